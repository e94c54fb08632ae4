"""Mechanical payload model v2 (issue 21): the thesis's torque balance plus friction and hose loss.

Version 1 (``lib.mechanics``, Table 4.1) balances the cylinder force measured at the sensors
against gravity and inertia. Two things it leaves out bias it: the cylinders' seal and pin
friction, which opposes the motion (and, at rest, holds inside a breakaway band in the direction
of the last motion), and the pressure lost in the hoses between chamber and sensor, which follows
the flow. Version 2 adds both to the same identifiable balance (symbols of ``lib.mechanics``:
``k``, ``rho``, ``phi``, ``s``, ``mu``, ``L_b``, ``h(b)``):

    v      = h(b) w                                  piston-rate proxy (h times boom rate, rad/s)
    dp     = a v + b v |v|                           hose loss: laminar + turbulent, sign of flow
    p_d    = p_pos - rho p_neg - dp                  chamber pressure difference (Pa)
    p_s    = p_pos + rho p_neg                       pressure sum that loads the seals (Pa)
    f      = z (f0 + c p_s)                          seal friction per head area (Pa)
    G      = g cos(beta) (1 + z eps)                 gravity moment incl. pin friction eps
    m_l    = (k h(b) (p_d - f) - mu (G + 2/3 L_b w')) / (G + L_b w').

``z`` is the friction state, with memory of the last motion direction:

    z = sign(w~)                                     while moving, |w~| > band
    z = eta d_last exp(-t_rest / tau)                at rest,

``w~`` the boom rate averaged over the trailing ``smoothing_s`` (causal: the estimate is a deep
model input), ``d_last`` the direction of the last motion (0 before any), ``t_rest`` the time
since it ended. ``eta`` in [0, 1.5] is the friction the seals hold at rest as a share of the
moving Coulomb friction (the simulator's breakaway band is 1.2-1.5 x Coulomb), ``tau`` how fast
it relaxes (creep, vibration). A hold after a raise thus reads a higher pressure than one after
a lowering at the same payload, and v2 maps both to the same payload.

Identifiability: ``a`` also absorbs the seals' viscous friction (also linear in piston rate),
and the hose-loss scale is in the gauge of ``h`` (units Pa per rad/s of ``v``). The pin friction
``eps`` and the seal coefficient ``c`` are (near) collinear: both scale with the load moment and
differ only through the inertial term and the rod pressure, so one is held (``eps = 0`` by
default: ``c`` then stands for seals and pins together). ``f0`` and ``c`` are told apart only by
the two payload levels; ``a`` and ``b`` by the raise and lowering speeds (a calibration without
lowering fixes ``b`` through the sign alone, weakly); ``eta`` by the holds, and ``tau`` only by
holds of different lengths or repeated holds: without them it is flagged unidentified. The fit
is bounded least squares (``trf``) in scaled coordinates; a parameter within ``BOUND_TOL`` of a
bound (relative to its scale) is flagged at_bound, and the Jacobian test of ``lib.mechanics``
flags the unidentified ones (``UnidentifiedParameterWarning``, standard error ``inf``).
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import least_squares

from lib import mechanics as v1
from lib.mechanics import (
    G_M_S2,
    PARAM_NAMES,
    REQUIRED_COLUMNS,
    UnidentifiedParameterWarning,
    _arm_shape,
    frame_boom_angle_rad,
    require_columns,
)
from lib.metrics import regression_metrics

FRICTION_NAMES: tuple[str, ...] = (
    "seal_offset_pa",
    "seal_coefficient",
    "pin_friction_fraction",
    "hose_laminar_pa_s_rad",
    "hose_turbulent_pa_s2_rad2",
    "hold_friction_ratio",
    "hold_decay_s",
)
V2_PARAM_NAMES: tuple[str, ...] = (*PARAM_NAMES, *FRICTION_NAMES)
# Per friction parameter: (lower bound, upper bound, scale of its fit coordinate, start value).
FRICTION_BOUNDS: dict[str, tuple[float, float, float, float]] = {
    "seal_offset_pa": (0.0, 2.0e6, 1.0e5, 2.0e4),
    "seal_coefficient": (0.0, 0.2, 0.01, 0.01),
    "pin_friction_fraction": (0.0, 0.2, 0.01, 0.0),
    "hose_laminar_pa_s_rad": (0.0, 1.0e9, 1.0e6, 1.0e6),
    "hose_turbulent_pa_s2_rad2": (0.0, 1.0e11, 1.0e7, 1.0e7),
    "hold_friction_ratio": (0.0, 1.5, 0.1, 0.5),
    "hold_decay_s": (0.05, 3600.0, 10.0, 30.0),
}
DEFAULT_FIXED: dict[str, float] = {"area_ratio": 0.5, "pin_friction_fraction": 0.0}
REST_BAND_RAD_S = math.radians(1.0)  # |smoothed boom rate| below this is rest (gyro noise ~0.3)
SMOOTHING_S = 0.25  # trailing mean of the boom rate for the motion direction
BOUND_TOL = 1e-6  # relative to a parameter's coordinate scale


@dataclass(frozen=True)
class MotionOptions:
    """How the boom's motion direction is read from its rate (``motion_state``)."""

    rest_band_rad_s: float = REST_BAND_RAD_S
    smoothing_s: float = SMOOTHING_S


