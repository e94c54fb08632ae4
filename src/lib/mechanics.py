"""Mechanical payload model (thesis 3.1): the boom as a homogeneous rod, point payload at the tip.

Coordinates: pivot at the origin, x forward, z up, torques positive when they raise the boom.
Boom mount ``P_cb = L_cb (cos b, sin b)`` with ``b`` the boom angle *relative to the frame*
(``boom_angle_rad - pitch_angle_rad``, since the cylinder mounts move with the body); frame mount
``P_cm = L_cm (-sin phi, -cos phi)`` (eq. 3.15). The cylinder pushes along
``u = (P_cb - P_cm) / |P_cb - P_cm|`` with force ``F = A_pos p_pos - A_neg p_neg`` (eq. 3.17), so
its moment arm (``l_cb sin(alpha)`` of eqs. 3.16-3.19) has the closed form

    r_c(b) = L_cb L_cm cos(b + phi) / sqrt(L_cb^2 + L_cm^2 + 2 L_cb L_cm sin(b + phi)).

Torque balance about the pivot with the boom angle ``beta`` *relative to gravity* (IMU angle) and
angular acceleration ``w'``:

    F r_c(b) = g cos(beta) (m_b L_b / 2 + m_l L_b) + w' (m_b L_b^2 / 3 + m_l L_b^2).

Departure from the thesis: eqs. 3.11-3.12 write the inertial torque as
``m L^2 w' (cos^2 beta - sin^2 beta)``, which does not follow from 3.9-3.10; the cross product
``r x (m w' x r)`` is ``m |r|^2 w'``, i.e. the rotational inertia ``I w'`` used here. Inverting
for ``m_l`` replaces eqs. 3.20-3.21.

Identifiability: with only pressures, angles and known payloads, the balance divided by ``L_b`` is

    m_l (g cos beta + L_b w') = k (p_pos - rho p_neg) h(b) - mu (g cos beta + 2/3 L_b w'),
    h(b) = cos(b + phi) / sqrt(1 + s sin(b + phi)),

so only ``k = A_pos L_cb L_cm / (L_b sqrt(L_cb^2 + L_cm^2))`` (effective head area referred to
the tip, m^2), ``rho = A_neg / A_pos``, ``phi``, the mount shape ``s = 2 L_cb L_cm / (L_cb^2 +
L_cm^2)`` in (0, 1), ``mu = m_b / 2`` (the rod's gravity moment ``m_b L_b / 2`` in units of
payload x ``L_b``, kg) and ``L_b`` (via the inertia, only if the lifts accelerate) are
identifiable. ``A_pos``, ``A_neg``, ``L_cb``, ``L_cm`` are not separately: a common length scale
of the mounts trades against the areas, and the arm is symmetric in ``L_cb <-> L_cm`` (a ratio
``L_cm / L_cb`` and its inverse fit equally well, hence ``s``). ``rho`` is only weakly
identifiable when ``p_neg`` barely varies and ``L_b`` when ``w'`` is small vs ``g``: both can be
held fixed. Standard errors treat the 40 Hz samples as independent, so they are optimistic.

A held parameter that does not match the machine (e.g. ``area_ratio`` with a measured, varying
rod pressure) can drive a free one to the edge of its range, where the payload no longer
depends on it: ``fit_calibration`` then warns (``UnidentifiedParameterWarning``) and records
the parameters in ``Calibration.at_bound`` / ``unidentified`` (their standard errors ``inf``).
"""

from __future__ import annotations

import math
import shutil
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd
from filterpy.kalman import KalmanFilter
from scipy.optimize import least_squares

from lib.datasets import LOWERING_THRESHOLD_RAD_S, build_sequences, lowering_mask
from lib.metrics import regression_metrics
from lib.splits import SplitPolicy, split_logs

G_M_S2 = 9.81
MODEL_COLUMNS: tuple[str, ...] = (
    "boom_angle_rad",
    "pitch_angle_rad",
    "boom_acceleration_rad_s2",
    "positive_pressure_pa",
    "negative_pressure_pa",
)
"""Decoded columns the torque balance reads (``Calibration.predict_kg``, ``fit_calibration``)."""
REQUIRED_COLUMNS: tuple[str, ...] = (*MODEL_COLUMNS, "boom_velocity_rad_s")
"""Decoded columns the stage reads: the balance's, plus the boom rate (``weighable_mask``)."""
PARAM_NAMES: tuple[str, ...] = (
    "effective_area_m2",
    "area_ratio",
    "mount_angle_rad",
    "mount_shape",
    "boom_tip_mass_kg",
    "boom_length_m",
)
MIN_BOOM_RANGE_RAD = math.radians(3.0)
MIN_PRESSURE_RANGE_PA = 1.0e4
MIN_PAYLOAD_SEPARATION_KG = 1.0
FEATURE_NAME = "mechanical_payload_kg"  # the filtered estimate the deep models take as input
WEIGHABLE_COLUMN = "mechanical_weighable"  # per sample: the torque balance applies (weighable_mask)
STOP_PERCENTILE = 1.0  # lower end stop: this percentile of the lifts' frame-relative boom angle
CALIBRATION_FILE = "calibration.json"
# Identifiability of a fit (``_identifiability``): a coordinate whose unit change moves the
# payload by less than SENSITIVITY_TOL x the payload scale (RMS over samples) is unidentified,
# as are those of Jacobian directions with a relative singular value below COLLINEAR_TOL; a
# parameter within BOUND_TOL (relative) of the edge of its range is at a bound.
SENSITIVITY_TOL = 1e-6
COLLINEAR_TOL = 1e-6
BOUND_TOL = 1e-6


