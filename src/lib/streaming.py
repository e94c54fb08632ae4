"""The streaming estimator: one 40 Hz sample in, payload, interval and lift events out.

What a machine's controller would run, with no look-ahead: per sample

1. the causal torque balance and Kalman filter (``lib.online_mechanics.OnlineMechanics``):
   mechanical estimate ``m_t`` and innovation;
2. the sample's inputs (the thesis's features, ``m_t``, the innovation) appended to a ring
   buffer of the last ``length`` samples, scaled exactly as in training (float32);
3. when the buffer holds ``length`` finite samples, the residual ensemble's corrections
   ``c_k`` (normalized by full scale): members ``y_k = m_t + c_k FS``, payload = their mean,
   interval = mean +/- q s (``lib.uncertainty``); otherwise NaN;
4. the causal lift segmenter (``lib.segmentation.LiftSegmenter``): lift events.

``batch_estimates`` computes the same on a whole log at once, vectorized, as the stage does;
a test shows the two agree. The network may be the torch ensemble or its ONNX export run by
onnxruntime (``lib.onnx_export.OnnxModel``): anything mapping ``(k, length, features)`` scaled
windows to ``(k, M)`` normalized corrections.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from lib import datasets, mechanics, models, online_mechanics, segmentation, training, uncertainty
from lib.datasets import WindowScaler

Network = Callable[[np.ndarray], np.ndarray]  # (k, length, features) float32 -> (k, M)


def torch_network(module: torch.nn.Module) -> Network:
    """A torch ensemble (``lib.uncertainty.Ensemble``) as a ``Network`` (eval, no grad, CPU)."""
    module.eval()

    def run(windows: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            out = module(torch.from_numpy(np.ascontiguousarray(windows, dtype=np.float32)))
        return out.double().numpy().reshape(windows.shape[0], -1)

    return run


@dataclass(frozen=True)
class StreamOutput:
    """The estimator's answer after one sample."""

    t_s: float
    payload_kg: float  # NaN until a full finite window
    lower_kg: float
    upper_kg: float
    mechanical_kg: float  # the causal mechanical estimate the network corrects
    in_lift: bool
    event: segmentation.LiftEvent | None  # a lift completed at this sample


@dataclass(frozen=True)
class SiteModel:
    """Everything the site estimator needs besides its state."""

    calibration: mechanics.Calibration
    mechanics_settings: online_mechanics.OnlineMechanicsSettings
    scaler: WindowScaler
    network: Network
    interval: uncertainty.IntervalCalibration
    features: Sequence[str]  # the decoded columns of the window, before the causal columns
    length: int
    full_scale_kg: float
    rate_hz: float
    segmenter: segmentation.SegmenterSettings | None = None


class SiteEstimator:
    """Stateful: ``step(sample)`` per 40 Hz sample (a mapping of decoded column names to
    values, ``t_s`` included); ``reset()`` between logs."""

    def __init__(self, model: SiteModel) -> None:
        self.model = model
        n_features = len(model.features) + 2
        if model.scaler.center_ is None or model.scaler.center_.size != n_features:
            raise ValueError(f"the scaler must be fitted on {n_features} inputs")
        self._center = model.scaler.center_.astype(np.float32)
        self._scale = model.scaler.scale_.astype(np.float32)
        self._buffer = np.full((model.length, n_features), np.nan, dtype=np.float32)
        self.reset()

    def reset(self) -> None:
        """Forget the past: a new log starts."""
        m = self.model
        self.mechanics = online_mechanics.OnlineMechanics(
            m.calibration, m.full_scale_kg, m.mechanics_settings, m.rate_hz
        )
        self.segmenter = segmentation.LiftSegmenter(m.segmenter)
        self._buffer[:] = np.nan
        self._filled = 0

    def step(self, sample: Mapping[str, float]) -> StreamOutput:
        """Consume one sample; the estimate, its interval and any completed lift."""
        m = self.model
        mech = self.mechanics.step(sample)
        row = [float(sample[f]) for f in m.features] + [mech.filtered_kg, mech.innovation_kg]
        self._buffer[:-1] = self._buffer[1:]
        self._buffer[-1] = np.asarray(row, dtype=np.float32)
        self._filled = min(self._filled + 1, m.length)
        payload = lower = upper = math.nan
        if self._filled == m.length and np.isfinite(self._buffer).all():
            scaled = (self._buffer - self._center) / self._scale
            corrections = np.asarray(m.network(scaled[None]), dtype=np.float64).reshape(-1)
            offset = float(self._buffer[-1, len(m.features)])  # float32, as in training
            members = corrections * m.full_scale_kg + offset
            mean, spread = float(members.mean()), float(members.std())
            half = float(m.interval.half_width_kg(np.array([spread]), m.full_scale_kg)[0])
            payload, lower, upper = mean, mean - half, mean + half
        t_s = float(sample["t_s"])
        event = self.segmenter.step(
            t_s,
            float(sample["boom_angle_rad"]) - float(sample["pitch_angle_rad"]),
            float(sample["boom_velocity_rad_s"]),
            float(sample["positive_pressure_pa"]),
            float(sample.get(segmentation.BODY_RATE_COLUMN, 0.0)),  # as segment_lifts reads it
        )
        return StreamOutput(
            t_s, payload, lower, upper, mech.filtered_kg, self.segmenter.in_lift, event
        )

    def finish(self, t_s: float) -> segmentation.LiftEvent | None:
        """The log has ended: close a lift still open."""
        return self.segmenter.finish(t_s)


