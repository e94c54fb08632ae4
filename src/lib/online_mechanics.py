"""Causal mechanical payload estimate (stage 04's v1 model) for a controller, sample by sample.

Stage 04 (``lib.mechanics``) weighs with ``weighable_mask``, which drops boom-lowering *runs
lasting >= 1 s* (``lib.datasets.lowering_mask``): whether a downward run counts is known only
up to 1 s after it starts. A controller has no look-ahead, so this module weighs with a causal
mask and runs the same scalar Kalman random walk in two forms with identical outputs: batch
(``estimate_causal``, vectorized balance + one compiled pass) and streaming (``OnlineMechanics``,
one 40 Hz sample per ``step``). Both call the same compiled update (``_kalman_step``).

Causal mask (``causal_weighable``), per sample ``i`` and from sample ``i`` alone:

    weighable_i = finite(inputs_i) & finite(z_i) & (b_i > b_stop + margin) & (w_i >= -w_thr)

with ``inputs`` the columns of ``mechanics.REQUIRED_COLUMNS``, ``z_i`` the torque balance
(``Calibration.predict_kg``, kg), ``b = boom_angle - pitch_angle`` the frame-relative boom angle
(rad), ``b_stop``/``margin`` the calibration's lower end stop and margin, ``w`` the boom rate
(rad/s) and ``w_thr = lib.datasets.LOWERING_THRESHOLD_RAD_S``.

Kalman random walk (the equations of ``mechanics.KalmanPayload.filter`` with a prior, which uses
filterpy's ``KalmanFilter`` with F = H = 1), ``FS`` the machine's full-scale load, ``dt = 1/rate``:

    R = max(residual_rms_kg, min_measurement_fraction FS)^2      measurement variance, kg^2
    Q = (process_fraction_per_sqrt_s FS)^2 dt                    process variance per step, kg^2
    x_{-1} = 0 kg,  P_{-1} = FS^2                                prior (as ``estimate_logs``)
    predict:     x-_i = x_{i-1},   P-_i = P_{i-1} + Q
    innovation:  y_i = z_i - x-_i,   S_i = P-_i + R              (y_i := 0 when not weighable)
    gate:        accepted_i = weighable_i & |y_i| <= gate_sigma sqrt(S_i)
    update:      K = P-_i / S_i,  x_i = x-_i + K y_i,  P_i = (1 - K)^2 P-_i + K^2 R   (Joseph form)
    otherwise:   x_i = x-_i,  P_i = P-_i                          (predict-only: holds the mean)

Outputs per sample: ``raw_kg`` = z_i, ``weighable``, ``filtered_kg`` = x_i, ``filtered_std_kg`` =
sqrt(P_i), ``innovation_kg`` = y_i, ``accepted``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pandas as pd
from numba import njit

from lib import mechanics
from lib.datasets import LOWERING_THRESHOLD_RAD_S
from lib.mechanics import REQUIRED_COLUMNS, Calibration, KalmanPayload, require_columns

OUTPUT_COLUMNS: tuple[str, ...] = (
    "raw_kg",
    "weighable",
    "filtered_kg",
    "filtered_std_kg",
    "innovation_kg",
    "accepted",
)
"""Per-sample outputs of the causal estimator (``estimate_causal`` adds ``t_s`` in front)."""
SETTING_NAMES: tuple[str, ...] = (
    "process_fraction_per_sqrt_s",
    "min_measurement_fraction",
    "gate_sigma",
)
"""Keys of params.yaml's ``mechanical:`` section that ``OnlineMechanicsSettings`` takes."""


