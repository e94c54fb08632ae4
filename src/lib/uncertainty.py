"""Predictive intervals for payload estimates: a deep ensemble, calibrated on validation logs.

Choice (issue 16): a small **deep ensemble** over training seeds (Lakshminarayanan et al. 2017,
"Simple and scalable predictive uncertainty estimation using deep ensembles") whose spread
is turned into an interval by **locally adaptive split-conformal calibration** on the
validation logs (Lei et al. 2018, "Distribution-free predictive inference for regression",
section 5.2). Per window, with the members' estimates ``y_m`` (kg) and full scale ``FS``:

    mean   = (1/M) sum_m y_m
    spread = sqrt((1/M) sum_m (y_m - mean)^2)                      (epistemic, kg)
    s      = spread + tau * FS                                    (tau: floor, fraction of FS)
    interval at level a:  mean +/- q_a * s,   q_a = the ceil((n+1) a)/n quantile of
                                                    |truth - mean| / s over validation windows

Why this and not quantile heads or a Gaussian likelihood: the members are the project's own
networks and training loop unchanged (L1 on the normalized payload), so the interval costs no
new loss and no second architecture; an ensemble of M seeds alone is over-confident (it sees
no sensor noise, only model disagreement), which ``tau`` and ``q`` correct on data the models
never trained on. ``tau`` is the median validation |error| in units of FS, so a window whose
members agree still gets the typical error, and a window where they disagree a wider band.
The conformal guarantee assumes exchangeable windows; windows of one log are correlated, and the
validation logs are few, so coverage on the test logs is measured, not assumed
(``coverage_pct``, ``reliability_curve``).

Gate (``interval_gate``): abstain when the nominal-90 % interval's half-width exceeds 1 % of
full scale, i.e. keep a window only when the estimate is, at 90 %, within the thesis's
reliability band (|error| < 1 % FS, eq 3.26). The half-width, not the full width, is compared
with 1 % FS because the band is +/- 1 %.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
import torch
from torch import nn

NOMINAL = 0.9  # the interval the stage reports and gates on
CURVE_LEVELS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95)  # reliability diagram
GATE_HALF_WIDTH_FS = 0.01  # abstain above +/- 1 % of full scale (eq 3.26's band)


class Ensemble(nn.Module):
    """Members run side by side: windows (batch, length, features) -> (batch, M) outputs.

    One module, so one forward pass (and one ONNX graph) serves the whole ensemble."""

    def __init__(self, members: Sequence[nn.Module]) -> None:
        super().__init__()
        if not members:
            raise ValueError("an ensemble needs at least one member")
        self.members = nn.ModuleList(members)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Each member's output (normalized target units), stacked on the last axis."""
        return torch.stack([m(x) for m in self.members], dim=-1)


