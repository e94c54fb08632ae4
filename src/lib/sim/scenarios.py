"""Weighing-session plans: what the operator, the engine and the terrain do (thesis 3.5.1).

A plan is input to ``lib.sim.dynamics``; it holds no physics. The thesis's logs were weighing
sessions: a known payload (weighed on a ±20 kg weighbridge) stays in the bucket while the
machine performs lifts under a scenario, lowering between lifts.

Three layers:

1. Signal builders (deterministic from a ``numpy.random.Generator``): the operator's lift
   schedule and lever command, bucket tilt, engine speed, vehicle speed/acceleration, terrain
   incline, road profile under both axles, boom-suspension (BSS) state.
2. Scenario catalogue (``SCENARIOS``): ``stationary``, ``driving``, ``accel_brake``,
   ``incline``, ``engine_speed``, ``distribution`` (thesis 3.5.1), ``calibration``
   (thesis 3.1.2) and ``fig34`` (thesis Figure 3.4). Each returns a ``Scenario``
   (inputs, tags, extra).
3. Fleet planner ``plan_fleet`` / ``iter_fleet``: payload levels, weighbridge readings,
   calibration sessions, per-session seeds.

Conventions (documented once here, used everywhere):

* Lift command: spool opening, −1 (lower) … +1 (raise); 0 = lever centred (hold).
* Boom *fraction*: 0 = lower stop (``boom_angle_min_rad``), 1 = upper stop. Planned angles are
  *open-loop estimates* (lever × engine-speed × time); the simulator decides where the boom
  really goes. Raise rate at full lever and high idle: full range in
  ``FULL_RAISE_HIGH_IDLE_S``, scaled by ``rpm / high_idle_rpm`` (pump flow ∝ engine speed);
  lowering (gravity-driven) takes ``FULL_LOWER_S`` for the full range at full lever.
* Bucket tilt: relative to the levelling reference, **+ = rolled back** (curled towards the
  machine, material held in), − = tipped forward (dumping side).
* Vehicle speed is **signed**: + forward, − reversing. Acceleration is ``np.gradient`` of the
  speed (exactly consistent). Only ``accel_brake`` reverses.
* Terrain pitch + = nose up; terrain pitch/roll are functions of the distance travelled, so
  they change only while the machine moves.
* Road profile: vertical profile (m) of the ground under each axle, relative to the smooth
  incline; ``road_rear_m(t) = road(s(t) − wheelbase)`` where ``road_front_m(t) = road(s(t))``,
  i.e. the rear axle sees the front's profile delayed by wheelbase / speed. The first metre is
  flat, so a machine that does not move sees a zero profile.
* BSS modes: ``"off"``, ``"on"`` (manual, engaged the whole session, also standing still) and
  ``"auto"`` (engages when |speed| > 9.5 km/h, physics.md [H]; disengages below 8 km/h, a
  hysteresis assumed here [L]).

Sources: physics.md "Work cycle and material" (raise 5–6.5 s loaded at high idle, lowering
2.5–4 s [L/M]), "Boom suspension system" (AUTO above ~9.5 km/h [H]); thesis 3.5.1 (scenarios,
weighbridge ±20 kg, gravel), 3.1.2 (empty + near-max calibration lifts), Figure 3.4 (L60H,
3 636 kg, three lifts at idle). Every other figure is an [L] estimate, named as a constant.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from scipy import signal

if TYPE_CHECKING:
    from lib.sim.fleet import Machine


@dataclass
class SessionInputs:
    """Exogenous inputs of one session, sampled at ``fs_hz`` (all arrays the same length)."""

    fs_hz: float
    lift_command: np.ndarray  # spool opening, -1 (lower) .. +1 (raise)
    bucket_tilt_rad: np.ndarray  # operator's bucket tilt relative to the levelling reference
    engine_speed_rpm: np.ndarray
    vehicle_speed_m_s: np.ndarray  # longitudinal, ground frame
    vehicle_accel_m_s2: np.ndarray  # its derivative (consistent with the speed)
    terrain_pitch_rad: np.ndarray  # incline under the machine (+ = nose up)
    terrain_roll_rad: np.ndarray
    road_front_m: np.ndarray  # vertical road profile under the front axle (bumps)
    road_rear_m: np.ndarray
    bss_engaged: np.ndarray  # bool: boom suspension (ride control) on
    payload_kg: float
    payload_cog_shift_m: float = 0.0  # material distribution: + = towards the cutting edge
    payload_cog_height_shift_m: float = 0.0  # + = heaped higher
    initial_boom_angle_rad: float | None = None  # None: resting on the lower stop
    oil_temperature_c: float = 50.0

    @property
    def n_steps(self) -> int:
        """Number of input samples."""
        return int(self.lift_command.shape[0])

    @property
    def duration_s(self) -> float:
        """Session length in seconds."""
        return self.n_steps / self.fs_hz


# the per-sample fields of SessionInputs (all the same length)
ARRAY_FIELDS = (
    "lift_command",
    "bucket_tilt_rad",
    "engine_speed_rpm",
    "vehicle_speed_m_s",
    "vehicle_accel_m_s2",
    "terrain_pitch_rad",
    "terrain_roll_rad",
    "road_front_m",
    "road_rear_m",
    "bss_engaged",
)


@dataclass
class SessionPlan:
    """One weighing session: which machine, what scenario, and its inputs."""

    log_id: str
    machine: str
    scenario: str  # e.g. "stationary", "driving", "accel_brake", "incline", ...
    tags: list[str]
    seed: int
    weighbridge_payload_kg: float  # what the weighbridge said (±20 kg certified)
    calibration: bool
    inputs: SessionInputs
    extra: dict = field(default_factory=dict)


# --------------------------------------------------------------------------------------------
# Constants (source in brackets; [L] = estimate of this module)
# --------------------------------------------------------------------------------------------

FS_HZ_DEFAULT = 100.0
MIN_SESSION_S = 20.0  # shortest session that holds one lift at low idle [L]
FULL_RAISE_HIGH_IDLE_S = 5.75  # full boom range, full lever, high idle (5–6.5 s) [physics.md]
FULL_LOWER_S = 3.25  # full boom range lowering at full lever (2.5–4 s) [physics.md]
HAND_RAMP_S = (0.25, 0.6)  # lever ramp time: a human hand needs >= ~0.2–0.4 s [L]
MAX_LEVER_RATE_PER_S = 8.0  # bound on |d lift_command / dt| that the builders respect [L]
ENGINE_TAU_S = 0.35  # engine speed response, per stage of a 2-stage lag [L]
ENGINE_RIPPLE_RPM = 6.0  # governor ripple RMS [L]
BSS_AUTO_ON_M_S = 9.5 / 3.6  # [physics.md, H]
BSS_AUTO_OFF_M_S = 8.0 / 3.6  # hysteresis [L]
MAX_INCLINE_RAD = math.radians(10.0)  # slope scenario limit [brief; L]
MAX_SPEED_M_S = 5.5  # ~20 km/h: test-site driving [L]
MAX_ACCEL_M_S2 = 3.0  # hard acceleration/braking of a loaded wheel loader [L]
CARRY_FRACTION = (0.10, 0.20)  # carry position above the lower stop, fraction of range [L]
LOADED_ROLLBACK_RAD = (0.10, 0.25)  # bucket rolled back to hold a load [L]
EMPTY_ROLLBACK_RAD = (0.0, 0.10)
OIL_TEMPERATURE_C = (35.0, 70.0)  # working temperature over the seasons (thesis 3.5.1) [L]
WEIGHBRIDGE_SIGMA_KG = 10.0  # weighbridge error N(0, 10 kg) ...
WEIGHBRIDGE_LIMIT_KG = 20.0  # ... clipped to its certified ±20 kg (thesis 3.5.1)
PAYLOAD_MAX_FRACTION = 0.55  # highest payload level, fraction of full scale [brief]
PAYLOAD_MIN_FRACTION = 0.05  # lowest non-empty level (a partial bucket) [L]
PAYLOAD_ROUND_KG = 10.0  # payload levels are rounded to this
MIN_SESSIONS_PER_LEVEL = 2  # a load stays in the bucket for several sessions (thesis)
CALIBRATION_LOAD_FRACTION = (0.95, 1.0)  # loaded calibration lift: of rated payload [L]
FIG34_PAYLOAD_KG = 3636.0  # thesis Figure 3.4
FIG34_SEED = 34  # default seed of the fig34 session when no generator is given

# Material distribution -> (CoG shift along x, CoG height shift), as multiples of the machine's
# payload_cog_spread_m [L]. "front": material slumped towards the cutting edge, a thinner, lower
# layer; "back": packed against the back wall, the bucket's deep part, slightly lower; "heaped":
# a peaked pile above the struck level, higher and roughly centred. Each draws uniformly in
# the given ranges. The baseline (every other scenario) is the evenly spread load: (0, 0).
DISTRIBUTIONS: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "front": ((0.6, 1.0), (-0.35, -0.15)),
    "back": ((-1.0, -0.6), (-0.25, -0.05)),
    "heaped": ((-0.1, 0.1), (0.3, 0.6)),
}

DEFAULT_SCENARIO_WEIGHTS: dict[str, float] = {
    "stationary": 0.25,
    "driving": 0.20,
    "accel_brake": 0.15,
    "incline": 0.15,
    "engine_speed": 0.15,
    "distribution": 0.10,
}


# --------------------------------------------------------------------------------------------
# Generic helpers
# --------------------------------------------------------------------------------------------


def _u(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    """One uniform draw from a (low, high) pair, as a Python float."""
    return float(rng.uniform(lo_hi[0], lo_hi[1]))


def _ease(x: np.ndarray) -> np.ndarray:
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


def _soft_limit(x: np.ndarray, limit: float) -> np.ndarray:
    """Smoothly squash values into (−limit, limit)."""
    return limit * np.tanh(x / limit)


def _first_order_lag(x: np.ndarray, fs_hz: float, tau_s: float, stages: int = 2) -> np.ndarray:
    """Cascaded first-order lag, started at rest on x[0]."""
    alpha = 1.0 - math.exp(-1.0 / (fs_hz * tau_s))
    y = x
    for _ in range(stages):
        y, _ = signal.lfilter([alpha], [1.0, alpha - 1.0], y, zi=[y[0] * (1.0 - alpha)])
    return y


def _n_steps(duration_s: float, fs_hz: float) -> int:
    return int(round(duration_s * fs_hz))


def _check_fs(fs_hz: float) -> None:
    if not (math.isfinite(fs_hz) and fs_hz > 0):
        raise ValueError(f"fs_hz must be a positive number, got {fs_hz!r}")


def _check_duration(duration_s: float, name: str = "duration_s") -> None:
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"{name} must be positive, got {duration_s!r}")
    if duration_s < MIN_SESSION_S:
        raise ValueError(f"{name} must be at least {MIN_SESSION_S} s, got {duration_s!r}")


def _check_payload(machine: Machine, payload_kg: float) -> None:
    if not math.isfinite(payload_kg) or payload_kg < 0:
        raise ValueError(f"payload_kg must be >= 0, got {payload_kg!r}")
    if payload_kg > machine.full_scale_load_kg:
        raise ValueError(
            f"payload_kg {payload_kg} exceeds {machine.name}'s full_scale_load_kg "
            f"{machine.full_scale_load_kg}"
        )


def _boom_range_rad(machine: Machine) -> float:
    return float(machine.boom_angle_max_rad - machine.boom_angle_min_rad)


def _fraction_to_angle(machine: Machine, fraction: float) -> float:
    return float(machine.boom_angle_min_rad + fraction * _boom_range_rad(machine))


# --------------------------------------------------------------------------------------------
# Operator: lift schedule and lever command
# --------------------------------------------------------------------------------------------


@dataclass
class LiftSegment:
    """One piece of the operator's plan: rest/hold (lever centred) or a lever pulse."""

    kind: str  # "rest", "raise", "hold", "lower", "correction"
    start_s: float
    duration_s: float
    lift: int  # index of the lift it belongs to (-1: before the first lift)
    level: float = 0.0  # lever plateau, signed (0 for rest/hold)
    ramp_up_s: float = 0.0
    ramp_down_s: float = 0.0
    engine_rpm: float = 0.0  # the operator's engine-speed request during the segment
    fraction_end: float = 0.0  # planned boom fraction at the end (open-loop estimate)

    @property
    def end_s(self) -> float:
        """Segment end time."""
        return self.start_s + self.duration_s


