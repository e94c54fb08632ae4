"""Invariants every session input must satisfy (shared by the scenario and planner tests)."""

from __future__ import annotations

import numpy as np
import pytest

from lib.sim.inputs import ARRAY_FIELDS
from lib.sim.operator import MAX_LEVER_RATE_PER_S
from lib.sim.scenarios import MAX_INCLINE_RAD, Scenario, resolve_machine
from lib.sim.terrain import MAX_SPEED_M_S

MOVING = {"driving", "accel_brake", "incline"}


def machine(name: str):  # noqa: ANN201 - lib.sim.fleet.Machine
    """A fleet machine by name."""
    return resolve_machine(name)


def check_invariants(result: Scenario, m, scenario: str) -> None:  # noqa: ANN001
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
    assert np.abs(np.diff(cmd)).max() / dt <= MAX_LEVER_RATE_PER_S  # no hand-impossible steps
    assert cmd[0] == 0.0 and abs(cmd[-1]) < 1e-9  # starts and ends at rest
    rpm = x.engine_speed_rpm
    assert rpm.min() >= m.low_idle_rpm and rpm.max() <= m.high_idle_rpm
    v, a = x.vehicle_speed_m_s, x.vehicle_accel_m_s2
    assert np.abs(a).max() <= 4.0
    np.testing.assert_allclose(a, np.gradient(v, dt), atol=1e-9)
    assert np.abs(v).max() <= MAX_SPEED_M_S + 0.3
    if scenario != "accel_brake":
        assert v.min() >= 0.0
    if scenario not in MOVING:
        assert not v.any()
    assert np.abs(x.terrain_pitch_rad).max() <= MAX_INCLINE_RAD + 1e-9
    assert np.abs(x.terrain_roll_rad).max() <= MAX_INCLINE_RAD + 1e-9
    assert np.abs(x.road_front_m).max() < 0.1 and np.abs(x.road_rear_m).max() < 0.1
    assert np.abs(x.bucket_tilt_rad).max() < 0.4
    assert 0.0 <= x.payload_kg <= m.full_scale_load_kg
    assert result.tags[0] == scenario
    check_lowering_between_lifts(result)


def check_lowering_between_lifts(result: Scenario) -> None:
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