def motion_state(
    velocity_rad_s: np.ndarray, rate_hz: float, options: MotionOptions = MotionOptions()
) -> dict[str, np.ndarray]:
    """Per sample: ``direction`` (+1 raising, -1 lowering, 0 at rest) of the causally smoothed
    boom rate, ``last_direction`` (of the last motion, 0 before any), ``rest_s`` (time since it
    ended, 0 while moving): the inputs of the friction state's memory."""
    w = np.nan_to_num(np.asarray(velocity_rad_s, dtype=float), nan=0.0)
    n_avg = max(1, round(options.smoothing_s * rate_hz))
    csum = np.concatenate([[0.0], np.cumsum(w)])
    lo = np.maximum(np.arange(1, w.size + 1) - n_avg, 0)
    smooth = (csum[1:] - csum[lo]) / (np.arange(1, w.size + 1) - lo)
    direction = np.where(
        smooth > options.rest_band_rad_s, 1, np.where(smooth < -options.rest_band_rad_s, -1, 0)
    )
    moving = direction != 0
    last_idx = np.where(moving, np.arange(w.size), -1)
    last_idx = np.maximum.accumulate(last_idx) if w.size else last_idx
    last = np.where(last_idx >= 0, direction[np.maximum(last_idx, 0)], 0)
    rest_s = np.where(last_idx >= 0, (np.arange(w.size) - last_idx) / rate_hz, 0.0)
    return {
        "direction": direction.astype(float),
        "last_direction": last.astype(float),
        "rest_s": rest_s,
    }


def friction_state(
    motion: Mapping[str, np.ndarray], hold_ratio: float, decay_s: float
) -> np.ndarray:
    """The friction state ``z`` (module doc): the direction while moving, ``eta d_last
    exp(-t_rest / tau)`` at rest."""
    rest = hold_ratio * motion["last_direction"] * np.exp(-motion["rest_s"] / max(decay_s, 1e-9))
    return np.where(motion["direction"] != 0, motion["direction"], rest)


def _columns(table: pd.DataFrame, rate_hz: float, options: MotionOptions) -> dict[str, np.ndarray]:
    """Model inputs of a decoded table: v1's plus the boom rate and its motion state."""
    require_columns(table, REQUIRED_COLUMNS)
    x = v1._columns(table)
    x["w"] = table["boom_velocity_rad_s"].to_numpy(float)
    x |= motion_state(x["w"], rate_hz, options)
    return x


def _payload(p: np.ndarray, x: Mapping[str, np.ndarray]) -> np.ndarray:
    """Payload (kg) from the parameter vector (order of ``V2_PARAM_NAMES``), module doc."""
    k, rho, phi, shape, mu, lb, f0, c, eps, a, b, eta, tau = p
    h = _arm_shape(shape, phi, x["beta_frame"])
    v = h * np.nan_to_num(x["w"], nan=0.0)
    z = friction_state(x, eta, tau)
    p_d = x["p_pos"] - rho * x["p_neg"] - (a * v + b * v * np.abs(v))
    p_s = x["p_pos"] + rho * x["p_neg"]
    gmom = G_M_S2 * np.cos(x["beta"]) * (1.0 + z * eps)
    num = k * h * (p_d - z * (f0 + c * p_s)) - mu * (gmom + 2.0 / 3.0 * lb * x["wdot"])
    return num / (gmom + lb * x["wdot"])


@dataclass(frozen=True)
class CalibrationV2:
    """The v2 parameters (``V2_PARAM_NAMES``), their standard errors, the fit's residual and
    flags, the lower end stop and how motion is read (``MotionOptions``)."""

    params: dict[str, float]
    std_errors: dict[str, float]
    residual_rms_kg: float
    n_samples: int
    fixed: tuple[str, ...] = ()
    lower_stop_rad: float | None = None
    stop_margin_rad: float = 0.0
    at_bound: tuple[str, ...] = ()
    unidentified: tuple[str, ...] = ()
    motion: MotionOptions = field(default_factory=MotionOptions)

    def vector(self) -> np.ndarray:
        """Parameters in ``V2_PARAM_NAMES`` order."""
        return np.array([self.params[n] for n in V2_PARAM_NAMES])

    def predict_kg(self, table: pd.DataFrame, rate_hz: float) -> np.ndarray:
        """Payload estimate (kg) per row of a whole decoded log (in time order: the friction
        state has memory); NaN where inputs are NaN."""
        return _payload(self.vector(), _columns(table, rate_hz, self.motion))

    def to_dict(self) -> dict[str, object]:
        """JSON-able form (calibration file, results)."""
        return {
            "params": dict(self.params),
            "std_errors": {
                k: (v if math.isfinite(v) else None) for k, v in self.std_errors.items()
            },
            "residual_rms_kg": self.residual_rms_kg,
            "n_samples": self.n_samples,
            "fixed": list(self.fixed),
            "lower_stop_rad": self.lower_stop_rad,
            "stop_margin_rad": self.stop_margin_rad,
            "at_bound": list(self.at_bound),
            "unidentified": list(self.unidentified),
            "rest_band_rad_s": self.motion.rest_band_rad_s,
            "smoothing_s": self.motion.smoothing_s,
        }

    @classmethod
    def from_dict(cls, state: Mapping[str, object]) -> CalibrationV2:
        """Inverse of ``to_dict``."""
        stop = state.get("lower_stop_rad")
        return cls(
            params={k: float(v) for k, v in dict(state["params"]).items()},
            std_errors={
                k: (math.inf if v is None else float(v))
                for k, v in dict(state["std_errors"]).items()
            },
            residual_rms_kg=float(state["residual_rms_kg"]),
            n_samples=int(state["n_samples"]),
            fixed=tuple(state.get("fixed", ())),
            lower_stop_rad=None if stop is None else float(stop),
            stop_margin_rad=float(state.get("stop_margin_rad", 0.0)),
            at_bound=tuple(state.get("at_bound", ())),
            unidentified=tuple(state.get("unidentified", ())),
            motion=MotionOptions(
                float(state.get("rest_band_rad_s", REST_BAND_RAD_S)),
                float(state.get("smoothing_s", SMOOTHING_S)),
            ),
        )


