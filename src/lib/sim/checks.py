"""Checks of the simulator against ``docs/physics.md``, measured from its signals.

Each check runs a small, purpose-built session through ``lib.sim.dynamics`` (the same code that
generates the fleet) and measures one quantity the way a test engineer would on a machine:
static head pressure with the boom held level, the boom-suspension oscillation period while
driving on a rough road, the loaded raise time at high idle, the head-pressure ripple while
driving, and the energy balance of a lift. Nothing here feeds back into the simulator.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from lib.sim import dynamics, fleet, terrain
from lib.sim.fleet import Machine
from lib.sim.inputs import SessionInputs

FS_HZ = 100.0
DRIVING_SPEED_M_S = 3.0  # 10.8 km/h: above the BSS AUTO threshold of 9.5 km/h (physics.md)


def constant_inputs(machine: Machine, duration_s: float, **overrides) -> SessionInputs:
    """A standing session on level ground at high idle, neutral valve, overridable per field."""
    n = int(round(duration_s * FS_HZ))
    zeros = np.zeros(n)
    values = {
        "fs_hz": FS_HZ,
        "lift_command": zeros.copy(),
        "bucket_tilt_rad": zeros.copy(),
        "engine_speed_rpm": np.full(n, machine.high_idle_rpm),
        "vehicle_speed_m_s": zeros.copy(),
        "vehicle_accel_m_s2": zeros.copy(),
        "terrain_pitch_rad": zeros.copy(),
        "terrain_roll_rad": zeros.copy(),
        "road_front_m": zeros.copy(),
        "road_rear_m": zeros.copy(),
        "bss_engaged": np.zeros(n, dtype=bool),
        "payload_kg": 0.0,
        "initial_boom_angle_rad": 0.0,
    }
    values.update(overrides)
    return SessionInputs(**values)


def _simulate(machines: Sequence[Machine], inputs: list[SessionInputs], options=None) -> list:
    """One vectorized run, one machine per session."""
    return dynamics.simulate_truth(list(machines), inputs, options=options)


def static_head_pressure_mpa(
    machines: Sequence[Machine], payloads_kg: Sequence[float], hold_s: float = 6.0
) -> np.ndarray:
    """Head pressure at the sensor with the boom held level, mean of the last 2 s (MPa)."""
    inputs = [
        constant_inputs(m, hold_s, payload_kg=float(p))
        for m, p in zip(machines, payloads_kg, strict=True)
    ]
    result = []
    for truth in _simulate(machines, inputs):
        tail = truth["t_s"] > hold_s - 2.0
        result.append(float(np.mean(truth["head_sensor_pressure_pa"][tail])) / 1e6)
    return np.asarray(result)


def raise_times_s(
    machines: Sequence[Machine], payloads_kg: Sequence[float], duration_s: float = 14.0
) -> np.ndarray:
    """Full raise at high idle and full lever from the lower stop: lever onset to 98 % of range."""
    n = int(round(duration_s * FS_HZ))
    t = np.arange(n) / FS_HZ
    onset_s = 1.0
    lever = np.clip((t - onset_s) / 0.3, 0.0, 1.0)  # a 0.3 s hand ramp
    inputs = [
        constant_inputs(
            m, duration_s, lift_command=lever, payload_kg=float(p), initial_boom_angle_rad=None
        )
        for m, p in zip(machines, payloads_kg, strict=True)
    ]
    result = []
    for m, truth in zip(machines, _simulate(machines, inputs), strict=True):
        target = m.boom_angle_min_rad + 0.98 * (m.boom_angle_max_rad - m.boom_angle_min_rad)
        reached = np.flatnonzero(truth["boom_angle_rad"] >= target)
        result.append(truth["t_s"][reached[0]] - onset_s if reached.size else float("nan"))
    return np.asarray(result, dtype=float)


def lowering_times_s(
    machines: Sequence[Machine], payloads_kg: Sequence[float], duration_s: float = 10.0
) -> np.ndarray:
    """Full lowering at high idle and full lever from the upper stop: lever onset to 98 % of the
    range travelled (the last 2 % above the lower stop, where the boom meets it, left out)."""
    n = int(round(duration_s * FS_HZ))
    t = np.arange(n) / FS_HZ
    onset_s = 1.0
    lever = -np.clip((t - onset_s) / 0.3, 0.0, 1.0)
    inputs = [
        constant_inputs(
            m,
            duration_s,
            lift_command=lever,
            payload_kg=float(p),
            initial_boom_angle_rad=m.boom_angle_max_rad - 1e-3,
        )
        for m, p in zip(machines, payloads_kg, strict=True)
    ]
    result = []
    for m, truth in zip(machines, _simulate(machines, inputs), strict=True):
        target = m.boom_angle_min_rad + 0.02 * (m.boom_angle_max_rad - m.boom_angle_min_rad)
        reached = np.flatnonzero(truth["boom_angle_rad"] <= target)
        result.append(truth["t_s"][reached[0]] - onset_s if reached.size else float("nan"))
    return np.asarray(result, dtype=float)


# how the hold is approached: a calibration technician's slow approach (lever 0.2, 1 s hand
# ramps) and an operator's everyday one (lever 0.5, 0.4 s ramps) [L]
HYSTERESIS_SLOW = (0.2, 1.0)  # (lever, ramp s)
HYSTERESIS_BRISK = (0.5, 0.4)
HYSTERESIS_START_RAD = math.radians(15.0)  # the boom starts this far below / above the hold
HYSTERESIS_READ_S = (1.0, 3.0)  # the hold is read this long after the lever is centred


@dataclass(frozen=True)
class HoldHysteresis:
    """A hold reached raising and the same hold reached lowering (rated payload, level boom)."""

    pct: float  # (arrived raising - arrived lowering) net force over the static, % of static
    raising: pd.DataFrame  # t_s, boom angle deg, net cylinder force and its static value (kN)
    lowering: pd.DataFrame
    read_s: tuple[float, float]  # the window the holds were read in


def hold_hysteresis(
    machines: Sequence[Machine],
    approach: tuple[float, float] = HYSTERESIS_SLOW,
    friction_on: bool = True,
) -> list[HoldHysteresis]:
    """Hold the rated payload at level boom, once arriving from below and once from above, at
    the ``approach``'s (lever, hand-ramp s) with the operator easing off on the target; compare
    the net cylinder force n (p_h A_h - p_r A_r) over ``HYSTERESIS_READ_S`` after the lever is
    centred, each against the frictionless static force at its own boom angle. Friction that
    holds (the seals' breakaway band) makes the hold reached raising read higher (physics.md:
    2-5 %); the machine rocking on its tyres after a brisk approach shakes part of it loose.
    ``friction_on=False``: the same runs frictionless (the protocol's own offset, ~0)."""
    lever, ramp_s = approach
    start_s = 1.0
    # long enough for the slowest machine and direction (the loop ends the move on target)
    areas = []
    for m in machines:
        rates = dynamics.lift_rates(m, m.rated_payload_kg)
        half = HYSTERESIS_START_RAD / (m.boom_angle_max_rad - m.boom_angle_min_rad)
        level = -m.boom_angle_min_rad / (m.boom_angle_max_rad - m.boom_angle_min_rad)
        areas += [
            rates.move_area_s(level - half, level, 1.0),
            rates.move_area_s(level + half, level, 1.0),
        ]
    move_s = 2.0 * ramp_s + 1.3 * max(areas) / lever
    duration_s = start_s + move_s + HYSTERESIS_READ_S[1] + 1.0
    n = int(round(duration_s * FS_HZ))
    t = np.arange(n) / FS_HZ
    end_s = start_s + move_s
    shape = np.clip(np.minimum(t - start_s, end_s - t) / ramp_s, 0.0, 1.0)
    inputs, pairs = [], []
    for m in machines:
        for sign in (1.0, -1.0):
            inputs.append(
                constant_inputs(
                    m,
                    duration_s,
                    lift_command=sign * lever * shape,
                    payload_kg=m.rated_payload_kg,
                    initial_boom_angle_rad=-sign * HYSTERESIS_START_RAD,
                    lever_target_rad=np.zeros(n),
                )
            )
            pairs.append(m)
    options = None if friction_on else dynamics.SimulationOptions(friction=False)
    truths = _simulate(pairs, inputs, options)
    result = []
    read = (end_s + HYSTERESIS_READ_S[0], end_s + HYSTERESIS_READ_S[1])
    for k, m in enumerate(machines):
        frames, residuals, statics = [], [], []
        for truth in truths[2 * k : 2 * k + 2]:
            angle = truth["boom_angle_rad"]
            static = dynamics.static_cylinder_force_n(m, m.rated_payload_kg, angle)
            frame = pd.DataFrame(
                {
                    "t_s": truth["t_s"],
                    "boom_angle_deg": np.degrees(angle),
                    "net_force_kn": truth["cylinder_force_n"] / 1e3,
                    "static_force_kn": static / 1e3,
                }
            )
            window = frame[(frame.t_s >= read[0]) & (frame.t_s <= read[1])]
            residuals.append(float((window.net_force_kn - window.static_force_kn).mean()))
            statics.append(float(window.static_force_kn.mean()))
            frames.append(frame)
        pct = 100.0 * (residuals[0] - residuals[1]) / float(np.mean(statics))
        result.append(HoldHysteresis(pct, frames[0], frames[1], read))
    return result


def hysteresis_traces(machine: Machine) -> tuple[dict[str, pd.DataFrame], dict[str, tuple]]:
    """The hold-hysteresis runs of one machine for a figure: per approach and arrival direction,
    ``t_s`` and the net cylinder force's deviation from its static value in % (``residual_pct``),
    keyed "<approach>, arrived <direction>"; and each approach's read window (s)."""
    traces, windows = {}, {}
    for label, approach in (("slow", HYSTERESIS_SLOW), ("brisk", HYSTERESIS_BRISK)):
        (h,) = hold_hysteresis([machine], approach)
        windows[label] = h.read_s
        for direction, frame in (("raising", h.raising), ("lowering", h.lowering)):
            residual = frame.net_force_kn - frame.static_force_kn
            traces[f"{label}, arrived {direction}"] = pd.DataFrame(
                {"t_s": frame.t_s, "residual_pct": 100 * residual / frame.static_force_kn}
            )
    return traces, windows


def carry_angle_rad(machine: Machine) -> float:
    """Carry height: 15 % of the boom range above the lower stop."""
    return machine.boom_angle_min_rad + 0.15 * (
        machine.boom_angle_max_rad - machine.boom_angle_min_rad
    )


def driving_inputs(
    machine: Machine, payload_kg: float, duration_s: float, bss: bool, seed: int
) -> SessionInputs:
    """Driving straight at constant speed over a rough road, boom held at carry height."""
    n = int(round(duration_s * FS_HZ))
    distance = np.arange(n) / FS_HZ * DRIVING_SPEED_M_S
    front, rear = terrain.road_profile(distance, machine.wheelbase_m, np.random.default_rng(seed))
    return constant_inputs(
        machine,
        duration_s,
        vehicle_speed_m_s=np.full(n, DRIVING_SPEED_M_S),
        road_front_m=front,
        road_rear_m=rear,
        bss_engaged=np.full(n, bss),
        payload_kg=payload_kg,
        initial_boom_angle_rad=carry_angle_rad(machine),
    )


def zero_crossing_periods_s(angle_rad: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Periods between upward zero crossings of an oscillation about its final value."""
    x = np.asarray(angle_rad) - np.mean(angle_rad[-len(angle_rad) // 4 :])
    up = t_s[1:][(x[:-1] < 0) & (x[1:] >= 0)]
    return np.diff(up)


@dataclass(frozen=True)
class BssResponse:
    """Free boom oscillation on the boom suspension after a bump under the front axle."""

    period_s: float  # natural period of the boom mode: free response, seal/pin friction off
    cycles_with_friction: int  # visible full cycles (BSS_VISIBLE_DEG) with physics.md's friction
    amplitude_deg: float  # half peak-to-peak boom angle after the bump, friction on
    amplitude_frictionless_deg: float


BUMP_HEIGHT_M = 0.10  # a 10 cm stone/pothole edge, 0.3 s under the front tyres
# a half-cycle is visible when it swings at least this far from the final angle: 10 x a J1939
# inclinometer's resolution (0.01 deg, physics.md), ~1.5 % of static head pressure there
BSS_VISIBLE_DEG = 0.1
BUMP_AT_S = 3.0


def visible_cycles(angle_rad: np.ndarray, threshold_deg: float = BSS_VISIBLE_DEG) -> int:
    """Full cycles of an oscillation about its final value (mean of the last quarter) whose
    half-cycles (lobes between zero crossings) swing at least ``threshold_deg``, counted from the
    first such lobe; the next lobe that stays below ends the count (stuck seals, damped out)."""
    x = np.degrees(np.asarray(angle_rad, float))
    x = x - np.mean(x[-len(x) // 4 :])
    sign = np.sign(x)
    sign[sign == 0] = 1.0
    edges = np.flatnonzero(np.diff(sign) != 0) + 1
    peaks = [lobe.max() for lobe in np.split(np.abs(x), edges) if lobe.size]
    first = next((i for i, p in enumerate(peaks) if p >= threshold_deg), len(peaks))
    visible = 0
    for peak in peaks[first:]:  # leading slivers (a record starting near a crossing) skipped
        if peak < threshold_deg:
            break
        visible += 1
    return visible // 2


def bss_inputs(machine: Machine, payload_kg: float, duration_s: float = 12.0) -> SessionInputs:
    """Standing, boom at carry height, BSS engaged, one bump under the front axle."""
    n = int(round(duration_s * FS_HZ))
    t = np.arange(n) / FS_HZ
    window = (t > BUMP_AT_S) & (t < BUMP_AT_S + 0.3)
    bump = np.where(window, BUMP_HEIGHT_M * np.sin(np.pi * (t - BUMP_AT_S) / 0.3) ** 2, 0.0)
    return constant_inputs(
        machine,
        duration_s,
        payload_kg=payload_kg,
        bss_engaged=np.ones(n, dtype=bool),
        road_front_m=bump,
        initial_boom_angle_rad=carry_angle_rad(machine),
    )


def bss_responses(machines: Sequence[Machine], payloads_kg: Sequence[float]) -> list[BssResponse]:
    """Time the boom mode after a bump, with friction (as built) and without."""
    inputs = [bss_inputs(m, float(p)) for m, p in zip(machines, payloads_kg, strict=True)]
    with_friction = _simulate(machines, inputs)
    frictionless = _simulate(machines, inputs, dynamics.SimulationOptions(friction=False))
    result = []
    for real, free in zip(with_friction, frictionless, strict=True):
        after = real["t_s"] > BUMP_AT_S + 0.3
        free_periods = zero_crossing_periods_s(free["boom_angle_rad"][after], free["t_s"][after])
        result.append(
            BssResponse(
                period_s=float(np.median(free_periods[:5])) if free_periods.size else float("nan"),
                cycles_with_friction=visible_cycles(real["boom_angle_rad"][after]),
                amplitude_deg=float(np.degrees(np.ptp(real["boom_angle_rad"][after])) / 2.0),
                amplitude_frictionless_deg=float(
                    np.degrees(np.ptp(free["boom_angle_rad"][after])) / 2.0
                ),
            )
        )
    return result


def _ripple_pct(pressure_pa: np.ndarray) -> float:
    """Half the 2-98 % range of a pressure signal, in % of its median."""
    low, high = np.percentile(pressure_pa, [2, 98])
    return float(100.0 * (high - low) / 2.0 / np.median(pressure_pa))


def driving_ripple_pct(
    machines: Sequence[Machine],
    payloads_kg: Sequence[float],
    duration_s: float = 40.0,
    seed: int = 0,
) -> list[dict[str, float]]:
    """Head-pressure ripple at the sensor while driving on a rough road, BSS on and off."""
    pairs = [(m, float(p)) for m, p in zip(machines, payloads_kg, strict=True)]
    inputs = [
        driving_inputs(m, p, duration_s, bss, seed) for m, p in pairs for bss in (True, False)
    ]
    truths = _simulate([m for m, _ in pairs for _ in (0, 1)], inputs)
    result = []
    for on, off in zip(truths[0::2], truths[1::2], strict=True):
        result.append(
            {
                "bss_on": _ripple_pct(on["head_sensor_pressure_pa"][on["t_s"] > 3.0]),
                "bss_off": _ripple_pct(off["head_sensor_pressure_pa"][off["t_s"] > 3.0]),
            }
        )
    return result


def energy_residual_fraction(machine: Machine, lossless: bool) -> float:
    """Largest energy-balance residual over a lift, as a fraction of the hydraulic work in."""
    n = int(round(4.0 * FS_HZ))
    lever = np.r_[np.zeros(int(FS_HZ / 2)), np.full(n - int(FS_HZ / 2), 0.7)]
    inputs = constant_inputs(
        machine,
        4.0,
        lift_command=lever,
        payload_kg=machine.rated_payload_kg / 2,
        initial_boom_angle_rad=-0.3,
    )
    options = (
        dynamics.SimulationOptions(
            friction=False, damping=False, restrictor=False, hose_losses=False
        )
        if lossless
        else dynamics.SimulationOptions()
    )
    r = _simulate([machine], [inputs], options)[0]
    stored = r["kinetic_energy_j"] + r["potential_energy_j"] + r["compliance_energy_j"]
    supplied = r["hydraulic_work_j"] + r["external_work_j"] - r["dissipated_energy_j"]
    residual = (stored - stored[0]) - (supplied - supplied[0])
    return float(np.max(np.abs(residual)) / abs(r["hydraulic_work_j"][-1]))


def fleet_checks(names: Sequence[str]) -> dict[str, dict]:
    """Every check for every named machine, batched across machines, as plain dicts."""
    machines = [fleet.get_machine(n) for n in names]
    rated = [m.rated_payload_kg for m in machines]
    empty = static_head_pressure_mpa(machines, [0.0] * len(machines))
    full = static_head_pressure_mpa(machines, rated)
    bss = bss_responses(machines, rated)
    ripple = driving_ripple_pct(machines, rated)
    raise_s = raise_times_s(machines, rated)
    lower_empty = lowering_times_s(machines, [0.0] * len(machines))
    lower_rated = lowering_times_s(machines, rated)
    hysteresis = hold_hysteresis(machines, HYSTERESIS_SLOW)
    brisk = hold_hysteresis(machines, HYSTERESIS_BRISK)
    return {
        "static_head_pressure_mpa": {
            m.name: {"empty": float(e), "full": float(f)}
            for m, e, f in zip(machines, empty, full, strict=True)
        },
        "bss_period_s": {m.name: b.period_s for m, b in zip(machines, bss, strict=True)},
        "bss_cycles_with_friction": {
            m.name: b.cycles_with_friction for m, b in zip(machines, bss, strict=True)
        },
        "bss_amplitude_deg": {
            m.name: {"friction": b.amplitude_deg, "frictionless": b.amplitude_frictionless_deg}
            for m, b in zip(machines, bss, strict=True)
        },
        "raise_time_s": {m.name: float(r) for m, r in zip(machines, raise_s, strict=True)},
        "lowering_time_s": {
            m.name: {"empty": float(e), "rated": float(r)}
            for m, e, r in zip(machines, lower_empty, lower_rated, strict=True)
        },
        "hold_hysteresis_pct": {m.name: h.pct for m, h in zip(machines, hysteresis, strict=True)},
        "hold_hysteresis_brisk_pct": {m.name: h.pct for m, h in zip(machines, brisk, strict=True)},
        "lowering_time_span_s": {
            "empty_min": float(np.min(lower_empty)),
            "empty_max": float(np.max(lower_empty)),
            "rated_min": float(np.min(lower_rated)),
            "rated_max": float(np.max(lower_rated)),
        },
        "driving_ripple_pct": {m.name: r for m, r in zip(machines, ripple, strict=True)},
    }


# physics.md's figures the checks are compared with (the reference, not our results)
PHYSICS_MD_BSS_PERIOD_S = 1.25  # L120H-class; the thesis's ACF peak at lag 50 at 40 Hz
PHYSICS_MD_RAISE_TIME_S = (5.0, 6.5)  # full raise, loaded, high idle [L/M]
PHYSICS_MD_LOWERING_TIME_S = (2.5, 4.0)  # full lowering [L/M]
PHYSICS_MD_HYSTERESIS_PCT = (2.0, 5.0)  # net raise/lower pressure hysteresis [L]
PHYSICS_MD_DRIVING_RIPPLE_PCT = (10.0, 30.0)  # dp/p ~ vertical bucket accel / g, 1-3 m/s2 [L]


# --------------------------------------------------------------------------- stage summaries


def validation_table(results: Mapping[str, dict], names: Sequence[str]) -> pd.DataFrame:
    """``fleet_checks`` results next to physics.md's static head pressures, one row per machine
    (index ``machine``, in ``names`` order)."""
    rows = []
    for name in names:
        reference = fleet.reference_static_head_pressure_mpa(name)
        rows.append(
            {
                "machine": name,
                "empty MPa": results["static_head_pressure_mpa"][name]["empty"],
                "empty MPa (physics.md)": reference["empty"],
                "full MPa": results["static_head_pressure_mpa"][name]["full"],
                "full MPa (physics.md)": reference["full"],
                "physics.md row": "tabulated" if reference["tabulated"] else "interpolated",
                "BSS period s": results["bss_period_s"][name],
                "BSS cycles with friction": results["bss_cycles_with_friction"][name],
                "bump response deg": results["bss_amplitude_deg"][name]["friction"],
                "bump response deg (no friction)": results["bss_amplitude_deg"][name][
                    "frictionless"
                ],
                "raise time s": results["raise_time_s"][name],
                "lowering empty s": results["lowering_time_s"][name]["empty"],
                "lowering rated s": results["lowering_time_s"][name]["rated"],
                "hold hysteresis %": results["hold_hysteresis_pct"][name],
                "hold hysteresis brisk %": results["hold_hysteresis_brisk_pct"][name],
                "ripple % BSS on": results["driving_ripple_pct"][name]["bss_on"],
                "ripple % BSS off": results["driving_ripple_pct"][name]["bss_off"],
            }
        )
    return pd.DataFrame(rows).set_index("machine")


def _span(values: pd.Series) -> tuple[float, float]:
    return float(values.min()), float(values.max())


def findings(validation: pd.DataFrame, machine: str = "L120H") -> dict[str, Any]:
    """What the stage's findings quote: fleet (min, max) of each checked quantity (deviations
    from physics.md in %), ``machine``'s raise time (the first row's if absent) and whether it
    lies in physics.md's range, and physics.md's reference figures."""
    row = validation.loc[machine] if machine in validation.index else validation.iloc[0]
    raise_low, raise_high = PHYSICS_MD_RAISE_TIME_S
    return {
        "empty_deviation_pct": _span(
            100 * (validation["empty MPa"] / validation["empty MPa (physics.md)"] - 1)
        ),
        "full_deviation_pct": _span(
            100 * (validation["full MPa"] / validation["full MPa (physics.md)"] - 1)
        ),
        "bss_period_s": _span(validation["BSS period s"]),
        "bump_deg": _span(validation["bump response deg"]),
        "bump_frictionless_deg": _span(validation["bump response deg (no friction)"]),
        "cycles_with_friction": _span(validation["BSS cycles with friction"]),
        "raise_time_s": _span(validation["raise time s"]),
        "lowering_empty_s": _span(validation["lowering empty s"]),
        "lowering_rated_s": _span(validation["lowering rated s"]),
        "hysteresis_pct": _span(validation["hold hysteresis %"]),
        "hysteresis_brisk_pct": _span(validation["hold hysteresis brisk %"]),
        "ripple_bss_on_pct": _span(validation["ripple % BSS on"]),
        "ripple_bss_off_pct": _span(validation["ripple % BSS off"]),
        "machine_raise_time_s": float(row["raise time s"]),
        "machine_raise_inside": bool(raise_low <= row["raise time s"] <= raise_high),
        "reference_bss_period_s": PHYSICS_MD_BSS_PERIOD_S,
        "reference_raise_time_s": PHYSICS_MD_RAISE_TIME_S,
        "reference_lowering_time_s": PHYSICS_MD_LOWERING_TIME_S,
        "reference_hysteresis_pct": PHYSICS_MD_HYSTERESIS_PCT,
        "reference_ripple_pct": PHYSICS_MD_DRIVING_RIPPLE_PCT,
    }


def energy_residuals(names: Sequence[str]) -> dict[str, dict[str, float]]:
    """``energy_residual_fraction`` lossless and with losses for every ``len(names) // 3``-th
    machine of ``names``: three to five machines spread over the sizes (all of fewer than three),
    since the balance does not depend on size and the runs are not free."""
    return {
        name: {
            "lossless": energy_residual_fraction(fleet.get_machine(name), lossless=True),
            "with_losses": energy_residual_fraction(fleet.get_machine(name), lossless=False),
        }
        for name in names[:: max(1, len(names) // 3)]
    }


def energy_table(energy: Mapping[str, Mapping[str, float]]) -> pd.DataFrame:
    """``energy_residuals`` for a reader: one row per machine, residuals in % of the work in."""
    return pd.DataFrame(energy).T.map(lambda v: f"{100 * v:.3f} %")
