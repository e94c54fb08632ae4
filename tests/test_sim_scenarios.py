"""Session inputs and fleet plans (lib.sim.scenarios): physical limits, specs, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lib.sim import scenarios as sc

ARRAY_FIELDS = sc.ARRAY_FIELDS
MOVING = {"driving", "accel_brake", "incline"}


def machine(name: str):  # noqa: ANN201 - lib.sim.fleet.Machine
    """A fleet machine by name."""
    return sc.resolve_machine(name)


def build(
    name: str,
    seed: int,
    payload_kg: float = 2000.0,
    duration_s: float = 90.0,
    machine_name: str = "L60H",
) -> sc.Scenario:
    """One scenario session."""
    return sc.SCENARIOS[name](
        machine(machine_name), payload_kg, duration_s, np.random.default_rng(seed)
    )


def check_invariants(result: sc.Scenario, m, scenario: str) -> None:  # noqa: ANN001
    """Everything every session must satisfy."""
    x = result.inputs
    n = x.n_steps
    assert n > 0
    for f in ARRAY_FIELDS:
        a = getattr(x, f)
        assert a.shape == (n,), f
        assert np.isfinite(a).all(), f
    assert x.bss_engaged.dtype == bool
    dt = 1.0 / x.fs_hz
    cmd = x.lift_command
    assert cmd.min() >= -1.0 and cmd.max() <= 1.0
    assert cmd.max() > 0.1 and cmd.min() < -0.1  # raises and lowers
    assert np.abs(np.diff(cmd)).max() / dt <= sc.MAX_LEVER_RATE_PER_S  # no hand-impossible steps
    assert cmd[0] == 0.0 and abs(cmd[-1]) < 1e-9  # starts and ends at rest
    rpm = x.engine_speed_rpm
    assert rpm.min() >= m.low_idle_rpm and rpm.max() <= m.high_idle_rpm
    v, a = x.vehicle_speed_m_s, x.vehicle_accel_m_s2
    assert np.abs(a).max() <= 4.0
    np.testing.assert_allclose(a, np.gradient(v, dt), atol=1e-9)
    assert np.abs(v).max() <= sc.MAX_SPEED_M_S + 0.3
    if scenario != "accel_brake":
        assert v.min() >= 0.0
    if scenario not in MOVING:
        assert not v.any()
    assert np.abs(x.terrain_pitch_rad).max() <= sc.MAX_INCLINE_RAD + 1e-9
    assert np.abs(x.terrain_roll_rad).max() <= sc.MAX_INCLINE_RAD + 1e-9
    assert np.abs(x.road_front_m).max() < 0.1 and np.abs(x.road_rear_m).max() < 0.1
    assert np.abs(x.bucket_tilt_rad).max() < 0.4
    assert 0.0 <= x.payload_kg <= m.full_scale_load_kg
    assert result.tags[0] == scenario
    check_lowering_between_lifts(result)


def check_lowering_between_lifts(result: sc.Scenario) -> None:
    """Each lift ends with a lowering back to the base; the command really goes negative."""
    schedule = result.extra["schedule"]
    base = result.extra["base_boom_fraction"]
    t = np.arange(result.inputs.n_steps) / result.inputs.fs_hz
    n_lifts = result.extra["n_lifts"]
    assert n_lifts >= 1
    for k in range(n_lifts):
        segs = [s for s in schedule if s["lift"] == k]
        assert segs[0]["kind"] == "raise"
        lowers = [s for s in segs if s["kind"] == "lower"]
        assert lowers and lowers[-1]["boom_fraction_end"] == pytest.approx(base)
        last = lowers[-1]
        window = (t >= last["start_s"]) & (t < last["end_s"])
        assert result.inputs.lift_command[window].min() < -0.1
        later_raises = [s for s in schedule if s["lift"] == k + 1 and s["kind"] == "raise"]
        if later_raises:
            assert later_raises[0]["start_s"] >= last["end_s"] - 1e-9
    holds = {round(s["boom_fraction_end"], 3) for s in schedule if s["kind"] == "hold"}
    assert holds  # holds at (various) boom angles


@pytest.mark.parametrize("scenario", sorted(sc.SCENARIOS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_scenario_builds_within_limits(scenario: str, seed: int) -> None:
    name = ["L60H", "L120H", "L350H"][seed]
    m = machine(name)
    result = build(scenario, seed, payload_kg=0.4 * m.full_scale_load_kg, machine_name=name)
    check_invariants(result, m, scenario)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    scenario=st.sampled_from(sorted(sc.REGULAR_SCENARIOS)),
    seed=st.integers(0, 2**32 - 1),
    duration_s=st.floats(sc.MIN_SESSION_S, 150.0),
    load_fraction=st.floats(0.0, 0.55),
    name=st.sampled_from(["L60H", "L90H", "L150H", "L260H"]),
)
def test_builder_invariants_hold_for_any_seed(
    scenario: str, seed: int, duration_s: float, load_fraction: float, name: str
) -> None:
    m = machine(name)
    result = build(scenario, seed, load_fraction * m.full_scale_load_kg, duration_s, name)
    check_invariants(result, m, scenario)
    assert result.inputs.duration_s == pytest.approx(duration_s, abs=0.011)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scenario=st.sampled_from(sorted(sc.SCENARIOS)))
def test_builders_are_deterministic(seed: int, scenario: str) -> None:
    a, b = build(scenario, seed, duration_s=40.0), build(scenario, seed, duration_s=40.0)
    for f in ARRAY_FIELDS:
        np.testing.assert_array_equal(getattr(a.inputs, f), getattr(b.inputs, f))
    assert a.tags == b.tags and a.extra == b.extra


def test_driving_rear_axle_sees_front_profile_delayed_by_wheelbase() -> None:
    m = machine("L120H")
    x = build("driving", 5, duration_s=120.0, machine_name="L120H").inputs
    s = sc.distance_m(x.vehicle_speed_m_s, x.fs_hz)
    assert np.abs(x.road_front_m).max() > 0.005  # the road is rough while driving
    s_u, idx = np.unique(s, return_index=True)
    ok = s - m.wheelbase_m > s_u[0]
    expected = np.interp(s[ok] - m.wheelbase_m, s_u, x.road_front_m[idx])
    np.testing.assert_allclose(x.road_rear_m[ok], expected, atol=2e-3)
    # at constant speed the rear signal is the front signal shifted by wheelbase / speed
    v = x.vehicle_speed_m_s
    assert v.max() > 1.0


def test_standing_machine_sees_a_flat_road_and_constant_incline() -> None:
    for scenario in ("stationary", "engine_speed", "distribution", "calibration", "fig34"):
        x = build(scenario, 3).inputs
        assert not x.road_front_m.any() and not x.road_rear_m.any()
        assert np.ptp(x.terrain_pitch_rad) == 0 and np.ptp(x.terrain_roll_rad) == 0
        assert abs(x.terrain_pitch_rad[0]) <= math.radians(1.0) + 1e-12


@pytest.mark.parametrize("seed", range(4))
def test_incline_slopes_change_only_while_moving(seed: int) -> None:
    x = build("incline", seed, duration_s=140.0).inputs
    slope = np.maximum(np.abs(x.terrain_pitch_rad), np.abs(x.terrain_roll_rad))
    assert slope.max() >= math.radians(3.0) - 1e-9
    standing = x.vehicle_speed_m_s[1:] == 0.0
    assert not np.diff(x.terrain_pitch_rad)[standing].any()
    assert not np.diff(x.terrain_roll_rad)[standing].any()
    assert not x.bss_engaged.any() or bool(x.bss_engaged.all())  # slow moves: AUTO stays off


def test_accel_brake_has_hard_events_and_bss_auto_follows_speed() -> None:
    seen_auto = False
    for seed in range(6):
        r = build("accel_brake", seed, duration_s=120.0)
        x = r.inputs
        assert np.abs(x.vehicle_accel_m_s2).max() >= 1.0
        assert x.vehicle_accel_m_s2.min() <= -0.9
        if r.extra["bss_mode"] == "auto":
            seen_auto = True
            engaged = x.bss_engaged
            assert (np.abs(x.vehicle_speed_m_s[engaged]) >= sc.BSS_AUTO_OFF_M_S).all()
            assert engaged[np.abs(x.vehicle_speed_m_s) > sc.BSS_AUTO_ON_M_S].all()
    assert seen_auto


def test_bss_modes() -> None:
    v = np.array([0.0, 2.0, 2.7, 2.5, 2.3, 2.1, 3.0])
    assert sc.bss_engaged(v, "auto").tolist() == [0, 0, 1, 1, 1, 0, 1]
    assert sc.bss_engaged(v, "on").all() and not sc.bss_engaged(v, "off").any()
    with pytest.raises(ValueError, match="bss mode"):
        sc.bss_engaged(v, "sometimes")


def test_engine_speed_scenario_spans_the_idle_range() -> None:
    m = machine("L120H")
    for seed in range(3):
        x = build("engine_speed", seed, duration_s=150.0, machine_name="L120H").inputs
        rpm = x.engine_speed_rpm
        assert np.ptp(rpm) >= 0.6 * (m.high_idle_rpm - m.low_idle_rpm)


@pytest.mark.parametrize("kind", sorted(sc.DISTRIBUTIONS))
def test_distribution_mapping(kind: str) -> None:
    m = machine("L120H")
    r = sc.distribution(m, 5000.0, 60.0, np.random.default_rng(1), kind=kind)
    dx, dz = r.inputs.payload_cog_shift_m, r.inputs.payload_cog_height_shift_m
    (x_lo, x_hi), (z_lo, z_hi) = sc.DISTRIBUTIONS[kind]
    spread = m.payload_cog_spread_m
    assert x_lo * spread <= dx <= x_hi * spread and z_lo * spread <= dz <= z_hi * spread
    assert kind in r.tags
    assert {"front": dx > 0, "back": dx < 0, "heaped": dz > 0}[kind]
    empty = sc.distribution(m, 0.0, 60.0, np.random.default_rng(1), kind=kind).inputs
    assert empty.payload_cog_shift_m == 0.0 and empty.payload_cog_height_shift_m == 0.0
    with pytest.raises(ValueError, match="kind"):
        sc.distribution(m, 5000.0, 60.0, np.random.default_rng(1), kind="sideways")


def test_calibration_matches_its_spec() -> None:
    m = machine("L120H")
    empty = sc.calibration(m, 0.0)
    loaded = sc.calibration(m, m.rated_payload_kg)
    for r in (empty, loaded):
        x = r.inputs
        assert r.extra["n_lifts"] == 1 and "calibration" in r.tags
        assert not x.vehicle_speed_m_s.any() and not x.bss_engaged.any()
        assert not x.terrain_pitch_rad.any() and not x.terrain_roll_rad.any()
        assert not x.road_front_m.any() and not x.bucket_tilt_rad.any()
        assert np.ptp(x.engine_speed_rpm) == 0.0
        assert x.engine_speed_rpm[0] == sc.calibration_rpm(m)
        assert x.lift_command.max() == pytest.approx(sc.CALIBRATION_LEVER)  # slow, steady
        assert x.initial_boom_angle_rad is None  # from the lower stop
        peak = max(s["boom_fraction_end"] for s in r.extra["schedule"])
        assert peak == pytest.approx(sc.CALIBRATION_TARGET_FRACTION)  # near full height
        holds = [s for s in r.extra["schedule"] if s["kind"] == "hold"]
        assert holds[0]["end_s"] - holds[0]["start_s"] == pytest.approx(sc.CALIBRATION_HOLD_S)
        check_invariants(r, m, "calibration")
    np.testing.assert_array_equal(empty.inputs.lift_command, loaded.inputs.lift_command)
    padded = sc.calibration(m, 0.0, 90.0)
    assert padded.inputs.duration_s == pytest.approx(90.0)


def test_fig34_matches_the_thesis_figure() -> None:
    r = sc.fig34()
    x = r.inputs
    m = machine("L60H")
    assert x.payload_kg == sc.FIG34_PAYLOAD_KG == 3636.0
    assert r.extra["n_lifts"] == 3
    assert x.engine_speed_rpm.max() <= m.low_idle_rpm + 4 * sc.ENGINE_RIPPLE_RPM  # idle
    assert not x.vehicle_speed_m_s.any() and not x.bss_engaged.any()
    assert x.initial_boom_angle_rad is None
    check_invariants(r, m, "fig34")
    assert "thesis_fig_3_4" in r.tags and "idle" in r.tags


# ------------------------------------------------------------------------------ fleet planner


PLAN_ARGS = {"hours_per_machine": 0.4, "session_s": (60.0, 150.0), "n_payloads": 4, "seed": 11}


def _fingerprint(p: sc.SessionPlan) -> tuple:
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
def two_machine_plan() -> list[sc.SessionPlan]:
    return sc.plan_fleet(["L60H", "L120H"], include_fig34=True, **PLAN_ARGS)


def test_plan_is_deterministic(two_machine_plan: list[sc.SessionPlan]) -> None:
    again = sc.plan_fleet(["L60H", "L120H"], include_fig34=True, **PLAN_ARGS)
    assert [_fingerprint(p) for p in again] == [_fingerprint(p) for p in two_machine_plan]
    for a, b in zip(again, two_machine_plan, strict=True):
        for f in ARRAY_FIELDS:
            np.testing.assert_array_equal(getattr(a.inputs, f), getattr(b.inputs, f))
    other = sc.plan_fleet(["L60H"], **{**PLAN_ARGS, "seed": 12})
    assert [p.seed for p in other] != [p.seed for p in two_machine_plan if p.machine == "L60H"]


def test_adding_a_machine_leaves_the_others_unchanged(
    two_machine_plan: list[sc.SessionPlan],
) -> None:
    alone = sc.plan_fleet(["L120H"], **PLAN_ARGS)
    together = [p for p in two_machine_plan if p.machine == "L120H"]
    assert [_fingerprint(p) for p in alone] == [_fingerprint(p) for p in together]


def test_plan_structure(two_machine_plan: list[sc.SessionPlan]) -> None:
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
        regular = [p for p in plans if p.scenario in sc.REGULAR_SCENARIOS]
        assert {p.scenario for p in plans} - {"fig34"} <= set(sc.SCENARIOS)
        loads = {p.inputs.payload_kg for p in regular}
        assert 0.0 in loads and len(loads) == PLAN_ARGS["n_payloads"]
        assert max(loads) <= sc.PAYLOAD_MAX_FRACTION * m.full_scale_load_kg
        assert min(loads - {0.0}) >= sc.PAYLOAD_MIN_FRACTION * m.full_scale_load_kg
        for level in loads:  # several sessions per level, one weighbridge reading each
            block = [p for p in regular if p.inputs.payload_kg == level]
            assert len(block) >= 2
            assert len({p.weighbridge_payload_kg for p in block}) == 1
        for p in plans:
            err = p.weighbridge_payload_kg - p.inputs.payload_kg
            assert abs(err) <= sc.WEIGHBRIDGE_LIMIT_KG
            if p.inputs.payload_kg == 0.0:
                assert p.weighbridge_payload_kg == 0.0
            check_invariants(sc.Scenario(p.inputs, p.tags, p.extra), m, p.scenario)
        total_s = sum(p.inputs.duration_s for p in plans)
        assert abs(total_s - PLAN_ARGS["hours_per_machine"] * 3600) <= PLAN_ARGS["session_s"][1]
        for p in regular:
            lo, hi = PLAN_ARGS["session_s"]
            assert lo - 1e-6 <= p.inputs.duration_s <= hi + 1e-6
    fig = [p for p in two_machine_plan if p.scenario == "fig34"]
    assert len(fig) == 1 and fig[0].machine == "L60H"
    assert fig[0].weighbridge_payload_kg == sc.FIG34_PAYLOAD_KG
    assert abs(fig[0].inputs.payload_kg - sc.FIG34_PAYLOAD_KG) <= sc.WEIGHBRIDGE_LIMIT_KG


def test_plan_can_be_rebuilt_from_its_fields(two_machine_plan: list[sc.SessionPlan]) -> None:
    for p in two_machine_plan[:6]:
        r = sc.build_session(
            p.machine, p.scenario, p.inputs.payload_kg, p.extra.get("requested_duration_s"), p.seed
        )
        np.testing.assert_array_equal(r.inputs.lift_command, p.inputs.lift_command)
        np.testing.assert_array_equal(r.inputs.road_rear_m, p.inputs.road_rear_m)


def test_scenario_weights_select_scenarios() -> None:
    plans = sc.plan_fleet(["L90H"], 0.1, (30.0, 60.0), 2, 3, {"driving": 1.0, "incline": 0.0})
    assert {p.scenario for p in plans if not p.calibration} == {"driving"}


def test_hours_are_honoured_within_one_session() -> None:
    for hours in (0.05, 0.2):
        plans = sc.plan_fleet(["L220H"], hours, (40.0, 100.0), 3, 5)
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
        sc.plan_fleet(**args)


def test_builder_errors_name_the_parameter() -> None:
    m = machine("L60H")
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="payload_kg"):
        sc.stationary(m, -1.0, 60.0, rng)
    with pytest.raises(ValueError, match="full_scale_load_kg"):
        sc.driving(m, m.full_scale_load_kg + 1.0, 60.0, rng)
    with pytest.raises(ValueError, match="duration_s"):
        sc.incline(m, 100.0, 0.0, rng)
    with pytest.raises(ValueError, match="duration_s"):
        sc.accel_brake(m, 100.0, -5.0, rng)
    with pytest.raises(ValueError, match="scenario"):
        sc.build_session("L60H", "moonwalk", 0.0, 60.0, 1)
    with pytest.raises(ValueError, match="machines"):
        sc.build_session("L61H", "stationary", 0.0, 60.0, 1)
    with pytest.raises(ValueError, match="fs_hz"):
        sc.stationary(m, 0.0, 60.0, rng, fs_hz=0.0)


def test_payload_levels_are_spread_and_distinct() -> None:
    m = machine("L350H")
    levels = sc.payload_levels(m, 8, np.random.default_rng(0))
    assert levels[0] == 0.0 and len(set(levels)) == 8
    assert np.all(np.diff(levels) >= 300.0)  # a few hundred kg apart on a large machine
    assert sc.payload_levels(m, 1, np.random.default_rng(0)) == [0.0]
    with pytest.raises(ValueError, match="n_payloads"):
        sc.payload_levels(m, 0, np.random.default_rng(0))


def test_weighbridge_error_is_clipped() -> None:
    rng = np.random.default_rng(0)
    errs = np.array([sc.weighbridge_reading(5000.0, rng) - 5000.0 for _ in range(2000)])
    assert np.abs(errs).max() <= sc.WEIGHBRIDGE_LIMIT_KG
    assert 7.0 < errs.std() < 11.0
    assert sc.weighbridge_reading(0.0, rng) == 0.0