@dataclass(frozen=True)
class OnlineMechanicsSettings:
    """Kalman tuning (params.yaml ``mechanical:``): random-walk std in fraction of full scale per
    sqrt(s), measurement-std floor in fraction of full scale, innovation gate in sigmas (None: off).
    """

    process_fraction_per_sqrt_s: float
    min_measurement_fraction: float
    gate_sigma: float | None

    def __post_init__(self) -> None:
        if not (
            math.isfinite(self.process_fraction_per_sqrt_s) and self.process_fraction_per_sqrt_s > 0
        ):
            raise ValueError(
                f"process_fraction_per_sqrt_s must be finite and > 0, got "
                f"{self.process_fraction_per_sqrt_s}"
            )
        if not (
            math.isfinite(self.min_measurement_fraction) and self.min_measurement_fraction >= 0
        ):
            raise ValueError(
                f"min_measurement_fraction must be finite and >= 0, got "
                f"{self.min_measurement_fraction}"
            )
        if self.gate_sigma is not None and not self.gate_sigma > 0:
            raise ValueError(f"gate_sigma must be > 0 or None (no gate), got {self.gate_sigma}")

    @classmethod
    def from_params(cls, mechanical: Mapping[str, object]) -> OnlineMechanicsSettings:
        """From params.yaml's ``mechanical:`` section (the values stage 04 filters with)."""
        missing = [k for k in SETTING_NAMES if k not in mechanical]
        if missing:
            raise ValueError(f"mechanical params lack {missing} (params.yaml mechanical:)")
        gate = mechanical["gate_sigma"]
        return cls(
            process_fraction_per_sqrt_s=float(mechanical["process_fraction_per_sqrt_s"]),
            min_measurement_fraction=float(mechanical["min_measurement_fraction"]),
            gate_sigma=None if gate is None else float(gate),
        )


class OnlineMechanicsOutput(NamedTuple):
    """One sample's causal estimate (fields: ``OUTPUT_COLUMNS``; kg, or bool flags)."""

    raw_kg: float
    weighable: bool
    filtered_kg: float
    filtered_std_kg: float
    innovation_kg: float
    accepted: bool


# --- the shared scalar Kalman update (compiled once; batch and streaming call the same code) ---


@njit(cache=True)
def _kalman_step(
    x_kg: float,
    p_kg2: float,
    z_kg: float,
    weighable: bool,
    q_kg2: float,
    r_kg2: float,
    gate_sigma: float,
) -> tuple[float, float, float, bool]:
    """One predict (+ gated update): posterior mean, variance, innovation, accepted."""
    x_prior = x_kg  # F = 1
    p_prior = p_kg2 + q_kg2
    if not weighable:
        return x_prior, p_prior, 0.0, False
    innovation = z_kg - x_prior
    s_kg2 = p_prior + r_kg2
    if not abs(innovation) <= gate_sigma * math.sqrt(s_kg2):
        return x_prior, p_prior, innovation, False
    gain = p_prior * (1.0 / s_kg2)  # filterpy: K = P H' inv(S)
    keep = 1.0 - gain
    return (
        x_prior + gain * innovation,
        keep * p_prior * keep + gain * r_kg2 * gain,
        innovation,
        True,
    )


