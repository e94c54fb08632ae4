"""Other fleet draws: the default profile re-run with another top-level ``seed``.

One simulated fleet is one draw: its machines, sessions and payloads come from ``seed``, and a
thesis verdict that flips when only the seed changes says more about the draw than about the
thesis. ``python -m lib.draws run --seed 7`` copies the project's tracked files (no data, no
reports) to a scratch folder, sets ``seed`` there, runs the whole ``dvc repro`` and keeps only
the stage results (``reports/results/*.json``: numbers and findings), under
``reports/draws/seed-7/`` with a ``draw.json`` saying which code made them. The report stage
(10) reads every draw there and marks a verdict that differs between draws as draw-dependent,
with each draw's verdict. A draw made from other code than the
current one is flagged in the report (``draw.json`` holds the source commit).

A draw costs one default ``dvc repro`` (about 25 min on 2 cores).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from lib import paths
from lib.stage import project_root

DRAW_FILE = "draw.json"
_SEED_LINE = re.compile(r"^seed: *\S+", re.M)


def draw_dir(root: Path, seed: int) -> Path:
    """``reports/draws/seed-<seed>``."""
    return paths.draws_dir(root) / f"seed-{int(seed)}"


def _git(root: Path, *args: str) -> str:
    done = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, check=False)
    return done.stdout.strip() if done.returncode == 0 else ""


REPORT_ONLY = ("src/lib/report.py", "src/lib/draws.py", "notebooks/10_report.ipynb")
"""The report stage's own code: it does not make a draw's metrics, so it is not fingerprinted
(a better report must not orphan the draws made before it)."""


def _digest(files: Mapping[str, bytes], params_text: str) -> str:
    digest = hashlib.sha256()
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + files[name])
    digest.update(_SEED_LINE.sub("seed:", params_text).encode())
    return digest.hexdigest()


def _fingerprinted(name: str) -> bool:
    code = name.startswith(("src/", "notebooks/")) and name.endswith((".py", ".ipynb"))
    return (code or name == "dvc.yaml") and name not in REPORT_ONLY


def code_fingerprint(root: Path) -> str:
    """SHA-256 of what makes a draw's metrics: ``src/`` and ``notebooks/`` (but the report
    stage's ``REPORT_ONLY``), ``dvc.yaml`` and ``params.yaml`` with its seed blanked, so every
    draw of the same code and profile shares it."""
    root = Path(root)
    names = [
        p.relative_to(root).as_posix()
        for d in ("src", "notebooks")
        for p in (root / d).rglob("*")
        if p.is_file()
    ]
    files = {n: (root / n).read_bytes() for n in [*names, "dvc.yaml"] if _fingerprinted(n)}
    return _digest(files, (root / "params.yaml").read_text())


def commit_fingerprint(root: Path, commit: str) -> str | None:
    """``code_fingerprint`` of a commit's tree (None when git cannot read it)."""
    listed = _git(root, "ls-tree", "-r", "--name-only", commit)
    if not listed:
        return None
    files = {}
    for name in [*filter(_fingerprinted, listed.splitlines()), "params.yaml"]:
        done = subprocess.run(
            ["git", "show", f"{commit}:{name}"], cwd=root, capture_output=True, check=False
        )
        if done.returncode != 0:
            return None
        files[name] = done.stdout
    params = files.pop("params.yaml").decode()
    return _digest(files, params)


def draw_code(root: Path, record: Mapping[str, Any]) -> str | None:
    """The fingerprint of a draw's code: recomputed from its commit when it was made from a
    clean tree (so the definition may evolve), else the one it recorded."""
    commit = record.get("commit")
    if commit and not record.get("dirty"):
        return commit_fingerprint(root, str(commit)) or record.get("code")
    return record.get("code")


def source_state(root: Path) -> dict[str, Any]:
    """The commit the draw is made from, whether the work tree differs from it, and the code
    fingerprint the report compares with its own."""
    return {
        "commit": _git(root, "rev-parse", "HEAD") or None,
        "dirty": bool(_git(root, "status", "--porcelain", "--untracked-files=no")),
        "code": code_fingerprint(root),
    }


def with_seed(params_text: str, seed: int) -> str:
    """``params.yaml`` text with its top-level ``seed`` replaced (comments kept)."""
    if not _SEED_LINE.search(params_text):
        raise ValueError("params.yaml has no top-level `seed:` line")
    return _SEED_LINE.sub(f"seed: {int(seed)}", params_text, count=1)


