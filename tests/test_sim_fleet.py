"""Checks of the simulated fleet against physics.md's figures and its own consistency."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from lib.sim.checks import constant_inputs
from lib.sim.dynamics import simulate_truth
from lib.sim.fleet import (
    BOOM_COG_ALONG_BOUNDS,
    BUCKET_PIN_ABOVE_FLOOR,
    BUCKET_PIN_BEHIND_WALL,
    FLEET,
    Machine,
    body_pitch_frequency_hz,
    boom_inertia_about_pivot_kgm2,
    bss_period_estimate_s,
    bucket_depth_m,
    fleet_table,
    get_machine,
    level_boom_static_head_pressure_pa,
    lift_cylinder_length_m,
    lift_moment_arm_m,
    sources_table,
)
from lib.sim.scenarios import DISTRIBUTIONS

EXPECTED_ORDER = ["L60H", "L90H", "L120H", "L150H", "L180H", "L220H", "L260H", "L350H"]
# physics.md linkage table: level-boom moment arm (m), static head pressure empty / full (MPa)
PHYSICS_TABLE = {
    "L60H": (0.45, 3.3, 9.8),
    "L120H": (0.55, 4.1, 11.5),
    "L220H": (0.65, 4.0, 11.5),
    "L350H": (0.75, 4.6, 11.1),
}


def test_all_eight_machines_in_order() -> None:
    assert list(FLEET) == EXPECTED_ORDER
    assert all(FLEET[name].name == name for name in FLEET)


def test_linkage_types() -> None:
    for name, machine in FLEET.items():
        expected = "TP" if name in ("L60H", "L90H", "L120H") else "Z-bar"
        assert machine.linkage == expected


@pytest.mark.parametrize("name", EXPECTED_ORDER)
def test_every_field_has_a_source(name: str) -> None:
    machine = FLEET[name]
    for f in dataclasses.fields(Machine):
        if f.name == "sources":
            continue
        assert f.name in machine.sources, f"{name}.{f.name} has no source"
        source = machine.sources[f.name]
        assert source.confidence in ("H", "M", "L")
        assert len(source.text) > 10
    assert set(machine.sources) == {f.name for f in dataclasses.fields(Machine)} - {"sources"}


def test_rated_payload_is_half_of_full_scale_and_l120h_full_scale() -> None:
    for machine in FLEET.values():
        assert machine.rated_payload_kg == pytest.approx(0.5 * machine.full_scale_load_kg)
    assert get_machine("L120H").full_scale_load_kg == 12_500.0
    assert get_machine("L120H").sources["full_scale_load_kg"].confidence == "H"


def test_sizes_grow_with_the_model_number() -> None:
    for key in ("operating_mass_kg", "full_scale_load_kg", "lift_bore_m", "boom_length_m"):
        values = [getattr(FLEET[n], key) for n in EXPECTED_ORDER]
        assert values == sorted(values), key


@pytest.mark.parametrize("name", EXPECTED_ORDER)
def test_moment_arm_positive_and_plausible_over_range(name: str) -> None:
    machine = FLEET[name]
    angles = np.linspace(machine.boom_angle_min_rad, machine.boom_angle_max_rad, 181)
    arms = np.array([lift_moment_arm_m(machine, a) for a in angles])
    level = lift_moment_arm_m(machine, 0.0)
    assert arms.min() >= 0.6 * level
    assert arms.max() <= 1.5 * level
    if name in PHYSICS_TABLE:
        assert level == pytest.approx(PHYSICS_TABLE[name][0], rel=1e-3)


@pytest.mark.parametrize("name", EXPECTED_ORDER)
def test_cylinder_lengths_match_stroke_and_virtual_work(name: str) -> None:
    machine = FLEET[name]
    lo, hi = machine.boom_angle_min_rad, machine.boom_angle_max_rad
    assert lift_cylinder_length_m(machine, lo) == pytest.approx(
        machine.lift_retracted_length_m, abs=1e-3
    )
    assert lift_cylinder_length_m(machine, hi) - lift_cylinder_length_m(
        machine, lo
    ) == pytest.approx(machine.lift_stroke_m, abs=1e-3)
    # a cylinder must be longer retracted than its stroke (piston, gland, eyes)
    assert machine.lift_retracted_length_m > machine.lift_stroke_m + 0.2
    # virtual work: d(length)/d(angle) is the moment arm
    h = 1e-5
    for angle in (lo + 0.1, 0.0, hi - 0.1):
        slope = (
            lift_cylinder_length_m(machine, angle + h) - lift_cylinder_length_m(machine, angle - h)
        ) / (2 * h)
        assert slope == pytest.approx(lift_moment_arm_m(machine, angle), rel=1e-4)


# physics.md's L350H row: its full - empty difference (6.5 MPa) is smaller than its own masses,
# bore, arm and rated payload give (>= 7.9 MPa even with the payload at the pin), so with the
# boom CoG at its plausible lower bound (0.35 L) the rated-payload pressure stays high
L350H_FULL_RESIDUAL_MAX = 0.15


@pytest.mark.parametrize("name", list(PHYSICS_TABLE))
def test_static_head_pressure_matches_physics_table(name: str) -> None:
    """Rod side at 0 gauge (the simulator's rest state): within 10 % except L350H's full."""
    machine = FLEET[name]
    _, empty_mpa, full_mpa = PHYSICS_TABLE[name]
    empty = level_boom_static_head_pressure_pa(machine, 0.0) / 1e6
    full = level_boom_static_head_pressure_pa(machine, machine.rated_payload_kg) / 1e6
    err_empty, err_full = empty / empty_mpa - 1.0, full / full_mpa - 1.0
    assert abs(err_empty) <= 0.10
    frac = machine.boom_cog_along_m / machine.boom_length_m
    if name == "L350H":
        assert frac == pytest.approx(BOOM_COG_ALONG_BOUNDS[0], abs=1e-3)
        assert 0.10 < err_full <= L350H_FULL_RESIDUAL_MAX
    else:
        assert abs(err_full) <= 0.10
        # design rule: equal and opposite errors (boom CoG rounded to 1 mm)
        assert err_empty + err_full == pytest.approx(0.0, abs=2e-3)


def test_static_head_pressure_hand_computed_l120h() -> None:
    """Virtual work: bucket and payload act at x_pin + G (x_cog - x_pin) on the lift cylinders."""
    m = get_machine("L120H")
    pin, gain = m.boom_length_m, m.tilt_levelling_gain
    moment = 9.81 * (
        m.boom_mass_kg * m.boom_cog_along_m
        + m.bucket_mass_kg * (pin + gain * m.bucket_cog_m[0])
        + 1000.0 * (pin + gain * m.payload_cog_m[0])
    )
    head_area = 2 * math.pi * 0.16**2 / 4
    expected = moment / lift_moment_arm_m(m, 0.0) / head_area
    assert level_boom_static_head_pressure_pa(m, 1000.0) == pytest.approx(expected, rel=1e-9)
    # rod pressure pushes down: it must be made up by head pressure times area ratio
    rod_area = 2 * math.pi * (0.16**2 - 0.09**2) / 4
    with_rod = level_boom_static_head_pressure_pa(m, 1000.0, 0.3e6)
    assert with_rod - expected == pytest.approx(0.3e6 * rod_area / head_area, rel=1e-9)
    with pytest.raises(ValueError, match="payload_kg"):
        level_boom_static_head_pressure_pa(m, -1.0)


def test_tilt_linkage_carries_most_of_the_load_moment() -> None:
    """A forward payload CoG shift reaches the lift cylinders only with the factor G."""
    for m in (get_machine("L120H"), get_machine("L350H")):
        shifted = dataclasses.replace(
            m, payload_cog_m=(m.payload_cog_m[0] + 0.5, m.payload_cog_m[1])
        )
        dp = level_boom_static_head_pressure_pa(shifted, 5000.0) - (
            level_boom_static_head_pressure_pa(m, 5000.0)
        )
        area = m.n_lift_cylinders * m.lift_head_area_m2
        expected = 9.81 * 5000.0 * m.tilt_levelling_gain * 0.5 / lift_moment_arm_m(m, 0.0) / area
        assert dp == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("name", ["L120H", "L350H"])
def test_static_head_pressure_agrees_with_simulator(name: str) -> None:
    """The fleet's statics and the simulator's held-level chamber pressure agree within 1 %."""
    machine = get_machine(name)
    payloads = [0.0, machine.rated_payload_kg]
    results = simulate_truth(
        machine, [constant_inputs(machine, 6.0, payload_kg=p) for p in payloads]
    )
    for payload_kg, truth in zip(payloads, results, strict=True):
        tail = truth["t_s"] > truth["t_s"][-1] - 2.0
        simulated = float(np.mean(truth["head_pressure_pa"][tail]))
        rod = float(np.mean(truth["rod_pressure_pa"][tail]))
        assert abs(rod) < 0.05e6  # rod chamber near 0 gauge at rest
        assert abs(truth["boom_angle_rad"][-1]) < 1e-3  # held level
        assert simulated == pytest.approx(
            level_boom_static_head_pressure_pa(machine, payload_kg), rel=0.01
        )


@pytest.mark.parametrize("name", EXPECTED_ORDER)
def test_bucket_and_payload_cog_physical(name: str) -> None:
    """CoGs in the bucket: ahead of the pin, behind the cutting edge, above the floor."""
    m = FLEET[name]
    depth = bucket_depth_m(m.bucket_capacity_m3)
    wall = BUCKET_PIN_BEHIND_WALL * depth
    edge = wall + depth
    floor = -BUCKET_PIN_ABOVE_FLOOR * depth
    for x, z in (m.bucket_cog_m, m.payload_cog_m):
        assert wall < x < edge
        assert floor < z < depth
    # every material distribution the scenarios draw keeps the payload CoG inside the bucket
    px, pz = m.payload_cog_m
    for (x_lo, x_hi), (z_lo, z_hi) in DISTRIBUTIONS.values():
        assert wall < px + x_lo * m.payload_cog_spread_m
        assert px + x_hi * m.payload_cog_spread_m < edge
        assert floor < pz + z_lo * m.payload_cog_spread_m
        assert pz + z_hi * m.payload_cog_spread_m < 0.5 * depth  # heap CoG below the heap top
    # bucket size scales with capacity: depth ~ capacity^(1/3)
    assert 0.9 < depth < 1.9
    assert m.payload_cog_spread_m == pytest.approx(0.2 * depth, abs=1e-3)


def test_payload_cog_grows_with_bucket_size() -> None:
    xs = [FLEET[n].payload_cog_m[0] for n in EXPECTED_ORDER]
    assert xs == sorted(xs)


@pytest.mark.parametrize("name", EXPECTED_ORDER)
def test_boom_cog_within_plausible_bounds(name: str) -> None:
    m = FLEET[name]
    lo, hi = BOOM_COG_ALONG_BOUNDS
    assert lo - 1e-3 <= m.boom_cog_along_m / m.boom_length_m <= hi + 1e-3


def test_boom_mode_inertia_hand_computed() -> None:
    """Load rides on the pin and turns at G x the boom rate: m (L^2 + 2 G L x + G^2 |c|^2)."""
    for m in (get_machine("L120H"), get_machine("L350H")):
        pin, gain = m.boom_length_m, m.tilt_levelling_gain
        px, pz = m.payload_cog_m
        own = 5000.0 * m.bucket_capacity_m3 ** (2.0 / 3.0) / 6.0
        expected = 5000.0 * (pin**2 + 2 * gain * pin * px + gain**2 * (px**2 + pz**2))
        expected += gain**2 * own
        added = boom_inertia_about_pivot_kgm2(m, 5000.0) - boom_inertia_about_pivot_kgm2(m, 0.0)
        assert added == pytest.approx(expected, rel=1e-9)


def test_untabulated_models_interpolate_sensibly() -> None:
    empty = [level_boom_static_head_pressure_pa(FLEET[n], 0.0) for n in EXPECTED_ORDER]
    full = [
        level_boom_static_head_pressure_pa(FLEET[n], FLEET[n].rated_payload_kg)
        for n in EXPECTED_ORDER
    ]
    assert all(3.0e6 < p < 5.0e6 for p in empty)
    assert all(9.5e6 < p < 13.0e6 for p in full)


@pytest.mark.parametrize("name", EXPECTED_ORDER)
def test_bss_period_in_range(name: str) -> None:
    machine = FLEET[name]
    loaded = bss_period_estimate_s(machine, machine.rated_payload_kg)
    assert 1.0 <= loaded <= 1.6
    if name == "L120H":
        assert loaded == pytest.approx(1.25, abs=0.1)
    # physics.md: with a fixed gas charge lighter loads oscillate slower
    assert bss_period_estimate_s(machine, 0.0) > loaded
    assert machine.bss_precharge_pa < level_boom_static_head_pressure_pa(machine, 0.0)


@pytest.mark.parametrize("name", EXPECTED_ORDER)
def test_body_pitch_frequency_in_range(name: str) -> None:
    machine = FLEET[name]
    for payload_kg in (0.0, machine.rated_payload_kg):
        assert 1.2 <= body_pitch_frequency_hz(machine, payload_kg) <= 2.0


def test_linkage_specific_tilt_gain() -> None:
    for machine in FLEET.values():
        if machine.linkage == "TP":
            assert abs(machine.tilt_levelling_gain) < 0.05
        else:
            assert abs(machine.tilt_levelling_gain) >= 0.1


def test_bucket_holds_the_rated_payload_of_gravel() -> None:
    for machine in FLEET.values():
        density_kg_m3 = machine.rated_payload_kg / machine.bucket_capacity_m3
        assert 1_500 <= density_kg_m3 <= 1_900


def test_boom_cog_and_inertia_not_a_uniform_rod() -> None:
    for machine in FLEET.values():
        assert abs(machine.boom_cog_along_m - machine.boom_length_m / 2) > 0.05
        rod_inertia = machine.boom_mass_kg * machine.boom_length_m**2 / 12
        assert machine.boom_inertia_cog_kgm2 > 1.5 * rod_inertia


def test_get_machine_error_names_unknown_and_known() -> None:
    assert get_machine("L90H") is FLEET["L90H"]
    with pytest.raises(ValueError, match="L999H") as info:
        get_machine("L999H")
    assert all(name in str(info.value) for name in EXPECTED_ORDER)


def test_tables() -> None:
    table = fleet_table()
    assert list(table.index) == EXPECTED_ORDER
    assert table.loc["L120H", "full_scale_load_kg"] == 12_500.0
    assert table.loc["L120H", "full_scale_load_kg_confidence"] == "H"
    sources = sources_table("L350H")
    assert list(sources.columns) == ["field", "value", "confidence", "source"]
    assert len(sources) == len(dataclasses.fields(Machine)) - 1
    assert set(sources["confidence"]) <= {"H", "M", "L"}
