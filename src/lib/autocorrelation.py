"""Autocorrelation of decoded signals (thesis 3.5.2, Figure 3.5): where the boom rings.

The thesis read the boom's oscillation period off the autocorrelation of boom angular
acceleration (a peak near lag 50 at 40 Hz) and chose a window of 20 samples against it.
Each log's ACF is computed with statsmodels; a machine's ACF is the length-weighted mean over
its logs (concatenating logs would correlate unrelated sessions across their seams).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from lib.thesis import THESIS_MACHINES


@dataclass(frozen=True)
class PooledAcf:
    """Length-weighted mean ACF over several logs, with a 95 % band under white noise."""

    acf: np.ndarray  # lags 0..max_lag
    band: np.ndarray  # half-width of the 95 % band per lag (Bartlett, from the pooled ACF)
    n_samples: int
    n_logs: int


def log_acf(values: np.ndarray, max_lag: int) -> np.ndarray | None:
    """ACF of one log's finite run (NaNs split nothing: the longest finite run is used)."""
    from statsmodels.tsa.stattools import acf

    finite = np.isfinite(values)
    if not finite.any():
        return None
    # longest run of finite samples
    edges = np.flatnonzero(np.diff(np.r_[0, finite.astype(int), 0]))
    starts, ends = edges[::2], edges[1::2]
    k = int(np.argmax(ends - starts))
    run = np.asarray(values[starts[k] : ends[k]], dtype=float)
    if run.size <= max_lag + 1 or np.std(run) == 0:
        return None
    return np.asarray(acf(run, nlags=max_lag, fft=True))


def pooled_acf(series: Iterable[np.ndarray], max_lag: int) -> PooledAcf:
    """Length-weighted mean ACF of several logs; the band is Bartlett's formula on it."""
    total = np.zeros(max_lag + 1)
    n_samples = n_logs = 0
    for values in series:
        acf = log_acf(values, max_lag)
        if acf is None:
            continue
        n = int(np.isfinite(values).sum())
        total += n * acf
        n_samples += n
        n_logs += 1
    if n_logs == 0:
        raise ValueError(f"no log is longer than max_lag={max_lag} samples with a varying signal")
    mean = total / n_samples
    # Bartlett: var(r_k) = (1 + 2 sum_{j<k} r_j^2) / N
    cumulative = np.r_[0.0, 0.0, np.cumsum(mean[1:-1] ** 2)]
    band = 1.96 * np.sqrt((1.0 + 2.0 * cumulative) / n_samples)
    band[0] = 0.0
    return PooledAcf(mean, band, n_samples, n_logs)


def dominant_peak_lag(acf: np.ndarray, min_lag: int = 2) -> int:
    """Lag of the first dominant local maximum after the ACF first drops below zero (0 if none).

    The first peak after the first zero crossing is the period of the dominant oscillation; a
    peak counts only if it reaches 80 % of the highest one, so a noisy wiggle is not the period.
    """
    acf = np.asarray(acf, dtype=float)
    below = np.flatnonzero(acf[min_lag:] < 0)
    if below.size == 0:
        return 0
    start = int(below[0]) + min_lag
    tail = acf[start:]
    peaks = np.flatnonzero((tail[1:-1] > tail[:-2]) & (tail[1:-1] >= tail[2:])) + 1
    if peaks.size == 0:
        return 0
    dominant = peaks[tail[peaks] >= 0.8 * tail[peaks].max()]
    return int(start + dominant[0])


def pooled_by_machine(
    index: pd.DataFrame,
    decoded_dir: Path,
    signal: str,
    max_lag: int,
    machine_order: Sequence[str] = THESIS_MACHINES,
) -> dict[str, PooledAcf]:
    """Pooled ACF of ``signal`` per machine over its regular (non-calibration) logs.

    Machines named in ``machine_order`` come first, in that order (the thesis's fleet order for
    the figures); any other machine follows in index order.
    """
    regular = index[~index.calibration]
    pooled = {}
    for machine, logs in regular.groupby("machine", sort=False):
        series = (
            pd.read_parquet(Path(decoded_dir) / path, columns=[signal])[signal].to_numpy()
            for path in logs.path
        )
        pooled[machine] = pooled_acf(series, max_lag)
    order = [m for m in machine_order if m in pooled] + [
        m for m in pooled if m not in machine_order
    ]
    return {m: pooled[m] for m in order}


def peak_table(pooled: Mapping[str, PooledAcf], rate_hz: float) -> pd.DataFrame:
    """Per machine: dominant peak lag (0 = none), its period (s, NaN if none), the ACF there,
    whether it lies outside the white-noise band (significant) and the number of logs."""
    rows = []
    for machine, result in pooled.items():
        lag = dominant_peak_lag(result.acf)
        rows.append(
            {
                "machine": machine,
                "peak_lag": lag,
                "period_s": lag / rate_hz if lag else np.nan,
                "acf_at_peak": result.acf[lag] if lag else np.nan,
                "outside_band": bool(lag and abs(result.acf[lag]) > result.band[lag]),
                "logs": result.n_logs,
            }
        )
    return pd.DataFrame(rows).set_index("machine")


def peak_metrics(peaks: pd.DataFrame) -> dict[str, dict[str, int | float | bool]]:
    """The stage's per-machine metrics from ``peak_table``: a machine without a peak has
    ``peak_lag`` 0 and ``period_s`` 0.0 (JSON has no NaN)."""
    return {
        "peak_lag": {m: int(v) for m, v in peaks.peak_lag.items()},
        "period_s": {m: (float(v) if np.isfinite(v) else 0.0) for m, v in peaks.period_s.items()},
        "significant": {m: bool(v) for m, v in peaks.outside_band.items()},
    }
