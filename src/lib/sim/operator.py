"""The operator: lift schedule, lever command, engine-speed request and bucket tilt.

A lift schedule is a list of ``LiftSegment`` (rest, raise, hold, correction, lower); the
renderers turn it into per-sample signals. Deterministic from a ``numpy.random.Generator``.

Conventions:

* Lift command: spool opening, −1 (lower) … +1 (raise); 0 = lever centred (hold).
* Boom *fraction*: 0 = lower stop (``boom_angle_min_rad``), 1 = upper stop.
* Planning with the machine's own hydraulics: the operator knows how fast *this* machine's boom
  moves (``lib.sim.dynamics.LiftRates``: raise = pump flow / head area, ∝ engine speed; lower =
  the faster of the pump-driven meter-in and gravity through the meter-out, so a loaded boom
  comes down faster) and sizes each lever pulse's lever-time area for the move, plus the
  engine's spin-up when it revs for the raise. Then, as a person does, they close the loop: a
  pulse toward a hold carries its target angle (``lever_target``) and the simulator eases the
  lever off over the last few degrees (``lib.sim.dynamics.APPROACH_BAND_RAD``). Pulses are
  planned ``CLOSED_LOOP_MARGIN`` longer than the open-loop estimate, so an unplanned extra load
  (friction, driving, a slow engine) still reaches the target; corrections and the final
  lowering onto the stop stay open loop.
* Bucket tilt: relative to the levelling reference, **+ = rolled back** (curled towards the
  machine, material held in), − = tipped forward (dumping side).

Sources: physics.md "Work cycle and material" (raise 5–6.5 s loaded at high idle, lowering
2.5–4 s [L/M]), delivered by ``lib.sim.dynamics``' sizing. Every other figure is an [L]
estimate, named as a constant.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from lib.sim.signals import (
    check_duration,
    ease,
    first_order_lag,
    smooth_noise,
    soft_limit,
    time_axis,
    uniform,
)

if TYPE_CHECKING:
    from lib.sim.dynamics import LiftRates
    from lib.sim.fleet import Machine

CLOSED_LOOP_MARGIN = 1.2  # pulses toward a target are planned 20 % longer; the gate ends them [L]
HAND_RAMP_S = (0.25, 0.6)  # lever ramp time: a human hand needs >= ~0.2–0.4 s [L]
MAX_LEVER_RATE_PER_S = 8.0  # bound on |d lift_command / dt| that the builders respect [L]
ENGINE_TAU_S = 0.35  # engine speed response, per stage of a 2-stage lag [L]
ENGINE_RIPPLE_RPM = 6.0  # governor ripple RMS [L]


def _boom_range_rad(machine: Machine) -> float:
    """The boom's travel between its stops (rad)."""
    return float(machine.boom_angle_max_rad - machine.boom_angle_min_rad)


def fraction_to_angle(machine: Machine, fraction: float) -> float:
    """Boom angle (rad) of a boom fraction (0 = lower stop, 1 = upper stop)."""
    return float(machine.boom_angle_min_rad + fraction * _boom_range_rad(machine))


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
    fraction_end: float = 0.0  # planned boom fraction at the end
    closed_loop: bool = False  # the lever aims at fraction_end (eased off near it)
    fraction_start: float = 0.0  # planned boom fraction at the start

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


def _pulse_for_area(
    area_s: float, level: float, ramp_up_s: float, ramp_down_s: float
) -> tuple[float, float]:
    """Lever level and total duration of a pulse of lever-time area ``area_s`` (lever x s).

    The pulse is a trapezoid with raised-cosine edges; its lever-time area is
    ``level * (plateau + (ramp_up + ramp_down) / 2)``; a small area lowers the level instead.
    """
    half_ramps = 0.5 * (ramp_up_s + ramp_down_s)
    plateau_s = area_s / level - half_ramps
    if plateau_s < 0.0:
        level = area_s / half_ramps
        plateau_s = 0.0
    return level, ramp_up_s + plateau_s + ramp_down_s