class UnidentifiedParameterWarning(UserWarning):
    """A calibration fit with parameters at a bound of their range or not identified by the data
    (their standard errors are ``inf``): typically a held parameter that does not match."""


@dataclass(frozen=True)
class RodModel:
    """Physical parameters of the rod-and-point-mass boom model (SI units)."""

    a_pos_m2: float
    a_neg_m2: float
    l_cb_m: float
    l_cm_m: float
    phi_rad: float
    m_b_kg: float
    l_b_m: float


def _arm_ratio(lam: float, phi_rad: float, beta_frame_rad: np.ndarray) -> np.ndarray:
    """Moment arm divided by ``L_cb`` for mount-length ratio ``lam = L_cm / L_cb``."""
    ang = np.asarray(beta_frame_rad, dtype=float) + phi_rad
    length2 = 1.0 + lam * lam + 2.0 * lam * np.sin(ang)
    return lam * np.cos(ang) / np.sqrt(np.maximum(length2, 1e-12))


def _arm_shape(shape: float, phi_rad: float, beta_frame_rad: np.ndarray) -> np.ndarray:
    """Moment arm over ``L_cb L_cm / sqrt(L_cb^2 + L_cm^2)`` for mount shape ``s``."""
    ang = np.asarray(beta_frame_rad, dtype=float) + phi_rad
    return np.cos(ang) / np.sqrt(np.maximum(1.0 + shape * np.sin(ang), 1e-12))


def cylinder_moment_arm_m(params: RodModel, beta_frame_rad: np.ndarray | float) -> np.ndarray:
    """Signed moment arm (m) of the cylinder force about the pivot at frame-relative boom angle."""
    lam = params.l_cm_m / params.l_cb_m
    return params.l_cb_m * _arm_ratio(lam, params.phi_rad, np.asarray(beta_frame_rad, dtype=float))


def payload_kg(
    params: RodModel,
    beta_rad: np.ndarray | float,
    beta_frame_rad: np.ndarray | float,
    omega_dot_rad_s2: np.ndarray | float,
    p_pos_pa: np.ndarray | float,
    p_neg_pa: np.ndarray | float,
) -> np.ndarray:
    """Payload (kg) from the torque balance; ``beta`` vs gravity, ``beta_frame`` for cylinder."""
    beta = np.asarray(beta_rad, dtype=float)
    wdot = np.asarray(omega_dot_rad_s2, dtype=float)
    force_n = params.a_pos_m2 * np.asarray(p_pos_pa, float) - params.a_neg_m2 * np.asarray(
        p_neg_pa, float
    )
    torque_nm = force_n * cylinder_moment_arm_m(params, beta_frame_rad)
    lb = params.l_b_m
    boom_nm = G_M_S2 * np.cos(beta) * params.m_b_kg * lb / 2 + wdot * params.m_b_kg * lb**2 / 3
    return (torque_nm - boom_nm) / (lb * (G_M_S2 * np.cos(beta) + lb * wdot))


def _payload_identifiable(p: np.ndarray, x: Mapping[str, np.ndarray]) -> np.ndarray:
    """Payload (kg) from the identifiable parameter vector (order of ``PARAM_NAMES``)."""
    k, rho, phi, shape, mu, lb = p
    gcos = G_M_S2 * np.cos(x["beta"])
    h = _arm_shape(shape, phi, x["beta_frame"])
    num = k * (x["p_pos"] - rho * x["p_neg"]) * h - mu * (gcos + 2.0 / 3.0 * lb * x["wdot"])
    return num / (gcos + lb * x["wdot"])


def require_columns(table: pd.DataFrame, columns: Sequence[str] = REQUIRED_COLUMNS) -> None:
    """An error naming every column of ``columns`` the decoded table lacks (never a KeyError)."""
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise ValueError(
            f"table lacks columns {missing}: the mechanical model needs {list(columns)} "
            "(decoded features: map them in params.yaml decode.signals)"
        )


def _columns(table: pd.DataFrame) -> dict[str, np.ndarray]:
    """Model inputs from a decoded table; rows with any NaN input are kept (NaN out)."""
    require_columns(table, MODEL_COLUMNS)
    beta = table["boom_angle_rad"].to_numpy(float)
    return {
        "beta": beta,
        "beta_frame": beta - table["pitch_angle_rad"].to_numpy(float),
        "wdot": table["boom_acceleration_rad_s2"].to_numpy(float),
        "p_pos": table["positive_pressure_pa"].to_numpy(float),
        "p_neg": table["negative_pressure_pa"].to_numpy(float),
    }


