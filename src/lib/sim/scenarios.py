"""The scenario catalogue: weighing sessions the thesis's machines performed (thesis 3.5.1).

A scenario builder turns a machine, a payload, a duration and a ``numpy.random.Generator`` into
a ``Scenario``: the session's ``SessionInputs`` (input to ``lib.sim.dynamics``; they hold no
physics), tags and plan details. The thesis's logs were weighing sessions: a known payload
(weighed on a ±20 kg weighbridge) stays in the bucket while the machine performs lifts under a
scenario, lowering between lifts. Builders combine the operator (``lib.sim.operator``) with the
vehicle and terrain (``lib.sim.terrain``); the fleet planner (``lib.sim.planning``) picks them.

``SCENARIOS``: ``stationary``, ``driving``, ``accel_brake``, ``incline``, ``engine_speed``,
``distribution`` (thesis 3.5.1), ``calibration`` (thesis 3.1.2) and ``fig34`` (thesis
Figure 3.4).

Sources: thesis 3.5.1 (scenarios, gravel, working temperatures), 3.1.2 (empty + near-max
calibration lifts), Figure 3.4 (L60H, 3 636 kg, three lifts at idle). Every other figure is an
[L] estimate, named as a constant.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from lib.sim.dynamics import LiftRates, lift_rates
from lib.sim.inputs import SessionInputs
from lib.sim.operator import (
    ENGINE_RIPPLE_RPM,
    EnginePolicy,
    OperatorStyle,
    bucket_tilt,
    engine_speed,
    fraction_to_angle,
    lever_target,
    lift_command,
    lift_schedule,
    schedule_records,
)
from lib.sim.signals import check_duration, check_fs, n_samples, time_axis, uniform
from lib.sim.terrain import (
    MotionEvent,
    accel_brake_events,
    bss_engaged,
    distance_m,
    driving_events,
    reposition_events,
    road_profile,
    terrain_random,
    terrain_stations,
    vehicle_motion,
)

if TYPE_CHECKING:
    from lib.sim.fleet import Machine

FS_HZ_DEFAULT = 100.0
MAX_INCLINE_RAD = math.radians(10.0)  # slope scenario limit [brief; L]
CARRY_FRACTION = (0.10, 0.20)  # carry position above the lower stop, fraction of range [L]
LOADED_ROLLBACK_RAD = (0.10, 0.25)  # bucket rolled back to hold a load [L]
EMPTY_ROLLBACK_RAD = (0.0, 0.10)
OIL_TEMPERATURE_C = (35.0, 70.0)  # working temperature over the seasons (thesis 3.5.1) [L]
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


LIFT_RATES_CACHE_SIZE = 1024  # (machine, payload) pairs: a fleet plans a few dozen per machine


@functools.lru_cache(maxsize=LIFT_RATES_CACHE_SIZE)
def _cached_lift_rates(machine: Machine, payload_kg: float) -> LiftRates:
    """``lift_rates`` behind an LRU cache keyed by the (hashable, frozen) machine and payload."""
    return lift_rates(machine, payload_kg)


def planning_lift_rates(machine: Machine, payload_kg: float) -> LiftRates:
    """``lib.sim.dynamics.lift_rates(machine, payload_kg)``, computed once per (machine,
    payload): the planner builds hundreds of sessions from a few dozen payload levels, and each
    evaluation sizes the hydraulics afresh. The result is shared; treat it as read-only.
    A machine that cannot be hashed is computed uncached."""
    try:
        return _cached_lift_rates(machine, float(payload_kg))
    except TypeError:  # unhashable machine (e.g. a test double holding arrays)
        return lift_rates(machine, payload_kg)


def check_payload(machine: Machine, payload_kg: float) -> None:
    """Refuse a payload below 0 or above the machine's full scale (error names ``payload_kg``)."""
    if not math.isfinite(payload_kg) or payload_kg < 0:
        raise ValueError(f"payload_kg must be >= 0, got {payload_kg!r}")
    if payload_kg > machine.full_scale_load_kg:
        raise ValueError(
            f"payload_kg {payload_kg} exceeds {machine.name}'s full_scale_load_kg "
            f"{machine.full_scale_load_kg}"
        )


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

    working = low + span * uniform(rng, (0.3, 0.6))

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
    lift_targets: Sequence[float] | None = None,
    wobble_rms: float | None = None,
    tilt_base_rad: float | None = None,
    tilt_adjust_p: float = 0.3,
    oil_temperature_c: float | None = None,
    ripple_rpm: float = ENGINE_RIPPLE_RPM,
    extra: dict[str, Any] | None = None,
) -> Scenario:
    """Common tail of all scenarios: schedule -> every input signal -> ``Scenario``."""
    check_fs(fs_hz)
    check_payload(machine, payload_kg)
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
        rates=planning_lift_rates(machine, payload_kg),
        lift_targets=lift_targets,
    )
    duration_s = schedule[-1].end_s
    n = n_samples(duration_s, fs_hz)
    wobble = uniform(rng, style.wobble_rms) if wobble_rms is None else wobble_rms
    cmd = lift_command(schedule, n, fs_hz, rng, wobble_rms=wobble)
    target = lever_target(machine, schedule, n, fs_hz)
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
        tilt_base_rad = uniform(rng, LOADED_ROLLBACK_RAD if payload_kg > 0 else EMPTY_ROLLBACK_RAD)
    tilt = bucket_tilt(schedule, n, fs_hz, rng, base_rad=tilt_base_rad, adjust_p=tilt_adjust_p)
    if terrain is None:
        pitch = np.full(n, uniform(rng, (-math.radians(1.0), math.radians(1.0))))
        roll = np.full(n, uniform(rng, (-math.radians(1.0), math.radians(1.0))))
    else:
        pitch, roll = terrain(s)
    if road:
        road_params = {
            "roughness_rms_m": uniform(rng, (0.002, 0.006)),
            "bumps_per_m": uniform(rng, (0.02, 0.1)),
        }
        front, rear = road_profile(s, float(machine.wheelbase_m), rng, **road_params)
    else:
        road_params = {}
        front, rear = np.zeros(n), np.zeros(n)
    bss = bss_engaged(speed, bss_mode)
    oil = uniform(rng, OIL_TEMPERATURE_C) if oil_temperature_c is None else oil_temperature_c
    initial = None if base_fraction == 0.0 else fraction_to_angle(machine, base_fraction)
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
        lever_target_rad=target,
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
        "schedule": schedule_records(machine, schedule),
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
    check_duration(duration_s)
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
    check_duration(duration_s)
    mode, policy = _engine_mode(machine, rng, {"revving": 0.7, "working": 0.3})
    bss = _draw_bss(rng, {"auto": 0.7, "on": 0.15, "off": 0.15})
    events = driving_events(duration_s, rng)
    p0, r0 = uniform(rng, (-0.015, 0.015)), uniform(rng, (-0.015, 0.015))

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
        base_fraction=uniform(rng, CARRY_FRACTION),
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
    check_duration(duration_s)
    mode, policy = _engine_mode(machine, rng, {"revving": 0.7, "working": 0.3})
    bss = _draw_bss(rng, {"auto": 0.7, "on": 0.15, "off": 0.15})
    events = accel_brake_events(duration_s, rng)
    tags = ["moving", "accelerating", "braking"]
    p0, r0 = uniform(rng, (-0.01, 0.01)), uniform(rng, (-0.01, 0.01))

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
        base_fraction=uniform(rng, CARRY_FRACTION),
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
    check_duration(duration_s)
    mode, policy = _engine_mode(machine, rng, {"idle": 0.2, "revving": 0.6, "working": 0.2})
    bss = _draw_bss(rng, {"auto": 0.85, "on": 0.15})
    n_stations = int(min(3, max(1, duration_s // 45)))
    events = reposition_events(duration_s, n_stations, rng)
    kinds = [str(rng.choice(["pitch", "roll", "pitch_roll"])) for _ in range(n_stations)]
    lim = math.degrees(MAX_INCLINE_RAD)
    pitches: list[float] = []
    rolls: list[float] = []
    for kind in kinds:
        mag = [
            math.radians(uniform(rng, (3.0, lim))) * (1 if rng.random() < 0.5 else -1) for _ in "pr"
        ]
        pitches.append(mag[0] if kind != "roll" else math.radians(uniform(rng, (-1.0, 1.0))))
        rolls.append(mag[1] if kind != "pitch" else math.radians(uniform(rng, (-1.0, 1.0))))
    # station positions = where the machine stands between moves (known after integration)
    n_probe = n_samples(duration_s, fs_hz)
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
        base_fraction=uniform(rng, CARRY_FRACTION) if n_stations > 1 else 0.0,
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
    check_duration(duration_s)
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
    check_duration(duration_s)
    if kind is None:
        kind = str(rng.choice(sorted(DISTRIBUTIONS)))
    if kind not in DISTRIBUTIONS:
        raise ValueError(f"kind must be one of {sorted(DISTRIBUTIONS)}, got {kind!r}")
    (x_lo, x_hi), (z_lo, z_hi) = DISTRIBUTIONS[kind]
    spread = float(machine.payload_cog_spread_m)
    shift = (uniform(rng, (x_lo, x_hi)) * spread, uniform(rng, (z_lo, z_hi)) * spread)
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


CALIBRATION_LEVER = (0.8, 0.8)  # a steady lever at working speed [L]
# thesis 3.1.2: an empty and a known near-rated load, lifted through the weighing range; a field
# calibration (US4919222's reference curves of pressure against boom position) lifts the load
# across the range at working speed and holds it at a few heights reached from both directions:
# a full raise to near the top, then down to three holds (from above), down to the stop, and up
# to the same three holds (from below), then down [L]
CALIBRATION_TARGETS = (0.92, 0.7, 0.45, 0.2, 0.0, 0.2, 0.45, 0.7)
CALIBRATION_HOLD_S = 4.0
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
    """Thesis 3.1.2's calibration with one load: from the lower stop a full raise at working
    speed (lever 0.8) to 92 % of the range, holds at 70, 45 and 20 % reached lowering, a pause
    on the stop, the same holds reached raising, then down to the stop (``CALIBRATION_TARGETS``,
    4 s holds). Flat ground, standing, fixed engine speed, BSS off, bucket at the levelling
    reference, oil at 50 °C, steady lever. Identical for the empty and the loaded session but
    for the hydraulics' speeds. ``duration_s`` only pads the final rest.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    rpm = calibration_rpm(machine) if engine_speed_rpm is None else float(engine_speed_rpm)
    if not machine.low_idle_rpm <= rpm <= machine.high_idle_rpm:
        raise ValueError(f"engine_speed_rpm {rpm} outside the idle range of {machine.name}")
    style = OperatorStyle(
        raise_level=CALIBRATION_LEVER,
        lower_level=CALIBRATION_LEVER,
        ramp_s=(0.5, 0.5),
        hold_s=(CALIBRATION_HOLD_S, CALIBRATION_HOLD_S),
        rest_s=(CALIBRATION_REST_S, CALIBRATION_REST_S),
        lead_s=(CALIBRATION_REST_S, CALIBRATION_REST_S),
        partial_lower_p=0.0,
        correction_p=0.0,
        wobble_rms=(0.0, 0.0),
        stop_overrun_s=(0.5, 0.5),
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
        lift_targets=CALIBRATION_TARGETS,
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

# the scenarios of regular sessions (calibration and fig34 are the planner's special sessions)
REGULAR_SCENARIOS: tuple[str, ...] = (
    "stationary",
    "driving",
    "accel_brake",
    "incline",
    "engine_speed",
    "distribution",
)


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
