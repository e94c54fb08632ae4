"""The simulator's checks against physics.md (lib.sim.checks): purpose-built inputs, the
measurements on short sessions, and the stage's summaries of their results."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from lib.sim import checks, fleet, terrain
from lib.sim.inputs import ARRAY_FIELDS


@pytest.fixture(scope="module")
def l60h():
    """The smallest machine: the cheapest to integrate."""
    return fleet.get_machine("L60H")


def test_constant_inputs_stand_still_at_high_idle(l60h) -> None:
    x = checks.constant_inputs(l60h, 2.0, payload_kg=500.0)
    assert x.n_steps == 200 and x.fs_hz == checks.FS_HZ
    for name in ARRAY_FIELDS:
        assert getattr(x, name).shape == (200,), name
    assert (x.engine_speed_rpm == l60h.high_idle_rpm).all()
    assert not x.lift_command.any() and not x.vehicle_speed_m_s.any() and not x.bss_engaged.any()
    assert x.payload_kg == 500.0 and x.initial_boom_angle_rad == 0.0


def test_zero_crossing_periods_of_a_sine() -> None:
    t = np.arange(0.0, 10.0, 0.001)
    periods = checks.zero_crossing_periods_s(0.3 + 0.01 * np.sin(2 * math.pi * t / 1.25), t)
    np.testing.assert_allclose(periods, 1.25, atol=2e-3)


def test_carry_angle_is_15_percent_above_the_lower_stop(l60h) -> None:
    span = l60h.boom_angle_max_rad - l60h.boom_angle_min_rad
    assert checks.carry_angle_rad(l60h) == pytest.approx(l60h.boom_angle_min_rad + 0.15 * span)


def test_driving_inputs_drive_above_the_bss_threshold_on_a_rough_road(l60h) -> None:
    x = checks.driving_inputs(l60h, 1000.0, 10.0, bss=True, seed=3)
    assert (x.vehicle_speed_m_s == checks.DRIVING_SPEED_M_S).all()
    assert checks.DRIVING_SPEED_M_S > terrain.BSS_AUTO_ON_M_S
    assert x.bss_engaged.all() and x.initial_boom_angle_rad == checks.carry_angle_rad(l60h)
    assert np.abs(x.road_front_m).max() > 0.005
    again = checks.driving_inputs(l60h, 1000.0, 10.0, bss=False, seed=3)
    np.testing.assert_array_equal(again.road_rear_m, x.road_rear_m)  # same road, BSS off
    assert not again.bss_engaged.any()


def test_bss_inputs_hold_one_bump_under_the_front_axle(l60h) -> None:
    x = checks.bss_inputs(l60h, 2000.0)
    t = np.arange(x.n_steps) / x.fs_hz
    bumped = t[x.road_front_m > 0]
    assert bumped.min() > checks.BUMP_AT_S and bumped.max() < checks.BUMP_AT_S + 0.3
    assert x.road_front_m.max() == pytest.approx(checks.BUMP_HEIGHT_M, rel=0.01)
    assert not x.road_rear_m.any() and x.bss_engaged.all()


def test_static_head_pressure_grows_with_payload_near_physics_md(l60h) -> None:
    empty, full = checks.static_head_pressure_mpa(
        [l60h, l60h], [0.0, l60h.rated_payload_kg], hold_s=3.0
    )
    assert 0.0 < empty < full
    reference = fleet.reference_static_head_pressure_mpa("L60H")
    assert full == pytest.approx(reference["full"], rel=0.25)


def test_raise_time_is_longer_loaded_and_nan_when_the_top_is_not_reached(l60h) -> None:
    empty, loaded = checks.raise_times_s([l60h, l60h], [0.0, l60h.rated_payload_kg], 11.0)
    assert 2.0 < empty < loaded < 10.0
    assert math.isnan(checks.raise_times_s([l60h], [0.0], 3.0)[0])


def test_boom_suspension_smooths_the_driving_ripple(l60h) -> None:
    (ripple,) = checks.driving_ripple_pct([l60h], [l60h.rated_payload_kg], duration_s=8.0)
    assert 0.0 < ripple["bss_on"] < ripple["bss_off"]


def test_bss_response_rings_at_about_a_second_and_friction_damps_it(l60h) -> None:
    (response,) = checks.bss_responses([l60h], [l60h.rated_payload_kg])
    assert 0.8 < response.period_s < 2.5
    assert 0.0 < response.amplitude_deg <= response.amplitude_frictionless_deg
    assert response.cycles_with_friction >= 2  # physics.md: several visible cycles


def test_energy_balance_closes_without_losses(l60h) -> None:
    assert checks.energy_residual_fraction(l60h, lossless=True) < 1e-3


def fake_results(names: list[str]) -> dict[str, dict]:
    """``fleet_checks``'s shape with made-up numbers (machine k gets k + 1)."""
    values = {name: float(k + 1) for k, name in enumerate(names)}
    return {
        "static_head_pressure_mpa": {n: {"empty": v, "full": 2 * v} for n, v in values.items()},
        "bss_period_s": values,
        "bss_cycles_with_friction": {n: int(v) for n, v in values.items()},
        "bss_amplitude_deg": {n: {"friction": v, "frictionless": v + 1} for n, v in values.items()},
        "raise_time_s": {n: 4.0 + v for n, v in values.items()},
        "lowering_time_s": {n: {"empty": 3.0 + v, "rated": 2.5 + v} for n, v in values.items()},
        "hold_hysteresis_pct": {n: 2.0 + v for n, v in values.items()},
        "hold_hysteresis_brisk_pct": {n: 0.5 * v for n, v in values.items()},
        "driving_ripple_pct": {n: {"bss_on": v, "bss_off": 10 * v} for n, v in values.items()},
    }