@dataclass(frozen=True)
class Calibration:
    """Identifiable parameters (``PARAM_NAMES``), their standard errors and the fit residual."""

    params: dict[str, float]
    std_errors: dict[str, float]
    residual_rms_kg: float
    n_samples: int
    fixed: tuple[str, ...] = field(default=())
    lower_stop_rad: float | None = None  # frame-relative boom angle of the lower end stop
    stop_margin_rad: float = 0.0  # samples this close to the stop are not weighable
    at_bound: tuple[str, ...] = ()  # free parameters at the edge of their range
    unidentified: tuple[str, ...] = ()  # free parameters the data do not determine (se inf)

    def vector(self) -> np.ndarray:
        """Parameters in ``PARAM_NAMES`` order."""
        return np.array([self.params[n] for n in PARAM_NAMES])

    def predict_kg(self, table: pd.DataFrame) -> np.ndarray:
        """Payload estimate (kg) per row of a decoded table (NaN where inputs are NaN)."""
        return _payload_identifiable(self.vector(), _columns(table))

    def to_dict(self) -> dict[str, object]:
        """JSON-able form (for the stage's calibration file and metrics)."""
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
        }

    @classmethod
    def from_dict(cls, state: Mapping[str, object]) -> Calibration:
        """Inverse of ``to_dict``."""
        se = {
            k: (math.inf if v is None else float(v)) for k, v in dict(state["std_errors"]).items()
        }
        stop = state.get("lower_stop_rad")
        return cls(
            params={k: float(v) for k, v in dict(state["params"]).items()},
            std_errors=se,
            residual_rms_kg=float(state["residual_rms_kg"]),
            n_samples=int(state["n_samples"]),
            fixed=tuple(state.get("fixed", ())),
            lower_stop_rad=None if stop is None else float(stop),
            stop_margin_rad=float(state.get("stop_margin_rad", 0.0)),
            at_bound=tuple(state.get("at_bound", ())),
            unidentified=tuple(state.get("unidentified", ())),
        )

    def rod_model(self, l_cb_m: float | None = None) -> RodModel:
        """A physical model in the gauge ``L_cb = l_cb_m`` (default ``L_b / 3``), ``L_cm <= L_cb``.

        Any gauge (and the swap ``L_cb <-> L_cm``) gives the same payloads."""
        p = self.params
        lb, shape = p["boom_length_m"], p["mount_shape"]
        lam = (1.0 - math.sqrt(max(1.0 - shape * shape, 0.0))) / shape
        l_cb = lb / 3.0 if l_cb_m is None else l_cb_m
        a_pos = p["effective_area_m2"] * lb * math.sqrt(1.0 + lam * lam) / (lam * l_cb)
        return RodModel(
            a_pos_m2=a_pos,
            a_neg_m2=p["area_ratio"] * a_pos,
            l_cb_m=l_cb,
            l_cm_m=lam * l_cb,
            phi_rad=p["mount_angle_rad"],
            m_b_kg=2.0 * p["boom_tip_mass_kg"],
            l_b_m=lb,
        )


# Unconstrained coordinates for LM: log k, logit rho, phi, logit s, log mu, log L_b.
def _to_natural(theta: np.ndarray) -> np.ndarray:
    """Map unconstrained coordinates to the identifiable parameters."""
    return np.array(
        [
            math.exp(theta[0]),
            1.0 / (1.0 + math.exp(-np.clip(theta[1], -700, 700))),
            theta[2],
            1.0 / (1.0 + math.exp(-np.clip(theta[3], -700, 700))),
            math.exp(theta[4]),
            math.exp(theta[5]),
        ]
    )


def _natural_derivative(p: np.ndarray) -> np.ndarray:
    """Diagonal d(natural)/d(theta) for the delta-method standard errors."""
    return np.array([p[0], p[1] * (1.0 - p[1]), 1.0, p[3] * (1.0 - p[3]), p[4], p[5]])


def _to_theta(p: np.ndarray) -> np.ndarray:
    """Inverse of ``_to_natural``."""
    return np.array(
        [
            math.log(p[0]),
            math.log(p[1] / (1.0 - p[1])),
            p[2],
            math.log(p[3] / (1.0 - p[3])),
            math.log(p[4]),
            math.log(p[5]),
        ]
    )


def _check_lifts(lifts: Sequence[tuple[pd.DataFrame, float]]) -> list[dict[str, np.ndarray]]:
    """Validate calibration lifts and return their finite input rows with the known payload."""
    if len(lifts) < 2:
        raise ValueError(f"calibration needs two lifts (empty and near full), got {len(lifts)}")
    masses = np.array([float(m) for _, m in lifts])
    if np.ptp(masses) < MIN_PAYLOAD_SEPARATION_KG:
        raise ValueError(
            "calibration lift missing: all lifts have the same payload "
            f"({masses.tolist()} kg); need an empty and a near-full lift"
        )
    data = []
    for i, (table, mass_kg) in enumerate(lifts):
        x = _columns(table)
        ok = np.all(np.isfinite(np.vstack(list(x.values()))), axis=0)
        x = {key: v[ok] for key, v in x.items()}
        if ok.sum() < 10:
            raise ValueError(f"lift {i}: fewer than 10 finite samples")
        if np.ptp(x["beta"]) < MIN_BOOM_RANGE_RAD:
            raise ValueError(
                f"lift {i} is degenerate: boom angle range "
                f"{math.degrees(np.ptp(x['beta'])):.2f} deg"
                f" < {math.degrees(MIN_BOOM_RANGE_RAD):.0f} deg (no boom motion)"
            )
        if np.ptp(x["p_pos"]) < MIN_PRESSURE_RANGE_PA:
            raise ValueError(f"lift {i} is degenerate: constant head pressure")
        x["mass"] = np.full(ok.sum(), float(mass_kg))
        data.append(x)
    return data


_UNIT_INTERVAL = ("area_ratio", "mount_shape")  # logit coordinates: range (0, 1)
_POSITIVE = ("effective_area_m2", "boom_tip_mass_kg", "boom_length_m")  # log: range (0, inf)


