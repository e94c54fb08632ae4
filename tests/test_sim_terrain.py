"""Vehicle motion, BSS, terrain and road (lib.sim.terrain): exact speed changes, a standing
machine's flat road, the rear axle's delayed profile, BSS modes."""

from __future__ import annotations

import numpy as np
import pytest

from lib.sim import terrain as tr


def test_bss_modes() -> None:
    v = np.array([0.0, 2.0, 2.7, 2.5, 2.3, 2.1, 3.0])
    assert tr.bss_engaged(v, "auto").tolist() == [0, 0, 1, 1, 1, 0, 1]
    assert tr.bss_engaged(v, "on").all() and not tr.bss_engaged(v, "off").any()
    with pytest.raises(ValueError, match="bss mode"):
        tr.bss_engaged(v, "sometimes")


FS_HZ = 100.0


def test_speed_events_change_the_speed_exactly_and_consistently() -> None:
    events = [tr.MotionEvent(2.0, 3.0, 1.0, 0.5), tr.MotionEvent(12.0, -3.0, 2.0, 0.4)]
    n = int(20.0 * FS_HZ)
    speed, accel = tr.vehicle_motion(events, n, FS_HZ, np.random.default_rng(0))
    t = np.arange(n) / FS_HZ
    assert not speed[t < 2.0].any() and not speed[t > 16.0].any()  # stopped stays exactly 0
    cruise = speed[(t > 7.0) & (t < 11.0)]
    assert abs(cruise.mean() - 3.0) < 0.1  # the change is dv (plus the foot's wobble)
    np.testing.assert_allclose(accel, np.gradient(speed, 1.0 / FS_HZ))
    assert np.abs(accel).max() <= 2.0 + 0.2
    assert events[0].duration_s == pytest.approx(tr.event_duration_s(3.0, 1.0, 0.5))


def test_distance_integrates_the_speed() -> None:
    s = tr.distance_m(np.full(101, 2.0), FS_HZ)
    assert s[0] == 0.0 and s[-1] == pytest.approx(2.0)


def test_road_is_flat_for_a_standing_machine_and_the_rear_trails_the_front() -> None:
    standing = np.zeros(500)
    front, rear = tr.road_profile(standing, 3.0, np.random.default_rng(1))
    assert not front.any() and not rear.any()
    s = np.linspace(0.0, 60.0, 3001)
    front, rear = tr.road_profile(s, 3.0, np.random.default_rng(1), bumps_per_m=0.2)
    assert np.abs(front).max() > 0.01 and np.abs(front).max() < 0.1
    later = s >= 3.0
    np.testing.assert_allclose(rear[later], np.interp(s[later] - 3.0, s, front), atol=2e-3)


def test_terrain_stations_hold_each_value_around_its_station() -> None:
    s = np.linspace(0.0, 30.0, 301)
    incline = tr.terrain_stations(s, [0.0, 20.0], [0.05, -0.1])
    assert (incline[s <= 4.0] == 0.05).all()
    np.testing.assert_allclose(incline[s >= 16.0], -0.1)
    assert (np.diff(incline) <= 1e-12).all()  # a monotone blend between them


def test_driving_events_start_and_end_stopped() -> None:
    for seed in range(5):
        rng = np.random.default_rng(seed)
        events = tr.driving_events(90.0, rng)
        assert sum(e.dv_m_s for e in events) == pytest.approx(0.0, abs=1e-12)
        assert 0.0 < events[0].dv_m_s <= tr.MAX_SPEED_M_S
        assert events[-1].start_s + events[-1].duration_s <= 90.0
        brakes = tr.accel_brake_events(90.0, rng)
        assert sum(e.dv_m_s for e in brakes) == pytest.approx(0.0, abs=1e-12)
        assert max(e.accel_m_s2 for e in brakes) <= tr.MAX_ACCEL_M_S2