def test_validation_table_and_findings() -> None:
    names = ["L350H", "L60H", "L120H"]
    table = checks.validation_table(fake_results(names), names)
    assert table.index.tolist() == names
    reference = fleet.reference_static_head_pressure_mpa("L60H")
    assert table.loc["L60H", "full MPa"] == 4.0
    assert table.loc["L60H", "full MPa (physics.md)"] == reference["full"]
    assert table.loc["L120H", "ripple % BSS off"] == 30.0
    found = checks.findings(table)
    assert found["bss_period_s"] == (1.0, 3.0) and found["ripple_bss_off_pct"] == (10.0, 30.0)
    assert found["machine_raise_time_s"] == 7.0 and not found["machine_raise_inside"]
    assert found["reference_raise_time_s"] == checks.PHYSICS_MD_RAISE_TIME_S
    assert checks.findings(table.drop(index="L120H"))["machine_raise_time_s"] == 5.0  # first row
    assert found["lowering_rated_s"] == (3.5, 5.5) and found["hysteresis_pct"] == (3.0, 5.0)
    assert found["reference_hysteresis_pct"] == checks.PHYSICS_MD_HYSTERESIS_PCT
    full_dev = 100 * (table["full MPa"] / table["full MPa (physics.md)"] - 1)
    assert found["full_deviation_pct"] == (full_dev.min(), full_dev.max())


def test_energy_residuals_spread_over_the_machines(monkeypatch) -> None:
    calls = []

    def fake(machine, lossless: bool) -> float:  # noqa: ANN001
        calls.append((machine.name, lossless))
        return 0.001 if lossless else 0.002

    monkeypatch.setattr(checks, "energy_residual_fraction", fake)
    names = ["L60H", "L90H", "L120H", "L150H", "L180H", "L220H", "L260H", "L350H"]
    energy = checks.energy_residuals(names)
    assert list(energy) == ["L60H", "L120H", "L180H", "L260H"]  # every 8 // 3 = 2nd
    assert energy["L60H"] == {"lossless": 0.001, "with_losses": 0.002}
    assert list(checks.energy_residuals(["L60H"])) == ["L60H"]
    table = checks.energy_table(energy)
    assert isinstance(table, pd.DataFrame)
    assert table.loc["L180H", "with_losses"] == "0.200 %"


def test_visible_cycles_count_lobes_above_the_threshold() -> None:
    t = np.arange(0, 10, 0.01)
    ringing = np.radians(1.0) * np.exp(-t / 2.0) * np.sin(2 * np.pi * t / 1.5)
    # lobe peaks ~ exp(-(0.375 + 0.75 k) / 2) deg: 0.83, 0.57, 0.39, 0.27, 0.19, 0.13, 0.09 ...
    assert checks.visible_cycles(ringing) == 3  # six lobes of at least 0.1 deg
    assert checks.visible_cycles(np.zeros_like(t)) == 0
    stuck = np.where(t < 2.0, np.radians(1.0) * np.sin(2 * np.pi * t / 1.5), np.radians(0.3))
    # about its final (held) angle: lobes of 0.3, 0.7, 1.3 and 0.57 deg, then none
    assert checks.visible_cycles(stuck) == 2