@dataclass(frozen=True)
class OperatorStyle:
    """Ranges the operator's timing, speed and smoothness are drawn from (per lift)."""

    raise_level: tuple[float, float] = (0.5, 1.0)
    lower_level: tuple[float, float] = (0.4, 1.0)
    ramp_s: tuple[float, float] = HAND_RAMP_S
    hold_s: tuple[float, float] = (2.0, 8.0)
    rest_s: tuple[float, float] = (1.5, 5.0)
    lead_s: tuple[float, float] = (2.0, 5.0)  # before the first lift
    n_holds_p: tuple[float, ...] = (0.5, 0.3, 0.2)  # P(1, 2, 3 holds per lift)
    target: tuple[float, float] = (0.25, 0.93)  # hold positions, boom fraction
    partial_lower_p: float = 0.25  # lower part-way and hold before the final lowering
    correction_p: float = 0.2  # small lever tap during a hold
    wobble_rms: tuple[float, float] = (0.02, 0.06)  # relative lever feathering
    stop_overrun_s: tuple[float, float] = (0.3, 0.8)  # lever held after reaching the stop


EnginePolicy = Callable[[int], tuple[float, float]]
"""Lift index -> (engine rpm while resting/holding/lowering, engine rpm while raising)."""


def _pulse_for_move(
    delta_fraction: float,
    rate_full_per_s: float,
    level: float,
    ramp_up_s: float,
    ramp_down_s: float,
) -> tuple[float, float]:
    """Lever level and total duration of a pulse that moves the boom by ``delta_fraction``.

    The pulse is a trapezoid with raised-cosine edges; its lever-time area is
    ``level * (plateau + (ramp_up + ramp_down) / 2)``.
    """
    area_s = abs(delta_fraction) / rate_full_per_s
    half_ramps = 0.5 * (ramp_up_s + ramp_down_s)
    plateau_s = area_s / level - half_ramps
    if plateau_s < 0.0:
        level = area_s / half_ramps
        plateau_s = 0.0
    return level, ramp_up_s + plateau_s + ramp_down_s


def _plan_one_lift(
    machine: Machine,
    lift: int,
    base_fraction: float,
    style: OperatorStyle,
    rng: np.random.Generator,
    rpm_rest: float,
    rpm_raise: float,
    *,
    n_holds: int | None = None,
    targets: Sequence[float] | None = None,
    allow_partial_lower: bool = True,
    allow_corrections: bool = True,
    rest_s: float | None = None,
) -> list[LiftSegment]:
    """Segments of one lift (start time 0): raise to 1–3 holds, lower to the base, rest."""
    raise_rate = (rpm_raise / machine.high_idle_rpm) / FULL_RAISE_HIGH_IDLE_S
    lower_rate = 1.0 / FULL_LOWER_S
    lo = max(style.target[0], base_fraction + 0.12)
    hi = style.target[1]
    if targets is None:
        if n_holds is None:
            p = np.asarray(style.n_holds_p, dtype=float)
            n_holds = int(rng.choice(np.arange(1, p.size + 1), p=p / p.sum()))
        edges = np.linspace(lo, hi, n_holds + 1)
        width = edges[1] - edges[0]
        targets = [_u(rng, (e + 0.1 * width, e + 0.9 * width)) for e in edges[:-1]]
    segs: list[LiftSegment] = []
    t = 0.0
    f = base_fraction

    def add(
        kind: str,
        dur: float,
        level: float = 0.0,
        r1: float = 0.0,
        r2: float = 0.0,
        rpm: float = rpm_rest,
        f_end: float = f,
    ) -> None:
        nonlocal t
        segs.append(LiftSegment(kind, t, dur, lift, level, r1, r2, rpm, f_end))
        t += dur

    def hold() -> None:
        nonlocal f
        dur = _u(rng, style.hold_s)
        if allow_corrections and rng.random() < style.correction_p and dur > 2.0:
            before = _u(rng, (0.4, 0.6)) * (dur - 1.5)
            add("hold", before, f_end=f)
            r = _u(rng, (HAND_RAMP_S[0], HAND_RAMP_S[0] + 0.1))
            sign = 1.0 if rng.random() < 0.5 else -1.0
            lvl = sign * _u(rng, (0.08, 0.18))
            plateau = _u(rng, (0.1, 0.3))
            area = abs(lvl) * (plateau + r)
            rate = raise_rate if sign > 0 else lower_rate
            f = float(np.clip(f + sign * area * rate, 0.0, 1.0))
            add("correction", 2 * r + plateau, lvl, r, r, rpm_rest, f)
            add("hold", dur - before - (2 * r + plateau), f_end=f)
        else:
            add("hold", dur, f_end=f)

    for target in targets:
        r1, r2 = _u(rng, style.ramp_s), _u(rng, style.ramp_s)
        level, dur = _pulse_for_move(target - f, raise_rate, _u(rng, style.raise_level), r1, r2)
        f = float(target)
        add("raise", dur, level, r1, r2, rpm_raise, f)
        hold()
    if allow_partial_lower and rng.random() < style.partial_lower_p and f - base_fraction > 0.35:
        target = _u(rng, (base_fraction + 0.12, f - 0.15))
        r1, r2 = _u(rng, style.ramp_s), _u(rng, style.ramp_s)
        level, dur = _pulse_for_move(f - target, lower_rate, _u(rng, style.lower_level), r1, r2)
        f = float(target)
        add("lower", dur, -level, r1, r2, rpm_rest, f)
        hold()
    r1, r2 = _u(rng, style.ramp_s), _u(rng, style.ramp_s)
    level, dur = _pulse_for_move(f - base_fraction, lower_rate, _u(rng, style.lower_level), r1, r2)
    if base_fraction == 0.0:  # to the stop: keep the lever down a moment after reaching it
        dur += _u(rng, style.stop_overrun_s)
    f = base_fraction
    add("lower", dur, -level, r1, r2, rpm_rest, f)
    add("rest", _u(rng, style.rest_s) if rest_s is None else rest_s, f_end=f)
    return segs