def spin_up_area_s(level: float, rpm_from: float, rpm_to: float) -> float:
    """Lever-time area lost while the engine revs from ``rpm_from`` to ``rpm_to`` for a raise:
    the pump flow lags the request through the engine's two lags (deficit = sum of the time
    constants x the relative step), which the operator makes up by holding the lever longer."""
    if rpm_to <= rpm_from:
        return 0.0
    return level * 2.0 * ENGINE_TAU_S * (1.0 - rpm_from / rpm_to)


MOVE_AREA_GRID = 64  # points of the lever-time area quadrature (as LiftRates.move_area_s)


def move_area_s(rates: LiftRates, start: float, end: float, rpm_fraction: float) -> float:
    """Lever-time area (lever x s) that moves the boom from ``start`` to ``end``.

    The same numbers as ``LiftRates.move_area_s`` (same grid, interpolation, max and
    trapezoid, element by element), with the 64 rate look-ups done as three array
    ``np.interp`` calls instead of a Python loop: the planner calls it for every pulse.
    """
    lo, hi = sorted((float(np.clip(start, 0, 1)), float(np.clip(end, 0, 1))))
    if hi - lo < 1e-12:
        return 0.0
    grid = np.linspace(lo, hi, MOVE_AREA_GRID)  # inside [0, 1]: rate_per_s's clip is a no-op
    if end > start:
        rate = rpm_fraction * np.interp(grid, rates.fractions, rates.raise_per_s)
    else:
        pump = rpm_fraction * np.interp(grid, rates.fractions, rates.lower_pump_per_s)
        rate = np.maximum(pump, np.interp(grid, rates.fractions, rates.lower_gravity_per_s))
    return float(np.trapezoid(1.0 / rate, grid))