@njit(cache=True)
def _filter_pass(
    z_kg: np.ndarray,
    weighable: np.ndarray,
    x0_kg: float,
    p0_kg2: float,
    q_kg2: float,
    r_kg2: float,
    gate_sigma: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``_kalman_step`` over a log: posterior mean, std, innovation and accepted per sample."""
    n = z_kg.shape[0]
    mean = np.empty(n)
    std = np.empty(n)
    innovation = np.empty(n)
    accepted = np.empty(n, dtype=np.bool_)
    x, p = x0_kg, p0_kg2
    for i in range(n):
        x, p, y, ok = _kalman_step(x, p, z_kg[i], weighable[i], q_kg2, r_kg2, gate_sigma)
        mean[i] = x
        std[i] = math.sqrt(p)
        innovation[i] = y
        accepted[i] = ok
    return mean, std, innovation, accepted


@dataclass(frozen=True)
class _Noise:
    """The filter's constants for one machine and rate (kg^2; gate in sigmas, inf: no gate)."""

    q_kg2: float
    r_kg2: float
    gate_sigma: float
    prior_kg: float
    prior_var_kg2: float


def _noise(
    calibration: Calibration,
    full_scale_kg: float,
    settings: OnlineMechanicsSettings,
    rate_hz: float,
) -> _Noise:
    """R, Q, gate and prior exactly as stage 04 sets them (``KalmanPayload.from_calibration``,
    ``KalmanPayload.filter``, prior 0 kg with std = full scale as in ``estimate_logs``)."""
    if not (math.isfinite(full_scale_kg) and full_scale_kg > 0):
        raise ValueError(f"full_scale_kg must be finite and > 0, got {full_scale_kg}")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz must be finite and > 0, got {rate_hz}")
    kalman = KalmanPayload.from_calibration(
        calibration,
        full_scale_kg,
        settings.process_fraction_per_sqrt_s,
        settings.min_measurement_fraction,
        settings.gate_sigma,
    )
    return _Noise(
        q_kg2=kalman.process_std_kg_per_sqrt_s**2 * (1.0 / rate_hz),
        r_kg2=kalman.measurement_std_kg**2,
        gate_sigma=math.inf if settings.gate_sigma is None else float(settings.gate_sigma),
        prior_kg=0.0,
        prior_var_kg2=float(full_scale_kg) ** 2,
    )


def _clear_of_stop_rad(calibration: Calibration) -> float:
    """Frame-relative boom angle (rad) above which the boom is clear of its lower end stop."""
    if calibration.lower_stop_rad is None:
        raise ValueError(
            "calibration has no lower end stop (lower_stop_rad); fit it with "
            "lib.mechanics.fit_machine"
        )
    return calibration.lower_stop_rad + calibration.stop_margin_rad


def _weighable(table: pd.DataFrame, raw_kg: np.ndarray, clear_rad: float) -> np.ndarray:
    """The causal mask of a decoded table (see ``causal_weighable``) given its balance."""
    inputs = table[list(REQUIRED_COLUMNS)].to_numpy(float)
    finite = np.all(np.isfinite(inputs), axis=1) & np.isfinite(raw_kg)
    clear = mechanics.frame_boom_angle_rad(table) > clear_rad
    velocity = table["boom_velocity_rad_s"].to_numpy(float)
    not_down = velocity >= -LOWERING_THRESHOLD_RAD_S  # NaN compares False
    return finite & clear & not_down


def causal_weighable(table: pd.DataFrame, calibration: Calibration) -> np.ndarray:
    """Samples the torque balance weighs, decided from each sample alone (no look-ahead).

    A sample is weighable when every input of ``REQUIRED_COLUMNS`` and the balance are finite,
    the boom is clear of its lower end stop (frame angle > ``lower_stop_rad + stop_margin_rad``,
    as in ``mechanics.weighable_mask``) and the boom is not moving down at this sample (rate >=
    ``-LOWERING_THRESHOLD_RAD_S``). Departures from stage 04's ``weighable_mask``, and why:

    - Any downward motion is excluded at once; stage 04 drops only lowering runs lasting >= 1 s,
      which takes up to 1 s of look-ahead a controller does not have. While the boom moves down
      the valve brakes the load and seal friction reverses, so the balance is biased from the
      first such sample, whatever the run's length. Cost: short dips (< 1 s, e.g. operator
      corrections, gyro noise beyond 1 deg/s) that stage 04 weighs are skipped here.
    - A NaN boom rate is not weighable (stage 04 reads it as 0 rad/s, i.e. not lowering).
    - A non-finite balance (singular denominator ``g cos(beta) + L_b w'`` = 0) is not weighable;
      stage 04 marks it weighable and its filter skips it as a NaN measurement.

    So on finite inputs the causal mask is a subset of stage 04's. Raises on missing columns
    and on a calibration without ``lower_stop_rad``.
    """
    require_columns(table, REQUIRED_COLUMNS)
    clear_rad = _clear_of_stop_rad(calibration)
    return _weighable(table, calibration.predict_kg(table), clear_rad)


def estimate_causal(
    table: pd.DataFrame,
    calibration: Calibration,
    full_scale_kg: float,
    settings: OnlineMechanicsSettings,
    rate_hz: float,
) -> pd.DataFrame:
    """The causal estimate of one decoded log, vectorized: ``t_s`` and ``OUTPUT_COLUMNS`` per
    sample, identical to feeding its rows one by one to ``OnlineMechanics.step``."""
    require_columns(table, REQUIRED_COLUMNS)
    clear_rad = _clear_of_stop_rad(calibration)
    noise = _noise(calibration, full_scale_kg, settings, rate_hz)
    raw = np.asarray(calibration.predict_kg(table), dtype=np.float64)
    weighable = _weighable(table, raw, clear_rad)
    mean, std, innovation, accepted = _filter_pass(
        np.ascontiguousarray(raw),
        np.ascontiguousarray(weighable),
        noise.prior_kg,
        noise.prior_var_kg2,
        noise.q_kg2,
        noise.r_kg2,
        noise.gate_sigma,
    )
    t_s = table["t_s"].to_numpy(float) if "t_s" in table else np.arange(len(table)) / rate_hz
    return pd.DataFrame(
        {
            "t_s": t_s,
            "raw_kg": raw,
            "weighable": weighable,
            "filtered_kg": mean,
            "filtered_std_kg": std,
            "innovation_kg": innovation,
            "accepted": accepted,
        }
    )


class OnlineMechanics:
    """Streaming causal estimator: ``step`` takes one decoded sample (a mapping with at least the
    ``REQUIRED_COLUMNS`` keys, SI units) and returns its ``OnlineMechanicsOutput``; the Kalman
    state (mean, variance) is kept between calls, ``reset`` returns it to the prior."""

    def __init__(
        self,
        calibration: Calibration,
        full_scale_kg: float,
        settings: OnlineMechanicsSettings,
        rate_hz: float,
    ) -> None:
        self.calibration = calibration
        self.full_scale_kg = float(full_scale_kg)
        self.settings = settings
        self.rate_hz = float(rate_hz)
        self._clear_rad = _clear_of_stop_rad(calibration)
        self._noise = _noise(calibration, self.full_scale_kg, settings, self.rate_hz)
        self._vector = calibration.vector()
        self._down_rad_s = -LOWERING_THRESHOLD_RAD_S
        self.reset()
        # Compile (or load from the numba cache) now, not on the first sample.
        _kalman_step(0.0, 1.0, 0.0, False, 0.0, 1.0, math.inf)

    def reset(self) -> None:
        """Back to the prior: 0 kg with std = full scale (as stage 04 starts every log)."""
        self._x_kg = self._noise.prior_kg
        self._p_kg2 = self._noise.prior_var_kg2

    @property
    def filtered_kg(self) -> float:
        """Current posterior mean (kg)."""
        return self._x_kg

    @property
    def filtered_std_kg(self) -> float:
        """Current posterior standard deviation (kg)."""
        return math.sqrt(self._p_kg2)

    def step(self, sample: Mapping[str, float]) -> OnlineMechanicsOutput:
        """Weigh one sample (causal mask, torque balance) and advance the filter by one step."""
        try:
            beta = float(sample["boom_angle_rad"])
            pitch = float(sample["pitch_angle_rad"])
            wdot = float(sample["boom_acceleration_rad_s2"])
            p_pos = float(sample["positive_pressure_pa"])
            p_neg = float(sample["negative_pressure_pa"])
            velocity = float(sample["boom_velocity_rad_s"])
        except KeyError:
            missing = [c for c in REQUIRED_COLUMNS if c not in sample]
            raise ValueError(
                f"sample lacks {missing}: the causal mechanical model needs "
                f"{list(REQUIRED_COLUMNS)} (decoded features)"
            ) from None
        beta_frame = beta - pitch  # as mechanics._columns / frame_boom_angle_rad
        inputs = {
            "beta": beta,
            "beta_frame": beta_frame,
            "wdot": wdot,
            "p_pos": p_pos,
            "p_neg": p_neg,
        }
        raw = float(mechanics._payload_identifiable(self._vector, inputs))
        weighable = (
            math.isfinite(beta)
            and math.isfinite(pitch)
            and math.isfinite(wdot)
            and math.isfinite(p_pos)
            and math.isfinite(p_neg)
            and math.isfinite(velocity)
            and math.isfinite(raw)
            and beta_frame > self._clear_rad
            and velocity >= self._down_rad_s
        )
        n = self._noise
        x, p, innovation, accepted = _kalman_step(
            self._x_kg, self._p_kg2, raw, weighable, n.q_kg2, n.r_kg2, n.gate_sigma
        )
        self._x_kg, self._p_kg2 = x, p
        return OnlineMechanicsOutput(
            raw, bool(weighable), x, math.sqrt(p), innovation, bool(accepted)
        )
