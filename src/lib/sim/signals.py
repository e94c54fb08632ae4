"""Signal primitives of the session builders: uniform draws, smooth steps, band-limited noise,
soft limits, engine-style lags, and the argument checks every builder shares.

Deterministic given a ``numpy.random.Generator`` (every draw is the caller's, in its order);
nothing here knows about machines or scenarios.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

MIN_SESSION_S = 20.0  # shortest session that holds one lift at low idle [L]


def uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    """One uniform draw from a (low, high) pair, as a Python float."""
    return float(rng.uniform(lo_hi[0], lo_hi[1]))


def ease(x: np.ndarray) -> np.ndarray:
    """Raised-cosine step 0 -> 1 on x in [0, 1] (clipped outside)."""
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(x, 0.0, 1.0))


def time_axis(n_steps: int, fs_hz: float) -> np.ndarray:
    """Sample times in seconds."""
    return np.arange(n_steps) / fs_hz


def smooth_noise(
    n: int, fs_hz: float, cutoff_hz: float, rms: float, rng: np.random.Generator
) -> np.ndarray:
    """Band-limited zero-mean noise with exactly the given RMS (Butterworth, zero phase).

    Used for slow, smooth variability (lever feathering, speed wobble, terrain); ``fs_hz`` may
    be samples per metre when the axis is distance.
    """
    if n <= 0:
        return np.zeros(0)
    pad = 64
    white = rng.standard_normal(n + 2 * pad)
    if rms == 0.0:
        return np.zeros(n)
    wn = min(0.99, max(1e-6, cutoff_hz / (fs_hz / 2.0)))
    sos = signal.butter(2, wn, output="sos")
    y = signal.sosfiltfilt(sos, white)[pad : pad + n]
    y = y - y.mean()
    std = float(y.std())
    return y * (rms / std) if std > 0 else np.zeros(n)


def soft_limit(x: np.ndarray, limit: float) -> np.ndarray:
    """Smoothly squash values into (−limit, limit)."""
    return limit * np.tanh(x / limit)


def first_order_lag(x: np.ndarray, fs_hz: float, tau_s: float, stages: int = 2) -> np.ndarray:
    """Cascaded first-order lag, started at rest on x[0]."""
    alpha = 1.0 - math.exp(-1.0 / (fs_hz * tau_s))
    y = x
    for _ in range(stages):
        y, _ = signal.lfilter([alpha], [1.0, alpha - 1.0], y, zi=[y[0] * (1.0 - alpha)])
    return y


def n_samples(duration_s: float, fs_hz: float) -> int:
    """Number of samples of a session of ``duration_s`` at ``fs_hz`` (rounded)."""
    return int(round(duration_s * fs_hz))


def check_fs(fs_hz: float) -> None:
    """Refuse a sample rate that is not a positive finite number (error names ``fs_hz``)."""
    if not (math.isfinite(fs_hz) and fs_hz > 0):
        raise ValueError(f"fs_hz must be a positive number, got {fs_hz!r}")


def check_duration(duration_s: float, name: str = "duration_s") -> None:
    """Refuse a session length below ``MIN_SESSION_S`` or not finite (error names ``name``)."""
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"{name} must be positive, got {duration_s!r}")
    if duration_s < MIN_SESSION_S:
        raise ValueError(f"{name} must be at least {MIN_SESSION_S} s, got {duration_s!r}")
