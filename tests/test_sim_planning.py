"""The fleet planner (lib.sim.planning): deterministic, per-machine streams, the thesis's
session structure, weighbridge readings, parameter errors."""

from __future__ import annotations

import numpy as np
import pytest
from _sim_invariants import check_invariants, machine

from lib.sim import planning as pl
from lib.sim.inputs import ARRAY_FIELDS
from lib.sim.scenarios import (
    FIG34_PAYLOAD_KG,
    REGULAR_SCENARIOS,
    SCENARIOS,
    Scenario,
    build_session,
)

PLAN_ARGS = {"hours_per_machine": 0.4, "session_s": (60.0, 150.0), "n_payloads": 4, "seed": 11}


def _fingerprint(p: pl.SessionPlan) -> tuple:
    x = p.inputs
    return (
        p.log_id,
        p.machine,
        p.scenario,
        tuple(p.tags),
        p.seed,
        p.weighbridge_payload_kg,
        p.calibration,
        x.payload_kg,
        x.n_steps,
        float(x.lift_command.sum()),
        float(x.vehicle_speed_m_s.sum()),
        float(x.engine_speed_rpm.sum()),
    )


@pytest.fixture(scope="module")
def two_machine_plan() -> list[pl.SessionPlan]:
    return pl.plan_fleet(["L60H", "L120H"], include_fig34=True, **PLAN_ARGS)


def test_plan_is_deterministic(two_machine_plan: list[pl.SessionPlan]) -> None:
    again = pl.plan_fleet(["L60H", "L120H"], include_fig34=True, **PLAN_ARGS)
    assert [_fingerprint(p) for p in again] == [_fingerprint(p) for p in two_machine_plan]
    for a, b in zip(again, two_machine_plan, strict=True):
        for f in ARRAY_FIELDS:
            np.testing.assert_array_equal(getattr(a.inputs, f), getattr(b.inputs, f))
    other = pl.plan_fleet(["L60H"], **{**PLAN_ARGS, "seed": 12})
    assert [p.seed for p in other] != [p.seed for p in two_machine_plan if p.machine == "L60H"]


def test_adding_a_machine_leaves_the_others_unchanged(
    two_machine_plan: list[pl.SessionPlan],
) -> None:
    alone = pl.plan_fleet(["L120H"], **PLAN_ARGS)
    together = [p for p in two_machine_plan if p.machine == "L120H"]
    assert [_fingerprint(p) for p in alone] == [_fingerprint(p) for p in together]


def test_plan_structure(two_machine_plan: list[pl.SessionPlan]) -> None:
    for name in ("L60H", "L120H"):
        m = machine(name)
        plans = [p for p in two_machine_plan if p.machine == name]
        assert [p.log_id for p in plans] == [f"{name}_{i:04d}" for i in range(len(plans))]
        assert len({p.seed for p in plans}) == len(plans)
        cal = [p for p in plans if p.calibration]
        assert [p.scenario for p in cal] == ["calibration", "calibration"]
        assert all("calibration" in p.tags for p in cal)
        assert cal[0].inputs.payload_kg == 0.0
        assert 0.9 * m.rated_payload_kg <= cal[1].inputs.payload_kg <= 1.05 * m.rated_payload_kg
        regular = [p for p in plans if p.scenario in REGULAR_SCENARIOS]
        assert {p.scenario for p in plans} - {"fig34"} <= set(SCENARIOS)
        loads = {p.inputs.payload_kg for p in regular}
        assert 0.0 in loads and len(loads) == PLAN_ARGS["n_payloads"]
        assert max(loads) <= pl.PAYLOAD_MAX_FRACTION * m.full_scale_load_kg
        assert min(loads - {0.0}) >= pl.PAYLOAD_MIN_FRACTION * m.full_scale_load_kg
        for level in loads:  # several sessions per level, one weighbridge reading each
            block = [p for p in regular if p.inputs.payload_kg == level]
            assert len(block) >= 2
            assert len({p.weighbridge_payload_kg for p in block}) == 1
        for p in plans:
            err = p.weighbridge_payload_kg - p.inputs.payload_kg
            assert abs(err) <= pl.WEIGHBRIDGE_LIMIT_KG
            if p.inputs.payload_kg == 0.0:
                assert p.weighbridge_payload_kg == 0.0
            check_invariants(Scenario(p.inputs, p.tags, p.extra), m, p.scenario)
        total_s = sum(p.inputs.duration_s for p in plans)
        assert abs(total_s - PLAN_ARGS["hours_per_machine"] * 3600) <= PLAN_ARGS["session_s"][1]
        for p in regular:
            lo, hi = PLAN_ARGS["session_s"]
            assert lo - 1e-6 <= p.inputs.duration_s <= hi + 1e-6
    fig = [p for p in two_machine_plan if p.scenario == "fig34"]
    assert len(fig) == 1 and fig[0].machine == "L60H"
    assert fig[0].weighbridge_payload_kg == FIG34_PAYLOAD_KG
    assert abs(fig[0].inputs.payload_kg - FIG34_PAYLOAD_KG) <= pl.WEIGHBRIDGE_LIMIT_KG


