"""A tiny decoded fleet on disk for the model-stage protocol tests (stages 05-07).

Each machine gets logs of a few payload levels (two logs per level, so every split can draw
from each); positive pressure follows the payload, the boom never lowers (every sample is
usable), and an optional mechanical estimate (stage 04's extra feature) is the payload plus
noise. Small enough that a network of width 0.02 trains an epoch in milliseconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from lib import datasets, mechanics
from lib.decode import FEATURES
from lib.models import RegressorConfig

FULL_SCALE_KG = {"M1": 10_000.0, "M2": 20_000.0, "M3": 15_000.0}
PAYLOAD_FRACTIONS = (0.0, 0.15, 0.3, 0.45, 0.6, 0.75)  # of full scale, two logs each
SCENARIOS = ("stationary", "incline")
SAMPLES_PER_LOG = 40
RATE_HZ = 40.0
LENGTH = 10  # window length of the tests (the reliability CNN needs >= 7)
STRIDE = 3
TINY = RegressorConfig(width=0.02)  # layers of 1..12 units


def _table(payload_fraction: float, rng: np.random.Generator) -> pd.DataFrame:
    n = SAMPLES_PER_LOG
    table = pd.DataFrame({"t_s": np.arange(n) / RATE_HZ})
    for f in FEATURES:
        table[f] = rng.normal(size=n)
    table["positive_pressure_pa"] = 1e6 * (1.0 + 4.0 * payload_fraction) + 2e4 * rng.normal(size=n)
    table["boom_velocity_rad_s"] = 0.0  # never lowering: every sample is usable
    table["boom_angle_rad"] = np.linspace(-0.4, 0.4, n)
    for f in FEATURES:
        table[f"gap_{f}"] = False
    table["gap_any"] = False
    return table


def write_fleet(out_dir: Path, machines: tuple[str, ...] = ("M1", "M2"), seed: int = 0) -> Path:
    """Decoded tables and ``index.csv`` of ``machines`` in ``out_dir``; returns ``out_dir``."""
    rng = np.random.default_rng(seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for machine in machines:
        k = 0
        for fraction in PAYLOAD_FRACTIONS:
            for _ in range(2):
                log_id = f"{machine}_{k:04d}"
                _table(fraction, rng).to_parquet(out_dir / f"{log_id}.parquet", index=False)
                rows.append(
                    {
                        "log_id": log_id,
                        "machine": machine,
                        "weighbridge_payload_kg": fraction * FULL_SCALE_KG[machine],
                        "scenario": SCENARIOS[k % len(SCENARIOS)],
                        "tags": "",
                        "calibration": False,
                        "full_scale_load_kg": FULL_SCALE_KG[machine],
                        "duration_s": SAMPLES_PER_LOG / 40.0,
                        "path": f"{log_id}.parquet",
                    }
                )
                k += 1
    pd.DataFrame(rows).to_csv(out_dir / "index.csv", index=False)
    return out_dir


def write_mechanical(decoded_dir: Path, out_dir: Path, noise_kg: float = 50.0) -> Path:
    """Stage-04-like estimates (payload + Gaussian noise) for every log of the fleet; weighable
    but for the first 30 samples (before the first weighing) and the last quarter of every
    100-sample block (the boom resting on its end stop)."""
    index = datasets.load_index(decoded_dir)
    rng = np.random.default_rng(1)
    for row in index.itertuples():
        estimate = row.weighbridge_payload_kg + noise_kg * rng.normal(size=SAMPLES_PER_LOG)
        rows = np.arange(SAMPLES_PER_LOG)
        weighable = (rows >= 30) & (rows % 100 < 75)
        table = pd.DataFrame(
            {mechanics.FEATURE_NAME: estimate, mechanics.WEIGHABLE_COLUMN: weighable}
        )
        mechanics.write_estimates(out_dir, row.log_id, table)
    return out_dir


SENSORS = ["boom_angle_rad", "positive_pressure_pa", "tilt_angle_rad"]  # the tests' features
