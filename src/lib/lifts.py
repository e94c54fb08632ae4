"""Per-lift weighing: each lift's weight from the estimates inside it, and the truck total.

Commercial loader scales report one weight per lift (bucket) and the running total of a
truck, specified at about +/- 1 % of full scale per bucket. Here a lift is a weighing interval
found by ``lib.segmentation`` from the decoded signals alone (raise start to the start of the
final lowering). Its weight, per estimator, is the **median** of that estimator's per-sample
estimates over the interval's *usable* samples: weighable for the torque balance (boom clear of
its end stop, not moving down: ``lib.online_mechanics``) and estimated by every estimator, so all
estimators are weighed on exactly the same samples. The median, not the mean, because the raise
and the settling after it carry inertia and friction transients that a scale must not average
in. A lift without ``min_samples`` usable samples is *not weighed*: it counts as a miss in the
within-tolerance shares and is left out of the errors.

Truck view: in the thesis's weighing sessions (and in the simulator) the bucket keeps one
weighed load through all lifts of a session, so a session of ``n`` lifts is read as ``n``
buckets tipped into one truck whose weighbridge total is ``n x`` the session's weighbridge
payload; a scale's total is the sum of its lift weights. Only sessions with at least two
weighed lifts count (a one-lift truck is the per-lift view again).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

GOALS = {  # issue 16's goals on the default profile (not thesis numbers: the thesis scored windows)
    "per_lift_within_1pct_fs_pct": 99.0,  # >= this share of L120H test lifts within +/- 1 % FS
    "residual_to_thesis_mae_ratio": 0.5,  # residual model's MAE <= this x the thesis architecture's
    "coverage_90_pct": (88.0, 92.0),  # the nominal 90 % interval's empirical coverage
    "p99_latency_ms": 1.0,  # per sample, one core
    "onnx_max_rel_diff": 1e-4,  # onnxruntime against torch
}
TOLERANCES_FS = {"within_1pct_fs_pct": 0.01, "within_0_5pct_fs_pct": 0.005}
MIN_SAMPLES = 8  # 0.2 s at 40 Hz: fewer usable samples and the lift is not weighed
TRUCK_MIN_LIFTS = 2
LIFT_COLUMNS = ("lift", "start_s", "end_s")


def lift_weights(
    t_s: np.ndarray,
    estimates_kg: Mapping[str, np.ndarray],
    usable: np.ndarray,
    lifts: pd.DataFrame,
    min_samples: int = MIN_SAMPLES,
) -> pd.DataFrame:
    """One row per lift of one log: ``n_samples`` usable in it and, per estimator, the median
    of its estimates there (NaN when fewer than ``min_samples``: not weighed)."""
    t = np.asarray(t_s, dtype=np.float64)
    keep = np.asarray(usable, dtype=bool)
    if keep.shape != t.shape:
        raise ValueError(f"usable has shape {keep.shape}, t_s {t.shape}")
    missing = [c for c in LIFT_COLUMNS if c not in lifts.columns]
    if missing:
        raise ValueError(f"lifts table lacks column(s) {missing}")
    values = {}
    for name, est in estimates_kg.items():
        arr = np.asarray(est, dtype=np.float64)
        if arr.shape != t.shape:
            raise ValueError(f"estimates {name!r} have shape {arr.shape}, t_s {t.shape}")
        values[name] = arr
    rows = []
    for lift in lifts.itertuples():
        inside = keep & (t >= lift.start_s) & (t <= lift.end_s)
        n = int(inside.sum())
        row = {"lift": int(lift.lift), "start_s": lift.start_s, "end_s": lift.end_s}
        row["n_samples"] = n
        for name, arr in values.items():
            row[name] = float(np.median(arr[inside])) if n >= min_samples else np.nan
        rows.append(row)
    columns = [*LIFT_COLUMNS, "n_samples", *values]
    return pd.DataFrame(rows, columns=columns)


def _errors(table: pd.DataFrame, estimator: str) -> np.ndarray:
    return (table[estimator] - table["weighbridge_payload_kg"]).to_numpy(np.float64)


def per_lift_metrics(
    table: pd.DataFrame, estimator: str, full_scale_kg: float
) -> dict[str, float | int | None]:
    """Shares of lifts within +/- 1 % and 0.5 % of full scale (a lift not weighed is a miss),
    MAE and worst |error| of the weighed lifts (None when none is), lift counts."""
    err = _errors(table, estimator)
    weighed = np.isfinite(err)
    out: dict[str, float | int | None] = {}
    for key, tol in TOLERANCES_FS.items():
        within = weighed & (np.abs(np.where(weighed, err, 0.0)) <= tol * full_scale_kg)
        out[key] = float(100.0 * within.mean()) if err.size else None
    out["mae_kg"] = float(np.mean(np.abs(err[weighed]))) if weighed.any() else None
    out["worst_kg"] = float(np.max(np.abs(err[weighed]))) if weighed.any() else None
    out["n_lifts"] = int(err.size)
    out["n_weighed"] = int(weighed.sum())
    return out


def metrics_table(
    table: pd.DataFrame, estimators: Sequence[str], full_scale_kg: float, by: str | None = None
) -> pd.DataFrame:
    """``per_lift_metrics`` per estimator (rows), or per (``by`` value, estimator)."""
    if by is None:
        return pd.DataFrame(
            {e: per_lift_metrics(table, e, full_scale_kg) for e in estimators}
        ).T.infer_objects()
    parts = {
        key: metrics_table(group, estimators, full_scale_kg)
        for key, group in table.groupby(by, sort=True)
    }
    return pd.concat(parts, names=[by, "estimator"])


def truck_totals(table: pd.DataFrame, estimators: Sequence[str]) -> pd.DataFrame:
    """Per session with at least ``TRUCK_MIN_LIFTS`` lifts weighed by every estimator: lifts,
    the weighbridge total (lifts x payload) and each estimator's sum of lift weights."""
    weighed = table.dropna(subset=list(estimators))
    rows = []
    for log_id, group in weighed.groupby("log_id", sort=True):
        if len(group) < TRUCK_MIN_LIFTS:
            continue
        row = {
            "log_id": log_id,
            "scenario": group["scenario"].iloc[0],
            "n_lifts": len(group),
            "truth_total_kg": float(group["weighbridge_payload_kg"].sum()),
        }
        row |= {e: float(group[e].sum()) for e in estimators}
        rows.append(row)
    columns = ["log_id", "scenario", "n_lifts", "truth_total_kg", *estimators]
    return pd.DataFrame(rows, columns=columns)


def truck_metrics(trucks: pd.DataFrame, estimators: Sequence[str]) -> dict[str, dict[str, object]]:
    """Per estimator: MAE of the truck totals (kg), and as % of the weighbridge total."""
    out: dict[str, dict[str, object]] = {}
    for e in estimators:
        err = (trucks[e] - trucks["truth_total_kg"]).to_numpy(np.float64)
        total = trucks["truth_total_kg"].to_numpy(np.float64)
        rel = np.abs(err[total > 0]) / total[total > 0]
        out[e] = {
            "mae_kg": float(np.mean(np.abs(err))) if err.size else None,
            "mape_pct": float(100.0 * rel.mean()) if rel.size else None,
            "n_trucks": int(err.size),
        }
    return out
