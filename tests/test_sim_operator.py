"""The operator (lib.sim.operator): lift schedules fill the session, the lever stays humanly
smooth, the engine stays between its idles, boom fractions map onto the stops."""

from __future__ import annotations

import numpy as np
import pytest

from lib.sim import operator as op
from lib.sim.fleet import get_machine

FS_HZ = 100.0


@pytest.fixture(scope="module")
def l120h():
    """The thesis's mid-size machine."""
    return get_machine("L120H")


def high_idle_policy(machine):  # noqa: ANN001, ANN201 - Machine -> EnginePolicy
    """Low idle while resting, high idle while raising."""
    return lambda i: (float(machine.low_idle_rpm), float(machine.high_idle_rpm))


def test_fraction_to_angle_maps_onto_the_stops(l120h) -> None:
    assert op.fraction_to_angle(l120h, 0.0) == pytest.approx(l120h.boom_angle_min_rad)
    assert op.fraction_to_angle(l120h, 1.0) == pytest.approx(l120h.boom_angle_max_rad)


@pytest.mark.parametrize("seed", range(3))
def test_schedule_fills_the_session_with_whole_lifts(l120h, seed: int) -> None:
    rng = np.random.default_rng(seed)
    schedule = op.lift_schedule(l120h, 60.0, rng, high_idle_policy(l120h))
    assert schedule[0].kind == "rest" and schedule[-1].kind == "rest"
    assert schedule[-1].end_s == pytest.approx(60.0)
    for a, b in zip(schedule[:-1], schedule[1:], strict=True):
        assert b.start_s == pytest.approx(a.end_s)  # contiguous, no gaps or overlaps
    lifts = {s.lift for s in schedule if s.lift >= 0}
    assert lifts == set(range(len(lifts))) and lifts
    for k in lifts:
        last = [s for s in schedule if s.lift == k and s.kind != "rest"][-1]
        assert last.kind == "lower" and last.fraction_end == 0.0  # back on the stop


def test_a_short_session_still_gets_one_lift(l120h) -> None:
    schedule = op.lift_schedule(l120h, 20.0, np.random.default_rng(1), high_idle_policy(l120h))
    assert any(s.kind == "raise" for s in schedule)
    assert schedule[-1].end_s == pytest.approx(20.0)


def test_fixed_number_of_lifts_pads_the_last_rest(l120h) -> None:
    policy = high_idle_policy(l120h)
    schedule = op.lift_schedule(
        l120h, None, np.random.default_rng(2), policy, max_lifts=2, pad_to_s=300.0
    )
    assert max(s.lift for s in schedule) == 1
    assert schedule[-1].end_s == pytest.approx(300.0)
    with pytest.raises(ValueError, match="max_lifts"):
        op.lift_schedule(l120h, None, np.random.default_rng(2), policy)


def test_lever_is_bounded_and_humanly_smooth(l120h) -> None:
    rng = np.random.default_rng(4)
    schedule = op.lift_schedule(l120h, 90.0, rng, high_idle_policy(l120h))
    n = int(round(90.0 * FS_HZ))
    cmd = op.lift_command(schedule, n, FS_HZ, rng, wobble_rms=0.06)
    assert cmd.min() >= -1.0 and cmd.max() <= 1.0
    assert np.abs(np.diff(cmd)).max() * FS_HZ <= op.MAX_LEVER_RATE_PER_S
    holds = [s for s in schedule if s.kind in ("hold", "rest")]
    t = np.arange(n) / FS_HZ
    for s in holds:  # lever centred while holding and resting
        inside = (t >= s.start_s + 1e-6) & (t < s.end_s - 1e-6)
        assert not cmd[inside].any()


def test_engine_speed_follows_the_request_within_the_idles(l120h) -> None:
    rng = np.random.default_rng(5)
    schedule = op.lift_schedule(l120h, 60.0, rng, high_idle_policy(l120h))
    n = int(round(60.0 * FS_HZ))
    rpm = op.engine_speed(l120h, schedule, n, FS_HZ, rng)
    assert rpm.min() >= l120h.low_idle_rpm and rpm.max() <= l120h.high_idle_rpm
    request = op.schedule_rpm(schedule, n, FS_HZ)
    assert set(np.unique(request)) <= {float(l120h.low_idle_rpm), float(l120h.high_idle_rpm)}
    raising = request == l120h.high_idle_rpm
    assert rpm[raising].mean() > rpm[~raising].mean()  # throttle up while raising


def test_bucket_tilt_stays_near_its_base(l120h) -> None:
    rng = np.random.default_rng(6)
    schedule = op.lift_schedule(l120h, 60.0, rng, high_idle_policy(l120h))
    n = int(round(60.0 * FS_HZ))
    tilt = op.bucket_tilt(schedule, n, FS_HZ, rng, base_rad=0.15, adjust_p=1.0)
    assert tilt[0] == pytest.approx(0.15)
    assert tilt.min() >= 0.15 - 0.04 - 1e-9 and tilt.max() <= 0.15 + 0.06 + 1e-9
    still = op.bucket_tilt(schedule, n, FS_HZ, rng, base_rad=0.1, adjust_p=0.0)
    assert np.ptp(still) == 0.0


def test_schedule_records_are_plain_floats(l120h) -> None:
    schedule = op.lift_schedule(l120h, 40.0, np.random.default_rng(7), high_idle_policy(l120h))
    records = op.schedule_records(l120h, schedule)
    assert len(records) == len(schedule)
    assert all(type(r["start_s"]) is float and type(r["lift"]) is int for r in records)
    assert records[-1]["boom_angle_end_rad"] == pytest.approx(l120h.boom_angle_min_rad)