def stream_log(estimator: SiteEstimator, table: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Run a decoded log through ``estimator`` sample by sample: per-sample outputs and the
    lift events (as ``lib.segmentation.segment_lifts`` tables them)."""
    estimator.reset()
    rows, events = [], []
    for sample in table.to_dict("records"):
        out = estimator.step(sample)
        rows.append(
            (out.t_s, out.payload_kg, out.lower_kg, out.upper_kg, out.mechanical_kg, out.in_lift)
        )
        if out.event is not None:
            events.append(out.event)
    last = estimator.finish(float(table["t_s"].iloc[-1])) if len(table) else None
    if last is not None:
        events.append(last)
    columns = ["t_s", "payload_kg", "lower_kg", "upper_kg", "mechanical_kg", "in_lift"]
    return pd.DataFrame(rows, columns=columns), segmentation.events_table(events)


def batch_estimates(model: SiteModel, table: pd.DataFrame) -> pd.DataFrame:
    """The same per-sample outputs as ``stream_log``, computed on the whole log at once."""
    est = online_mechanics.estimate_causal(
        table, model.calibration, model.full_scale_kg, model.mechanics_settings, model.rate_hz
    )
    x = np.column_stack(
        [table[f].to_numpy(np.float64) for f in model.features]
        + [est["filtered_kg"].to_numpy(np.float64), est["innovation_kg"].to_numpy(np.float64)]
    ).astype(np.float32)
    n, length = len(table), model.length
    valid = np.isfinite(x).all(axis=1)
    starts = datasets.window_starts(valid, length, 1)
    payload = np.full(n, np.nan)
    lower, upper = payload.copy(), payload.copy()
    if starts.size:
        center = model.scaler.center_.astype(np.float32)
        scale = model.scaler.scale_.astype(np.float32)
        windows = (x[starts[:, None] + np.arange(length)] - center) / scale
        corrections = np.asarray(model.network(windows), dtype=np.float64)
        ends = starts + length - 1
        members = corrections * model.full_scale_kg + x[ends, len(model.features)][:, None]
        mean, spread = uncertainty.member_stats_kg(members)
        half = model.interval.half_width_kg(spread, model.full_scale_kg)
        payload[ends], lower[ends], upper[ends] = mean, mean - half, mean + half
    return pd.DataFrame(
        {
            "t_s": table["t_s"].to_numpy(np.float64),
            "payload_kg": payload,
            "lower_kg": lower,
            "upper_kg": upper,
            "mechanical_kg": est["filtered_kg"].to_numpy(np.float64),
        }
    )


ENSEMBLE_KIND = "residual_ensemble"
ENSEMBLE_VERSION = 1


def save_ensemble(
    path: str | Path,
    members: Sequence[models.PayloadRegressor],
    scaler: WindowScaler,
    interval: uncertainty.IntervalCalibration,
    features: Sequence[str],
) -> Path:
    """The residual ensemble as one checkpoint: the members' weights, their architecture, the
    scaler, the interval calibration and the decoded features of the window (JSON beside)."""
    first = members[0]
    extra = {
        "kind": ENSEMBLE_KIND,
        "version": ENSEMBLE_VERSION,
        "config": first.config.to_dict(),
        "n_members": len(members),
        "n_features": int(first.n_features),
        "length": int(first.length),
        "scaler": scaler.state_dict(),
        "interval": interval.to_dict(),
        "features": list(features),
    }
    return training.save_checkpoint(path, uncertainty.Ensemble(list(members)), extra)


def _build_ensemble(extra: dict[str, Any]) -> uncertainty.Ensemble:
    if extra.get("kind") != ENSEMBLE_KIND or extra.get("version") != ENSEMBLE_VERSION:
        raise ValueError(
            f"not a residual ensemble of version {ENSEMBLE_VERSION}: {extra.get('kind')!r}"
        )
    config = models.RegressorConfig.from_dict(extra["config"])
    members = [
        models.PayloadRegressor(config, int(extra["n_features"]), int(extra["length"]))
        for _ in range(int(extra["n_members"]))
    ]
    return uncertainty.Ensemble(members)


def load_ensemble(path: str | Path) -> tuple[uncertainty.Ensemble, dict[str, Any]]:
    """Read ``save_ensemble``'s checkpoint (weights_only): the ensemble in eval mode and the
    description (scaler, interval, features)."""
    module, extra = training.load_model(path, _build_ensemble)
    module.eval()
    return module, extra  # type: ignore[return-value]


def step_latency_ms(
    estimator: SiteEstimator, table: pd.DataFrame, n_samples: int
) -> dict[str, float]:
    """Wall-clock cost of ``step`` per sample (whole engine: mechanics, network, segmenter) on
    the first ``n_samples`` samples of ``table`` after a warm-up over the window length: p50,
    p99, mean and max in ms. Wall clock: it varies between runs and machines."""
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    records = table.to_dict("records")
    warmup = min(len(records), 2 * estimator.model.length)
    estimator.reset()
    for sample in records[:warmup]:
        estimator.step(sample)
    timed = records[warmup : warmup + n_samples] or records[:n_samples]
    costs_ns = np.empty(len(timed))
    for i, sample in enumerate(timed):
        start = time.perf_counter_ns()
        estimator.step(sample)
        costs_ns[i] = time.perf_counter_ns() - start
    ms = costs_ns / 1e6
    return {
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "mean_ms": float(ms.mean()),
        "max_ms": float(ms.max()),
        "n": int(ms.size),
    }
