"""Vehicle motion and the ground under it: speed profiles, boom-suspension state, terrain
incline and the road profile under both axles.

Conventions:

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

Sources: physics.md "Boom suspension system" (AUTO above ~9.5 km/h [H]). Every other figure
is an [L] estimate, named as a constant.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lib.sim.signals import ease, smooth_noise, soft_limit, time_axis, uniform

BSS_AUTO_ON_M_S = 9.5 / 3.6  # [physics.md, H]
BSS_AUTO_OFF_M_S = 8.0 / 3.6  # hysteresis [L]
MAX_SPEED_M_S = 5.5  # ~20 km/h: test-site driving [L]
MAX_ACCEL_M_S2 = 3.0  # hard acceleration/braking of a loaded wheel loader [L]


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
            inside, np.minimum(ease(local / ev.ramp_s), ease((dur - local) / ev.ramp_s)), 0.0
        )
        area = shape.sum() / fs_hz
        if area > 0:
            accel += shape * (ev.dv_m_s / area)
    speed = np.concatenate([[0.0], np.cumsum(0.5 * (accel[1:] + accel[:-1])) / fs_hz])
    speed[np.abs(speed) < 1e-9] = 0.0
    x = np.clip((np.abs(speed) - 0.5) / 2.0, 0.0, 1.0)
    envelope = x * x * (3.0 - 2.0 * x)
    wobble = soft_limit(smooth_noise(n_steps, fs_hz, 0.15, cruise_wobble_m_s, rng), 0.2)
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
    return np.interp(s_m, grid, soft_limit(offset_rad + undulation, limit_rad))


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
        out = np.where(s_m >= x0, y0 + (y1 - y0) * ease((s_m - x0) / (x1 - x0)), out)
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
        length = uniform(rng, bump_length_m)
        height = uniform(rng, bump_height_m) * (1.0 if rng.random() < 0.5 else -1.0)
        x = (grid - centre) / length + 0.5
        z += height * np.where((x > 0) & (x < 1), 0.5 - 0.5 * np.cos(2 * np.pi * x), 0.0)
    z *= ease((grid - flat_m) / 3.0)
    return np.interp(s_m, grid, z), np.interp(s_m - wheelbase_m, grid, z)


def driving_events(duration_s: float, rng: np.random.Generator) -> list[MotionEvent]:
    """Start, cruise at a near-constant speed (one gentle change), stop near the end."""
    t0 = uniform(rng, (2.0, 5.0))
    stop_margin = uniform(rng, (2.0, 4.0))
    v = uniform(rng, (1.5, 5.0))
    a_go, a_stop = uniform(rng, (0.4, 1.0)), uniform(rng, (0.4, 1.0))
    ramp = uniform(rng, (0.4, 0.8))
    budget = duration_s - t0 - stop_margin - 2.0
    while v > 0.6 and event_duration_s(v, a_go, ramp) + event_duration_s(v, a_stop, ramp) > budget:
        v *= 0.8
    go = MotionEvent(t0, v, a_go, ramp)
    stop_dur = event_duration_s(v, a_stop, ramp)
    stop = MotionEvent(duration_s - stop_margin - stop_dur, -v, a_stop, ramp)
    events = [go]
    mid_start = go.start_s + go.duration_s + 2.0
    if rng.random() < 0.5:
        dv = uniform(rng, (-0.6, 0.6))
        dv = float(np.clip(v + dv, 1.2, MAX_SPEED_M_S)) - v
        change = MotionEvent(0.5 * (mid_start + stop.start_s), dv, uniform(rng, (0.2, 0.5)), ramp)
        if dv != 0.0 and change.start_s + change.duration_s + 2.0 < stop.start_s:
            events.append(change)
            stop_dur = event_duration_s(v + dv, a_stop, ramp)
            stop = MotionEvent(duration_s - stop_margin - stop_dur, -(v + dv), a_stop, ramp)
    events.append(stop)
    return events


def accel_brake_events(duration_s: float, rng: np.random.Generator) -> list[MotionEvent]:
    """Cycles of hard acceleration (1–3 m/s²), short cruise, braking (partial or to a stop);
    sometimes a reversing leg. Every cycle ends stopped, so the session ends stopped."""
    events: list[MotionEvent] = []
    t = uniform(rng, (2.0, 4.0))
    end = duration_s - 1.0
    while True:
        cycle: list[tuple[float, float, float, float]] = []  # (gap before, dv, a, ramp)
        v = 0.0
        if rng.random() < 0.25:  # reversing leg
            vr = -uniform(rng, (1.0, 3.0))
            cycle += [(0.0, vr, uniform(rng, (0.8, 2.0)), uniform(rng, (0.3, 0.6)))]
            cycle += [
                (uniform(rng, (1.0, 4.0)), -vr, uniform(rng, (1.0, 2.5)), uniform(rng, (0.3, 0.6)))
            ]
        else:
            v = uniform(rng, (2.0, MAX_SPEED_M_S))
            cycle += [(0.0, v, uniform(rng, (1.0, MAX_ACCEL_M_S2)), uniform(rng, (0.3, 0.6)))]
            if rng.random() < 0.4:  # brake part-way, then accelerate again
                v2 = uniform(rng, (0.5, max(0.6, v - 1.0)))
                cycle += [
                    (uniform(rng, (1.0, 5.0)), v2 - v, uniform(rng, (1.0, MAX_ACCEL_M_S2)), 0.4)
                ]
                v3 = uniform(rng, (2.0, MAX_SPEED_M_S))
                cycle += [
                    (uniform(rng, (1.0, 3.0)), v3 - v2, uniform(rng, (1.0, MAX_ACCEL_M_S2)), 0.4)
                ]
                v = v3
            cycle += [
                (
                    uniform(rng, (1.0, 6.0)),
                    -v,
                    uniform(rng, (1.0, MAX_ACCEL_M_S2)),
                    uniform(rng, (0.3, 0.6)),
                )
            ]
        wait = uniform(rng, (1.0, 4.0))
        length = sum(g + event_duration_s(dv, a, r) for g, dv, a, r in cycle) + wait
        if t + length > end:
            break
        for gap, dv, a, r in cycle:
            t += gap
            events.append(MotionEvent(t, dv, a, r))
            t += event_duration_s(dv, a, r)
        t += wait
    if not events:  # too short for a full cycle: one brisk start and stop
        a = uniform(rng, (1.0, 2.0))
        v = min(2.0, a * (duration_s - 6.0) / 4.0)
        events = [MotionEvent(1.0, v, a, 0.3)]
        events.append(MotionEvent(events[0].start_s + events[0].duration_s + 1.0, -v, a, 0.3))
    return events


def reposition_events(
    duration_s: float, n_stations: int, rng: np.random.Generator
) -> list[MotionEvent]:
    """Stand at ``n_stations`` places; move slowly (1–2 m/s) between them."""
    events: list[MotionEvent] = []
    for k in range(1, n_stations):
        centre = duration_s * k / n_stations
        v = uniform(rng, (1.0, 2.0))
        a, ramp = uniform(rng, (0.5, 1.0)), uniform(rng, (0.4, 0.7))
        cruise = uniform(rng, (2.0, 6.0))
        length = 2 * event_duration_s(v, a, ramp) + cruise
        start = centre - 0.5 * length
        events.append(MotionEvent(start, v, a, ramp))
        events.append(MotionEvent(start + event_duration_s(v, a, ramp) + cruise, -v, a, ramp))
    return events