def test_plan_can_be_rebuilt_from_its_fields(two_machine_plan: list[pl.SessionPlan]) -> None:
    for p in two_machine_plan[:6]:
        r = build_session(
            p.machine, p.scenario, p.inputs.payload_kg, p.extra.get("requested_duration_s"), p.seed
        )
        np.testing.assert_array_equal(r.inputs.lift_command, p.inputs.lift_command)
        np.testing.assert_array_equal(r.inputs.road_rear_m, p.inputs.road_rear_m)


def test_scenario_weights_select_scenarios() -> None:
    plans = pl.plan_fleet(["L90H"], 0.1, (30.0, 60.0), 2, 3, {"driving": 1.0, "incline": 0.0})
    assert {p.scenario for p in plans if not p.calibration} == {"driving"}


def test_hours_are_honoured_within_one_session() -> None:
    for hours in (0.05, 0.2):
        plans = pl.plan_fleet(["L220H"], hours, (40.0, 100.0), 3, 5)
        total = sum(p.inputs.duration_s for p in plans)
        assert abs(total - hours * 3600) <= 100.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"machines": ["L999X"]}, "machines"),
        ({"machines": ["L60H", "L60H"]}, "machines"),
        ({"payloads_kg": [0.0, -5.0]}, "payload_kg"),
        ({"payloads_kg": [0.0, 8000.0]}, "full_scale_load_kg"),
        ({"hours_per_machine": 0.0}, "hours_per_machine"),
        ({"hours_per_machine": -1.0}, "hours_per_machine"),
        ({"session_s": (0.0, 60.0)}, "session_s"),
        ({"session_s": (-10.0, 60.0)}, "session_s"),
        ({"session_s": (90.0, 60.0)}, "session_s"),
        ({"n_payloads": 0}, "n_payloads"),
        ({"scenario_weights": {"drifting": 1.0}}, "scenario_weights"),
        ({"scenario_weights": {"calibration": 1.0}}, "scenario_weights"),
        ({"scenario_weights": {"driving": 0.0}}, "scenario_weights"),
    ],
)
def test_plan_errors_name_the_parameter(kwargs: dict, match: str) -> None:
    args = {"machines": ["L60H"], **PLAN_ARGS, **kwargs}
    with pytest.raises(ValueError, match=match):
        pl.plan_fleet(**args)


def test_payload_levels_are_spread_and_distinct() -> None:
    m = machine("L350H")
    levels = pl.payload_levels(m, 8, np.random.default_rng(0))
    assert levels[0] == 0.0 and len(set(levels)) == 8
    assert np.all(np.diff(levels) >= 300.0)  # a few hundred kg apart on a large machine
    assert pl.payload_levels(m, 1, np.random.default_rng(0)) == [0.0]
    with pytest.raises(ValueError, match="n_payloads"):
        pl.payload_levels(m, 0, np.random.default_rng(0))


def test_weighbridge_error_is_clipped() -> None:
    rng = np.random.default_rng(0)
    errs = np.array([pl.weighbridge_reading(5000.0, rng) - 5000.0 for _ in range(2000)])
    assert np.abs(errs).max() <= pl.WEIGHBRIDGE_LIMIT_KG
    assert 7.0 < errs.std() < 11.0
    assert pl.weighbridge_reading(0.0, rng) == 0.0


def test_default_weights_cover_the_regular_scenarios_in_catalogue_order() -> None:
    """The scenario draw follows the weights' order: it must stay the catalogue's."""
    assert tuple(pl.DEFAULT_SCENARIO_WEIGHTS) == REGULAR_SCENARIOS
    assert sum(pl.DEFAULT_SCENARIO_WEIGHTS.values()) == pytest.approx(1.0)
    assert set(REGULAR_SCENARIOS) < set(SCENARIOS)