def lift_schedule(
    machine: Machine,
    duration_s: float | None,
    rng: np.random.Generator,
    engine: EnginePolicy,
    *,
    style: OperatorStyle | None = None,
    base_fraction: float = 0.0,
    max_lifts: int | None = None,
    pad_to_s: float | None = None,
) -> list[LiftSegment]:
    """Fill ``duration_s`` with whole lifts (each ends lowered to ``base_fraction``), then rest.

    ``base_fraction`` 0 lowers onto the lower stop; a carry fraction (0.1–0.2) is used while
    driving. Raising speed follows the engine policy's raise rpm. With ``duration_s`` given at
    least one lift is always planned (shortened if needed); with ``duration_s=None`` exactly
    ``max_lifts`` lifts are planned and the last rest is stretched to ``pad_to_s`` if longer.
    """
    if duration_s is None:
        if max_lifts is None or max_lifts < 1:
            raise ValueError("max_lifts must be >= 1 when duration_s is None")
    else:
        _check_duration(duration_s)
    style = style or OperatorStyle()
    lead = _u(rng, style.lead_s)
    rpm0 = engine(0)[0]
    segs = [LiftSegment("rest", 0.0, lead, -1, engine_rpm=rpm0, fraction_end=base_fraction)]
    t = lead
    tail_min_s = 1.0
    lift = 0
    while max_lifts is None or lift < max_lifts:
        rpm_rest, rpm_raise = engine(lift)
        cand = _plan_one_lift(machine, lift, base_fraction, style, rng, rpm_rest, rpm_raise)
        total = sum(s.duration_s for s in cand)
        if duration_s is not None and t + total + tail_min_s > duration_s:
            if lift > 0:
                break
            cand, t = _short_lift(machine, base_fraction, style, rng, rpm_rest, rpm_raise, lead)
            total = sum(s.duration_s for s in cand)
            segs[0].duration_s = t
            if t + total > duration_s:
                raise ValueError(
                    f"duration_s {duration_s} s is too short for one lift of {machine.name}"
                )
        for s in cand:
            s.start_s += t
        segs.extend(cand)
        t += total
        lift += 1
    end_s = duration_s if duration_s is not None else max(t, pad_to_s or 0.0)
    if end_s > t:
        segs[-1].duration_s += end_s - t  # the last segment is always a rest
    return segs


def _short_lift(
    machine: Machine,
    base_fraction: float,
    style: OperatorStyle,
    rng: np.random.Generator,
    rpm_rest: float,
    rpm_raise: float,
    lead_s: float,
) -> tuple[list[LiftSegment], float]:
    """A brisk lift to a moderate height for a short session; returns it and the lead time."""
    short = replace(
        style,
        raise_level=(0.9, 1.0),
        lower_level=(0.8, 1.0),
        hold_s=(1.0, 2.0),
        rest_s=(0.5, 1.0),
        stop_overrun_s=(0.3, 0.4),
    )
    target = min(0.9, base_fraction + 0.3)
    lift = _plan_one_lift(
        machine,
        0,
        base_fraction,
        short,
        rng,
        rpm_rest,
        rpm_raise,
        targets=[target],
        allow_partial_lower=False,
        allow_corrections=False,
    )
    return lift, min(lead_s, 1.0)


def lift_command(
    schedule: Sequence[LiftSegment],
    n_steps: int,
    fs_hz: float,
    rng: np.random.Generator,
    *,
    wobble_rms: float = 0.04,
) -> np.ndarray:
    """Render the schedule as a lever signal in [−1, 1].

    Pulses have raised-cosine edges (no step faster than ``HAND_RAMP_S``); a slow relative
    feathering (``wobble_rms``, ~0.5 Hz) models the operator's unsteady hand; holds are 0.
    """
    t = time_axis(n_steps, fs_hz)
    cmd = np.zeros(n_steps)
    for seg in schedule:
        if seg.level == 0.0:
            continue
        i0 = int(np.searchsorted(t, seg.start_s))
        i1 = int(np.searchsorted(t, seg.end_s))
        if i1 <= i0:
            continue
        local = t[i0:i1] - seg.start_s
        up = _ease(local / seg.ramp_up_s) if seg.ramp_up_s > 0 else np.ones_like(local)
        down = _ease((seg.duration_s - local) / seg.ramp_down_s) if seg.ramp_down_s > 0 else 1.0
        cmd[i0:i1] += seg.level * np.minimum(up, down)
    wobble = _soft_limit(smooth_noise(n_steps, fs_hz, 0.5, wobble_rms, rng), 0.15)
    return np.clip(cmd * (1.0 + wobble), -1.0, 1.0)


def schedule_rpm(schedule: Sequence[LiftSegment], n_steps: int, fs_hz: float) -> np.ndarray:
    """The operator's engine-speed request per sample (piecewise constant over segments)."""
    t = time_axis(n_steps, fs_hz)
    starts = np.array([s.start_s for s in schedule])
    rpms = np.array([s.engine_rpm for s in schedule])
    idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(schedule) - 1)
    return rpms[idx]


def engine_speed(
    machine: Machine,
    schedule: Sequence[LiftSegment],
    n_steps: int,
    fs_hz: float,
    rng: np.random.Generator,
    *,
    vehicle_speed_m_s: np.ndarray | None = None,
    vehicle_accel_m_s2: np.ndarray | None = None,
    ripple_rpm: float = ENGINE_RIPPLE_RPM,
) -> np.ndarray:
    """Engine speed (rpm) within [low idle, high idle].

    Request = max(the schedule's request, the throttle the driving needs: more rpm with speed
    and while accelerating), through a 2-stage engine lag, plus governor ripple.
    """
    low, high = float(machine.low_idle_rpm), float(machine.high_idle_rpm)
    request = schedule_rpm(schedule, n_steps, fs_hz)
    if vehicle_speed_m_s is not None:
        accel = np.zeros(n_steps) if vehicle_accel_m_s2 is None else vehicle_accel_m_s2
        throttle = np.clip(0.12 * np.abs(vehicle_speed_m_s) + 0.2 * np.maximum(accel, 0), 0, 0.85)
        request = np.maximum(request, low + (high - low) * throttle)
    rpm = _first_order_lag(np.clip(request, low, high), fs_hz, ENGINE_TAU_S)
    ripple = smooth_noise(n_steps, fs_hz, 2.0, 1.0, rng) * ripple_rpm
    return np.clip(rpm + ripple, low, high)


def bucket_tilt(
    schedule: Sequence[LiftSegment],
    n_steps: int,
    fs_hz: float,
    rng: np.random.Generator,
    *,
    base_rad: float,
    adjust_p: float = 0.3,
    offset_rad: tuple[float, float] = (-0.04, 0.06),
) -> np.ndarray:
    """Bucket tilt (+ = rolled back): a base roll-back plus small smooth corrections.

    At the start of a lift or during a hold the operator sometimes re-adjusts the bucket to a
    new offset (absolute, so the tilt stays bounded), over 0.4–1.0 s.
    """
    t = time_axis(n_steps, fs_hz)
    tilt = np.full(n_steps, float(base_rad))
    current = 0.0
    for seg in schedule:
        if seg.kind not in ("raise", "hold") or rng.random() >= adjust_p:
            continue
        new = _u(rng, offset_rad)
        ramp = _u(rng, (0.4, 1.0))
        start = seg.start_s + _u(rng, (0.0, 0.5)) * max(0.0, seg.duration_s - ramp)
        tilt += (new - current) * _ease((t - start) / ramp)
        current = new
    return tilt


# --------------------------------------------------------------------------------------------
# Vehicle motion, BSS, terrain, road
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MotionEvent:
    """A speed change by ``dv_m_s`` starting at ``start_s``: jerk-limited accel pulse."""

    start_s: float
    dv_m_s: float
    accel_m_s2: float  # peak magnitude (reduced if the change is too small for the ramps)
    ramp_s: float

    @property
    def duration_s(self) -> float:
        """Pulse length: two ramps and the plateau."""
        return event_duration_s(self.dv_m_s, self.accel_m_s2, self.ramp_s)


def event_duration_s(dv_m_s: float, accel_m_s2: float, ramp_s: float) -> float:
    """Length of a speed change with the given peak acceleration and edge ramps."""
    plateau = abs(dv_m_s) / accel_m_s2 - ramp_s
    return 2.0 * ramp_s + max(0.0, plateau)