def _plan_one_lift(
    machine: Machine,
    lift: int,
    base_fraction: float,
    style: OperatorStyle,
    rng: np.random.Generator,
    rpm_rest: float,
    rpm_raise: float,
    rates: LiftRates,
    *,
    n_holds: int | None = None,
    targets: Sequence[float] | None = None,
    allow_partial_lower: bool = True,
    allow_corrections: bool = True,
    rest_s: float | None = None,
) -> list[LiftSegment]:
    """Segments of one lift (start time 0): 1–3 holds on the way up (or the ``targets``, in
    order, up or down, each held), maybe a partial lowering and hold, lower to the base, rest."""
    lo = max(style.target[0], base_fraction + 0.12)
    hi = style.target[1]
    if targets is None:
        if n_holds is None:
            p = np.asarray(style.n_holds_p, dtype=float)
            n_holds = int(rng.choice(np.arange(1, p.size + 1), p=p / p.sum()))
        edges = np.linspace(lo, hi, n_holds + 1)
        width = edges[1] - edges[0]
        targets = [uniform(rng, (e + 0.1 * width, e + 0.9 * width)) for e in edges[:-1]]
    segs: list[LiftSegment] = []
    t = 0.0
    f = base_fraction
    high = float(machine.high_idle_rpm)

    def add(
        kind: str,
        dur: float,
        level: float = 0.0,
        r1: float = 0.0,
        r2: float = 0.0,
        rpm: float = rpm_rest,
        f_end: float | None = None,
        closed_loop: bool = False,
    ) -> None:
        nonlocal t
        end = f if f_end is None else f_end
        segs.append(LiftSegment(kind, t, dur, lift, level, r1, r2, rpm, end, closed_loop, f))
        t += dur

    def hold() -> None:
        nonlocal f
        dur = uniform(rng, style.hold_s)
        if allow_corrections and rng.random() < style.correction_p and dur > 2.0:
            before = uniform(rng, (0.4, 0.6)) * (dur - 1.5)
            add("hold", before)
            r = uniform(rng, (HAND_RAMP_S[0], HAND_RAMP_S[0] + 0.1))
            sign = 1.0 if rng.random() < 0.5 else -1.0
            lvl = sign * uniform(rng, (0.08, 0.18))
            plateau = uniform(rng, (0.1, 0.3))
            area = abs(lvl) * (plateau + r)
            rate = rates.rate_per_s(f, sign > 0, rpm_rest / high)
            f_end = float(np.clip(f + sign * area * rate, 0.0, 1.0))
            add("correction", 2 * r + plateau, lvl, r, r, rpm_rest, f_end)
            f = f_end
            add("hold", dur - before - (2 * r + plateau))
        else:
            add("hold", dur)

    def move(target: float, level_range: tuple[float, float]) -> None:
        """A closed-loop pulse to ``target`` (its open-loop area x CLOSED_LOOP_MARGIN)."""
        nonlocal f
        up = target > f
        rpm = rpm_raise if up else rpm_rest
        r1, r2 = uniform(rng, style.ramp_s), uniform(rng, style.ramp_s)
        level = uniform(rng, level_range)
        area = move_area_s(rates, f, target, rpm / high)
        if up:
            area += spin_up_area_s(level, rpm_rest, rpm_raise)
        level, dur = _pulse_for_area(CLOSED_LOOP_MARGIN * area, level, r1, r2)
        add("raise" if up else "lower", dur, level if up else -level, r1, r2, rpm, target, True)
        f = float(target)

    for target in targets:
        move(float(target), style.raise_level if target > f else style.lower_level)
        hold()
    if allow_partial_lower and rng.random() < style.partial_lower_p and f - base_fraction > 0.35:
        move(uniform(rng, (base_fraction + 0.12, f - 0.15)), style.lower_level)
        hold()
    if base_fraction > 0.0:  # back to the carry height: aimed at, like a hold
        move(base_fraction, style.lower_level)
    else:  # onto the stop: open loop, the lever kept down a moment after reaching it
        r1, r2 = uniform(rng, style.ramp_s), uniform(rng, style.ramp_s)
        area = move_area_s(rates, f, 0.0, rpm_rest / high)
        level, dur = _pulse_for_area(area, uniform(rng, style.lower_level), r1, r2)
        dur += uniform(rng, style.stop_overrun_s)
        add("lower", dur, -level, r1, r2, rpm_rest, 0.0)
        f = 0.0
    add("rest", uniform(rng, style.rest_s) if rest_s is None else rest_s)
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
    rates: LiftRates | None = None,
    lift_targets: Sequence[float] | None = None,
) -> list[LiftSegment]:
    """Fill ``duration_s`` with whole lifts (each ends lowered to ``base_fraction``), then rest.

    ``base_fraction`` 0 lowers onto the lower stop; a carry fraction (0.1–0.2) is used while
    driving. Pulses are sized with the machine's ``rates`` (default: its empty-bucket rates;
    pass ``lib.sim.dynamics.lift_rates(machine, payload_kg)``) at the engine policy's rpm.
    ``lift_targets``: every lift visits these boom fractions in order (up or down, each held,
    no partial lowering or corrections) instead of drawn holds. With ``duration_s`` given at
    least one lift is always planned (shortened if needed); with ``duration_s=None`` exactly
    ``max_lifts`` lifts are planned and the last rest is stretched to ``pad_to_s`` if longer.
    """
    if rates is None:
        from lib.sim.dynamics import lift_rates

        rates = lift_rates(machine, 0.0)
    fixed: dict[str, Any] = {}
    if lift_targets is not None:
        fixed = {"targets": list(lift_targets), "allow_partial_lower": False}
        fixed["allow_corrections"] = False
    if duration_s is None:
        if max_lifts is None or max_lifts < 1:
            raise ValueError("max_lifts must be >= 1 when duration_s is None")
    else:
        check_duration(duration_s)
    style = style or OperatorStyle()
    lead = uniform(rng, style.lead_s)
    rpm0 = engine(0)[0]
    segs = [LiftSegment("rest", 0.0, lead, -1, engine_rpm=rpm0, fraction_end=base_fraction)]
    t = lead
    tail_min_s = 1.0
    lift = 0
    while max_lifts is None or lift < max_lifts:
        rpm_rest, rpm_raise = engine(lift)
        cand = _plan_one_lift(
            machine, lift, base_fraction, style, rng, rpm_rest, rpm_raise, rates, **fixed
        )
        total = sum(s.duration_s for s in cand)
        if duration_s is not None and t + total + tail_min_s > duration_s:
            if lift > 0:
                break
            cand, t = _short_lift(
                machine, base_fraction, style, rng, rpm_rest, rpm_raise, rates, lead
            )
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
    rates: LiftRates,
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
        rates,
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
        up = ease(local / seg.ramp_up_s) if seg.ramp_up_s > 0 else np.ones_like(local)
        down = ease((seg.duration_s - local) / seg.ramp_down_s) if seg.ramp_down_s > 0 else 1.0
        cmd[i0:i1] += seg.level * np.minimum(up, down)
    wobble = soft_limit(smooth_noise(n_steps, fs_hz, 0.5, wobble_rms, rng), 0.15)
    return np.clip(cmd * (1.0 + wobble), -1.0, 1.0)


