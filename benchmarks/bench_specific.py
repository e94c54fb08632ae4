"""Benchmark: training throughput (sequences/s) of the specific model, default width vs the thesis's
full width, in one process on the same synthetic windows (10 inputs, 20 steps, batch 256).

The default model is the chosen configuration of the last default-profile run when
``data/specific/config.json`` exists, else the thesis architecture at width 0.1. Writes
``benchmarks/results/specific.json`` with both rates and their ratio.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "benchmarks" / "results" / "specific.json"
N_FEATURES, LENGTH, BATCH = 10, 20, 256
WINDOWS = {"default": 20_000, "thesis_full_width": 2_048}  # per timed epoch


def _data(n_samples: int, seed: int):
    """A SequenceData of random features (one log per 2 000 samples) and payload labels."""
    from lib.datasets import SequenceData

    rng = np.random.default_rng(seed)
    n_logs = n_samples // 2000
    logs = pd.DataFrame(
        {
            "log_id": [f"B_{i:04d}" for i in range(n_logs)],
            "weighbridge_payload_kg": rng.uniform(0, 6000, n_logs),
            "full_scale_load_kg": 12500.0,
        }
    )
    log_pos = np.repeat(np.arange(n_logs, dtype=np.int32), 2000)
    starts = np.concatenate([k * 2000 + np.arange(2000 - LENGTH + 1) for k in range(n_logs)])
    return SequenceData(
        features=rng.standard_normal((n_logs * 2000, N_FEATURES)).astype(np.float32),
        targets_kg=logs.weighbridge_payload_kg.to_numpy(np.float32)[log_pos],
        log_pos=log_pos,
        starts=starts.astype(np.int64),
        length=LENGTH,
        feature_names=[f"f{i}" for i in range(N_FEATURES)],
        logs=logs,
    )


def main() -> dict:
    """Train one epoch of each model on the same windows; write the JSON result."""
    sys.path.insert(0, str(ROOT / "src"))
    import torch

    from lib import models, training
    from lib.stage import load_params

    params = load_params(ROOT)
    torch.set_num_threads(int(params["threads"]))
    chosen = ROOT / params["specific"]["model_dir"] / "config.json"
    if chosen.exists():
        default_cfg = models.RegressorConfig.from_dict(json.loads(chosen.read_text())["config"])
        source = str(chosen.relative_to(ROOT))
    else:
        default_cfg, source = models.RegressorConfig(width=0.1), "thesis architecture, width 0.1"
    configs = {"default": default_cfg, "thesis_full_width": models.THESIS_BEST}
    train, val = _data(40_000, 0), _data(4_000, 1)
    rates, counts = {}, {}
    for name, cfg in configs.items():
        training.seed_everything(0)
        model = models.PayloadRegressor(cfg, N_FEATURES, LENGTH)
        counts[name] = models.count_parameters(model)
        result = training.train_regressor(
            model,
            train,
            val,
            epochs=1,
            batch_size=BATCH,
            lr=1e-3,
            patience=1,
            seed=0,
            max_train_windows=WINDOWS[name],
            progress=None,
            device="cpu",
        )
        rates[name] = result.sequences_per_s
        print(f"{name}: {counts[name]:,} parameters, {rates[name]:,.0f} sequences/s")
    result = {
        "benchmark": "specific",
        "default_config_from": source,
        "parameters": counts,
        "sequences_per_s": rates,
        "ratio_default_over_full_width": rates["default"] / rates["thesis_full_width"],
        "threads": torch.get_num_threads(),
    }
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