def _at_bound(
    p: np.ndarray, free: np.ndarray, scale_kg: float, x: Mapping[str, np.ndarray]
) -> list[str]:
    """Free parameters within ``BOUND_TOL`` of an edge of their range, relative to the scale
    each has on these lifts (``k ~ m g / p``, ``mu ~`` payload, ``L_b ~ 1 m``)."""
    pressure_pa = max(float(np.max(np.abs(x["p_pos"]))), 1.0)
    scale = {
        "effective_area_m2": scale_kg * G_M_S2 / pressure_pa,
        "boom_tip_mass_kg": scale_kg,
        "boom_length_m": 1.0,
    }
    edge = {n: min(v, 1.0 - v) for n, v in zip(PARAM_NAMES, p, strict=True) if n in _UNIT_INTERVAL}
    edge |= {n: v / scale[n] for n, v in zip(PARAM_NAMES, p, strict=True) if n in _POSITIVE}
    return [n for n, f in zip(PARAM_NAMES, free, strict=True) if f and edge.get(n, 1.0) < BOUND_TOL]


def _identifiability(jac: np.ndarray, names: Sequence[str], scale_kg: float) -> list[str]:
    """Free parameters the fit does not determine, from the Jacobian of the residuals (kg) in
    the fit's coordinates: a dead column, or a part of a (near) null direction."""
    jac = np.where(np.isfinite(jac), jac, 0.0)
    sensitivity = np.sqrt(np.mean(jac**2, axis=0))
    dead = sensitivity <= SENSITIVITY_TOL * scale_kg
    out = {names[i] for i in np.flatnonzero(dead)}
    live = np.flatnonzero(~dead)
    if live.size > 1:
        cols = jac[:, live] / np.linalg.norm(jac[:, live], axis=0)
        _, sv, vt = np.linalg.svd(cols, full_matrices=False)
        for row in vt[sv < COLLINEAR_TOL * sv[0]]:
            out |= {names[live[i]] for i in np.flatnonzero(np.abs(row) > 0.1)}
    return [n for n in names if n in out]


def fit_calibration(
    lifts: list[tuple[pd.DataFrame, float]],
    n_starts: int = 8,
    seed: int = 0,
    fixed: Mapping[str, float] | None = None,
    label: str = "calibration",
) -> Calibration:
    """Fit the identifiable parameters to lifts of known payload (LM, multi-start, thesis 3.1.2).

    ``fixed`` holds named parameters (e.g. ``area_ratio``, ``boom_length_m``) at given values.
    Free parameters left at a bound or unidentified are flagged and warned about
    (``UnidentifiedParameterWarning``, naming ``label``); their standard errors are ``inf``.
    """
    fixed = dict(fixed or {})
    unknown = set(fixed) - set(PARAM_NAMES)
    if unknown:
        raise ValueError(f"unknown fixed parameters {sorted(unknown)}")
    data = _check_lifts(lifts)
    x = {key: np.concatenate([d[key] for d in data]) for key in data[0]}
    free = np.array([n not in fixed for n in PARAM_NAMES])
    base = np.zeros(len(PARAM_NAMES))
    rng = np.random.default_rng(seed)
    scale_kg = max(float(np.max(np.abs(x["mass"]))), 1.0)

    def full_theta(t_free: np.ndarray) -> np.ndarray:
        theta = base.copy()
        theta[free] = t_free
        return theta

    def residuals(t_free: np.ndarray) -> np.ndarray:
        r = _payload_identifiable(_to_natural(full_theta(t_free)), x) - x["mass"]
        return np.where(np.isfinite(r), r, 1e3 * scale_kg)

    best = None
    for _ in range(max(n_starts, 1)):
        p0 = np.array(
            [
                1.0,
                rng.uniform(0.2, 0.8),
                rng.uniform(-math.pi / 2, math.pi / 2),
                rng.uniform(0.3, 0.95),
                scale_kg * math.exp(rng.uniform(math.log(0.05), math.log(1.0))),
                math.exp(rng.uniform(math.log(1.0), math.log(6.0))),
            ]
        )
        for i, name in enumerate(PARAM_NAMES):
            if name in fixed:
                p0[i] = fixed[name]
        # k enters linearly: its least-squares value given the other start values.
        gcos = G_M_S2 * np.cos(x["beta"])
        basis = (x["p_pos"] - p0[1] * x["p_neg"]) * _arm_shape(p0[3], p0[2], x["beta_frame"])
        target = x["mass"] * (gcos + p0[5] * x["wdot"]) + p0[4] * (gcos + 2 / 3 * p0[5] * x["wdot"])
        k0 = float(basis @ target / max(basis @ basis, 1e-300))
        if "effective_area_m2" in fixed:
            k0 = fixed["effective_area_m2"]
        if not k0 > 0:
            continue
        p0[0] = k0
        theta0 = _to_theta(p0)
        base[:] = theta0
        res = least_squares(residuals, theta0[free], method="lm", x_scale="jac")
        if best is None or res.cost < best[0].cost:
            best = (res, full_theta(res.x))
    if best is None:
        raise ValueError("no start gave a positive cylinder moment arm; check the pressure signs")
    res, theta = best
    base[:] = theta
    p = _to_natural(theta)
    n, n_free = res.fun.size, int(free.sum())
    s2 = 2.0 * res.cost / max(n - n_free, 1)
    # Delta method: cov(natural) = D cov(theta) D, D = d natural / d theta (diagonal).
    d = _natural_derivative(p)[free]
    try:
        cov_theta = np.linalg.inv(res.jac.T @ res.jac) * s2
        se_free = np.abs(d) * np.sqrt(np.clip(np.diag(cov_theta), 0.0, None))
    except np.linalg.LinAlgError:
        se_free = np.full(n_free, np.inf)
    se = np.zeros(len(PARAM_NAMES))
    se[free] = se_free
    free_names = [nm for nm, f in zip(PARAM_NAMES, free, strict=True) if f]
    at_bound = _at_bound(p, free, scale_kg, x)
    unidentified = _identifiability(res.jac, free_names, scale_kg)
    for name in unidentified:
        se[PARAM_NAMES.index(name)] = math.inf
    if at_bound or unidentified:
        advice = (
            f"; a held value that does not match the machine does this (held: {fixed})"
            if fixed
            else ""
        )
        if "area_ratio" in fixed:
            advice += (
                "; with the rod-side pressure measured, area_ratio can be fitted: leave it "
                "out of mechanical.fixed"
            )
        warnings.warn(
            f"{label}: parameter(s) {at_bound} at a bound of their range, {unidentified} not "
            "identified by the lifts (standard error inf: at the fit the payload does not "
            f"depend on them, or only on a combination){advice}",
            UnidentifiedParameterWarning,
            stacklevel=2,
        )
    return Calibration(
        params={nm: float(v) for nm, v in zip(PARAM_NAMES, p, strict=True)},
        std_errors={nm: float(v) for nm, v in zip(PARAM_NAMES, se, strict=True)},
        residual_rms_kg=float(math.sqrt(2.0 * res.cost / n)),
        n_samples=n,
        fixed=tuple(n for n in PARAM_NAMES if n in fixed),
        at_bound=tuple(at_bound),
        unidentified=tuple(unidentified),
    )


