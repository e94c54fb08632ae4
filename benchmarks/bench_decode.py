"""Benchmark: reading and decoding CAN logs, fast path against the python-can/cantools reference.

In this process, on a few simulated logs: reading (the compiled candump parser vs python-can's
LogReader) and decoding (numpy over all frames of a message vs cantools per frame, the latter
on a slice); end to end, log file -> 40 Hz parquet table on the same files, ``decode.decode_log``
(what a stage task runs per log) against python-can's reader + cantools per frame + the same
resampling and parquet writing. Ratios are fast / reference.

The stage path, each run in a fresh interpreter (``_child.run_child``: peak RSS of the process
tree, Dask workers included): ``decode.decode_dataset`` on the default fleet's logs (1x) on one
worker and on ``cluster.workers`` local Dask workers (the speed-up from 1 to 2 workers), and on
four times the hours (4x: the 1x logs hard-linked under new names), for memory against hours.
A paper extrapolation to N machines comes from the per-log time and bytes. Writes
``benchmarks/results/decode.json``.
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _child import ROOT, run_child  # noqa: E402

RESULT = ROOT / "benchmarks" / "results" / "decode.json"
REFERENCE_DECODE_FRAMES = 100_000  # cantools per frame is slow: time it on a slice
GOAL_END_TO_END_FRAMES_PER_S = 2e6  # issue 20: log file -> 40 Hz parquet, one process
STORAGE_BANDWIDTH_B_S = 1e9  # a shared file system over 10 GbE, for the extrapolation
TASK_OVERHEAD_S = 0.005  # Dask's per-task scheduling cost (its docs: ~1 ms; 5 ms is generous)
MACHINES = (1, 2, 4, 8, 16, 64)

STAGE_CHILD = r"""
import json, sys, time
from pathlib import Path
import pandas as pd
from lib import cluster, decode
from lib.stage import load_params
raw, out, workers = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3])
specs = decode.mapping_from_params(load_params(Path.cwd())["decode"]["signals"])
started = time.perf_counter()
index, bad = decode.decode_dataset(
    raw, out, specs, progress=None, cluster_config=cluster.ClusterConfig(workers=workers)
)
wall = time.perf_counter() - started
frames = int(bad.frames.sum())
print(json.dumps({
    "logs": len(index), "frames": frames, "hours": float(index.duration_s.sum() / 3600),
    "workers": workers, "wall_s": wall, "frames_per_s": frames / wall,
    "bytes_read": sum((raw / f).stat().st_size for f in pd.read_csv(raw / "manifest.csv").file),
    "bytes_written": sum(p.stat().st_size for p in out.iterdir()),
}))
"""


def _rate(n: int, seconds: float) -> float:
    return n / seconds if seconds > 0 else float("inf")


def _end_to_end(logs: list[Path], db, specs, tmp: Path) -> tuple[float, float]:
    """Seconds for log files -> 40 Hz parquet tables: the fast path, then the reference path."""
    from lib import bus, decode

    fast_dir, reference_dir = tmp / "e2e_fast", tmp / "e2e_reference"
    fast_dir.mkdir()
    reference_dir.mkdir()
    started = time.perf_counter()
    for path in logs:
        table, _ = decode.decode_log(path, db, specs)
        table.to_parquet(fast_dir / f"{path.stem}.parquet")
    fast_s = time.perf_counter() - started
    started = time.perf_counter()
    for path in logs:
        signals, _ = decode.decode_signals_reference(bus.read_frames_reference(path), db, specs)
        table, _ = decode.resample(signals)
        table.to_parquet(reference_dir / f"{path.stem}.parquet")
    return fast_s, time.perf_counter() - started


def main() -> dict:
    """Time the fast and reference paths on the same logs; write the JSON result."""
    sys.path.insert(0, str(ROOT / "src"))
    import cantools

    from lib import bus, decode
    from lib.sim import sessions
    from lib.stage import load_params

    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "raw"
        config = sessions.FleetConfig.from_params(
            {
                "machines": ["L120H"],
                "hours_per_machine": 0.05,
                "session_s": [60.0, 120.0],
                "n_payloads": 2,
                "include_fig34": False,
            }
        )
        sessions.generate(config, 1, raw, Path(tmp) / "truth", progress=None)
        logs = sorted((raw / "logs").glob("*.log"))
        db = cantools.database.load_file(str(raw / "fleet.dbc"))
        specs = decode.mapping_from_params(load_params(ROOT)["decode"]["signals"])

        started = time.perf_counter()
        fast = [bus.read_frames(p)[0] for p in logs]
        fast_read_s = time.perf_counter() - started
        started = time.perf_counter()
        for p in logs:
            bus.read_frames_reference(p)
        reference_read_s = time.perf_counter() - started
        n_frames = sum(len(f.can_id) for f in fast)

        started = time.perf_counter()
        for frames in fast:
            decode.decode_signals(frames, db, specs)
        fast_decode_s = time.perf_counter() - started
        first = fast[0]
        count = min(REFERENCE_DECODE_FRAMES, len(first.can_id))
        sliced = bus.Frames(first.timestamp_us[:count], first.can_id[:count], first.data[:count])
        started = time.perf_counter()
        decode.decode_signals_reference(sliced, db, specs)
        reference_decode_s = time.perf_counter() - started

        fast_e2e_s, reference_e2e_s = _end_to_end(logs, db, specs, Path(tmp))

    result = {
        "benchmark": "decode",
        "logs": len(logs),
        "frames": n_frames,
        "read_frames_per_s": {
            "fast": _rate(n_frames, fast_read_s),
            "python_can": _rate(n_frames, reference_read_s),
        },
        "decode_frames_per_s": {
            "vectorized": _rate(n_frames, fast_decode_s),
            "cantools_per_frame": _rate(count, reference_decode_s),
        },
    }
    result["read_speedup"] = (
        result["read_frames_per_s"]["fast"] / result["read_frames_per_s"]["python_can"]
    )
    result["end_to_end_frames_per_s"] = _rate(n_frames, fast_e2e_s)
    result["end_to_end_reference_frames_per_s"] = _rate(n_frames, reference_e2e_s)
    result["end_to_end_speedup_vs_reference"] = reference_e2e_s / fast_e2e_s
    result["goal_end_to_end_frames_per_s"] = GOAL_END_TO_END_FRAMES_PER_S
    result["goal_met"] = result["end_to_end_frames_per_s"] >= GOAL_END_TO_END_FRAMES_PER_S
    result["decode_speedup"] = (
        result["decode_frames_per_s"]["vectorized"]
        / result["decode_frames_per_s"]["cantools_per_frame"]
    )
    result["stage_path"] = stage_path()
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(result, indent=2) + "\n")
    return result


def _quadrupled(raw: Path, dest: Path) -> None:
    """``raw``'s logs four times under new names (hard links: no extra disk), same DBC."""
    import pandas as pd

    (dest / "logs").mkdir(parents=True)
    for name in ("fleet.dbc", "machines.csv"):
        os.link(raw / name, dest / name)
    manifest = pd.read_csv(raw / "manifest.csv")
    parts = []
    for copy in range(4):
        part = manifest.copy()
        part["log_id"] = [f"{lid}_{copy}" for lid in manifest.log_id]
        part["file"] = [f"logs/{lid}_{copy}.log" for lid in manifest.log_id]
        for src, new in zip(manifest.file, part.file, strict=True):
            os.link(raw / src, dest / new)
        parts.append(part)
    pd.concat(parts).to_csv(dest / "manifest.csv", index=False)


