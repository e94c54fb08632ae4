"""Checks of the simulated fleet against physics.md's figures and its own consistency."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from lib.fleet import (
    FLEET,
    Machine,
    body_pitch_frequency_hz,
    bss_period_estimate_s,
    fleet_table,
    get_machine,
    level_boom_static_head_pressure_pa,
    lift_cylinder_length_m,
    lift_moment_arm_m,
    sources_table,
)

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


@pytest.mark.parametrize("name", list(PHYSICS_TABLE))
@pytest.mark.parametrize("rod_pressure_pa", [0.0, 0.3e6])
def test_static_head_pressure_matches_physics_table(name: str, rod_pressure_pa: float) -> None:
    machine = FLEET[name]
    _, empty_mpa, full_mpa = PHYSICS_TABLE[name]
    empty = level_boom_static_head_pressure_pa(machine, 0.0, rod_pressure_pa) / 1e6
    full = level_boom_static_head_pressure_pa(machine, machine.rated_payload_kg, rod_pressure_pa)
    assert empty == pytest.approx(empty_mpa, rel=0.10)
    assert full / 1e6 == pytest.approx(full_mpa, rel=0.10)


def test_static_head_pressure_hand_computed_l120h() -> None:
    m = get_machine("L120H")
    moment = 9.81 * (
        m.boom_mass_kg * m.boom_cog_along_m
        + m.bucket_mass_kg * (m.boom_length_m + m.bucket_cog_m[0])
        + 1000.0 * (m.boom_length_m + m.payload_cog_m[0])
    )
    head_area = 2 * math.pi * 0.16**2 / 4
    expected = moment / lift_moment_arm_m(m, 0.0) / head_area
    assert level_boom_static_head_pressure_pa(m, 1000.0) == pytest.approx(expected, rel=1e-9)
    # rod pressure pushes down: it must be made up by head pressure times area ratio
    rod_area = 2 * math.pi * (0.16**2 - 0.09**2) / 4
    with_rod = level_boom_static_head_pressure_pa(m, 1000.0, 0.3e6)
    assert with_rod - expected == pytest.approx(0.3e6 * rod_area / head_area, rel=1e-9)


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