def member_stats_kg(members_kg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and spread (population sd) of ``(n, M)`` member estimates, kg."""
    values = np.asarray(members_kg, dtype=np.float64)
    if values.ndim != 2 or values.shape[1] < 1:
        raise ValueError(f"member estimates must be (n, M), got shape {values.shape}")
    return values.mean(axis=1), values.std(axis=1)


def _conformal_quantile(scores: np.ndarray, level: float) -> float:
    """The finite-sample conformal quantile: the ceil((n+1) level)-th smallest score."""
    n = scores.size
    k = min(n, math.ceil((n + 1) * level))
    # 1e-12 relative: (score * s) / s must not round below the calibration window it came from
    return float(np.sort(scores)[k - 1]) * (1.0 + 1e-12)


@dataclass(frozen=True)
class IntervalCalibration:
    """``tau`` (spread floor, fraction of FS) and ``q`` per nominal level (module docstring)."""

    tau_fs: float
    quantiles: Mapping[float, float]
    n_windows: int  # validation windows it was fitted on

    def scale_kg(self, spread_kg: np.ndarray, full_scale_kg: np.ndarray | float) -> np.ndarray:
        """``s = spread + tau * FS`` per window, kg."""
        return np.asarray(spread_kg, dtype=np.float64) + self.tau_fs * np.asarray(
            full_scale_kg, dtype=np.float64
        )

    def half_width_kg(
        self,
        spread_kg: np.ndarray,
        full_scale_kg: np.ndarray | float,
        level: float = NOMINAL,
    ) -> np.ndarray:
        """Half-width of the ``level`` interval per window, kg."""
        if level not in self.quantiles:
            raise ValueError(f"level {level} not calibrated; calibrated: {sorted(self.quantiles)}")
        return self.quantiles[level] * self.scale_kg(spread_kg, full_scale_kg)

    def to_dict(self) -> dict[str, object]:
        """JSON-able form (quantile levels as strings)."""
        return {
            "tau_fs": self.tau_fs,
            "quantiles": {f"{k:g}": v for k, v in self.quantiles.items()},
            "n_windows": self.n_windows,
        }

    @classmethod
    def from_dict(cls, state: Mapping[str, object]) -> IntervalCalibration:
        """Inverse of ``to_dict``."""
        quantiles = {float(k): float(v) for k, v in dict(state["quantiles"]).items()}  # type: ignore[arg-type]
        return cls(float(state["tau_fs"]), quantiles, int(state["n_windows"]))  # type: ignore[arg-type]


def fit_intervals(
    truth_kg: np.ndarray,
    mean_kg: np.ndarray,
    spread_kg: np.ndarray,
    full_scale_kg: np.ndarray | float,
    levels: Sequence[float] = CURVE_LEVELS,
) -> IntervalCalibration:
    """Calibrate on validation windows (never test): ``tau`` = median |error| / FS, then the
    conformal quantile of the normalized scores per level."""
    truth = np.asarray(truth_kg, dtype=np.float64)
    mean = np.asarray(mean_kg, dtype=np.float64)
    spread = np.asarray(spread_kg, dtype=np.float64)
    fs = np.broadcast_to(np.asarray(full_scale_kg, dtype=np.float64), truth.shape)
    if not (truth.shape == mean.shape == spread.shape) or truth.ndim != 1 or truth.size == 0:
        raise ValueError("truth, mean and spread must be 1-D, non-empty and of one length")
    if not all(np.isfinite(a).all() for a in (truth, mean, spread, fs)):
        raise ValueError("calibration inputs must be finite")
    if any(not 0 < lv < 1 for lv in levels):
        raise ValueError(f"levels must lie in (0, 1), got {list(levels)}")
    error = np.abs(truth - mean)
    tau_fs = max(float(np.median(error / fs)), 1e-6)
    scores = error / (spread + tau_fs * fs)
    quantiles = {float(lv): _conformal_quantile(scores, lv) for lv in sorted(set(levels))}
    return IntervalCalibration(tau_fs, quantiles, int(truth.size))


def coverage_pct(truth_kg: np.ndarray, mean_kg: np.ndarray, half_width_kg: np.ndarray) -> float:
    """Share of windows whose truth lies inside ``mean +/- half_width``, %."""
    inside = np.abs(np.asarray(truth_kg, float) - np.asarray(mean_kg, float)) <= np.asarray(
        half_width_kg, float
    )
    if inside.size == 0:
        raise ValueError("coverage of no window")
    return float(100.0 * inside.mean())


def reliability_curve(
    truth_kg: np.ndarray,
    mean_kg: np.ndarray,
    spread_kg: np.ndarray,
    full_scale_kg: np.ndarray | float,
    calibration: IntervalCalibration,
) -> pd.DataFrame:
    """Nominal against empirical coverage at every calibrated level (the reliability diagram),
    with the mean half-width in % of FS."""
    fs = np.broadcast_to(np.asarray(full_scale_kg, dtype=np.float64), np.shape(truth_kg))
    rows = []
    for level in sorted(calibration.quantiles):
        half = calibration.half_width_kg(spread_kg, fs, level)
        rows.append(
            {
                "nominal_pct": 100.0 * level,
                "empirical_pct": coverage_pct(truth_kg, mean_kg, half),
                "mean_half_width_fs_pct": float(100.0 * np.mean(half / fs)),
            }
        )
    return pd.DataFrame(rows)


def interval_gate(
    half_width_kg: np.ndarray,
    full_scale_kg: np.ndarray | float,
    max_half_width_fs: float = GATE_HALF_WIDTH_FS,
) -> np.ndarray:
    """Keep (True) the windows whose interval half-width is within ``max_half_width_fs`` of FS."""
    if not max_half_width_fs > 0:
        raise ValueError(f"max_half_width_fs must be > 0, got {max_half_width_fs}")
    return np.asarray(half_width_kg, float) <= max_half_width_fs * np.asarray(full_scale_kg, float)
