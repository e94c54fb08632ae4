"""Run every benchmark in this folder (``bench_*.py``); each writes results/<name>.json."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

if __name__ == "__main__":
    selected = set(sys.argv[1:])
    for path in sorted(HERE.glob("bench_*.py")):
        name = path.stem.removeprefix("bench_")
        if selected and name not in selected:
            continue
        print(f"== benchmark {name}", flush=True)
        runpy.run_path(str(path), run_name="__main__")