def calibration_samples(table: pd.DataFrame, stop_rad: float, margin_rad: float) -> np.ndarray:
    """Rows of a calibration session v2 fits: boom clear of its lower end stop, inputs finite;
    raising, holding *and* lowering (the friction and hose terms need every direction)."""
    require_columns(table, REQUIRED_COLUMNS)
    x = v1._columns(table)
    finite = np.all(np.isfinite(np.vstack([*x.values(), table["boom_velocity_rad_s"]])), axis=0)
    return finite & (frame_boom_angle_rad(table) > stop_rad + margin_rad)


# Fit coordinates: v1's unconstrained ones for the balance, (p - 0) / scale for the friction.
_SCALES = np.array([FRICTION_BOUNDS[n][2] for n in FRICTION_NAMES])
_LOWER = np.array([FRICTION_BOUNDS[n][0] for n in FRICTION_NAMES])
_UPPER = np.array([FRICTION_BOUNDS[n][1] for n in FRICTION_NAMES])


def _natural(theta: np.ndarray) -> np.ndarray:
    """Fit coordinates -> parameters (``V2_PARAM_NAMES`` order)."""
    return np.concatenate([v1._to_natural(theta[:6]), theta[6:] * _SCALES])


def _derivative(p: np.ndarray) -> np.ndarray:
    """Diagonal d(parameter)/d(coordinate), for the delta-method standard errors."""
    return np.concatenate([v1._natural_derivative(p[:6]), _SCALES])


def _theta(p: np.ndarray) -> np.ndarray:
    """Parameters -> fit coordinates."""
    return np.concatenate([v1._to_theta(p[:6]), p[6:] / _SCALES])


def _coordinate_bounds(theta_start: np.ndarray, scale_kg: float) -> tuple[np.ndarray, np.ndarray]:
    """Box of the fit coordinates: the friction parameters' physical ranges, and for the
    balance a wide box (k within e^+-15 of its start, logits +-15, phi +-2 pi, mu from 1e-6
    to 100 payload scales, L_b 0.1-100 m) that keeps the steps finite."""
    lo = np.array(
        [theta_start[0] - 15, -15, -2 * math.pi, -15, math.log(1e-6 * scale_kg), math.log(0.1)]
    )
    hi = np.array(
        [theta_start[0] + 15, 15, 2 * math.pi, 15, math.log(100 * scale_kg), math.log(100.0)]
    )
    return np.concatenate([lo, _LOWER / _SCALES]), np.concatenate([hi, _UPPER / _SCALES])


def _at_bound(
    p: np.ndarray, theta: np.ndarray, free: np.ndarray, box: tuple, scale_kg: float, x: Mapping
) -> list[str]:
    """Free parameters at an edge of their range: v1's test for the balance, and any free
    coordinate within ``BOUND_TOL`` of the fit's box (friction: its physical range)."""
    out = set(v1._at_bound(p[:6], free[:6], scale_kg, x))
    gap = np.minimum(theta - box[0], box[1] - theta)
    out |= {n for n, g, f in zip(V2_PARAM_NAMES, gap, free, strict=True) if f and g < BOUND_TOL}
    return [n for n in V2_PARAM_NAMES if n in out]


def _direction_weights(direction: np.ndarray) -> np.ndarray:
    """Residual weights giving raise, hold and lowering samples of a session equal total weight
    (mean square weight 1): the raise would otherwise dominate, though weighing is on holds."""
    classes, inverse, counts = np.unique(direction, return_inverse=True, return_counts=True)
    return np.sqrt(direction.size / (classes.size * counts[inverse]))