class KalmanPayload:
    """Payload as a 1-D random walk smoothed by a filterpy Kalman filter (thesis 3.5.4).

    Tuning: ``R = measurement_std_kg^2`` (the calibration residual, floored); process noise
    ``Q = process_std_kg_per_sqrt_s^2 dt`` (random walk), so the filter can follow a load change
    at a few % of full scale per second. Optional innovation gating drops spikes beyond
    ``gate_sigma`` standard deviations; NaN measurements are predict-only.
    """

    def __init__(
        self,
        measurement_std_kg: float,
        process_std_kg_per_sqrt_s: float,
        gate_sigma: float | None = None,
    ) -> None:
        if measurement_std_kg <= 0 or process_std_kg_per_sqrt_s <= 0:
            raise ValueError("noise standard deviations must be positive")
        self.measurement_std_kg = float(measurement_std_kg)
        self.process_std_kg_per_sqrt_s = float(process_std_kg_per_sqrt_s)
        self.gate_sigma = gate_sigma

    @classmethod
    def from_calibration(
        cls,
        calibration: Calibration,
        full_scale_load_kg: float,
        process_fraction_per_sqrt_s: float = 0.03,
        min_measurement_fraction: float = 0.005,
        gate_sigma: float | None = None,
    ) -> KalmanPayload:
        """R from the calibration RMS (at least ``min_measurement_fraction`` of full scale); Q from
        ``process_fraction_per_sqrt_s`` of full scale per sqrt(s); optional innovation gate."""
        r_std = max(calibration.residual_rms_kg, min_measurement_fraction * full_scale_load_kg)
        return cls(r_std, process_fraction_per_sqrt_s * full_scale_load_kg, gate_sigma)

    def filter(
        self,
        estimates_kg: np.ndarray,
        dt_s: float,
        prior_kg: float | None = None,
        prior_std_kg: float | None = None,
    ) -> np.ndarray:
        """Filtered payload (kg) per sample; NaN measurements are predict-only.

        Without a prior the filter starts at the first finite measurement (NaN before it); with
        ``prior_kg`` (std ``prior_std_kg``) it starts at sample 0, so every sample has a value.
        """
        z = np.asarray(estimates_kg, dtype=float)
        out = np.full(z.shape, np.nan)
        finite = np.flatnonzero(np.isfinite(z))
        if z.size == 0 or (finite.size == 0 and prior_kg is None):
            return out
        kf = KalmanFilter(dim_x=1, dim_z=1)
        kf.F[:] = 1.0
        kf.H[:] = 1.0
        kf.R[:] = self.measurement_std_kg**2
        kf.Q[:] = self.process_std_kg_per_sqrt_s**2 * dt_s
        if prior_kg is not None:
            if prior_std_kg is None or not prior_std_kg > 0:
                raise ValueError("prior_kg needs a positive prior_std_kg")
            first = -1
            kf.x[:] = float(prior_kg)
            kf.P[:] = float(prior_std_kg) ** 2
        else:
            first = int(finite[0])
            kf.x[:] = z[first]
            kf.P[:] = self.measurement_std_kg**2
            out[first] = z[first]
        for i in range(first + 1, z.size):
            kf.predict()
            zi = z[i]
            if np.isfinite(zi):
                innov_std = math.sqrt(float(kf.P[0, 0] + kf.R[0, 0]))
                if self.gate_sigma is None or abs(zi - kf.x[0, 0]) <= self.gate_sigma * innov_std:
                    kf.update(zi)
            out[i] = kf.x[0, 0]
        return out


# --- Calibration and estimation on decoded logs (the stage's entry points) -------------------


def frame_boom_angle_rad(table: pd.DataFrame) -> np.ndarray:
    """Boom angle relative to the front frame (IMU boom angle minus body pitch), rad."""
    return (table["boom_angle_rad"] - table["pitch_angle_rad"]).to_numpy(float)


def lower_stop_rad(tables: Sequence[pd.DataFrame]) -> float:
    """Frame-relative boom angle of the lower end stop, from the calibration lifts (which start
    and end on it): the ``STOP_PERCENTILE`` percentile of their angles (robust to bounces)."""
    angles = np.concatenate([frame_boom_angle_rad(t) for t in tables])
    angles = angles[np.isfinite(angles)]
    if angles.size == 0:
        raise ValueError("no finite boom angle in the calibration lifts")
    return float(np.percentile(angles, STOP_PERCENTILE))