def lever_target(
    machine: Machine, schedule: Sequence[LiftSegment], n_steps: int, fs_hz: float
) -> np.ndarray:
    """Per sample, the frame-relative boom angle the current closed-loop pulse aims at (NaN
    outside them): what the simulator's operator loop eases the lever off against."""
    t = time_axis(n_steps, fs_hz)
    target = np.full(n_steps, np.nan)
    for seg in schedule:
        if not seg.closed_loop:
            continue
        i0 = int(np.searchsorted(t, seg.start_s))
        i1 = int(np.searchsorted(t, seg.end_s))
        target[i0:i1] = fraction_to_angle(machine, seg.fraction_end)
    return target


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
    rpm = first_order_lag(np.clip(request, low, high), fs_hz, ENGINE_TAU_S)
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
        new = uniform(rng, offset_rad)
        ramp = uniform(rng, (0.4, 1.0))
        start = seg.start_s + uniform(rng, (0.0, 0.5)) * max(0.0, seg.duration_s - ramp)
        tilt += (new - current) * _ramp_step((t - start) / ramp)
        current = new
    return tilt


def _ramp_step(x: np.ndarray) -> np.ndarray:
    """``ease(x)`` of a non-decreasing ``x``, the cosine evaluated on the ramp only.

    Where ``x <= 0`` ease is exactly 0.0 and where ``x >= 1`` exactly 1.0 (cos(0) = 1,
    cos(pi) = -1 in floating point), so filling those parts gives the same array as
    ``ease(x)``, bit for bit, for a fraction of the cost (a ramp is < 1 s of a session).
    """
    i0 = int(np.searchsorted(x, 0.0, side="right"))
    i1 = max(i0, int(np.searchsorted(x, 1.0, side="left")))
    out = np.empty_like(x)
    out[:i0] = 0.0
    out[i0:i1] = ease(x[i0:i1])
    out[i1:] = 1.0
    return out


def schedule_records(machine: Machine, schedule: Sequence[LiftSegment]) -> list[dict[str, Any]]:
    """The operator's plan as plain floats (JSON-friendly), for labelling and debugging."""
    return [
        {
            "kind": s.kind,
            "lift": int(s.lift),
            "start_s": float(s.start_s),
            "end_s": float(s.end_s),
            "level": float(s.level),
            "engine_rpm": float(s.engine_rpm),
            "boom_fraction_start": float(s.fraction_start),
            "boom_fraction_end": float(s.fraction_end),
            "boom_angle_end_rad": fraction_to_angle(machine, s.fraction_end),
            "closed_loop": bool(s.closed_loop),
        }
        for s in schedule
    ]