def fit_calibration(
    sessions: Sequence[tuple[pd.DataFrame, np.ndarray, float]],
    rate_hz: float,
    fixed: Mapping[str, float] | None = None,
    start: Mapping[str, float] | None = None,
    n_starts: int = 4,
    seed: int = 0,
    motion: MotionOptions = MotionOptions(),
    label: str = "calibration v2",
    balance: bool = False,
) -> CalibrationV2:
    """Fit v2 to calibration sessions given as (whole decoded log, rows to fit, known payload):
    bounded multi-start least squares from ``start`` (e.g. v1's balance parameters); flags and
    warns (``UnidentifiedParameterWarning``) about parameters at a bound or not identified."""
    fixed = dict(DEFAULT_FIXED if fixed is None else fixed)
    unknown = set(fixed) - set(V2_PARAM_NAMES)
    if unknown:
        raise ValueError(f"unknown fixed parameters {sorted(unknown)}")
    if len(sessions) < 2 or np.ptp([m for _, _, m in sessions]) < v1.MIN_PAYLOAD_SEPARATION_KG:
        raise ValueError("calibration v2 needs an empty and a near-full session of known payload")
    parts = []
    for table, rows, mass_kg in sessions:
        x = _columns(table, rate_hz, motion)
        rows = np.asarray(rows, dtype=bool)
        if rows.sum() < 10:
            raise ValueError(f"calibration session ({mass_kg:.0f} kg): fewer than 10 samples")
        part = {key: val[rows] for key, val in x.items()} | {"mass": np.full(rows.sum(), mass_kg)}
        part["weight"] = _direction_weights(part["direction"]) if balance else np.ones(rows.sum())
        parts.append(part)
    x = {key: np.concatenate([d[key] for d in parts]) for key in parts[0]}
    scale_kg = max(float(np.max(np.abs(x["mass"]))), 1.0)
    free = np.array([n not in fixed for n in V2_PARAM_NAMES])
    p_start = {n: FRICTION_BOUNDS[n][3] for n in FRICTION_NAMES} | dict(start or {})
    missing = [n for n in PARAM_NAMES if n not in p_start]
    if missing:
        raise ValueError(f"no start value for {missing} (pass v1's calibration as start)")
    # A start at the edge of a range (v1 at a bound) is moved inside it, where LM can move.
    for name in ("area_ratio", "mount_shape"):
        p_start[name] = min(max(p_start[name], 0.02), 0.98)
    p_start["boom_tip_mass_kg"] = max(p_start["boom_tip_mass_kg"], 0.01 * scale_kg)
    p_start |= fixed
    theta_base = _theta(np.array([p_start[n] for n in V2_PARAM_NAMES]))
    lo_all, hi_all = _coordinate_bounds(theta_base, scale_kg)
    lo, hi = lo_all[free], hi_all[free]

    def full(t_free: np.ndarray) -> np.ndarray:
        theta = theta_base.copy()
        theta[free] = t_free
        return theta

    def residuals(t_free: np.ndarray) -> np.ndarray:
        r = (_payload(_natural(full(t_free)), x) - x["mass"]) * x["weight"]
        return np.where(np.isfinite(r), r, 1e3 * scale_kg)

    rng = np.random.default_rng(seed)
    best = None
    for i in range(max(n_starts, 1)):
        t0 = theta_base[free].copy()
        if i:  # perturbed starts: friction anywhere in a plausible part of its range
            t0 = t0 + rng.normal(0.0, 0.3, t0.size)
        t0 = np.clip(t0, lo + 1e-9, hi - 1e-9)
        res = least_squares(residuals, t0, method="trf", bounds=(lo, hi), x_scale="jac")
        if best is None or res.cost < best.cost:
            best = res
    theta = full(best.x)
    p = _natural(theta)
    n, n_free = best.fun.size, int(free.sum())
    s2 = 2.0 * best.cost / max(n - n_free, 1)
    names_free = [nm for nm, f in zip(V2_PARAM_NAMES, free, strict=True) if f]
    at_bound = _at_bound(p, theta, free, (lo_all, hi_all), scale_kg, x)
    unidentified = v1._identifiability(best.jac, names_free, scale_kg)
    # Delta method over the identified coordinates (an unidentified one would make J^T J
    # singular and every standard error inf); the unidentified ones get inf.
    known = np.array([nm not in unidentified for nm in names_free])
    se_free = np.full(n_free, np.inf)
    jac = best.jac[:, known]
    try:
        cov = np.linalg.inv(jac.T @ jac) * s2
        se_free[known] = np.abs(_derivative(p)[free][known]) * np.sqrt(
            np.clip(np.diag(cov), 0.0, None)
        )
    except np.linalg.LinAlgError:
        pass
    se = np.zeros(len(V2_PARAM_NAMES))
    se[free] = se_free
    if at_bound or unidentified:
        warnings.warn(
            f"{label}: parameter(s) {at_bound} at a bound of their range, {unidentified} not "
            "identified by the calibration sessions (standard error inf); hold them in "
            f"mechanical.v2.fixed if the sessions cannot tell them (held: {fixed})",
            UnidentifiedParameterWarning,
            stacklevel=2,
        )
    return CalibrationV2(
        params={nm: float(v) for nm, v in zip(V2_PARAM_NAMES, p, strict=True)},
        std_errors={nm: float(v) for nm, v in zip(V2_PARAM_NAMES, se, strict=True)},
        residual_rms_kg=float(math.sqrt(2.0 * best.cost / n)),
        n_samples=n,
        fixed=tuple(nm for nm in V2_PARAM_NAMES if nm in fixed),
        at_bound=tuple(at_bound),
        unidentified=tuple(unidentified),
        motion=motion,
    )


