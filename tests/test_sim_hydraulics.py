"""Tests of the lift hydraulics the operator plans with: raise and lowering times against
physics.md, lowering never slower with load, the operator's closed loop, the planner's rates,
and planned against delivered travel."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lib.sim import checks, dynamics, planning, sessions
from lib.sim.fleet import FLEET, get_machine


@pytest.fixture(scope="module")
def l120h():
    return get_machine("L120H")


def test_lowering_is_inside_physics_md_and_never_slower_with_load() -> None:
    """Full lowering at high idle: pump-driven when light, gravity-driven when heavy; the time
    falls (or stays) as the load grows, inside physics.md's 2.5-4 s at both ends."""
    m = get_machine("L90H")
    fractions = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
    times = checks.lowering_times_s(
        [m] * len(fractions), [f * m.rated_payload_kg for f in fractions]
    )
    assert np.all(np.diff(times) <= 0.02), times
    assert times[-1] < times[0] - 0.2  # a loaded boom overruns the pump
    low, high = checks.PHYSICS_MD_LOWERING_TIME_S
    assert low <= times[-1] and times[0] <= high


@settings(max_examples=10, deadline=None)
@given(light=st.floats(0.0, 0.45), heavy=st.floats(0.55, 1.0))
def test_planner_lowering_rate_is_monotone_in_load(light, heavy) -> None:
    """The planner's model of the same circuit: a heavier load never lowers slower."""
    m = get_machine("L150H")
    slow = dynamics.lift_rates(m, light * m.rated_payload_kg).move_area_s(1.0, 0.0, 0.4)
    fast = dynamics.lift_rates(m, heavy * m.rated_payload_kg).move_area_s(1.0, 0.0, 0.4)
    assert fast <= slow + 1e-9


def test_raise_and_lowering_times_of_the_fleet_are_inside_physics_md() -> None:
    machines = list(FLEET.values())
    rated = [m.rated_payload_kg for m in machines]
    raise_s = checks.raise_times_s(machines, rated)
    assert np.all((raise_s >= 5.0) & (raise_s <= 6.5)), raise_s
    lower_s = checks.lowering_times_s(machines, [0.0] * len(machines))
    assert np.all((lower_s >= 2.5) & (lower_s <= 4.0)), lower_s


def test_planner_rates_match_the_simulated_raise(l120h) -> None:
    """LiftRates is the same sizing the simulator integrates: a full-lever full raise agrees
    with the simulated one within the lever ramp and the last 2 %."""
    planned = dynamics.lift_rates(l120h, l120h.rated_payload_kg).move_area_s(0.0, 0.98, 1.0)
    simulated = checks.raise_times_s([l120h], [l120h.rated_payload_kg])[0]
    assert simulated == pytest.approx(planned + 0.15, abs=0.15)


def test_the_operator_eases_off_on_the_target(l120h) -> None:
    """A long full-lever pulse with a target stops the boom at it; without one it runs on."""
    duration_s = 8.0
    n = int(duration_s * checks.FS_HZ)
    t = np.arange(n) / checks.FS_HZ
    lever = np.where(t > 0.5, 1.0, 0.0)
    target_rad = np.radians(10.0)
    runs = [
        checks.constant_inputs(
            l120h,
            duration_s,
            lift_command=lever,
            initial_boom_angle_rad=-0.3,
            lever_target_rad=np.full(n, target_rad),
        ),
        checks.constant_inputs(l120h, duration_s, lift_command=lever, initial_boom_angle_rad=-0.3),
    ]
    aimed, free = dynamics.simulate_truth(l120h, runs)
    assert aimed["boom_angle_rad"][-1] == pytest.approx(target_rad, abs=np.radians(0.5))
    assert aimed["boom_angle_rad"].max() < target_rad + np.radians(0.5)  # no overshoot
    assert free["boom_angle_rad"][-1] > l120h.boom_angle_max_rad - np.radians(1.0)


def test_open_loop_target_is_nan_and_shapes_are_checked(l120h) -> None:
    s = checks.constant_inputs(l120h, 2.0, lever_target_rad=np.full(5, 0.1))
    with pytest.raises(ValueError, match="lever_target_rad"):
        dynamics.simulate_truth(l120h, [s])


def test_planned_raise_travel_is_delivered() -> None:
    """Over planned sessions of a small and a large machine, the boom travels what the operator
    planned (0.9-1.1): the plan uses each machine's own hydraulics and closes the loop."""
    plans = planning.plan_fleet(
        ["L60H", "L350H"], hours_per_machine=0.08, session_s=(60, 90), n_payloads=3, seed=3
    )
    machines = [get_machine(p.machine) for p in plans]
    truths = dynamics.simulate_truth(machines, [p.inputs for p in plans], step_hz=500)
    totals: dict[str, list[float]] = {}
    for plan, machine, truth in zip(plans, machines, truths, strict=True):
        planned, delivered = sessions.raise_travel_rad(machine, plan.extra["schedule"], truth)
        acc = totals.setdefault(plan.machine, [0.0, 0.0])
        acc[0] += planned
        acc[1] += delivered
    for name, (planned, delivered) in totals.items():
        assert planned > 0, name
        assert 0.9 <= delivered / planned <= 1.1, (name, delivered / planned)


def test_travel_ratios_sum_over_sessions() -> None:
    import pandas as pd

    manifest = pd.DataFrame(
        {
            "machine": ["A", "A", "B"],
            "planned_travel_rad": [1.0, 3.0, 0.0],
            "delivered_travel_rad": [1.0, 2.6, 0.0],
        }
    )
    assert sessions.travel_ratios(manifest, ["A", "B", "C"]) == {"A": pytest.approx(0.9)}


def test_static_force_is_the_gravity_load_at_rest(l120h) -> None:
    """The frictionless static force the hysteresis is read against is what a held,
    frictionless boom shows."""
    duration_s = 5.0
    inputs = checks.constant_inputs(
        l120h, duration_s, payload_kg=3000.0, initial_boom_angle_rad=0.2
    )
    r = dynamics.simulate_truth(
        l120h, [inputs], options=dynamics.SimulationOptions(friction=False)
    )[0]
    tail = r["t_s"] > duration_s - 1.0
    static = dynamics.static_cylinder_force_n(l120h, 3000.0, r["boom_angle_rad"][tail])
    assert np.mean(r["cylinder_force_n"][tail]) == pytest.approx(np.mean(static), rel=2e-3)


def test_holding_the_lever_down_on_the_stop_is_pressure_limited() -> None:
    """Power-down is limited by the meter-in's compensator: the boom is not pressed into its
    stop with the relief pressure (which sank the L350H's boom 10 degrees into it)."""
    m = get_machine("L350H")
    n = int(6.0 * checks.FS_HZ)
    inputs = checks.constant_inputs(
        m, 6.0, lift_command=np.full(n, -1.0), initial_boom_angle_rad=-0.5, payload_kg=0.0
    )
    r = dynamics.simulate_truth(m, [inputs])[0]
    assert r["rod_pressure_pa"].max() < dynamics.POWER_DOWN_PRESSURE_PA + 0.5e6
    assert r["boom_angle_rad"].min() > m.boom_angle_min_rad - np.radians(0.5)
