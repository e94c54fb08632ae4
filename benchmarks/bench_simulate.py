"""Benchmark: generation of the default fleet (the ``simulate`` stage's work).

Each configuration runs in a fresh interpreter, so its peak memory (process tree, Dask workers
included: ``_child.run_child``) is its own:

* the default fleet (params.yaml ``simulate`` on ``cluster.workers`` local Dask workers):
  simulated seconds per wall second, the issue's goal >= 1000x on 2 cores;
* the same fleet on one worker (in-process): the speed-up from 1 to 2 workers;
* four times its hours: speed and peak RSS at 1x and 4x (memory should grow no more than
  linearly with hours);
* baselines in the same run: the L120H sessions one at a time (no batching), and a small L120H
  fleet integrated by the numpy reference loop (``kernel="numpy"``) against the compiled kernel.

It also writes a paper extrapolation to N machines from the per-task time and the bytes each
task writes (see ``extrapolate``). Writes ``benchmarks/results/simulate.json``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _child import ROOT, run_child  # noqa: E402

RESULT = ROOT / "benchmarks" / "results" / "simulate.json"
GOAL_REALTIME_FACTOR = 1000.0
STORAGE_BANDWIDTH_B_S = 1e9  # a shared file system over 10 GbE, for the extrapolation
TASK_OVERHEAD_S = 0.005  # Dask's per-task scheduling cost (its docs: ~1 ms; 5 ms is generous)
MACHINES = (1, 2, 4, 8, 16, 64)

CHILD = r"""
import json, sys, tempfile, time
from pathlib import Path
from lib import cluster
from lib.sim import dynamics, sessions
section, workers, kernel = json.loads(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
if kernel != "compiled":
    from dataclasses import replace
    dynamics.DEFAULT_OPTIONS = replace(dynamics.DEFAULT_OPTIONS, kernel=kernel)
with tempfile.TemporaryDirectory() as tmp:
    config = sessions.FleetConfig.from_params(section)
    where = cluster.ClusterConfig(workers=workers)
    started = time.perf_counter()
    plans = sessions.plan_sessions(config, 20240611, lazy=True)
    plan_s = time.perf_counter() - started
    raw, truth = Path(tmp) / "raw", Path(tmp) / "truth"
    report = sessions.generate(config, 20240611, raw, truth, None, where)
    written = sum(p.stat().st_size for p in Path(tmp).rglob("*") if p.is_file())
    n_tasks = len(sessions.batches(plans, config.batch_size, workers))
print(json.dumps({
    "sessions": len(report.manifest),
    "tasks": n_tasks,
    "workers": workers,
    "kernel": kernel,
    "simulated_s": report.simulated_s,
    "wall_s": report.wall_s,
    "planning_s": plan_s,
    "bytes_written": written,
    "realtime_factor": report.realtime_factor,
}))
"""


def run(section: dict, workers: int, kernel: str = "compiled") -> dict:
    """Generate a fleet in a fresh interpreter; its timing and peak memory."""
    result = run_child(CHILD, json.dumps(section), str(workers), kernel)
    print(f"  {workers} worker(s), {kernel}: {result['realtime_factor']:.0f}x", flush=True)
    return result


def extrapolate(one_worker: dict, cores_per_machine: int) -> dict:
    """Wall time and real-time factor on N machines, on paper, for a fleet with many batches.

    T(N) = planning + max(tasks x task_s / (N cores), bytes / storage bandwidth) + tasks x
    overhead; task_s and bytes per task come from the one-worker run of the default fleet.
    Planning is serial (on the client), so it bounds the speed-up of a fleet this size.
    """
    tasks = one_worker["tasks"]
    task_s = (one_worker["wall_s"] - one_worker["planning_s"]) / tasks
    bytes_per_task = one_worker["bytes_written"] / tasks
    rows = {}
    for n in MACHINES:
        compute_s = math.ceil(tasks / (n * cores_per_machine)) * task_s
        io_s = one_worker["bytes_written"] / STORAGE_BANDWIDTH_B_S
        wall = one_worker["planning_s"] + max(compute_s, io_s) + tasks * TASK_OVERHEAD_S
        many = tasks * task_s / (n * cores_per_machine)  # the same fleet cut into many tasks
        rows[str(n)] = {
            "wall_s_this_fleet": wall,
            "realtime_factor_many_tasks": one_worker["simulated_s"] / max(many, io_s),
        }
    return {
        "assumptions": {
            "cores_per_machine": cores_per_machine,
            "storage_bandwidth_b_s": STORAGE_BANDWIDTH_B_S,
            "task_overhead_s": TASK_OVERHEAD_S,
        },
        "tasks": tasks,
        "task_s": task_s,
        "bytes_written_per_task": bytes_per_task,
        "bytes_to_client_per_task": "a manifest row per session (~0.5 kB)",
        "bytes_written_per_simulated_s": one_worker["bytes_written"] / one_worker["simulated_s"],
        "storage_bound_realtime_factor": STORAGE_BANDWIDTH_B_S
        * one_worker["simulated_s"]
        / one_worker["bytes_written"],
        "machines": rows,
    }


def main() -> dict:
    """Run the configurations and write the JSON result."""
    sys.path.insert(0, str(ROOT / "src"))
    from lib.stage import load_params

    params = load_params(ROOT)
    default = dict(params["simulate"])
    workers = int(params["cluster"]["workers"])
    small = {
        **default,
        "machines": ["L120H"],
        "hours_per_machine": 0.1,
        "hours_overrides": {},
        "n_payloads_overrides": {},
        "n_payloads": 2,
        "include_fig34": False,
    }
    quadrupled = {
        **default,
        "hours_per_machine": 4 * default["hours_per_machine"],
        "hours_overrides": {k: 4 * v for k, v in (default.get("hours_overrides") or {}).items()},
    }
    fleet = run(default, workers)
    serial = run(default, 1)
    grown = run(quadrupled, workers)
    one_at_a_time = run({**small, "batch_size": 1}, 1)
    reference_loop = run(small, 1, "numpy")
    compiled = run(small, 1)
    result = {
        "benchmark": "simulate",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "default_fleet": fleet,
        "default_fleet_one_worker": serial,
        "four_times_the_hours": grown,
        "speedup_1_to_2_workers": fleet["realtime_factor"] / serial["realtime_factor"],
        "baseline_one_session_at_a_time": one_at_a_time,
        "speedup_vs_baseline": fleet["realtime_factor"] / one_at_a_time["realtime_factor"],
        "kernel": {
            "numpy_reference": reference_loop,
            "compiled": compiled,
            "speedup": compiled["realtime_factor"] / reference_loop["realtime_factor"],
        },
        "realtime_factor": {"1x": fleet["realtime_factor"], "4x": grown["realtime_factor"]},
        "peak_rss_mib": {"1x": fleet["peak_rss_mib"], "4x": grown["peak_rss_mib"]},
        "hours_ratio": grown["simulated_s"] / fleet["simulated_s"],
        "memory_growth_ratio": grown["peak_rss_mib"] / fleet["peak_rss_mib"],
        "extrapolation": extrapolate(serial, cores_per_machine=os.cpu_count() or 2),
        "goal_realtime_factor": GOAL_REALTIME_FACTOR,
        "goal_met": fleet["realtime_factor"] >= GOAL_REALTIME_FACTOR,
    }
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    print(json.dumps(main(), indent=2))
