"""The scenario catalogue (lib.sim.scenarios): every builder within physical limits, to its
spec, deterministic."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _sim_invariants import check_invariants, machine
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lib.sim import scenarios as sc
from lib.sim import terrain
from lib.sim.inputs import ARRAY_FIELDS
from lib.sim.operator import ENGINE_RIPPLE_RPM
from lib.sim.signals import MIN_SESSION_S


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
    duration_s=st.floats(MIN_SESSION_S, 150.0),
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
    s = terrain.distance_m(x.vehicle_speed_m_s, x.fs_hz)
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
            assert (np.abs(x.vehicle_speed_m_s[engaged]) >= terrain.BSS_AUTO_OFF_M_S).all()
            assert engaged[np.abs(x.vehicle_speed_m_s) > terrain.BSS_AUTO_ON_M_S].all()
    assert seen_auto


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
        # working speed, steady: every pulse plateaus at the calibration lever
        assert x.lift_command.max() == pytest.approx(sc.CALIBRATION_LEVER[0])
        assert x.lift_command.min() == pytest.approx(-sc.CALIBRATION_LEVER[0])
        assert x.initial_boom_angle_rad is None  # from the lower stop
        schedule = r.extra["schedule"]
        moves = [s for s in schedule if s["kind"] in ("raise", "lower")]
        visited = [s["boom_fraction_end"] for s in moves]
        assert visited == pytest.approx([*sc.CALIBRATION_TARGETS, 0.0])
        assert max(visited) == pytest.approx(0.92)  # a full raise through the weighing range
        # every hold height is reached once lowering and once raising
        heights = [f for f in sc.CALIBRATION_TARGETS[1:] if f > 0]
        for f in set(heights):
            arrivals = {s["kind"] for s in moves if s["boom_fraction_end"] == pytest.approx(f)}
            assert arrivals == {"raise", "lower"}, f
        holds = [s for s in schedule if s["kind"] == "hold"]
        assert all(h["end_s"] - h["start_s"] == pytest.approx(sc.CALIBRATION_HOLD_S) for h in holds)
        assert all(s["closed_loop"] for s in moves[:-1])  # aimed at; the last one onto the stop
        assert np.isfinite(x.lever_target_rad).any()
        check_invariants(r, m, "calibration")
    padded = sc.calibration(m, 0.0, 90.0)
    assert padded.inputs.duration_s == pytest.approx(90.0)


def test_fig34_matches_the_thesis_figure() -> None:
    r = sc.fig34()
    x = r.inputs
    m = machine("L60H")
    assert x.payload_kg == sc.FIG34_PAYLOAD_KG == 3636.0
    assert r.extra["n_lifts"] == 3
    assert x.engine_speed_rpm.max() <= m.low_idle_rpm + 4 * ENGINE_RIPPLE_RPM  # idle
    assert not x.vehicle_speed_m_s.any() and not x.bss_engaged.any()
    assert x.initial_boom_angle_rad is None
    check_invariants(r, m, "fig34")
    assert "thesis_fig_3_4" in r.tags and "idle" in r.tags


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
