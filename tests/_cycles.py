"""A small decoded fleet of realistic weighing cycles on disk (one machine), for the tests of
the lifts stage's protocol and the streaming estimator: every log rests on the end stop,
raises, holds, lowers and rests again, twice, with the head pressure of its payload under the
calibrated torque balance of ``test_online_mechanics`` (so the mechanical model weighs it)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
from test_online_mechanics import (
    CALIBRATION,
    FULL_SCALE_KG,
    RATE_HZ,
    SETTINGS,
    STOP_RAD,
    pressure_for_payload_pa,
    smooth_step,
)

from lib.decode import FEATURES

__all__ = ["CALIBRATION", "FULL_SCALE_KG", "RATE_HZ", "SETTINGS", "cycle_log", "write_cycles"]
SENSORS = ["boom_angle_rad", "boom_velocity_rad_s", "positive_pressure_pa"]
PAYLOADS_KG = (0.0, 1500.0, 3000.0, 4500.0, 6000.0, 7500.0)


def cycle_log(payload_kg: float, seed: int, duration_s: float = 24.0) -> pd.DataFrame:
    """A decoded 40 Hz log of two lifts of ``payload_kg`` (every FEATURES column, gap masks)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, 1.0 / RATE_HZ)
    top = 0.2 + 0.1 * rng.random()
    up = np.zeros_like(t)
    for start in (2.0, 13.0):
        up += smooth_step(t, start, start + 2.5) - smooth_step(t, start + 6.0, start + 8.5)
    frame = STOP_RAD + (top - STOP_RAD) * up
    pitch = 0.005 * np.sin(0.5 * t)
    beta = frame + pitch
    velocity = np.gradient(beta, 1.0 / RATE_HZ)
    wdot = np.gradient(velocity, 1.0 / RATE_HZ)
    p_neg = np.full_like(t, 4.0e5)
    on_stop = frame <= STOP_RAD + 1e-9
    p_pos = np.where(on_stop, 2.0e5, pressure_for_payload_pa(frame, beta, wdot, p_neg, payload_kg))
    table = pd.DataFrame({"t_s": t})
    for name in FEATURES:
        table[name] = rng.normal(0.0, 0.01, t.size)
    table["boom_angle_rad"] = beta + rng.normal(0.0, 1e-3, t.size)
    table["pitch_angle_rad"] = pitch + rng.normal(0.0, 1e-3, t.size)
    table["boom_velocity_rad_s"] = velocity + rng.normal(0.0, math.radians(0.3), t.size)
    table["boom_acceleration_rad_s2"] = wdot + rng.normal(0.0, 0.02, t.size)
    table["positive_pressure_pa"] = p_pos + rng.normal(0.0, 5.0e4, t.size)
    table["negative_pressure_pa"] = p_neg + rng.normal(0.0, 2.0e4, t.size)
    for name in FEATURES:
        table[f"gap_{name}"] = False
    table["gap_any"] = False
    return table


def write_cycles(out_dir: Path, machine: str = "M1") -> Path:
    """Two logs per payload of ``PAYLOADS_KG`` and an ``index.csv`` in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for k, payload in enumerate(np.repeat(PAYLOADS_KG, 2)):
        log_id = f"{machine}_{k:04d}"
        table = cycle_log(float(payload), seed=k)
        table.to_parquet(out_dir / f"{log_id}.parquet", index=False)
        rows.append(
            {
                "log_id": log_id,
                "machine": machine,
                "weighbridge_payload_kg": float(payload),
                "scenario": ("stationary", "driving")[k % 2],
                "tags": "",
                "calibration": False,
                "full_scale_load_kg": FULL_SCALE_KG,
                "duration_s": len(table) / RATE_HZ,
                "path": f"{log_id}.parquet",
            }
        )
    pd.DataFrame(rows).to_csv(out_dir / "index.csv", index=False)
    return out_dir