def weighable_mask(
    table: pd.DataFrame,
    stop_rad: float,
    margin_rad: float,
    rate_hz: float,
    lowering_min_s: float = 1.0,
) -> np.ndarray:
    """Samples where the torque balance applies: boom clear of its lower end stop (on the stop
    the stop, not the cylinders, carries the load) and not lowering (thesis 3.6.1: the valve
    brakes the load and seal friction reverses), all model inputs finite."""
    require_columns(table, REQUIRED_COLUMNS)
    x = _columns(table)
    finite = np.all(np.isfinite(np.vstack(list(x.values()))), axis=0)
    clear = frame_boom_angle_rad(table) > stop_rad + margin_rad
    velocity = table["boom_velocity_rad_s"].to_numpy(float)
    lowering = lowering_mask(np.nan_to_num(velocity, nan=0.0), rate_hz, lowering_min_s)
    return finite & clear & ~lowering


def calibration_samples(
    table: pd.DataFrame, stop_rad: float, margin_rad: float, rate_hz: float
) -> pd.DataFrame:
    """Rows of a calibration lift used in the fit: weighable and not moving down at all."""
    require_columns(table, REQUIRED_COLUMNS)
    down = table["boom_velocity_rad_s"].to_numpy(float) < -LOWERING_THRESHOLD_RAD_S
    keep = weighable_mask(table, stop_rad, margin_rad, rate_hz) & ~down
    return table.loc[keep]


def fit_machine(
    lifts: Sequence[tuple[pd.DataFrame, float]],
    rate_hz: float,
    stop_margin_rad: float,
    n_starts: int = 8,
    seed: int = 0,
    fixed: Mapping[str, float] | None = None,
    label: str = "calibration",
) -> Calibration:
    """Calibrate one machine from its lifts of known payload (thesis 3.1.2): find the lower end
    stop, keep the raise and hold samples clear of it, fit the identifiable parameters."""
    if len(lifts) < 2:
        raise ValueError(f"calibration needs two lifts (empty and near full), got {len(lifts)}")
    for table, _ in lifts:
        require_columns(table, REQUIRED_COLUMNS)
    stop = lower_stop_rad([t for t, _ in lifts])
    used = []
    for i, (table, mass_kg) in enumerate(lifts):
        rows = calibration_samples(table, stop, stop_margin_rad, rate_hz)
        if len(rows) < 10:
            raise ValueError(
                f"calibration lift {i} ({mass_kg:.0f} kg) is degenerate: {len(rows)} samples "
                "clear of the lower end stop (no boom motion?)"
            )
        used.append((rows, mass_kg))
    cal = fit_calibration(used, n_starts=n_starts, seed=seed, fixed=fixed, label=label)
    return replace(cal, lower_stop_rad=stop, stop_margin_rad=float(stop_margin_rad))


def estimate_log(
    calibration: Calibration,
    kalman: KalmanPayload,
    table: pd.DataFrame,
    rate_hz: float,
    prior_kg: float,
    prior_std_kg: float,
) -> pd.DataFrame:
    """Per-sample raw torque-balance estimate, its weighability and the Kalman-filtered estimate
    (``FEATURE_NAME``; non-weighable samples are predict-only, so it holds the last weighing)."""
    if calibration.lower_stop_rad is None:
        raise ValueError("calibration has no lower end stop; fit it with fit_machine")
    raw = calibration.predict_kg(table)
    valid = weighable_mask(table, calibration.lower_stop_rad, calibration.stop_margin_rad, rate_hz)
    filtered = kalman.filter(np.where(valid, raw, np.nan), 1.0 / rate_hz, prior_kg, prior_std_kg)
    return pd.DataFrame(
        {
            "t_s": table["t_s"].to_numpy(float)
            if "t_s" in table
            else np.arange(len(table)) / rate_hz,
            "mechanical_raw_kg": raw,
            WEIGHABLE_COLUMN: valid,
            FEATURE_NAME: filtered,
        }
    )