def fit_machine(
    lifts: Sequence[tuple[pd.DataFrame, float]],
    v1_calibration: v1.Calibration,
    rate_hz: float,
    fixed: Mapping[str, float] | None = None,
    n_starts: int = 4,
    seed: int = 0,
    motion: MotionOptions = MotionOptions(),
    label: str = "calibration v2",
    balance: bool = False,
) -> CalibrationV2:
    """Calibrate v2 on a machine's sessions (raise, hold and lowering samples clear of v1's lower
    end stop and margin), starting from v1's balance parameters."""
    if v1_calibration.lower_stop_rad is None:
        raise ValueError(
            "v1 calibration has no lower end stop; fit it with lib.mechanics.fit_machine"
        )
    stop, margin = v1_calibration.lower_stop_rad, v1_calibration.stop_margin_rad
    sessions = [(t, calibration_samples(t, stop, margin), m) for t, m in lifts]
    cal = fit_calibration(
        sessions, rate_hz, fixed, v1_calibration.params, n_starts, seed, motion, label, balance
    )
    return replace(cal, lower_stop_rad=stop, stop_margin_rad=margin)


# --- Both versions over the fleet: calibrate, estimate, pick on validation, score per lift -----

V1_COLUMN = "mechanical_v1_kg"  # v1's Kalman-filtered estimate
V2_COLUMN = "mechanical_v2_kg"  # v2's Kalman-filtered estimate
V2_RAW_COLUMN = "mechanical_v2_raw_kg"  # v2's per-sample torque balance (v1's: mechanical_raw_kg)
VERSION_COLUMNS: dict[str, str] = {"v1": V1_COLUMN, "v2": V2_COLUMN}
RAW_COLUMNS: dict[str, str] = {"v1": "mechanical_raw_kg", "v2": V2_RAW_COLUMN}
CALIBRATION_V2_FILE = "calibration_v2.json"
LIFT_MIN_HOLD_S = 0.5  # a lift is weighed on at least this much settled hold
LIFT_SETTLE_S = 0.5  # hold samples this soon after the boom stopped are not used (transients)
PER_LIFT_TOLERANCE_FS = 0.01  # per-lift score: error within +-1 % of full scale


def calibrate_machines(
    lifts: Mapping[str, v1.Lifts],
    calibrations: Mapping[str, v1.Calibration],
    rate_hz: float,
    options: Mapping[str, object],
    n_starts: int,
    seed: int,
) -> dict[str, CalibrationV2]:
    """Each machine's v2 from its own sessions and its v1 (start values, lower end stop);
    ``options`` is params.yaml's ``mechanical.v2`` (``fixed``, ``rest_band_deg_s``,
    ``smoothing_s``, ``balance_directions``)."""
    motion = MotionOptions(
        math.radians(float(options.get("rest_band_deg_s", math.degrees(REST_BAND_RAD_S)))),
        float(options.get("smoothing_s", SMOOTHING_S)),
    )
    fixed = options.get("fixed", DEFAULT_FIXED)
    balance = bool(options.get("balance_directions", False))
    return {
        name: fit_machine(
            lifts[name],
            calibrations[name],
            rate_hz,
            fixed,
            n_starts,
            seed,
            motion,
            f"{name} v2",
            balance,
        )
        for name in calibrations
    }


def write_calibrations(estimates_dir: Path, calibrations: Mapping[str, CalibrationV2]) -> Path:
    """Every machine's v2 calibration as ``estimates_dir/CALIBRATION_V2_FILE`` (JSON)."""
    path = Path(estimates_dir) / CALIBRATION_V2_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({k: c.to_dict() for k, c in calibrations.items()}, indent=2))
    return path


def parameter_table(calibration: CalibrationV2) -> pd.DataFrame:
    """v2's parameters with their (optimistic) standard errors and fixed/at-bound/unidentified
    flags (``lib.mechanics.parameter_table``'s columns)."""
    return v1.parameter_table(calibration)  # same fields, duck-typed