def extrapolate(one_worker: dict, cores_per_machine: int) -> dict:
    """Wall time and frames/s on N machines, on paper, from the one-worker run of the stage.

    T(N) = max(logs x log_s / (N cores), bytes read / storage bandwidth) + logs x overhead:
    every log is a task of its own; the client gets back ~1 kB per log (its counts).
    """
    logs = one_worker["logs"]
    log_s = one_worker["wall_s"] / logs
    io_s = (one_worker["bytes_read"] + one_worker["bytes_written"]) / STORAGE_BANDWIDTH_B_S
    rows = {}
    for n in MACHINES:
        compute_s = math.ceil(logs / (n * cores_per_machine)) * log_s
        wall = max(compute_s, io_s) + logs * TASK_OVERHEAD_S / (n * cores_per_machine)
        rows[str(n)] = {"wall_s": wall, "frames_per_s": one_worker["frames"] / wall}
    return {
        "assumptions": {
            "cores_per_machine": cores_per_machine,
            "storage_bandwidth_b_s": STORAGE_BANDWIDTH_B_S,
            "task_overhead_s": TASK_OVERHEAD_S,
        },
        "tasks": logs,
        "task_s": log_s,
        "bytes_read_per_task": one_worker["bytes_read"] / logs,
        "bytes_written_per_task": one_worker["bytes_written"] / logs,
        "bytes_to_client_per_task": "the log's bad-frame counts and table summary (~1 kB)",
        "storage_bound_frames_per_s": one_worker["frames"] / io_s,
        "machines": rows,
    }


def stage_path() -> dict:
    """``decode_dataset`` on the default fleet's logs: 1 and N workers, 1x and 4x the hours."""
    from lib.sim import sessions
    from lib.stage import load_params

    params = load_params(ROOT)
    workers = int(params["cluster"]["workers"])
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        config = sessions.FleetConfig.from_params(params["simulate"])
        sessions.generate(config, int(params["seed"]), tmp / "raw", tmp / "truth", None)
        _quadrupled(tmp / "raw", tmp / "raw4")
        runs = {}
        for label, raw, n in (
            ("1x_1", "raw", 1),
            ("1x_n", "raw", workers),
            ("4x_n", "raw4", workers),
        ):
            runs[label] = run_child(STAGE_CHILD, str(tmp / raw), str(tmp / f"out_{label}"), str(n))
            print(f"  {label}: {runs[label]['frames_per_s'] / 1e6:.2f} M frames/s", flush=True)
    one, many, grown = runs["1x_1"], runs["1x_n"], runs["4x_n"]
    return {
        "one_worker": one,
        "workers": many,
        "four_times_the_hours": grown,
        "speedup_1_to_n_workers": many["frames_per_s"] / one["frames_per_s"],
        "peak_rss_mib": {"1x": many["peak_rss_mib"], "4x": grown["peak_rss_mib"]},
        "memory_growth_ratio": grown["peak_rss_mib"] / many["peak_rss_mib"],
        "hours_ratio": grown["hours"] / many["hours"],
        "extrapolation": extrapolate(one, cores_per_machine=os.cpu_count() or 2),
    }


if __name__ == "__main__":
    print(json.dumps(main(), indent=2))
