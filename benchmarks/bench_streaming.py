"""Benchmark: the streaming estimator's latency per 40 Hz sample on one core, torch against
onnxruntime (the baseline and the deployable runtime, in one process, on the same samples).

Reads what the lifts stage left (``data/lifts/ensemble.pt``, ``ensemble.onnx``, ``lifts.csv``)
and stage 04's calibration; run ``make repro`` first. Per runtime: the whole engine's cost per
``SiteEstimator.step`` (causal mechanics, ring buffer, network, interval, segmenter) and the
network alone on one window, p50 / p99 / mean; the model's size in bytes. Goal: p99 <= 1 ms.
Writes ``benchmarks/results/streaming.json``.
"""

from __future__ import annotations

import json
import platform
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "benchmarks" / "results" / "streaming.json"
N_SAMPLES = 5000  # timed samples per runtime (one test log, repeated if shorter)
N_WINDOWS = 3000  # timed single-window network calls per runtime


def main() -> dict:
    """Time both runtimes on the same test log; write the JSON result."""
    sys.path.insert(0, str(ROOT / "src"))
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import torch
    from _latency import latency_ms

    from lib import datasets, lifts, mechanics, online_mechanics, paths, streaming, uncertainty
    from lib.onnx_export import OnnxModel
    from lib.stage import load_params

    params = load_params(ROOT)
    out_dir = ROOT / params["lifts"]["lifts_dir"]
    needed = [out_dir / n for n in ("ensemble.pt", "ensemble.onnx", "lifts.csv")]
    if not all(p.is_file() for p in needed):
        raise SystemExit(
            f"missing {[str(p) for p in needed if not p.is_file()]}: run `make repro` first"
        )
    torch.set_num_threads(1)
    machine = params["specific"]["machine"]
    mech = params["mechanical"]
    decoded_dir = paths.decoded_dir(ROOT)
    index = datasets.load_index(decoded_dir)
    weighed = pd.read_csv(out_dir / "lifts.csv", dtype={"log_id": str})
    log_id = weighed.log_id.value_counts().sort_index().idxmax()
    row = index[index.log_id == log_id].iloc[0]
    table = pd.read_parquet(decoded_dir / row.path)
    while len(table) < N_SAMPLES + 100:  # a longer "log": the same samples again, time shifted
        shifted = table.assign(
            t_s=table.t_s + table.t_s.iloc[-1] + 1.0 / params["decode"]["rate_hz"]
        )
        table = pd.concat([table, shifted], ignore_index=True)
    ensemble, extra = streaming.load_ensemble(out_dir / "ensemble.pt")
    calibration = mechanics.Calibration.from_dict(
        json.loads((ROOT / mech["estimates_dir"] / mechanics.CALIBRATION_FILE).read_text())[machine]
    )
    site = dict(
        calibration=calibration,
        mechanics_settings=online_mechanics.OnlineMechanicsSettings(
            mech["process_fraction_per_sqrt_s"],
            mech["min_measurement_fraction"],
            mech["gate_sigma"],
        ),
        scaler=datasets.WindowScaler.from_state_dict(extra["scaler"]),
        interval=uncertainty.IntervalCalibration.from_dict(extra["interval"]),
        features=extra["features"],
        length=int(extra["length"]),
        full_scale_kg=float(row.full_scale_load_kg),
        rate_hz=float(params["decode"]["rate_hz"]),
    )
    runtimes = {
        "torch": streaming.torch_network(ensemble),
        "onnxruntime": OnnxModel(out_dir / "ensemble.onnx", threads=1),
    }
    window = np.random.default_rng(0).standard_normal((1, site["length"], int(extra["n_features"])))
    window = window.astype(np.float32)
    result: dict = {"log_id": log_id, "samples_timed": N_SAMPLES, "windows_timed": N_WINDOWS}
    for name, net in runtimes.items():
        engine = streaming.SiteEstimator(streaming.SiteModel(network=net, **site))
        result[name] = {
            "step": streaming.step_latency_ms(engine, table, N_SAMPLES),
            "network_only": latency_ms(net, [window], repeats=N_WINDOWS),
        }
        print(
            f"{name}: step p50 {result[name]['step']['p50_ms']:.3f} ms, "
            f"p99 {result[name]['step']['p99_ms']:.3f} ms",
            flush=True,
        )
    result["onnx_bytes"] = int((out_dir / "ensemble.onnx").stat().st_size)
    result["checkpoint_bytes"] = int((out_dir / "ensemble.pt").stat().st_size)
    result["parameters"] = int(sum(p.numel() for p in ensemble.parameters()))
    result["p99_ratio_onnx_to_torch"] = (
        result["onnxruntime"]["step"]["p99_ms"] / result["torch"]["step"]["p99_ms"]
    )
    result["goal_p99_ms"] = lifts.GOALS["p99_latency_ms"]
    result["meets_goal"] = {
        n: result[n]["step"]["p99_ms"] <= lifts.GOALS["p99_latency_ms"] for n in runtimes
    }
    result["machine"] = {"processor": platform.processor() or platform.machine(), "threads": 1}
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {RESULT.relative_to(ROOT)}")
    return result


if __name__ == "__main__":
    main()