def estimate_logs(
    index: pd.DataFrame,
    decoded_dir: Path,
    estimates_dir: Path,
    calibrations: Mapping[str, v1.Calibration],
    calibrations_v2: Mapping[str, CalibrationV2],
    rate_hz: float,
    process_fraction_per_sqrt_s: float,
    min_measurement_fraction: float,
    gate_sigma: float,
) -> pd.DataFrame:
    """Both versions on every log, written (``lib.mechanics.write_estimates``) with v1's columns
    plus ``V1_COLUMN``, ``V2_RAW_COLUMN``, ``V2_COLUMN`` (same weighable samples, same filter
    tuning, R from each version's calibration residual); ``FEATURE_NAME`` is written by
    ``pick_versions``. Returns each log's share of weighable samples (``weighable_pct``)."""
    rows = []
    for row in index.itertuples():
        table = pd.read_parquet(Path(decoded_dir) / row.path)
        cal, cal2 = calibrations[row.machine], calibrations_v2[row.machine]
        tuning = (row.full_scale_load_kg, process_fraction_per_sqrt_s, min_measurement_fraction)
        est = v1.estimate_log(
            cal,
            v1.KalmanPayload.from_calibration(cal, *tuning, gate_sigma),
            table,
            rate_hz,
            prior_kg=0.0,
            prior_std_kg=row.full_scale_load_kg,
        )
        raw2 = cal2.predict_kg(table, rate_hz)
        kalman2 = v1.KalmanPayload.from_calibration(cal2, *tuning, gate_sigma)  # duck-typed
        filtered2 = kalman2.filter(
            np.where(est[v1.WEIGHABLE_COLUMN], raw2, np.nan),
            1.0 / rate_hz,
            0.0,
            row.full_scale_load_kg,
        )
        est = est.rename(columns={v1.FEATURE_NAME: V1_COLUMN}).assign(
            **{V2_RAW_COLUMN: raw2, V2_COLUMN: filtered2}
        )
        v1.write_estimates(estimates_dir, row.log_id, est)
        rows.append({"log_id": row.log_id, "weighable_pct": 100 * est[v1.WEIGHABLE_COLUMN].mean()})
    return pd.DataFrame(rows).set_index("log_id")


def pick_versions(
    index: pd.DataFrame, machines: Sequence[str], windows: v1.EstimateWindows
) -> dict[str, dict[str, object]]:
    """Per machine, the version with the lower MAE on its *validation* windows (v1 on a tie or
    without validation logs), and that version's filtered estimate written as ``FEATURE_NAME``
    into every log of the machine (what ``load_feature`` and the deep models read)."""
    picks: dict[str, dict[str, object]] = {}
    for name in machines:
        logs = windows.split_logs(index, name, "val")
        mae = {}
        if not logs.empty:
            t = windows.of_logs(logs, columns=tuple(VERSION_COLUMNS.values()))
            mae = {
                v: float(np.mean(np.abs(t[c] - t.weighbridge_payload_kg)))
                for v, c in VERSION_COLUMNS.items()
            }
        picked = "v2" if mae and mae["v2"] < mae["v1"] else "v1"
        for log_id in index.loc[index.machine == name, "log_id"]:
            est = v1.read_estimates(windows.estimates_dir, log_id)
            est[v1.FEATURE_NAME] = est[VERSION_COLUMNS[picked]]
            v1.write_estimates(windows.estimates_dir, log_id, est)
        picks[name] = {"picked": picked, "val_mae_kg": mae, "val_logs": int(len(logs))}
    return picks


def version_metrics(windows: pd.DataFrame, full_scale_kg: float) -> pd.DataFrame:
    """``regression_metrics`` plus the median error of each version on the same windows (rows
    ``v1``, ``v2``; ``windows`` from ``EstimateWindows.of_logs`` with both version columns)."""
    rows = {}
    for version, column in VERSION_COLUMNS.items():
        m = regression_metrics(windows.weighbridge_payload_kg, windows[column], full_scale_kg)
        rows[version] = m | {
            "median_error_kg": float(np.median(windows[column] - windows.weighbridge_payload_kg))
        }
    return pd.DataFrame.from_dict(rows, orient="index")


def lift_segments(table: pd.DataFrame, stop_rad: float, margin_rad: float) -> list[slice]:
    """The lifts of a decoded log: from the boom leaving the lower end stop (frame-relative angle
    rising above ``stop + margin``) until it is back within the margin (or the log ends); a log
    that starts with the boom already up does not count that first run as a lift."""
    up = np.nan_to_num(frame_boom_angle_rad(table), nan=-np.inf) > stop_rad + margin_rad
    edges = np.flatnonzero(np.diff(np.concatenate([[False], up, [False]]).astype(int)))
    return [slice(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True) if a > 0]


def lift_estimates(
    table: pd.DataFrame,
    estimates: pd.DataFrame,
    calibration: CalibrationV2,
    rate_hz: float,
) -> pd.DataFrame:
    """One row per lift (``lift_segments``): start/end time, seconds of settled hold weighed and
    each version's estimate, the median of its raw torque balance over the lift's weighable
    samples at rest at least ``LIFT_SETTLE_S`` after the boom stopped (NaN under
    ``LIFT_MIN_HOLD_S`` of them: the lift is not weighed)."""
    motion = motion_state(table["boom_velocity_rad_s"].to_numpy(float), rate_hz, calibration.motion)
    hold = (
        estimates[v1.WEIGHABLE_COLUMN].to_numpy(bool)
        & (motion["direction"] == 0)
        & (motion["rest_s"] >= LIFT_SETTLE_S)
    )
    t = table["t_s"].to_numpy(float) if "t_s" in table else np.arange(len(table)) / rate_hz
    rows = []
    for seg in lift_segments(table, calibration.lower_stop_rad, calibration.stop_margin_rad):
        k = np.zeros(len(table), dtype=bool)
        k[seg] = True
        k &= hold
        enough = k.sum() >= LIFT_MIN_HOLD_S * rate_hz
        rows.append(
            {"start_s": t[seg.start], "end_s": t[seg.stop - 1], "hold_s": k.sum() / rate_hz}
            | {
                f"{v}_kg": float(np.median(estimates[c].to_numpy(float)[k])) if enough else math.nan
                for v, c in RAW_COLUMNS.items()
            }
        )
    return pd.DataFrame(rows, columns=["start_s", "end_s", "hold_s", "v1_kg", "v2_kg"])