def copy_project(root: Path, dest: Path) -> Path:
    """The tracked and unignored files of ``root`` without data/ and reports/ (the outputs),
    as a fresh git repository at ``dest`` (DVC needs one)."""
    listed = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard", "-z"],
        cwd=root,
        capture_output=True,
        check=True,
    ).stdout.split(b"\0")
    for name in filter(None, (f.decode() for f in listed)):
        if name.startswith(("reports/", "data/")) and not name.endswith(".gitignore"):
            continue
        source = root / name
        if source.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, dest / name)
    (dest / "dvc.lock").unlink(missing_ok=True)
    (dest / paths.DRAWS).mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "GIT_AUTHOR_NAME": "draw", "GIT_COMMITTER_NAME": "draw"}
    env |= {"GIT_AUTHOR_EMAIL": "draw@localhost", "GIT_COMMITTER_EMAIL": "draw@localhost"}
    for cmd in (["init", "-q"], ["add", "-A"], ["commit", "-q", "-m", "draw"]):
        subprocess.run(["git", *cmd], cwd=dest, env=env, check=True, capture_output=True)
    return dest


def run_draw(root: Path, seed: int, workdir: Path | None = None) -> Path:
    """Run the default profile with ``seed`` in a scratch copy; keep its stage results under
    ``draw_dir(root, seed)``. The current ``params.yaml`` must hold the default profile."""
    root = Path(root).resolve()
    params = (root / "params.yaml").read_text()
    if not params.lstrip().startswith("# Default profile"):
        raise ValueError("params.yaml holds another profile; `git checkout params.yaml` first")
    started, source = time.time(), source_state(root)  # the code as copied, not as it ends
    with tempfile.TemporaryDirectory(dir=workdir) as scratch:
        repo = copy_project(root, Path(scratch) / "repo")
        (repo / "params.yaml").write_text(with_seed(params, seed))
        env = dict(os.environ)
        env["PYTHONPATH"] = str(repo / "src")
        env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
        print(f"draw seed {seed}: dvc repro in {repo} (about 25 min on 2 cores)", flush=True)
        subprocess.run([sys.executable, "-m", "dvc", "repro"], cwd=repo, env=env, check=True)
        out = draw_dir(root, seed)
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir(parents=True)
        # the full results (findings included); the headline metrics hold numbers only
        for results in sorted((repo / paths.RESULTS).glob("*.json")):
            shutil.copy2(results, out / results.name)
    record = {"seed": int(seed), **source, "wall_s": round(time.time() - started)}
    (out / DRAW_FILE).write_text(json.dumps(record, indent=2) + "\n")
    print(f"draw seed {seed}: results in {out}", flush=True)
    return out


def load_draws(root: Path) -> dict[int, dict[str, Any]]:
    """Every stored draw: seed -> ``{"draw": draw.json, "metrics": {stage: metrics}}``."""
    found: dict[int, dict[str, Any]] = {}
    base = paths.draws_dir(root)
    for folder in sorted(base.glob("seed-*")) if base.is_dir() else []:
        record_file = folder / DRAW_FILE
        if not record_file.is_file():
            raise ValueError(f"{folder} has no {DRAW_FILE}: not a draw made by lib.draws")
        record = json.loads(record_file.read_text())
        metrics = {
            p.stem: json.loads(p.read_text()) for p in folder.glob("*.json") if p != record_file
        }
        found[int(record["seed"])] = {"draw": record, "metrics": metrics}
    return found


def verdicts_of(metrics: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, str]]:
    """finding id -> {stage: verdict} from one draw's stage metrics."""
    out: dict[str, dict[str, str]] = {}
    for stage, m in metrics.items():
        for finding_id, entry in (m.get("findings") or {}).items():
            out.setdefault(finding_id, {})[stage] = str(entry["verdict"])
    return out


def main(argv: list[str] | None = None) -> int:
    """``python -m lib.draws run --seed N [--seed M ...]``: make and store draws."""
    parser = argparse.ArgumentParser(prog="python -m lib.draws", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run the default profile on other fleet draws")
    run.add_argument("--seed", type=int, action="append", required=True)
    run.add_argument("--workdir", type=Path, default=None, help="scratch space (default: /tmp)")
    args = parser.parse_args(argv)
    root = project_root()
    for seed in args.seed:
        run_draw(root, seed, args.workdir)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
