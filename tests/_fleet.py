"""A small decoded fleet of three machines of different sizes on disk, with stage 04's outputs,
for the leave-one-machine-out study (``lib.protocols.universal``).

Each machine's logs are ``_cycles.cycle_log`` weighing cycles with payloads a fixed set of
fractions of its full scale, and both cylinder pressures multiplied by the machine's pressure
factor ``s``; its calibration is ``_cycles.CALIBRATION`` with the effective area divided by
``s``, so the torque balance still returns the payload. Two calibration lifts per machine
(empty and near full scale, ``calibration=True``), an ``index.csv`` as
``lib.datasets.load_index`` reads it, and the estimates folder stage 04 writes
(``mechanics.write_calibrations`` and ``mechanics.estimate_logs``).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pandas as pd
from _cycles import CALIBRATION, RATE_HZ, SETTINGS, cycle_log

from lib import mechanics

__all__ = ["MACHINES", "RATE_HZ", "SETTINGS", "calibration_of", "write_fleet"]
# name -> (full scale kg, pressure factor); index order is neither alphabetical nor by size
MACHINES: dict[str, tuple[float, float]] = {
    "C": (12500.0, 1.0),
    "A": (18000.0, 0.8),
    "B": (9000.0, 1.3),
}
PAYLOAD_FRACTIONS = (0.0, 0.12, 0.24, 0.36, 0.48, 0.6)  # of full scale, two logs each
CALIBRATION_FRACTIONS = (0.0, 0.9)  # the two calibration lifts: empty and near full scale


def calibration_of(machine: str) -> mechanics.Calibration:
    """The machine's stage-04 calibration: the cycles' balance for its pressure factor."""
    factor = MACHINES[machine][1]
    params = dict(CALIBRATION.params)
    params["effective_area_m2"] /= factor
    return replace(CALIBRATION, params=params)


def _log(payload_kg: float, factor: float, seed: int) -> pd.DataFrame:
    table = cycle_log(payload_kg, seed)
    for column in ("positive_pressure_pa", "negative_pressure_pa"):
        table[column] *= factor
    return table


def write_fleet(root: Path, machines: tuple[str, ...] = tuple(MACHINES)) -> Path:
    """``root/decoded`` (tables and ``index.csv``) and ``root/estimates`` (stage 04's
    calibration file and per-log estimates) of ``machines``; returns ``root``."""
    decoded = root / "decoded"
    decoded.mkdir(parents=True, exist_ok=True)
    rows = []
    seed = 0
    for machine in machines:
        full_scale, factor = MACHINES[machine]
        plan = [(f, False) for f in PAYLOAD_FRACTIONS for _ in range(2)]
        plan += [(f, True) for f in CALIBRATION_FRACTIONS]
        for k, (fraction, calibration) in enumerate(plan):
            log_id = f"{machine}_{k:04d}"
            payload = round(fraction * full_scale, 1)
            table = _log(payload, factor, seed)
            seed += 1
            table.to_parquet(decoded / f"{log_id}.parquet", index=False)
            rows.append(
                {
                    "log_id": log_id,
                    "machine": machine,
                    "weighbridge_payload_kg": payload,
                    "scenario": "calibration" if calibration else ("stationary", "driving")[k % 2],
                    "tags": "",
                    "calibration": calibration,
                    "full_scale_load_kg": full_scale,
                    "duration_s": len(table) / RATE_HZ,
                    "path": f"{log_id}.parquet",
                }
            )
    index = pd.DataFrame(rows)
    index.to_csv(decoded / "index.csv", index=False)
    estimates = root / "estimates"
    calibrations = {m: calibration_of(m) for m in machines}
    mechanics.write_calibrations(estimates, calibrations)
    mechanics.estimate_logs(
        index,
        decoded,
        estimates,
        calibrations,
        RATE_HZ,
        SETTINGS.process_fraction_per_sqrt_s,
        SETTINGS.min_measurement_fraction,
        SETTINGS.gate_sigma,
    )
    return root