def per_lift(
    logs: pd.DataFrame,
    decoded_dir: Path,
    estimates_dir: Path,
    calibration: CalibrationV2,
    rate_hz: float,
) -> pd.DataFrame:
    """``lift_estimates`` of every log of ``logs`` (one machine), with the log's columns and
    each version's error (``v1_error_kg``, ``v2_error_kg``)."""
    parts = []
    for row in logs.itertuples():
        lifts = lift_estimates(
            pd.read_parquet(Path(decoded_dir) / row.path),
            v1.read_estimates(estimates_dir, row.log_id),
            calibration,
            rate_hz,
        )
        parts.append(
            lifts.assign(
                log_id=row.log_id,
                scenario=row.scenario,
                weighbridge_payload_kg=row.weighbridge_payload_kg,
            )
        )
    out = pd.concat(parts, ignore_index=True)
    for v in VERSION_COLUMNS:
        out[f"{v}_error_kg"] = out[f"{v}_kg"] - out.weighbridge_payload_kg
    return out


def per_lift_metrics(lifts: pd.DataFrame, full_scale_kg: float) -> dict[str, dict[str, object]]:
    """Per version: lifts found and weighed, the median error of the weighed ones (None when
    none is) and ``per_lift_within_1pct_fs_pct``, the share of the lifts *found* weighed within
    ``PER_LIFT_TOLERANCE_FS`` of full scale (a lift not weighed is a miss; 0 without lifts)."""
    out: dict[str, dict[str, object]] = {}
    for v in VERSION_COLUMNS:
        err = lifts[f"{v}_error_kg"].to_numpy(float)
        weighed = np.isfinite(err)
        within = weighed & (
            np.abs(np.where(weighed, err, 0.0)) <= PER_LIFT_TOLERANCE_FS * full_scale_kg
        )
        out[v] = {
            "lifts": int(err.size),
            "lifts_weighed": int(weighed.sum()),
            "median_error_kg": float(np.median(err[weighed])) if weighed.any() else None,
            "per_lift_within_1pct_fs_pct": float(100 * within.mean()) if err.size else 0.0,
        }
    return out


def calibration_table(
    index: pd.DataFrame,
    calibrations: Mapping[str, v1.Calibration],
    calibrations_v2: Mapping[str, CalibrationV2],
    lifts: Mapping[str, v1.Lifts],
) -> pd.DataFrame:
    """``lib.mechanics.calibration_table`` with v2's samples fitted, residual RMS (kg, % FS) and
    the parameters its fit left at a bound or could not identify."""
    table = v1.calibration_table(index, calibrations, lifts)
    v2 = {name: c for name, c in calibrations_v2.items() if name in table.index}
    table["v2 samples fitted"] = pd.Series({n: c.n_samples for n, c in v2.items()})
    table["v2 residual RMS [kg]"] = pd.Series({n: c.residual_rms_kg for n, c in v2.items()})
    table["v2 residual RMS [% FS]"] = (
        table["v2 residual RMS [kg]"] * table["residual RMS [% FS]"] / table["residual RMS [kg]"]
    )
    table["v2 at bound / unidentified"] = pd.Series(
        {n: ", ".join([*c.at_bound, *(f"{u}?" for u in c.unidentified)]) for n, c in v2.items()}
    )
    return table


def calibration_traces(
    lifts: v1.Lifts, calibration: CalibrationV2, rate_hz: float
) -> list[tuple[pd.DataFrame, float]]:
    """Per calibration session, with its known payload: ``t_s``, v2's ``raw_kg`` on every sample
    and ``fitted`` (the samples its fit used), for ``lib.figures.calibration_fit``."""
    return [
        (
            pd.DataFrame(
                {
                    "t_s": table["t_s"].to_numpy(float),
                    "raw_kg": calibration.predict_kg(table, rate_hz),
                    "fitted": calibration_samples(
                        table, calibration.lower_stop_rad, calibration.stop_margin_rad
                    ),
                }
            ),
            payload_kg,
        )
        for table, payload_kg in lifts
    ]


def fleet_table(
    fleet_v1: pd.DataFrame, fleet_v2: pd.DataFrame, picks: Mapping[str, Mapping[str, object]]
) -> pd.DataFrame:
    """Per machine: both versions' test MAE and 1%RER, their validation MAE and the pick."""
    table = pd.DataFrame(
        {
            "v1 MAE [kg]": fleet_v1.mae_kg,
            "v2 MAE [kg]": fleet_v2.mae_kg,
            "v1 1%RER [%]": fleet_v1.rer1_pct,
            "v2 1%RER [%]": fleet_v2.rer1_pct,
        }
    )
    for v in VERSION_COLUMNS:
        table[f"{v} val MAE [kg]"] = pd.Series(
            {n: p["val_mae_kg"].get(v, math.nan) for n, p in picks.items()}
        )
    table["picked"] = pd.Series({n: p["picked"] for n, p in picks.items()})
    return table