def vehicle_motion(
    events: Sequence[MotionEvent],
    n_steps: int,
    fs_hz: float,
    rng: np.random.Generator,
    *,
    cruise_wobble_m_s: float = 0.08,
) -> tuple[np.ndarray, np.ndarray]:
    """Signed speed (m/s) and its exact derivative (m/s²) from speed-change events.

    Each event is an acceleration pulse (raised-cosine edges) scaled so that its integral is
    exactly ``dv``; a slow speed wobble (the driver's foot) is faded in above 0.5 m/s so a
    stopped machine stays at exactly 0. Acceleration = ``np.gradient(speed, 1/fs)``.
    """
    t = time_axis(n_steps, fs_hz)
    accel = np.zeros(n_steps)
    for ev in events:
        if ev.dv_m_s == 0.0:
            continue
        a = min(ev.accel_m_s2, abs(ev.dv_m_s) / ev.ramp_s)
        dur = event_duration_s(ev.dv_m_s, a, ev.ramp_s)
        local = t - ev.start_s
        inside = (local >= 0) & (local <= dur)
        shape = np.where(
            inside, np.minimum(_ease(local / ev.ramp_s), _ease((dur - local) / ev.ramp_s)), 0.0
        )
        area = shape.sum() / fs_hz
        if area > 0:
            accel += shape * (ev.dv_m_s / area)
    speed = np.concatenate([[0.0], np.cumsum(0.5 * (accel[1:] + accel[:-1])) / fs_hz])
    speed[np.abs(speed) < 1e-9] = 0.0
    x = np.clip((np.abs(speed) - 0.5) / 2.0, 0.0, 1.0)
    envelope = x * x * (3.0 - 2.0 * x)
    wobble = _soft_limit(smooth_noise(n_steps, fs_hz, 0.15, cruise_wobble_m_s, rng), 0.2)
    speed = speed + np.sign(speed) * envelope * wobble
    return speed, np.gradient(speed, 1.0 / fs_hz)


def distance_m(speed_m_s: np.ndarray, fs_hz: float) -> np.ndarray:
    """Signed distance travelled (trapezoidal integral of the speed), starting at 0."""
    return np.concatenate([[0.0], np.cumsum(0.5 * (speed_m_s[1:] + speed_m_s[:-1])) / fs_hz])


def bss_engaged(speed_m_s: np.ndarray, mode: str) -> np.ndarray:
    """Boom suspension state: "off", "on" (manual) or "auto" (9.5 km/h on, 8 km/h off)."""
    n = speed_m_s.shape[0]
    if mode == "off":
        return np.zeros(n, dtype=bool)
    if mode == "on":
        return np.ones(n, dtype=bool)
    if mode != "auto":
        raise ValueError(f"bss mode must be 'off', 'on' or 'auto', got {mode!r}")
    out = np.zeros(n, dtype=bool)
    on = False
    above, below = np.abs(speed_m_s) > BSS_AUTO_ON_M_S, np.abs(speed_m_s) < BSS_AUTO_OFF_M_S
    for i in range(n):  # hysteresis; sessions are short enough for a plain loop
        on = (on and not below[i]) or above[i]
        out[i] = on
    return out


def _grid_m(s_m: np.ndarray, margin_m: float, ds_m: float) -> np.ndarray:
    lo = float(min(0.0, s_m.min())) - margin_m
    hi = float(max(0.0, s_m.max())) + margin_m
    return np.arange(lo, hi + ds_m, ds_m)


def terrain_random(
    s_m: np.ndarray,
    rng: np.random.Generator,
    *,
    offset_rad: float,
    rms_rad: float,
    correlation_m: float = 30.0,
    limit_rad: float = math.radians(4.0),
) -> np.ndarray:
    """Gently undulating incline along the travelled distance (constant when standing)."""
    grid = _grid_m(s_m, 2.0, 0.5)
    undulation = smooth_noise(grid.size, 2.0, 1.0 / correlation_m, rms_rad, rng)
    return np.interp(s_m, grid, _soft_limit(offset_rad + undulation, limit_rad))


def terrain_stations(
    s_m: np.ndarray, positions_m: Sequence[float], values_rad: Sequence[float]
) -> np.ndarray:
    """Incline that is ``values_rad[k]`` around ``positions_m[k]`` (ascending), cosine-blended.

    The blend between two stations spans the middle 60 % of the distance between them.
    """
    out = np.full(s_m.shape, float(values_rad[0]))
    for k in range(1, len(positions_m)):
        p0, p1 = positions_m[k - 1], positions_m[k]
        x0, x1 = p0 + 0.2 * (p1 - p0), p1 - 0.2 * (p1 - p0)
        y0, y1 = values_rad[k - 1], values_rad[k]
        out = np.where(s_m >= x0, y0 + (y1 - y0) * _ease((s_m - x0) / (x1 - x0)), out)
    return out