def write_estimates(out_dir: Path, log_id: str, estimates: pd.DataFrame) -> Path:
    """Write one log's estimates to ``out_dir/<log_id>.parquet``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{log_id}.parquet"
    estimates.to_parquet(path, index=False)
    return path


def load_feature(
    estimates_dir: Path, log_ids: Sequence[str], columns: Sequence[str] = (FEATURE_NAME,)
) -> dict[str, dict[str, np.ndarray]]:
    """The mechanical feature (or other estimate ``columns``) per log, in
    ``lib.datasets.build_sequences``'s ``extra_features`` form; a missing log is an error
    naming it (run the mechanical stage over every log)."""
    estimates_dir = Path(estimates_dir)
    out: dict[str, dict[str, np.ndarray]] = {}
    missing = [lid for lid in log_ids if not (estimates_dir / f"{lid}.parquet").exists()]
    if missing:
        raise ValueError(f"{estimates_dir}: no mechanical estimate for log(s) {missing[:10]}")
    for lid in log_ids:
        table = pd.read_parquet(estimates_dir / f"{lid}.parquet", columns=list(columns))
        out[str(lid)] = {c: table[c].to_numpy(np.float64) for c in columns}
    return out


def load_weighable(estimates_dir: Path, log_ids: Sequence[str]) -> dict[str, np.ndarray]:
    """Per log, the samples where the torque balance weighs (``WEIGHABLE_COLUMN``: boom clear of
    its lower end stop, not lowering, inputs finite), as written by the mechanical stage."""
    estimates_dir = Path(estimates_dir)
    missing = [lid for lid in log_ids if not (estimates_dir / f"{lid}.parquet").exists()]
    if missing:
        raise ValueError(f"{estimates_dir}: no mechanical estimate for log(s) {missing[:10]}")
    return {
        str(lid): pd.read_parquet(estimates_dir / f"{lid}.parquet", columns=[WEIGHABLE_COLUMN])[
            WEIGHABLE_COLUMN
        ].to_numpy(bool)
        for lid in log_ids
    }


def calibration_lifts(
    index: pd.DataFrame, decoded_dir: Path, machine: str
) -> list[tuple[pd.DataFrame, float]]:
    """A machine's calibration lifts (index rows flagged ``calibration``) as (table, payload kg),
    lightest first; a clear error when the machine lacks an empty or a loaded lift."""
    calibration = index["calibration"].astype(str).str.lower().isin(["true", "1"])
    rows = index.loc[calibration & (index["machine"].astype(str) == machine)]
    rows = rows.sort_values("weighbridge_payload_kg")
    payloads = rows["weighbridge_payload_kg"].astype(float).tolist()
    if len(rows) < 2 or np.ptp(payloads) < MIN_PAYLOAD_SEPARATION_KG:
        raise ValueError(
            f"{machine}: calibration lift missing: need an empty and a near-full lift of known "
            f"payload (index rows with calibration=True), found payloads {payloads} kg"
        )
    out = []
    for row in rows.to_dict("records"):
        path = Path(decoded_dir) / str(row.get("path") or f"{row['log_id']}.parquet")
        out.append((pd.read_parquet(path), float(row["weighbridge_payload_kg"])))
    return out


# --- The stage over the whole fleet: calibrate, estimate every log, evaluate on test windows -----

Lifts = list[tuple[pd.DataFrame, float]]  # calibration lifts as (decoded table, payload kg)


def calibrate_machines(
    index: pd.DataFrame,
    decoded_dir: Path,
    machines: Sequence[str],
    rate_hz: float,
    stop_margin_deg: float,
    n_starts: int,
    seed: int,
    fixed: Mapping[str, float] | None,
) -> tuple[dict[str, Calibration], dict[str, Lifts]]:
    """Each machine calibrated from its own two lifts (``fit_machine``, samples within
    ``stop_margin_deg`` of the lower end stop left out), in ``machines`` order; also returns the
    lifts (for the calibration table and figure)."""
    margin_rad = math.radians(stop_margin_deg)
    calibrations, lifts_by_machine = {}, {}
    for name in machines:
        lifts = calibration_lifts(index, decoded_dir, name)
        calibrations[name] = fit_machine(
            lifts, rate_hz, margin_rad, n_starts=n_starts, seed=seed, fixed=fixed, label=name
        )
        lifts_by_machine[name] = lifts
    return calibrations, lifts_by_machine


def calibration_table(
    index: pd.DataFrame, calibrations: Mapping[str, Calibration], lifts: Mapping[str, Lifts]
) -> pd.DataFrame:
    """One row per machine: lift payloads, samples fitted, residual RMS (kg and % of the
    machine's full scale) and the lower end stop (deg)."""
    rows = []
    for name, cal in calibrations.items():
        full_scale = float(index.loc[index.machine == name, "full_scale_load_kg"].iloc[0])
        rows.append(
            {
                "machine": name,
                "lift payloads [kg]": ", ".join(f"{m:.0f}" for _, m in lifts[name]),
                "samples fitted": cal.n_samples,
                "residual RMS [kg]": cal.residual_rms_kg,
                "residual RMS [% FS]": 100 * cal.residual_rms_kg / full_scale,
                "lower stop [deg]": math.degrees(cal.lower_stop_rad),
            }
        )
    return pd.DataFrame(rows).set_index("machine")


def parameter_table(calibration: Calibration) -> pd.DataFrame:
    """The fitted parameters with their (optimistic, Jacobian) standard errors; held ones
    flagged ``fixed``, those the fit left at a bound or could not identify flagged too."""
    return pd.DataFrame(
        {"estimate": calibration.params, "std. error (Jacobian)": calibration.std_errors}
    ).assign(
        fixed=lambda t: t.index.isin(calibration.fixed),
        at_bound=lambda t: t.index.isin(calibration.at_bound),
        unidentified=lambda t: t.index.isin(calibration.unidentified),
    )


def clear_estimates(estimates_dir: Path) -> None:
    """Remove the estimates folder: a stale estimate of a removed log must not survive."""
    if Path(estimates_dir).exists():
        shutil.rmtree(estimates_dir)


def write_calibrations(estimates_dir: Path, calibrations: Mapping[str, Calibration]) -> Path:
    """Every machine's calibration as ``estimates_dir/CALIBRATION_FILE`` (JSON)."""
    estimates_dir = Path(estimates_dir)
    estimates_dir.mkdir(parents=True, exist_ok=True)
    path = estimates_dir / CALIBRATION_FILE
    path.write_text(pd.Series({k: c.to_dict() for k, c in calibrations.items()}).to_json(indent=2))
    return path


def estimate_logs(
    index: pd.DataFrame,
    decoded_dir: Path,
    estimates_dir: Path,
    calibrations: Mapping[str, Calibration],
    rate_hz: float,
    process_fraction_per_sqrt_s: float,
    min_measurement_fraction: float,
    gate_sigma: float,
) -> pd.DataFrame:
    """Estimate every log of ``index`` with its machine's calibration and write it
    (``write_estimates``); returns each log's share of weighable samples (``weighable_pct``).

    The filter starts at 0 kg with a prior std of the machine's full scale."""
    rows = []
    for row in index.itertuples():
        table = pd.read_parquet(Path(decoded_dir) / row.path)
        cal = calibrations[row.machine]
        kalman = KalmanPayload.from_calibration(
            cal,
            row.full_scale_load_kg,
            process_fraction_per_sqrt_s,
            min_measurement_fraction,
            gate_sigma,
        )
        est = estimate_log(
            cal, kalman, table, rate_hz, prior_kg=0.0, prior_std_kg=row.full_scale_load_kg
        )
        write_estimates(estimates_dir, row.log_id, est)
        rows.append({"log_id": row.log_id, "weighable_pct": 100 * est.mechanical_weighable.mean()})
    return pd.DataFrame(rows).set_index("log_id")


@dataclass(frozen=True)
class EstimateWindows:
    """Where the mechanical model is evaluated: the last sample of every window of the deep
    models' window builder (lowering excluded, same log split as stages 03 and 05)."""

    decoded_dir: Path
    estimates_dir: Path
    features: Sequence[str]
    length: int
    stride: int
    seed: int  # of the log split
    policy: SplitPolicy = SplitPolicy()

    def of_logs(self, logs: pd.DataFrame, columns: Sequence[str] = (FEATURE_NAME,)) -> pd.DataFrame:
        """One row per window of ``logs``: its log's columns and the estimate ``columns`` at its
        last sample; the first as ``estimate_kg`` with ``error_kg`` = estimate - weighbridge,
        and every one under its own name too (same windows: the estimates are finite)."""
        data = build_sequences(
            logs,
            self.decoded_dir,
            self.features,
            length=self.length,
            stride=self.stride,
            extra_features=load_feature(self.estimates_dir, logs.log_id.tolist(), columns),
        )
        last = data.starts + data.length - 1
        values = {
            c: data.features[last, data.feature_names.index(c)].astype(float) for c in columns
        }
        keep = ["log_id", "machine", "scenario", "weighbridge_payload_kg", "full_scale_load_kg"]
        return data.window_logs()[keep].assign(
            estimate_kg=values[columns[0]],
            error_kg=lambda t: t.estimate_kg - t.weighbridge_payload_kg,
            **{c: v for c, v in values.items() if c not in ("estimate_kg", "error_kg")},
        )

    def split_logs(self, index: pd.DataFrame, machine: str, part: str) -> pd.DataFrame:
        """The index rows of ``machine``'s logs in split ``part`` (``lib.splits.SPLITS``)."""
        split = split_logs(index[index.machine == machine], self.policy, seed=self.seed)
        return index[index.log_id.isin(split[part])]

    def test_logs(self, index: pd.DataFrame, machine: str) -> pd.DataFrame:
        """The index rows of ``machine``'s test logs (empty when its split has none)."""
        return self.split_logs(index, machine, "test")

    def of_test(
        self, index: pd.DataFrame, machine: str, columns: Sequence[str] = (FEATURE_NAME,)
    ) -> pd.DataFrame:
        """``of_logs`` of ``machine``'s test logs."""
        return self.of_logs(self.test_logs(index, machine), columns)


def fleet_metrics(
    index: pd.DataFrame,
    machines: Sequence[str],
    windows: EstimateWindows,
    column: str = FEATURE_NAME,
) -> tuple[pd.DataFrame, list[str]]:
    """``regression_metrics`` of each machine's test windows (its own calibration and full
    scale) for the estimate ``column``, one row per machine; and the machines with no test log
    (not evaluated)."""
    rows, no_test = {}, []
    for name in machines:
        logs = windows.test_logs(index, name)
        if logs.empty:
            no_test.append(name)
            continue
        t = windows.of_logs(logs, (column,))
        full_scale_kg = float(t.full_scale_load_kg.iloc[0])
        rows[name] = regression_metrics(t.weighbridge_payload_kg, t.estimate_kg, full_scale_kg)
    return pd.DataFrame.from_dict(rows, orient="index"), no_test  # counts stay integers


def calibration_traces(
    lifts: Lifts, calibration: Calibration, rate_hz: float
) -> list[tuple[pd.DataFrame, float]]:
    """Per calibration lift, with its known payload: time ``t_s``, the calibrated torque balance
    ``raw_kg`` on every sample and ``fitted``, whether the fit used the sample (the figure of
    the calibration, so a reader sees what the fit saw)."""
    if calibration.lower_stop_rad is None:
        raise ValueError("calibration has no lower end stop; fit it with fit_machine")
    traces = []
    for table, payload_kg in lifts:
        used = calibration_samples(
            table, calibration.lower_stop_rad, calibration.stop_margin_rad, rate_hz
        ).index
        trace = pd.DataFrame(
            {
                "t_s": table["t_s"].to_numpy(float),
                "raw_kg": calibration.predict_kg(table),
                "fitted": table.index.isin(used),
            }
        )
        traces.append((trace, payload_kg))
    return traces


def calibration_metrics(calibrations: Mapping[str, Calibration]) -> dict[str, dict[str, object]]:
    """The stage's ``calibration`` results: residual RMS, samples fitted, parameters, and the
    parameters the fit left at a bound or could not identify (empty when all is well)."""
    return {
        name: {
            "residual_rms_kg": c.residual_rms_kg,
            "n_samples": c.n_samples,
            "params": c.params,
            "at_bound": list(c.at_bound),
            "unidentified": list(c.unidentified),
        }
        for name, c in calibrations.items()
    }


def read_estimates(estimates_dir: Path, log_id: str) -> pd.DataFrame:
    """One log's estimates as ``write_estimates`` wrote them."""
    return pd.read_parquet(Path(estimates_dir) / f"{log_id}.parquet")