def results(
    scores: VersionScores,
    fleet_v2: pd.DataFrame,
    calibrations_v2: Mapping[str, CalibrationV2],
    picks: Mapping[str, Mapping[str, object]],
) -> dict[str, object]:
    """The stage results v2 adds: ``v2`` (its test-window metrics, median error, per-lift score,
    fleet, calibrations), v1's per-lift score at the top level beside v1's, and the ``picks``."""
    per_lift_scores = scores.per_lift
    v2_row = {k: float(v) if k != "n" else int(v) for k, v in scores.versions.loc["v2"].items()}
    return {
        "per_lift_within_1pct_fs_pct": per_lift_scores["v1"]["per_lift_within_1pct_fs_pct"],
        "per_lift": dict(per_lift_scores),
        "v2": v2_row
        | {
            "per_lift_within_1pct_fs_pct": per_lift_scores["v2"]["per_lift_within_1pct_fs_pct"],
            "fleet": {
                str(k): {c: float(x) if c != "n" else int(x) for c, x in row.items()}
                for k, row in fleet_v2.iterrows()
            },
            "calibration": {name: c.to_dict() for name, c in calibrations_v2.items()},
        },
        "picks": {name: dict(p) for name, p in picks.items()},
    }


@dataclass(frozen=True)
class VersionScores:
    """Both versions on one machine's test logs: window metrics (``version_metrics``), the
    lifts (``per_lift``) and their scores (``per_lift_metrics``)."""

    versions: pd.DataFrame
    lifts: pd.DataFrame
    per_lift: dict[str, dict[str, object]]

    def table(self) -> pd.DataFrame:
        """One row per version: window metrics and the per-lift columns (prefixed ``lift``)."""
        lift = pd.DataFrame(self.per_lift).T.add_prefix("lift ")
        return self.versions.drop(columns="mape_pct").join(lift)


def score_versions(
    test: pd.DataFrame,
    test_logs: pd.DataFrame,
    decoded_dir: Path,
    estimates_dir: Path,
    calibration: CalibrationV2,
    rate_hz: float,
) -> VersionScores:
    """``VersionScores`` of one machine: ``test`` its windows with both version columns
    (``EstimateWindows.of_logs``), ``test_logs`` their index rows."""
    full_scale_kg = float(test_logs.full_scale_load_kg.iloc[0])
    lifts = per_lift(test_logs, decoded_dir, estimates_dir, calibration, rate_hz)
    return VersionScores(
        version_metrics(test, full_scale_kg), lifts, per_lift_metrics(lifts, full_scale_kg)
    )


def summary_markdown(
    scores: VersionScores, picks: Mapping[str, Mapping[str, object]], full_scale_kg: float
) -> str:
    """The notebook's paragraph on v2 against v1 (every number from ``scores`` and ``picks``)."""
    v1m, v2m = scores.versions.loc["v1"], scores.versions.loc["v2"]
    lift1, lift2 = scores.per_lift["v1"], scores.per_lift["v2"]
    n_v2 = sum(p["picked"] == "v2" for p in picks.values())
    return (
        f"**v2** (friction with memory, hose loss) on the same windows: MAE "
        f"**{v2m.mae_kg:.0f} kg** "
        f"(v1 {v1m.mae_kg:.0f}), 1%RER **{v2m.rer1_pct:.1f} %** (v1 {v1m.rer1_pct:.1f}), median "
        f"error **{v2m.median_error_kg:+.0f} kg** (v1 {v1m.median_error_kg:+.0f}; the goal, "
        f"±0.5 % FS, is ±{0.005 * full_scale_kg:.0f} kg). Per lift, "
        f"{lift2['per_lift_within_1pct_fs_pct']:.0f} % of the {lift2['lifts']} test lifts are "
        f"weighed within ±{100 * PER_LIFT_TOLERANCE_FS:g} % FS (v1 "
        f"{lift1['per_lift_within_1pct_fs_pct']:.0f} %; {lift2['lifts_weighed']} lifts have a "
        f"settled hold). Validation picked v2 for {n_v2} of {len(picks)} machines."
    )


def fleet_metrics(
    index: pd.DataFrame, machines: Sequence[str], windows: v1.EstimateWindows
) -> tuple[pd.DataFrame, pd.DataFrame, list[str]]:
    """``lib.mechanics.fleet_metrics`` of v1 and of v2 (each machine's test windows built once),
    and the machines without a test log."""
    rows: dict[str, dict[str, dict[str, float]]] = {"v1": {}, "v2": {}}
    no_test = []
    for name in machines:
        logs = windows.test_logs(index, name)
        if logs.empty:
            no_test.append(name)
            continue
        t = windows.of_logs(logs, tuple(VERSION_COLUMNS.values()))
        full_scale_kg = float(t.full_scale_load_kg.iloc[0])
        for v, c in VERSION_COLUMNS.items():
            rows[v][name] = regression_metrics(t.weighbridge_payload_kg, t[c], full_scale_kg)
    tables = [pd.DataFrame.from_dict(rows[v], orient="index") for v in VERSION_COLUMNS]
    return tables[0], tables[1], no_test