def road_profile(
    s_m: np.ndarray,
    wheelbase_m: float,
    rng: np.random.Generator,
    *,
    roughness_rms_m: float = 0.006,
    roughness_cutoff_per_m: float = 1.0 / 0.8,
    bumps_per_m: float = 0.05,
    bump_height_m: tuple[float, float] = (0.02, 0.06),
    bump_length_m: tuple[float, float] = (0.3, 0.8),
    flat_m: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Road profile under the front and rear axles: (front, rear) in metres.

    Smooth roughness (wavelengths ≳ 0.8 m; shorter ones the ~1.5 m tyre envelops) plus
    stones (+) and potholes (−) with raised-cosine shapes. The profile is 0 for distance
    ≤ ``flat_m`` and fades in over 3 m, so a standing machine sees zeros. The rear samples the
    same profile at s − wheelbase: a delay of wheelbase / speed.
    """
    ds = 0.02
    grid = _grid_m(s_m, wheelbase_m + 2.0, ds)
    z = smooth_noise(grid.size, 1.0 / ds, roughness_cutoff_per_m, roughness_rms_m, rng)
    centre = flat_m + 2.0
    while bumps_per_m > 0:  # bumps at least 1 m apart (no overlapping stones)
        centre += 1.0 + float(rng.exponential(1.0 / bumps_per_m))
        if centre > grid[-1]:
            break
        length = _u(rng, bump_length_m)
        height = _u(rng, bump_height_m) * (1.0 if rng.random() < 0.5 else -1.0)
        x = (grid - centre) / length + 0.5
        z += height * np.where((x > 0) & (x < 1), 0.5 - 0.5 * np.cos(2 * np.pi * x), 0.0)
    z *= _ease((grid - flat_m) / 3.0)
    return np.interp(s_m, grid, z), np.interp(s_m - wheelbase_m, grid, z)


def _driving_events(duration_s: float, rng: np.random.Generator) -> list[MotionEvent]:
    """Start, cruise at a near-constant speed (one gentle change), stop near the end."""
    t0 = _u(rng, (2.0, 5.0))
    stop_margin = _u(rng, (2.0, 4.0))
    v = _u(rng, (1.5, 5.0))
    a_go, a_stop = _u(rng, (0.4, 1.0)), _u(rng, (0.4, 1.0))
    ramp = _u(rng, (0.4, 0.8))
    budget = duration_s - t0 - stop_margin - 2.0
    while v > 0.6 and event_duration_s(v, a_go, ramp) + event_duration_s(v, a_stop, ramp) > budget:
        v *= 0.8
    go = MotionEvent(t0, v, a_go, ramp)
    stop_dur = event_duration_s(v, a_stop, ramp)
    stop = MotionEvent(duration_s - stop_margin - stop_dur, -v, a_stop, ramp)
    events = [go]
    mid_start = go.start_s + go.duration_s + 2.0
    if rng.random() < 0.5:
        dv = _u(rng, (-0.6, 0.6))
        dv = float(np.clip(v + dv, 1.2, MAX_SPEED_M_S)) - v
        change = MotionEvent(0.5 * (mid_start + stop.start_s), dv, _u(rng, (0.2, 0.5)), ramp)
        if dv != 0.0 and change.start_s + change.duration_s + 2.0 < stop.start_s:
            events.append(change)
            stop_dur = event_duration_s(v + dv, a_stop, ramp)
            stop = MotionEvent(duration_s - stop_margin - stop_dur, -(v + dv), a_stop, ramp)
    events.append(stop)
    return events


def _accel_brake_events(duration_s: float, rng: np.random.Generator) -> list[MotionEvent]:
    """Cycles of hard acceleration (1–3 m/s²), short cruise, braking (partial or to a stop);
    sometimes a reversing leg. Every cycle ends stopped, so the session ends stopped."""
    events: list[MotionEvent] = []
    t = _u(rng, (2.0, 4.0))
    end = duration_s - 1.0
    while True:
        cycle: list[tuple[float, float, float, float]] = []  # (gap before, dv, a, ramp)
        v = 0.0
        if rng.random() < 0.25:  # reversing leg
            vr = -_u(rng, (1.0, 3.0))
            cycle += [(0.0, vr, _u(rng, (0.8, 2.0)), _u(rng, (0.3, 0.6)))]
            cycle += [(_u(rng, (1.0, 4.0)), -vr, _u(rng, (1.0, 2.5)), _u(rng, (0.3, 0.6)))]
        else:
            v = _u(rng, (2.0, MAX_SPEED_M_S))
            cycle += [(0.0, v, _u(rng, (1.0, MAX_ACCEL_M_S2)), _u(rng, (0.3, 0.6)))]
            if rng.random() < 0.4:  # brake part-way, then accelerate again
                v2 = _u(rng, (0.5, max(0.6, v - 1.0)))
                cycle += [(_u(rng, (1.0, 5.0)), v2 - v, _u(rng, (1.0, MAX_ACCEL_M_S2)), 0.4)]
                v3 = _u(rng, (2.0, MAX_SPEED_M_S))
                cycle += [(_u(rng, (1.0, 3.0)), v3 - v2, _u(rng, (1.0, MAX_ACCEL_M_S2)), 0.4)]
                v = v3
            cycle += [
                (_u(rng, (1.0, 6.0)), -v, _u(rng, (1.0, MAX_ACCEL_M_S2)), _u(rng, (0.3, 0.6)))
            ]
        wait = _u(rng, (1.0, 4.0))
        length = sum(g + event_duration_s(dv, a, r) for g, dv, a, r in cycle) + wait
        if t + length > end:
            break
        for gap, dv, a, r in cycle:
            t += gap
            events.append(MotionEvent(t, dv, a, r))
            t += event_duration_s(dv, a, r)
        t += wait
    if not events:  # too short for a full cycle: one brisk start and stop
        a = _u(rng, (1.0, 2.0))
        v = min(2.0, a * (duration_s - 6.0) / 4.0)
        events = [MotionEvent(1.0, v, a, 0.3)]
        events.append(MotionEvent(events[0].start_s + events[0].duration_s + 1.0, -v, a, 0.3))
    return events


def _reposition_events(
    duration_s: float, n_stations: int, rng: np.random.Generator
) -> list[MotionEvent]:
    """Stand at ``n_stations`` places; move slowly (1–2 m/s) between them."""
    events: list[MotionEvent] = []
    for k in range(1, n_stations):
        centre = duration_s * k / n_stations
        v = _u(rng, (1.0, 2.0))
        a, ramp = _u(rng, (0.5, 1.0)), _u(rng, (0.4, 0.7))
        cruise = _u(rng, (2.0, 6.0))
        length = 2 * event_duration_s(v, a, ramp) + cruise
        start = centre - 0.5 * length
        events.append(MotionEvent(start, v, a, ramp))
        events.append(MotionEvent(start + event_duration_s(v, a, ramp) + cruise, -v, a, ramp))
    return events


# --------------------------------------------------------------------------------------------
# Scenario catalogue
# --------------------------------------------------------------------------------------------


class Scenario(NamedTuple):
    """What a scenario builder returns: the inputs, tags and plan details (JSON-friendly)."""

    inputs: SessionInputs
    tags: list[str]
    extra: dict[str, Any]


ScenarioBuilder = Callable[..., Scenario]


def _engine_mode(
    machine: Machine, rng: np.random.Generator, modes: Mapping[str, float]
) -> tuple[str, EnginePolicy]:
    """Draw an engine mode: "idle" (low idle throughout), "revving" (throttle up while raising)
    or "working" (a steady working rpm, more while raising)."""
    names = list(modes)
    p = np.array([modes[m] for m in names], dtype=float)
    mode = str(rng.choice(names, p=p / p.sum()))
    low, high = float(machine.low_idle_rpm), float(machine.high_idle_rpm)
    span = high - low
    draws = rng.uniform(size=(256, 2))  # per-lift draws, fixed up front for determinism

    def idle(i: int) -> tuple[float, float]:
        return low, low

    def revving(i: int) -> tuple[float, float]:
        return low, low + span * (0.55 + 0.45 * draws[i % 256, 0])

    working = low + span * _u(rng, (0.3, 0.6))

    def steady(i: int) -> tuple[float, float]:
        return working, min(high, working + span * 0.3 * draws[i % 256, 1])

    return mode, {"idle": idle, "revving": revving, "working": steady}[mode]


def _style_for(mode: str, base: OperatorStyle | None = None) -> OperatorStyle:
    """At low idle the operator uses (nearly) full lever, else the lifts take very long."""
    base = base or OperatorStyle()
    if mode == "idle":
        return replace(base, raise_level=(0.8, 1.0))
    return base


def _draw_bss(rng: np.random.Generator, p: Mapping[str, float]) -> str:
    names = list(p)
    w = np.array([p[k] for k in names], dtype=float)
    return str(rng.choice(names, p=w / w.sum()))


def _schedule_extra(machine: Machine, schedule: Sequence[LiftSegment]) -> list[dict[str, Any]]:
    """The operator's plan as plain floats (JSON-friendly), for labelling and debugging."""
    return [
        {
            "kind": s.kind,
            "lift": int(s.lift),
            "start_s": float(s.start_s),
            "end_s": float(s.end_s),
            "level": float(s.level),
            "engine_rpm": float(s.engine_rpm),
            "boom_fraction_end": float(s.fraction_end),
            "boom_angle_end_rad": _fraction_to_angle(machine, s.fraction_end),
        }
        for s in schedule
    ]


def _assemble(
    machine: Machine,
    payload_kg: float,
    duration_s: float | None,
    rng: np.random.Generator,
    fs_hz: float,
    *,
    scenario: str,
    tags: list[str],
    engine_mode: str,
    engine_policy: EnginePolicy,
    events: Sequence[MotionEvent] = (),
    bss_mode: str = "auto",
    base_fraction: float = 0.0,
    style: OperatorStyle | None = None,
    terrain: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
    road: bool = True,
    cog_shift_m: tuple[float, float] = (0.0, 0.0),
    max_lifts: int | None = None,
    pad_to_s: float | None = None,
    wobble_rms: float | None = None,
    tilt_base_rad: float | None = None,
    tilt_adjust_p: float = 0.3,
    oil_temperature_c: float | None = None,
    ripple_rpm: float = ENGINE_RIPPLE_RPM,
    extra: dict[str, Any] | None = None,
) -> Scenario:
    """Common tail of all scenarios: schedule -> every input signal -> ``Scenario``."""
    _check_fs(fs_hz)
    _check_payload(machine, payload_kg)
    style = _style_for(engine_mode, style)
    schedule = lift_schedule(
        machine,
        duration_s,
        rng,
        engine_policy,
        style=style,
        base_fraction=base_fraction,
        max_lifts=max_lifts,
        pad_to_s=pad_to_s,
    )
    duration_s = schedule[-1].end_s
    n = _n_steps(duration_s, fs_hz)
    wobble = _u(rng, style.wobble_rms) if wobble_rms is None else wobble_rms
    cmd = lift_command(schedule, n, fs_hz, rng, wobble_rms=wobble)
    speed, accel = vehicle_motion(events, n, fs_hz, rng)
    s = distance_m(speed, fs_hz)
    rpm = engine_speed(
        machine,
        schedule,
        n,
        fs_hz,
        rng,
        vehicle_speed_m_s=speed,
        vehicle_accel_m_s2=accel,
        ripple_rpm=ripple_rpm,
    )
    if tilt_base_rad is None:
        tilt_base_rad = _u(rng, LOADED_ROLLBACK_RAD if payload_kg > 0 else EMPTY_ROLLBACK_RAD)
    tilt = bucket_tilt(schedule, n, fs_hz, rng, base_rad=tilt_base_rad, adjust_p=tilt_adjust_p)
    if terrain is None:
        pitch = np.full(n, _u(rng, (-math.radians(1.0), math.radians(1.0))))
        roll = np.full(n, _u(rng, (-math.radians(1.0), math.radians(1.0))))
    else:
        pitch, roll = terrain(s)
    if road:
        road_params = {
            "roughness_rms_m": _u(rng, (0.002, 0.006)),
            "bumps_per_m": _u(rng, (0.02, 0.1)),
        }
        front, rear = road_profile(s, float(machine.wheelbase_m), rng, **road_params)
    else:
        road_params = {}
        front, rear = np.zeros(n), np.zeros(n)
    bss = bss_engaged(speed, bss_mode)
    oil = _u(rng, OIL_TEMPERATURE_C) if oil_temperature_c is None else oil_temperature_c
    initial = None if base_fraction == 0.0 else _fraction_to_angle(machine, base_fraction)
    inputs = SessionInputs(
        fs_hz=float(fs_hz),
        lift_command=cmd,
        bucket_tilt_rad=tilt,
        engine_speed_rpm=rpm,
        vehicle_speed_m_s=speed,
        vehicle_accel_m_s2=accel,
        terrain_pitch_rad=pitch,
        terrain_roll_rad=roll,
        road_front_m=front,
        road_rear_m=rear,
        bss_engaged=bss,
        payload_kg=float(payload_kg),
        payload_cog_shift_m=float(cog_shift_m[0]),
        payload_cog_height_shift_m=float(cog_shift_m[1]),
        initial_boom_angle_rad=initial,
        oil_temperature_c=float(oil),
    )
    all_tags = [scenario, *tags, engine_mode, f"bss_{bss_mode}"]
    if bss.any() and bss_mode == "auto":
        all_tags.append("bss_engaged")
    all_tags.append("loaded" if payload_kg > 0 else "empty")
    n_lifts = 1 + max(seg.lift for seg in schedule)
    info: dict[str, Any] = {
        "scenario": scenario,
        "n_lifts": n_lifts,
        "engine_mode": engine_mode,
        "bss_mode": bss_mode,
        "base_boom_fraction": float(base_fraction),
        "lever_wobble_rms": float(wobble),
        "bucket_tilt_base_rad": float(tilt_base_rad),
        "distance_m": float(s[-1]) if n else 0.0,
        "max_speed_m_s": float(np.abs(speed).max()) if n else 0.0,
        "motion_events": [
            {"start_s": e.start_s, "dv_m_s": e.dv_m_s, "accel_m_s2": e.accel_m_s2} for e in events
        ],
        **{k: float(v) for k, v in road_params.items()},
        **(extra or {}),
        "schedule": _schedule_extra(machine, schedule),
    }
    return Scenario(inputs, list(dict.fromkeys(all_tags)), info)


def stationary(
    machine: Machine,
    payload_kg: float,
    duration_s: float,
    rng: np.random.Generator,
    *,
    fs_hz: float = FS_HZ_DEFAULT,
) -> Scenario:
    """Lifts standing still on the (nearly flat, ±1°) test-site ground, lowered to the stop."""
    _check_duration(duration_s)
    mode, policy = _engine_mode(machine, rng, {"idle": 0.3, "revving": 0.5, "working": 0.2})
    bss = _draw_bss(rng, {"auto": 0.8, "on": 0.2})
    return _assemble(
        machine,
        payload_kg,
        duration_s,
        rng,
        fs_hz,
        scenario="stationary",
        tags=[],
        engine_mode=mode,
        engine_policy=policy,
        bss_mode=bss,
        road=False,
    )


def driving(
    machine: Machine,
    payload_kg: float,
    duration_s: float,
    rng: np.random.Generator,
    *,
    fs_hz: float = FS_HZ_DEFAULT,
) -> Scenario:
    """Lifts while driving forward at a near-constant 1.5–5 m/s (gentle start and stop).

    The boom is lowered to a carry position (never to the stop while moving); terrain
    undulates gently (±~1°) and the road is rough with stones and potholes.
    """
    _check_duration(duration_s)
    mode, policy = _engine_mode(machine, rng, {"revving": 0.7, "working": 0.3})
    bss = _draw_bss(rng, {"auto": 0.7, "on": 0.15, "off": 0.15})
    events = _driving_events(duration_s, rng)
    p0, r0 = _u(rng, (-0.015, 0.015)), _u(rng, (-0.015, 0.015))

    def terrain(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (
            terrain_random(s, rng, offset_rad=p0, rms_rad=math.radians(1.0)),
            terrain_random(s, rng, offset_rad=r0, rms_rad=math.radians(0.6)),
        )

    return _assemble(
        machine,
        payload_kg,
        duration_s,
        rng,
        fs_hz,
        scenario="driving",
        tags=["moving"],
        engine_mode=mode,
        engine_policy=policy,
        events=events,
        bss_mode=bss,
        base_fraction=_u(rng, CARRY_FRACTION),
        terrain=terrain,
        extra={"cruise_speed_m_s": float(events[0].dv_m_s)},
    )


def accel_brake(
    machine: Machine,
    payload_kg: float,
    duration_s: float,
    rng: np.random.Generator,
    *,
    fs_hz: float = FS_HZ_DEFAULT,
) -> Scenario:
    """Lifts while accelerating and braking hard (1–3 m/s²), sometimes reversing."""
    _check_duration(duration_s)
    mode, policy = _engine_mode(machine, rng, {"revving": 0.7, "working": 0.3})
    bss = _draw_bss(rng, {"auto": 0.7, "on": 0.15, "off": 0.15})
    events = _accel_brake_events(duration_s, rng)
    tags = ["moving", "accelerating", "braking"]
    p0, r0 = _u(rng, (-0.01, 0.01)), _u(rng, (-0.01, 0.01))

    def terrain(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (
            terrain_random(s, rng, offset_rad=p0, rms_rad=math.radians(0.5)),
            terrain_random(s, rng, offset_rad=r0, rms_rad=math.radians(0.4)),
        )

    result = _assemble(
        machine,
        payload_kg,
        duration_s,
        rng,
        fs_hz,
        scenario="accel_brake",
        tags=tags,
        engine_mode=mode,
        engine_policy=policy,
        events=events,
        bss_mode=bss,
        base_fraction=_u(rng, CARRY_FRACTION),
        terrain=terrain,
    )
    if (result.inputs.vehicle_speed_m_s < -0.1).any():
        result.tags.append("reversing")
    return result


def incline(
    machine: Machine,
    payload_kg: float,
    duration_s: float,
    rng: np.random.Generator,
    *,
    fs_hz: float = FS_HZ_DEFAULT,
) -> Scenario:
    """Lifts standing on slopes: 1–3 stations (pitch and/or roll, 3–10°), moving slowly between
    them. Incline is a function of position, so it changes only while moving."""
    _check_duration(duration_s)
    mode, policy = _engine_mode(machine, rng, {"idle": 0.2, "revving": 0.6, "working": 0.2})
    bss = _draw_bss(rng, {"auto": 0.85, "on": 0.15})
    n_stations = int(min(3, max(1, duration_s // 45)))
    events = _reposition_events(duration_s, n_stations, rng)
    kinds = [str(rng.choice(["pitch", "roll", "pitch_roll"])) for _ in range(n_stations)]
    lim = math.degrees(MAX_INCLINE_RAD)
    pitches: list[float] = []
    rolls: list[float] = []
    for kind in kinds:
        mag = [math.radians(_u(rng, (3.0, lim))) * (1 if rng.random() < 0.5 else -1) for _ in "pr"]
        pitches.append(mag[0] if kind != "roll" else math.radians(_u(rng, (-1.0, 1.0))))
        rolls.append(mag[1] if kind != "pitch" else math.radians(_u(rng, (-1.0, 1.0))))
    # station positions = where the machine stands between moves (known after integration)
    n_probe = _n_steps(duration_s, fs_hz)
    probe_speed, _ = vehicle_motion(
        events, n_probe, fs_hz, np.random.default_rng(0), cruise_wobble_m_s=0.0
    )
    probe_s = distance_m(probe_speed, fs_hz)
    cuts = [0.0] + [
        events[2 * k + 1].start_s + events[2 * k + 1].duration_s + 0.5
        for k in range(n_stations - 1)
    ]
    positions = [float(np.interp(c, time_axis(n_probe, fs_hz), probe_s)) for c in cuts]

    def terrain(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return terrain_stations(s, positions, pitches), terrain_stations(s, positions, rolls)

    tags = ["slope"]
    tags += [k for k in ("pitch", "roll") if any(k in kind for kind in kinds)]
    return _assemble(
        machine,
        payload_kg,
        duration_s,
        rng,
        fs_hz,
        scenario="incline",
        tags=tags,
        engine_mode=mode,
        engine_policy=policy,
        events=events,
        bss_mode=bss,
        base_fraction=_u(rng, CARRY_FRACTION) if n_stations > 1 else 0.0,
        terrain=terrain,
        extra={
            "stations_pitch_rad": [float(p) for p in pitches],
            "stations_roll_rad": [float(r) for r in rolls],
            "stations_position_m": positions,
        },
    )


def engine_speed_scenario(
    machine: Machine,
    payload_kg: float,
    duration_s: float,
    rng: np.random.Generator,
    *,
    fs_hz: float = FS_HZ_DEFAULT,
) -> Scenario:
    """Stationary lifts, each at a different steady engine speed spanning low to high idle.

    Levels cycle through a shuffled set {low idle, ⅓, ⅔, high idle} (±5 % jitter), so even a
    short session covers the range; the engine changes speed during the rest between lifts.
    """
    _check_duration(duration_s)
    low, high = float(machine.low_idle_rpm), float(machine.high_idle_rpm)
    order = rng.permutation(4)
    jitter = rng.uniform(-0.05, 0.05, size=256)

    def policy(i: int) -> tuple[float, float]:
        frac = float(np.clip(order[i % 4] / 3.0 + jitter[i % 256], 0.0, 1.0))
        rpm = low + (high - low) * frac
        return rpm, rpm

    bss = _draw_bss(rng, {"auto": 0.85, "on": 0.15})
    return _assemble(
        machine,
        payload_kg,
        duration_s,
        rng,
        fs_hz,
        scenario="engine_speed",
        tags=["stationary"],
        engine_mode="rpm_steps",
        engine_policy=policy,
        bss_mode=bss,
        road=False,
        style=OperatorStyle(raise_level=(0.8, 1.0)),
    )


def distribution(
    machine: Machine,
    payload_kg: float,
    duration_s: float,
    rng: np.random.Generator,
    *,
    fs_hz: float = FS_HZ_DEFAULT,
    kind: str | None = None,
) -> Scenario:
    """Stationary lifts with the material at the front, at the back or heaped (``DISTRIBUTIONS``).

    Shifts are multiples of ``machine.payload_cog_spread_m``; an empty bucket gets no shift.
    """
    _check_duration(duration_s)
    if kind is None:
        kind = str(rng.choice(sorted(DISTRIBUTIONS)))
    if kind not in DISTRIBUTIONS:
        raise ValueError(f"kind must be one of {sorted(DISTRIBUTIONS)}, got {kind!r}")
    (x_lo, x_hi), (z_lo, z_hi) = DISTRIBUTIONS[kind]
    spread = float(machine.payload_cog_spread_m)
    shift = (_u(rng, (x_lo, x_hi)) * spread, _u(rng, (z_lo, z_hi)) * spread)
    if payload_kg == 0:
        shift = (0.0, 0.0)
    mode, policy = _engine_mode(machine, rng, {"idle": 0.3, "revving": 0.5, "working": 0.2})
    bss = _draw_bss(rng, {"auto": 0.85, "on": 0.15})
    return _assemble(
        machine,
        payload_kg,
        duration_s,
        rng,
        fs_hz,
        scenario="distribution",
        tags=["stationary", kind],
        engine_mode=mode,
        engine_policy=policy,
        bss_mode=bss,
        road=False,
        cog_shift_m=shift,
        extra={"distribution": kind},
    )


CALIBRATION_LEVER = 0.5  # slow, steady raise [L]
CALIBRATION_TARGET_FRACTION = 0.92  # "near full height"
CALIBRATION_HOLD_S = 6.0
CALIBRATION_REST_S = 3.0


def calibration_rpm(machine: Machine) -> float:
    """Fixed engine speed of the calibration lift: mid-way between the idles, to 50 rpm."""
    return 50.0 * round(0.5 * (machine.low_idle_rpm + machine.high_idle_rpm) / 50.0)


def calibration(
    machine: Machine,
    payload_kg: float,
    duration_s: float | None = None,
    rng: np.random.Generator | None = None,
    *,
    fs_hz: float = FS_HZ_DEFAULT,
    engine_speed_rpm: float | None = None,
) -> Scenario:
    """Thesis 3.1.2's standard lift: from the lower stop, slowly (lever 0.5) to ~92 % of the
    range, hold 6 s, lower to the stop. Flat ground, standing, fixed engine speed, BSS off,
    bucket at the levelling reference, oil at 50 °C, steady lever. Identical for the empty
    and the loaded lift except for the raise time. ``duration_s`` only pads the final rest.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    rpm = calibration_rpm(machine) if engine_speed_rpm is None else float(engine_speed_rpm)
    if not machine.low_idle_rpm <= rpm <= machine.high_idle_rpm:
        raise ValueError(f"engine_speed_rpm {rpm} outside the idle range of {machine.name}")
    style = OperatorStyle(
        raise_level=(CALIBRATION_LEVER, CALIBRATION_LEVER),
        lower_level=(0.6, 0.6),
        ramp_s=(0.5, 0.5),
        hold_s=(CALIBRATION_HOLD_S, CALIBRATION_HOLD_S),
        rest_s=(CALIBRATION_REST_S, CALIBRATION_REST_S),
        lead_s=(CALIBRATION_REST_S, CALIBRATION_REST_S),
        partial_lower_p=0.0,
        correction_p=0.0,
        wobble_rms=(0.0, 0.0),
        stop_overrun_s=(0.5, 0.5),
        target=(CALIBRATION_TARGET_FRACTION - 1e-9, CALIBRATION_TARGET_FRACTION + 1e-9),
    )
    return _assemble(
        machine,
        payload_kg,
        None,
        rng,
        fs_hz,
        scenario="calibration",
        tags=["stationary"],
        engine_mode="fixed_rpm",
        engine_policy=lambda i: (rpm, rpm),
        bss_mode="off",
        style=style,
        terrain=lambda s: (np.zeros_like(s), np.zeros_like(s)),
        road=False,
        max_lifts=1,
        pad_to_s=duration_s,
        wobble_rms=0.0,
        tilt_base_rad=0.0,
        tilt_adjust_p=0.0,
        oil_temperature_c=50.0,
        ripple_rpm=0.0,
        extra={"engine_speed_rpm": rpm},
    )


def fig34(
    machine: Machine | None = None,
    payload_kg: float = FIG34_PAYLOAD_KG,
    duration_s: float | None = None,
    rng: np.random.Generator | None = None,
    *,
    fs_hz: float = FS_HZ_DEFAULT,
) -> Scenario:
    """Thesis Figure 3.4: the L60H with 3 636 kg performs three stationary lifts at idle.

    Each lift raises at (nearly) full lever to 75–92 % of the range, holds 4–8 s and lowers to
    the stop. BSS AUTO (never engaged standing), flat ground. ``duration_s`` pads the end.
    """
    if machine is None:
        machine = resolve_machine("L60H")
    rng = np.random.default_rng(FIG34_SEED) if rng is None else rng
    low = float(machine.low_idle_rpm)
    style = OperatorStyle(
        raise_level=(0.85, 1.0),
        hold_s=(4.0, 8.0),
        rest_s=(2.0, 4.0),
        n_holds_p=(1.0,),
        target=(0.75, 0.92),
        partial_lower_p=0.0,
        correction_p=0.1,
    )
    return _assemble(
        machine,
        payload_kg,
        None,
        rng,
        fs_hz,
        scenario="fig34",
        tags=["stationary", "thesis_fig_3_4"],
        engine_mode="idle",
        engine_policy=lambda i: (low, low),
        bss_mode="auto",
        style=style,
        terrain=lambda s: (np.zeros_like(s), np.zeros_like(s)),
        road=False,
        max_lifts=3,
        pad_to_s=duration_s,
    )


SCENARIOS: dict[str, ScenarioBuilder] = {
    "stationary": stationary,
    "driving": driving,
    "accel_brake": accel_brake,
    "incline": incline,
    "engine_speed": engine_speed_scenario,
    "distribution": distribution,
    "calibration": calibration,
    "fig34": fig34,
}
"""Name -> builder(machine, payload_kg, duration_s, rng, *, fs_hz) -> Scenario."""

REGULAR_SCENARIOS: tuple[str, ...] = tuple(DEFAULT_SCENARIO_WEIGHTS)


def build_session(
    machine: Machine | str,
    scenario: str,
    payload_kg: float,
    duration_s: float | None,
    seed: int,
    *,
    fs_hz: float = FS_HZ_DEFAULT,
) -> Scenario:
    """Rebuild one session from its plan fields (the generator is ``default_rng(seed)``)."""
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario must be one of {sorted(SCENARIOS)}, got {scenario!r}")
    return SCENARIOS[scenario](
        resolve_machine(machine), payload_kg, duration_s, np.random.default_rng(seed), fs_hz=fs_hz
    )


# --------------------------------------------------------------------------------------------
# Fleet planner
# --------------------------------------------------------------------------------------------


def resolve_machine(machine: Machine | str) -> Machine:
    """A ``Machine`` as is; a name through ``lib.sim.fleet`` (``get_machine``, else the ``FLEET``
    or ``FLEET_DESIGN`` registry). Unknown names raise ``ValueError`` naming ``machines``."""
    if not isinstance(machine, str):
        return machine
    from lib.sim import fleet

    getter = getattr(fleet, "get_machine", None)
    try:
        if getter is not None:
            return getter(machine)
        for attr in ("FLEET", "FLEET_DESIGN"):
            registry = getattr(fleet, attr, None)
            if isinstance(registry, Mapping):
                return registry[machine]
            if registry is not None:
                return next(m for m in registry if m.name == machine)
    except (LookupError, ValueError, StopIteration) as exc:
        raise ValueError(f"machines: unknown machine {machine!r}") from exc
    raise ValueError(f"machines: cannot resolve {machine!r}: lib.sim.fleet has no machine registry")


def machine_seed_sequence(seed: int, machine_name: str) -> np.random.SeedSequence:
    """Per-machine stream keyed by the machine's *name* (CRC-32), not its list position, so
    adding or reordering machines leaves every other machine's sessions unchanged."""
    return np.random.SeedSequence(seed, spawn_key=(zlib.crc32(machine_name.encode()),))


def _seed_int(ss: np.random.SeedSequence) -> int:
    """A 63-bit integer seed (fits int64 columns) from a spawned SeedSequence."""
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def payload_levels(machine: Machine, n_payloads: int, rng: np.random.Generator) -> list[float]:
    """0 kg plus ``n_payloads − 1`` distinct levels over 5–55 % of full scale (stratified).

    One level per equal-width stratum, drawn in the stratum's middle 80 %, rounded to 10 kg:
    levels are spread over the range and at least ~20 % of a stratum apart (a few hundred kg
    for the fleet's sizes, like separate gravel loads).
    """
    if n_payloads < 1:
        raise ValueError(f"n_payloads must be >= 1, got {n_payloads!r}")
    lo = PAYLOAD_MIN_FRACTION * machine.full_scale_load_kg
    hi = PAYLOAD_MAX_FRACTION * machine.full_scale_load_kg
    edges = np.linspace(lo, hi, n_payloads)  # n_payloads - 1 strata
    levels = [0.0]
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        w = b - a
        levels.append(
            PAYLOAD_ROUND_KG * round(_u(rng, (a + 0.1 * w, b - 0.1 * w)) / PAYLOAD_ROUND_KG)
        )
    if len(set(levels)) != len(levels):
        raise ValueError(f"n_payloads {n_payloads} too many distinct levels for {machine.name}")
    return levels


def weighbridge_reading(payload_kg: float, rng: np.random.Generator) -> float:
    """What the weighbridge says: true + N(0, 10 kg) clipped to ±20 kg; 0 kg stays 0 (an empty
    bucket needs no loaded weighing)."""
    if payload_kg == 0:
        return 0.0
    err = float(
        np.clip(rng.normal(0.0, WEIGHBRIDGE_SIGMA_KG), -WEIGHBRIDGE_LIMIT_KG, WEIGHBRIDGE_LIMIT_KG)
    )
    return round(payload_kg + err, 1)


def _check_weights(scenario_weights: Mapping[str, float] | None) -> dict[str, float]:
    weights = dict(DEFAULT_SCENARIO_WEIGHTS if scenario_weights is None else scenario_weights)
    for name, w in weights.items():
        if name not in REGULAR_SCENARIOS:
            raise ValueError(
                f"scenario_weights: unknown scenario {name!r} (choose from "
                f"{list(REGULAR_SCENARIOS)}; calibration/fig34 are added by the planner)"
            )
        if not (math.isfinite(w) and w >= 0):
            raise ValueError(f"scenario_weights: weight of {name!r} must be >= 0, got {w!r}")
    if sum(weights.values()) <= 0:
        raise ValueError("scenario_weights: at least one weight must be positive")
    return {k: v for k, v in weights.items() if v > 0}


def iter_fleet(
    machines: Sequence[Machine] | Sequence[str],
    hours_per_machine: float,
    session_s: tuple[float, float],
    n_payloads: int,
    seed: int,
    scenario_weights: Mapping[str, float] | None = None,
    *,
    include_fig34: bool = False,
    fs_hz: float = FS_HZ_DEFAULT,
    payloads_kg: Sequence[float] | None = None,
) -> Iterator[SessionPlan]:
    """Generator form of ``plan_fleet``: yields one session at a time (bounded memory)."""
    if not (math.isfinite(hours_per_machine) and hours_per_machine > 0):
        raise ValueError(f"hours_per_machine must be positive, got {hours_per_machine!r}")
    if len(session_s) != 2:
        raise ValueError(f"session_s must be (min_s, max_s), got {session_s!r}")
    s_min, s_max = (float(x) for x in session_s)
    for x in (s_min, s_max):
        _check_duration(x, "session_s")
    if s_min > s_max:
        raise ValueError(f"session_s: min {s_min} > max {s_max}")
    if n_payloads < 1:
        raise ValueError(f"n_payloads must be >= 1, got {n_payloads!r}")
    _check_fs(fs_hz)
    weights = _check_weights(scenario_weights)
    resolved = [resolve_machine(m) for m in machines]
    names = [m.name for m in resolved]
    if len(set(names)) != len(names):
        raise ValueError(f"machines: duplicate machine in {names}")
    for m in resolved:
        if payloads_kg is not None:
            for p in payloads_kg:
                _check_payload(m, float(p))
    for m in resolved:
        yield from _plan_machine(
            m,
            hours_per_machine * 3600.0,
            (s_min, s_max),
            n_payloads,
            seed,
            weights,
            include_fig34=include_fig34,
            fs_hz=fs_hz,
            payloads_kg=payloads_kg,
        )


def plan_fleet(
    machines: Sequence[Machine] | Sequence[str],
    hours_per_machine: float,
    session_s: tuple[float, float],
    n_payloads: int,
    seed: int,
    scenario_weights: Mapping[str, float] | None = None,
    *,
    include_fig34: bool = False,
    fs_hz: float = FS_HZ_DEFAULT,
    payloads_kg: Sequence[float] | None = None,
) -> list[SessionPlan]:
    """Plan every machine's weighing sessions (see ``_plan_machine``); deterministic in ``seed``.

    Note: each plan holds its input arrays (~11 float arrays × 100 Hz); for many hours use
    ``iter_fleet`` and simulate session by session.
    """
    return list(
        iter_fleet(
            machines,
            hours_per_machine,
            session_s,
            n_payloads,
            seed,
            scenario_weights,
            include_fig34=include_fig34,
            fs_hz=fs_hz,
            payloads_kg=payloads_kg,
        )
    )


def _plan_machine(
    machine: Machine,
    target_s: float,
    session_s: tuple[float, float],
    n_payloads: int,
    seed: int,
    weights: Mapping[str, float],
    *,
    include_fig34: bool,
    fs_hz: float,
    payloads_kg: Sequence[float] | None,
) -> Iterator[SessionPlan]:
    """One machine's sessions: two calibration lifts (empty, 95–100 % of rated load),
    optionally fig34, then regular sessions until ``target_s`` is reached: all sessions count,
    and the total stays within one ``session_s[0]`` of it (the calibration lifts alone may
    exceed a tiny target). Logs are numbered ``<machine>_0000`` upwards in that order.

    Regular sessions are split into contiguous blocks (at least ``MIN_SESSIONS_PER_LEVEL``
    each; with too few sessions some non-zero levels are dropped), one per payload level in a
    random order: a load stays in the bucket for several sessions and is weighed once (its
    weighbridge reading is shared by the block), as in the thesis.
    """
    ss = machine_seed_sequence(seed, machine.name)
    plan_rng = np.random.default_rng(ss.spawn(1)[0])
    if payloads_kg is None:
        levels = payload_levels(machine, n_payloads, plan_rng)
    else:
        levels = [float(p) for p in payloads_kg]
    cal_load = PAYLOAD_ROUND_KG * round(
        min(
            _u(plan_rng, CALIBRATION_LOAD_FRACTION) * machine.rated_payload_kg,
            PAYLOAD_MAX_FRACTION * machine.full_scale_load_kg,
        )
        / PAYLOAD_ROUND_KG
    )
    specials: list[tuple[str, float, float]] = [  # (scenario, true payload, weighbridge)
        ("calibration", 0.0, 0.0),
        ("calibration", float(cal_load), weighbridge_reading(float(cal_load), plan_rng)),
    ]
    if include_fig34 and machine.name == "L60H":
        # the thesis's 3 636 kg is the weighbridge's reading; the true mass differs by its error
        err = weighbridge_reading(FIG34_PAYLOAD_KG, plan_rng) - FIG34_PAYLOAD_KG
        specials.append(("fig34", round(FIG34_PAYLOAD_KG - err, 1), FIG34_PAYLOAD_KG))
    count = 0
    used_s = 0.0

    def make(
        scenario: str, payload: float, duration: float | None, reading: float, extra: dict[str, Any]
    ) -> SessionPlan:
        nonlocal count, used_s
        session_seed = _seed_int(ss.spawn(1)[0])
        built = SCENARIOS[scenario](
            machine, payload, duration, np.random.default_rng(session_seed), fs_hz=fs_hz
        )
        log_id = f"{machine.name}_{count:04d}"
        count += 1
        used_s += built.inputs.duration_s
        return SessionPlan(
            log_id=log_id,
            machine=machine.name,
            scenario=scenario,
            tags=built.tags,
            seed=session_seed,
            weighbridge_payload_kg=reading,
            calibration=scenario == "calibration",
            inputs=built.inputs,
            extra={**extra, **built.extra},
        )

    for scenario, payload, reading in specials:
        yield make(scenario, payload, None, reading, {"payload_level": None})
    # regular sessions: durations first, then payload blocks, then scenarios
    durations: list[float] = []
    remaining = target_s - used_s
    while remaining >= session_s[0]:
        d = min(remaining, _u(plan_rng, session_s))
        d = round(d * fs_hz) / fs_hz
        durations.append(d)
        remaining -= d
    n = len(durations)
    if n == 0:
        return
    order = [int(i) for i in plan_rng.permutation(len(levels))]
    n_used = min(len(levels), max(1, n // MIN_SESSIONS_PER_LEVEL))
    if n_used < len(levels):  # too few sessions for every level: keep 0 kg, drop others
        zero = levels.index(0.0) if 0.0 in levels else None
        others = [i for i in order if i != zero]
        keep = order[:n_used] if zero is None else [zero, *others[: n_used - 1]]
        order = [i for i in order if i in keep]
    readings = {i: weighbridge_reading(levels[i], plan_rng) for i in order}
    blocks = np.array_split(np.arange(n), len(order))
    names = list(weights)
    p = np.array([weights[k] for k in names], dtype=float)
    scenarios = [str(s) for s in plan_rng.choice(names, size=n, p=p / p.sum())]
    for level_idx, block in zip(order, blocks, strict=True):
        for j in block:
            yield make(
                scenarios[j],
                levels[level_idx],
                durations[j],
                readings[level_idx],
                {"payload_level": level_idx, "requested_duration_s": durations[j]},
            )
