"""Lift segmentation on hand-built traces: the causal state machine, its batch form, the
agreement measure; and properties over generated sessions (hypothesis)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lib import segmentation as sg

HZ = 40.0
STOP_RAD = -0.6  # frame angle of the lower stop
STOP_PA = 2.0e5  # head pressure with the boom on its stop
CARRY_PA = 6.0e6
LIFTED_PA = 9.0e6


def build(
    moves: list[tuple[float, float]],
    start_rad: float = STOP_RAD,
    base_rad: float = STOP_RAD,
    rest_pa: float = STOP_PA,
    lifted_pa: float = LIFTED_PA,
    pitch_rad: float = 0.0,
) -> pd.DataFrame:
    """A decoded-like table from piecewise-linear moves ``(duration_s, angle at its end)``.

    Head pressure: ``rest_pa`` while the boom is within 1 mrad of ``base_rad``, else
    ``lifted_pa``; the body pitch is a constant ``pitch_rad`` (the IMU boom angle includes it).
    """
    times, angles = [0.0], [start_rad]
    for duration, target in moves:
        times.append(times[-1] + duration)
        angles.append(target)
    n = int(round(times[-1] * HZ)) + 1
    t = np.arange(n) / HZ
    frame = np.interp(t, times, angles)
    rate = np.gradient(frame, t) if n > 1 else np.zeros(n)
    pressure = np.where(np.abs(frame - base_rad) < 1e-3, rest_pa, lifted_pa)
    return pd.DataFrame(
        {
            "t_s": t,
            "boom_angle_rad": frame + pitch_rad,
            "pitch_angle_rad": np.full(n, pitch_rad),
            "boom_velocity_rad_s": rate,
            "pitch_velocity_rad_s": np.zeros(n),
            "positive_pressure_pa": pressure,
        }
    )


def one_lift(base: float = STOP_RAD, rest_s: float = 3.0) -> list[tuple[float, float]]:
    """Rest, raise 0.6 rad in 4 s, hold 4 s, lower in 3 s, rest: start 3 s, end 11 s."""
    return [(rest_s, base), (4.0, base + 0.6), (4.0, base + 0.6), (3.0, base), (3.0, base)]


def stream(table: pd.DataFrame, segmenter: sg.LiftSegmenter | None = None) -> pd.DataFrame:
    """The table fed sample by sample through ``step`` and ``finish``."""
    segmenter = segmenter or sg.LiftSegmenter()
    events = []
    for row in table.itertuples(index=False):
        event = segmenter.step(
            row.t_s,
            row.boom_angle_rad - row.pitch_angle_rad,
            row.boom_velocity_rad_s,
            row.positive_pressure_pa,
            row.pitch_velocity_rad_s,
        )
        if event is not None:
            events.append(event)
    last = segmenter.finish(float(table["t_s"].iloc[-1]))
    if last is not None:
        events.append(last)
    return sg.events_table(events)


# --------------------------------------------------------------------------- hand-built traces


def test_a_trapezoid_lift_on_the_stop() -> None:
    lifts = sg.segment_lifts(build(one_lift()))
    assert len(lifts) == 1
    lift = lifts.iloc[0]
    assert lift.start_s == pytest.approx(3.0, abs=0.3)
    assert lift.end_s == pytest.approx(11.0, abs=0.3)
    assert 11.0 < lift.emitted_s < 14.0  # known once the boom is back down, back-dated
    assert bool(lift.complete) and lift.lift == 0
    assert lift.rest_angle_rad == pytest.approx(STOP_RAD, abs=1e-6)
    assert lift.peak_angle_rad == pytest.approx(STOP_RAD + 0.6, abs=1e-3)
    assert lift.lift_pressure_pa == pytest.approx(LIFTED_PA)


def test_holds_with_moves_up_and_down_end_at_the_final_lowering() -> None:
    b = STOP_RAD
    moves = [
        (3.0, b),
        (3.0, b + 0.4),  # raise: starts at 3 s
        (3.0, b + 0.4),  # hold
        (1.0, b + 0.42),  # small correction up
        (2.0, b + 0.42),
        (2.0, b + 0.8),  # raise further
        (3.0, b + 0.8),
        (2.0, b + 0.3),  # partial lowering, still 0.3 rad up
        (3.0, b + 0.3),  # hold: ends at 22 s, the final lowering starts
        (2.0, b),
        (3.0, b),
    ]
    lifts = sg.segment_lifts(build(moves))
    assert len(lifts) == 1
    assert lifts.start_s.iloc[0] == pytest.approx(3.0, abs=0.3)
    assert lifts.end_s.iloc[0] == pytest.approx(22.0, abs=0.3)


def test_a_carry_height_base_while_driving() -> None:
    base = STOP_RAD + 0.2  # carried 15 % of the range up: the cylinder carries it at rest
    table = build(
        one_lift(base), start_rad=base, base_rad=base, rest_pa=CARRY_PA, lifted_pa=0.9 * CARRY_PA
    )
    lifts = sg.segment_lifts(table)
    assert len(lifts) == 1
    assert lifts.start_s.iloc[0] == pytest.approx(3.0, abs=0.3)
    assert lifts.end_s.iloc[0] == pytest.approx(11.0, abs=0.3)
    assert lifts.rest_pressure_pa.iloc[0] == pytest.approx(CARRY_PA)


def test_a_log_that_starts_inside_a_lift() -> None:
    b = STOP_RAD
    moves = [(3.0, b + 0.5), (3.0, b), *one_lift(b, 2.0)]  # hold to 3 s, lower, then a lift
    lifts = sg.segment_lifts(build(moves, start_rad=b + 0.5))
    assert len(lifts) == 2
    first, second = lifts.iloc[0], lifts.iloc[1]
    assert not first.complete and first.start_s == 0.0
    assert first.end_s == pytest.approx(3.0, abs=0.3)
    assert bool(second.complete)
    assert second.start_s == pytest.approx(8.0, abs=0.3)
    assert second.end_s == pytest.approx(16.0, abs=0.3)


def test_a_log_that_ends_inside_a_lift() -> None:
    table = build(one_lift()[:3])  # rest, raise, hold to the end (11 s)
    lifts = sg.segment_lifts(table)
    assert len(lifts) == 1
    assert not lifts.complete.iloc[0]
    assert lifts.start_s.iloc[0] == pytest.approx(3.0, abs=0.3)
    assert lifts.end_s.iloc[0] == lifts.emitted_s.iloc[0] == table.t_s.iloc[-1]


def test_a_log_that_starts_in_a_raise_is_incomplete() -> None:
    b = STOP_RAD
    table = build([(3.0, b + 0.6), (4.0, b + 0.6), (3.0, b), (3.0, b)], start_rad=b + 0.1)
    lifts = sg.segment_lifts(table)
    assert len(lifts) == 1 and not lifts.complete.iloc[0]
    assert lifts.start_s.iloc[0] < 0.5  # its rest before the log is not seen


def test_nan_gaps_are_missing_samples() -> None:
    table = build(one_lift())
    clean = sg.segment_lifts(table)
    gappy = table.copy()
    t = gappy.t_s
    gappy.loc[(t > 1.0) & (t < 1.5), "boom_angle_rad"] = np.nan  # at rest
    gappy.loc[(t > 8.0) & (t < 8.6), ["boom_angle_rad", "boom_velocity_rad_s"]] = np.nan
    gappy.loc[(t > 9.0) & (t < 9.5), "positive_pressure_pa"] = np.nan  # holding
    gappy.loc[(t > 15.0) & (t < 16.0)] = gappy.loc[(t > 15.0) & (t < 16.0)].assign(
        boom_angle_rad=np.nan, positive_pressure_pa=np.nan, pitch_velocity_rad_s=np.nan
    )
    lifts = sg.segment_lifts(gappy)
    assert len(lifts) == 1
    np.testing.assert_allclose(lifts[["start_s", "end_s"]], clean[["start_s", "end_s"]])
    silent = table.assign(boom_angle_rad=np.nan)  # a dead boom IMU: no lift, no error
    assert sg.segment_lifts(silent).empty


def test_a_long_gap_restarts_the_filter_at_the_imu_angle() -> None:
    table = build(one_lift())
    t = table.t_s
    table.loc[(t > 5.0) & (t < 8.0), ["boom_angle_rad", "boom_velocity_rad_s"]] = np.nan
    lifts = sg.segment_lifts(table)
    assert len(lifts) == 1
    assert lifts.end_s.iloc[0] == pytest.approx(11.0, abs=0.3)


def test_a_bump_or_a_pitch_error_on_the_stop_is_not_a_lift() -> None:
    b = STOP_RAD
    bump = build([(3.0, b), (0.25, b + 0.15), (0.25, b), (3.0, b)], rest_pa=STOP_PA)
    assert sg.segment_lifts(bump).empty  # too short
    # 3 s of a spurious 0.15 rad with the boom on its stop: no oil moved, pressure stays low
    glitch = build([(3.0, b), (0.5, b + 0.15), (3.0, b + 0.15), (0.5, b), (3.0, b)])
    glitch["positive_pressure_pa"] = STOP_PA
    segmenter = sg.LiftSegmenter()
    assert stream(glitch, segmenter).empty
    assert segmenter.rejected == 1
    # the same motion with the cylinder carrying the boom is a (short) lift
    carried = glitch.assign(positive_pressure_pa=np.where(glitch.t_s.between(3.0, 7.0), 9e6, 2e5))
    assert len(sg.segment_lifts(carried)) == 1


def test_two_lifts_back_to_back() -> None:
    b = STOP_RAD
    moves = [*one_lift(b, 3.0)[:4], (1.5, b), *one_lift(b, 0.0)[1:]]
    lifts = sg.segment_lifts(build(moves))
    assert lifts.lift.tolist() == [0, 1]
    np.testing.assert_allclose(lifts.start_s, [3.0, 15.5], atol=0.3)
    np.testing.assert_allclose(lifts.end_s, [11.0, 23.5], atol=0.3)


def test_the_raise_starts_when_the_pressure_rises_before_the_boom_moves() -> None:
    """With the boom suspension on, the pump charges its accumulator first (seconds at idle)."""
    table = build(one_lift(rest_s=8.0))
    t = table.t_s
    charging = (t >= 4.0) & (t <= 8.05)  # the boom lifts off at 8 s
    table.loc[charging, "positive_pressure_pa"] = np.interp(t[charging], [4.0, 8.0], [3e6, 9e6])
    lifts = sg.segment_lifts(table)
    assert lifts.start_s.iloc[0] == pytest.approx(4.0, abs=0.1)


def test_body_pitch_drops_out_of_the_frame_angle() -> None:
    tilted = sg.segment_lifts(build(one_lift(), pitch_rad=0.15))
    flat = sg.segment_lifts(build(one_lift()))
    np.testing.assert_allclose(tilted[["start_s", "end_s"]], flat[["start_s", "end_s"]])


def test_in_lift_while_a_lift_is_open_and_confirmed() -> None:
    table = build(one_lift())
    segmenter = sg.LiftSegmenter()
    state = {}
    for row in table.itertuples(index=False):
        segmenter.step(
            row.t_s, row.boom_angle_rad, row.boom_velocity_rad_s, row.positive_pressure_pa
        )
        state[round(row.t_s, 3)] = segmenter.in_lift
    assert not state[2.0] and state[9.0] and not state[16.0]
    assert segmenter.phase == "rest"


def test_without_the_filter_the_same_lifts() -> None:
    settings = replace(sg.SegmenterSettings(), fusion_tau_s=0.0)
    lifts = sg.segment_lifts(build(one_lift()), settings)
    np.testing.assert_allclose(lifts[["start_s", "end_s"]], [[3.0, 11.0]], atol=0.3)


def test_errors_name_what_is_wrong() -> None:
    table = build(one_lift())
    with pytest.raises(ValueError, match="positive_pressure_pa"):
        sg.segment_lifts(table.drop(columns="positive_pressure_pa"))
    segmenter = sg.LiftSegmenter()
    segmenter.step(1.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="t_s must increase"):
        segmenter.step(1.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="before the last sample"):
        segmenter.finish(0.5)
    segmenter.finish(1.0)
    with pytest.raises(RuntimeError, match="reset"):
        segmenter.step(2.0, 0.0, 0.0, 0.0)
    segmenter.reset()
    assert segmenter.step(2.0, 0.0, 0.0, 0.0) is None
    with pytest.raises(ValueError, match="open_rise_rad"):
        sg.SegmenterSettings(open_rise_rad=0.05)
    with pytest.raises(ValueError, match="min_lift_s"):
        sg.SegmenterSettings(min_lift_s=-1.0)
    with pytest.raises(ValueError, match="start_s"):
        sg.lift_mask(table, pd.DataFrame({"end_s": [1.0]}))


def test_empty_tables_keep_their_columns() -> None:
    empty = sg.segment_lifts(build([])[:0])
    assert list(empty.columns) == list(sg.EVENT_COLUMNS) and empty.empty
    assert sg.segment_lifts(build([(5.0, STOP_RAD)])).empty
    assert sg.events_table([]).dtypes["complete"] == np.dtype(bool)


def test_lift_mask_marks_the_weighing_intervals() -> None:
    table = build(one_lift())
    lifts = sg.segment_lifts(table)
    mask = sg.lift_mask(table, lifts)
    inside = table.t_s.between(lifts.start_s.iloc[0], lifts.end_s.iloc[0])
    np.testing.assert_array_equal(mask, inside.to_numpy())
    assert not sg.lift_mask(table, lifts.iloc[:0]).any()


def test_agreement_counts_matches_within_the_tolerance() -> None:
    planned = pd.DataFrame(
        {
            "log_id": ["a", "a", "a", "b"],
            "start_s": [3.0, 20.0, 40.0, 3.0],
            "end_s": [11.0, 30, 50, 9],
        }
    )
    detected = pd.DataFrame(
        {
            "log_id": ["a", "a", "a", "a", "b"],
            "start_s": [3.4, 20.2, 45.0, 60.0, 3.0],  # the third starts 5 s late
            "end_s": [11.2, 30.4, 50.0, 70.0, 9.0],
        }
    )
    result = sg.agreement(detected, planned, tolerance_s=1.0)
    assert (result["detected"], result["planned"], result["matched"]) == (5, 4, 3)
    assert result["precision_pct"] == pytest.approx(60.0)
    assert result["recall_pct"] == pytest.approx(75.0)
    assert result["f1_pct"] == pytest.approx(2 * 60 * 75 / (60 + 75))
    assert result["start_abs_median_s"] == pytest.approx(0.2)
    assert result["end_bias_s"] == pytest.approx(0.2)
    crossed = detected.assign(log_id="b")  # a log's lifts never match another log's
    assert sg.agreement(crossed, planned, 1.0)["matched"] == 1
    nothing = sg.agreement(detected.iloc[:0], planned, 1.0)
    assert nothing["matched"] == 0 and math.isnan(nothing["precision_pct"])
    assert nothing["recall_pct"] == 0.0
    pairs = sg.match_lifts(detected, planned, 1.0, "log_id")
    assert sorted(pairs.planned) == [0, 1, 3]
    with pytest.raises(ValueError, match="tolerance_s"):
        sg.agreement(detected, planned, 0.0)
    with pytest.raises(ValueError, match="log_id"):
        sg.agreement(detected.drop(columns="log_id"), planned, 1.0)


# --------------------------------------------------------------------------- properties


@st.composite
def sessions(draw: st.DrawFn) -> tuple[pd.DataFrame, list[tuple[float, float]]]:
    """A session of 0-3 lifts on the stop or at a carry height; planned (start, end) per lift."""
    carry = draw(st.booleans())
    base = STOP_RAD + (draw(st.floats(0.12, 0.24)) if carry else 0.0)
    rest_pa, lifted_pa = (CARRY_PA, 0.95 * CARRY_PA) if carry else (STOP_PA, LIFTED_PA)
    moves = [(draw(st.floats(2.0, 5.0)), base)]
    planned = []
    t = moves[0][0]
    for _ in range(draw(st.integers(0, 3))):
        start = t
        level = base
        for _ in range(draw(st.integers(1, 3))):  # holds, each reached up or down
            target = base + draw(st.floats(0.2, 0.9))
            speed = draw(st.floats(0.05, 0.3))
            duration = max(abs(target - level) / speed, 0.5)
            moves += [(duration, target), (draw(st.floats(2.0, 6.0)), target)]
            t += duration + moves[-1][0]
            level = target
        planned.append((start, t))
        lower_s = (level - base) / draw(st.floats(0.1, 0.3))
        moves += [(lower_s, base), (draw(st.floats(1.5, 5.0)), base)]
        t += lower_s + moves[-1][0]
    table = build(moves, start_rad=base, base_rad=base, rest_pa=rest_pa, lifted_pa=lifted_pa)
    return table, planned


@settings(max_examples=30, deadline=None)
@given(sessions())
def test_events_are_ordered_complete_and_the_planned_ones(session) -> None:
    table, planned = session
    lifts = sg.segment_lifts(table)
    assert lifts.lift.tolist() == list(range(len(lifts)))
    assert (lifts.start_s < lifts.end_s).all() and (lifts.end_s <= lifts.emitted_s).all()
    assert (lifts.end_s.to_numpy()[:-1] <= lifts.start_s.to_numpy()[1:]).all()
    assert lifts.complete.all()
    reference = pd.DataFrame(planned, columns=["start_s", "end_s"])
    result = sg.agreement(lifts, reference, tolerance_s=0.5, by=None)
    assert result["matched"] == len(planned) == len(lifts)


@settings(max_examples=15, deadline=None)
@given(sessions())
def test_batch_equals_streaming(session) -> None:
    table, _ = session
    pd.testing.assert_frame_equal(sg.segment_lifts(table), stream(table))


@settings(max_examples=15, deadline=None)
@given(sessions(), st.floats(-1.0, 1.0))
def test_a_constant_angle_offset_changes_nothing(session, offset) -> None:
    table, _ = session
    lifts = sg.segment_lifts(table)
    moved = sg.segment_lifts(table.assign(boom_angle_rad=table.boom_angle_rad + offset))
    assert len(moved) == len(lifts)
    np.testing.assert_allclose(moved[["start_s", "end_s"]], lifts[["start_s", "end_s"]], atol=0.05)
    np.testing.assert_allclose(moved.rise_rad, lifts.rise_rad, atol=1e-6)
