"""Lifts found in a decoded log from boom motion and head pressure alone (no truth, no calibration).

A weighing session is a sequence of **lifts**: the boom rests (on its lower end stop, or at a
carry height while driving), the operator raises it, holds it at one or more heights (moving
up or down between holds, with small corrections), then lowers it back to where it rested. A
lift's **weighing interval** runs from the start of the raise to the start of that final
lowering. ``LiftSegmenter`` finds lifts causally, one sample at a time with no look-ahead, as a
machine's controller would; ``segment_lifts`` runs the same state machine over a decoded table.

Method:

* **Angle**: the boom angle relative to the front frame (IMU boom angle minus body pitch, as
  ``lib.mechanics.frame_boom_angle_rad``: the cylinder moves the boom against the frame, so the
  body's pitch on a slope or on its tyres drops out), through a complementary filter with the
  frame rate of the two gyros (boom minus body pitch rate; ``fusion_tau_s``). An IMU's fused
  angle is tilted by linear acceleration (up to atan(a/g) for seconds: 0.26 rad of body pitch
  while braking in the simulated fleet) and upset after a lowering; a gyro is not, so the filter
  keeps the angle within about 0.05 rad of the truth in every scenario. (With two real IMUs
  much of the acceleration's tilt would cancel in the difference; the simulator's boom IMU
  misses the vehicle's acceleration along its axis, so there it does not.)
* **Rest level**: the median angle over ``rest_window_s`` up to the last sample at which the
  boom was *still* (within ``onset_rad`` of its low of the last ``onset_window_s``), taken when
  it leaves that low; the median shrugs off a dip (a bounce off the stop), and the same rule
  serves the lower stop and a carry height. The head pressure's rest level is taken alike.
* **Hysteresis**: a lift opens when the boom is ``open_rise_rad`` above its rest level and
  closes when it is back within ``close_rise_rad`` of it, or when a descent stops within
  ``settled_close_rad`` of it (a rest level misjudged by a few hundredths).
* **Start**: the last still sample before the rise, or earlier where a steady rise of head
  pressure of ``pressure_lead_min_s`` or longer was under way there: from the stop, with the
  boom suspension on, the pump first charges its accumulator (at low idle for up to about 6 s)
  before the boom lifts off, and the raise began when the pressure began to rise.
* **End**, tracked while streaming: the last sample at which the boom was within
  ``hold_band_rad`` of its current top. A descent that stops (no new low for ``settle_s``) or
  turns up again makes the current level the new top, so after a partial lowering and hold the
  final lowering is timed from the lower hold. When the boom is back at rest the lift is
  emitted, back-dated: ``end_s`` is that time, ``emitted_s`` when the machine knew.
* **Checks at the close**: a weighing interval shorter than ``min_lift_s`` is a bump or a lever
  tap, not a lift; and the lift cylinder must carry the boom: at least half of the interval's
  head-pressure samples must reach ``max(min_support_pressure_pa, support_pressure_ratio x rest
  pressure)``. On the stop the stop carries the boom and the head pressure is near tank
  pressure, so the floor rejects a bump or a pitch change of the body with the boom on its stop,
  which moves no oil (with the boom suspension on, its accumulator keeps pressure on the stop,
  and ``min_lift_s`` and the filtered angle are the guards); at a carry height the cylinder
  carries the boom already at rest and the pressure while lifted stays near the rest pressure
  (the linkage's moment arms change over the range: down to -13 % here), so the test there is
  only that it does not collapse (the bucket set down on something).
* **Log edges**: a log that starts with the boom up and lowers it ``open_rise_rad`` or more
  before any lift opened began inside a lift: that lift is emitted from the log's first sample
  when the boom has settled (``complete=False``; a partial lowering that holds is taken for the
  final one there, as nothing else tells them apart); so is a lift whose rise began within
  ``onset_window_s`` of the first sample (its rest was not seen). A lift still open at the end
  is closed there by ``finish`` (``complete=False``). NaN samples are missing: an angle gap up to
  ``max_gap_s`` is bridged by the gyros, and a missing sample opens, closes and moves nothing
  (a non-finite pressure is simply not counted).

The thresholds (``SegmenterSettings``, each with its reason) are angles of boom rotation and
machine-independent: every wheel loader's boom swings about 70 degrees (1.2 rad), and a load is
held well clear of the rest level (every hold of the simulated sessions is 0.15 rad or more
above it), while the filtered angle of a resting boom moves by up to 0.10 rad peak-to-peak
(95th percentile, braking; 0.07 driving: the boom suspension's bounce and the IMUs' residual
errors). The only pressure figures are physical orders of magnitude (tens of bar to carry a
boom, a few on its stop) and ratios. They were set from these figures and from decoded logs
looked at beside their plans, not searched for: the simulate stage measures the agreement with
the simulator's plan, and halving or doubling any one of them (where the settings stay valid,
``open_rise_rad`` below the lowest hold and the pressure ratio below 1) keeps precision and
recall over the whole fleet above 97 %. Without the gyros (``fusion_tau_s=0``) they fall to
about 30 % under hard acceleration and braking and 90 % while driving.

Known limits, measured there:

* Timing: the start lags the operator's first lever movement by the hydraulics' response and
  the ``onset_rad`` band (median about 0.45 s), the end lags the start of the lowering by the
  valve's response and ``hold_band_rad`` / lowering speed (about 0.35 s).
* A raise that barely lifts the boom (the smallest machine at low idle with the boom suspension
  on: the lever pulse ends while the accumulator charges) is seen only from the next rise above
  ``open_rise_rad``, so the lift starts late.
* A rest level taken during an IMU upset that the filter does not remove (long braking, bad
  road with the suspension off) can keep the boom from closing its lift: the next lifts merge
  into it, or it stays open to the log's end (``complete=False``).
* ``pitch_velocity_rad_s`` (the body gyro) is optional; without it the body's pitching, e.g.
  driving onto a slope, passes into the filtered angle for ``fusion_tau_s``, and on slopes
  about one lift in ten is missed or mistimed.
"""

from __future__ import annotations

import bisect
import math
import statistics
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pandas as pd

REQUIRED_COLUMNS = (
    "t_s",
    "boom_angle_rad",
    "pitch_angle_rad",
    "boom_velocity_rad_s",
    "positive_pressure_pa",
)
"""Decoded columns ``segment_lifts`` needs (``lib.decode``'s names)."""
BODY_RATE_COLUMN = "pitch_velocity_rad_s"
"""Read too where present: the body gyro, so that the filter sees the boom's frame rate."""

EVENT_COLUMNS = (
    "lift",
    "start_s",
    "end_s",
    "emitted_s",
    "complete",
    "peak_angle_rad",
    "rise_rad",
    "rest_angle_rad",
    "rest_pressure_pa",
    "lift_pressure_pa",
)
"""Columns of ``segment_lifts`` / ``events_table``: one row per ``LiftEvent``."""


@dataclass(frozen=True)
class SegmenterSettings:
    """Thresholds of ``LiftSegmenter`` (the module docstring gives the physical reasoning)."""

    fusion_tau_s: float = 10.0
    """Crossover of the complementary filter: the IMUs' frame angle is trusted for slower
    changes, the gyros' frame rate for faster ones. Longer than an acceleration, a braking or
    the IMU transient after a lowering (seconds); a constant gyro bias only offsets the angle
    (bias x tau, about 0.01 rad), which no threshold sees. 0 turns the filter off."""
    max_gap_s: float = 1.0
    """Angle gap bridged with the gyros alone; after a longer one the filter restarts at the
    IMU angle (integrated gyros drift without it)."""
    open_rise_rad: float = 0.12
    """Rise above the rest level that opens a lift: above the filtered angle's motion at rest
    (up to 0.10 rad peak-to-peak while braking, 95th percentile, around its median), below the
    lowest hold (0.15 rad above the rest level)."""
    close_rise_rad: float = 0.05
    """A lift closes when the boom is back within this of its rest level: well below the
    lowest hold, and the hysteresis (against ``open_rise_rad``) keeps a carry height's bounce
    (the boom suspension: about 1.5 degrees) from reopening it."""
    settled_close_rad: float = 0.08
    """A descent that stops within this of the rest level has reached the base (its level
    misjudged by a few hundredths: the filtered angle errs by up to 0.05 rad), while every hold
    is 0.15 rad or more above it."""
    onset_rad: float = 0.02
    """The boom is still while within this of its low of the last ``onset_window_s``: above
    the filtered angle's noise at rest (0.015 rad standard deviation at the 95th percentile,
    driving), 0.15-0.5 s of travel at raise speeds (0.04-0.15 rad/s)."""
    onset_window_s: float = 1.0
    """Memory of that low: the slowest raise (0.04 rad/s) leaves it by ``onset_rad`` within
    0.5 s, and a dip older than this (a bounce off the stop) no longer holds the start back."""
    rest_window_s: float = 2.0
    """Rest level and rest pressure: medians over this much rest before the boom left it,
    robust to a dip and spanning the boom suspension's 1.5 s period and the road's ripple."""
    hold_band_rad: float = 0.03
    """The boom is still at its top (holding) while within this of it: twice the filtered
    angle's noise at a hold (0.012 rad standard deviation at the 95th percentile), about
    0.1-0.3 s of lowering (0.1-0.3 rad/s)."""
    settle_s: float = 0.75
    """A descent that makes no new low (by ``hold_band_rad``) this long has stopped: a hold
    after a lowering lasts 2 s or more; a lowering at 0.08 rad/s or faster makes a new low
    every 0.4 s."""
    min_lift_s: float = 2.0
    """Shortest weighing interval: a lift raises, holds and lowers in 5 s or more; a bump or
    a lever tap lasts under a second (the boom suspension's half period is 0.75 s)."""
    min_support_pressure_pa: float = 1.0e6
    """Head pressure of a boom carried by its cylinder: tens of bar (the lightest empty
    boom here needs 30 bar), against a few bar on the end stop with the boom suspension off;
    10 bar splits the two. (With it on, its accumulator keeps pressure on the stop, and only
    ``min_lift_s`` and the filtered angle stand between a bump and a lift.)"""
    support_pressure_ratio: float = 0.7
    """At a carry height, the pressure while lifted stays within -13 % of the rest pressure
    (linkage geometry, friction): 0.7 leaves room for both and for the ripple of driving."""
    pressure_band_pa: float = 2.0e5
    """A head-pressure rise is steady while it never falls this far below its running max:
    ten times the transducer's noise (0.2 bar); the ripple of driving (tens of bar) breaks it."""
    pressure_lead_min_s: float = 1.0
    """A steady rise of head pressure at least this long, ending where the boom starts to move,
    is the raise starting before the boom moves (the boom suspension's accumulator charging):
    longer than the suspension's half period (0.75 s), so its oscillation never qualifies."""
    pressure_lead_max_s: float = 10.0
    """Longest such lead: the accumulator charging at low idle before the boom lifts off its
    stop takes up to about 6 s in the simulated fleet."""

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"SegmenterSettings.{name} must be a finite number >= 0")
        if not 0 < self.onset_rad < self.close_rise_rad <= self.settled_close_rad:
            raise ValueError(
                "SegmenterSettings needs 0 < onset_rad < close_rise_rad <= settled_close_rad"
            )
        if self.settled_close_rad >= self.open_rise_rad:
            raise ValueError("SegmenterSettings needs settled_close_rad < open_rise_rad")
        for name in ("hold_band_rad", "settle_s", "onset_window_s", "rest_window_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"SegmenterSettings.{name} must be > 0")


@dataclass(frozen=True)
class LiftEvent:
    """One lift: its weighing interval (``start_s`` to ``end_s``, the start of the final
    lowering), when the segmenter knew it (``emitted_s``) and what it measured."""

    lift: int  # 0-based, in the order emitted
    start_s: float
    end_s: float
    emitted_s: float
    complete: bool  # False: its rest before it not seen (log start), or open at the log's end
    peak_angle_rad: float  # highest frame angle in the lift
    rise_rad: float  # peak above the rest level
    rest_angle_rad: float  # rest level (frame angle) the lift rose from, or settled at
    rest_pressure_pa: float  # median head pressure at rest before it (NaN: unknown)
    lift_pressure_pa: float  # median head pressure over the weighing interval


class LiftSegmenter:
    """Causal lift segmentation, one sample at a time (no look-ahead): ``step`` per sample,
    ``finish`` at the log's end; events may be back-dated (``LiftEvent.emitted_s``).

    ``in_lift`` tells whether a lift is open now, ``phase`` the state, ``rejected`` how many
    opened lifts the checks at the close dropped (too short, or no pressure to carry them)."""

    def __init__(self, settings: SegmenterSettings | None = None) -> None:
        self.settings = settings or SegmenterSettings()
        self.reset()

    def reset(self) -> None:
        """Forget everything: a new log starts (lift numbers start again at 0)."""
        self._phase = "start"
        self._n_lifts = 0
        self.rejected = 0  # lifts opened and dropped at the close (too short, no pressure)
        self._t_last = -math.inf
        self._fused = math.nan  # the filtered frame angle
        self._t_fused = math.nan
        self._t_angle = math.nan  # time of the last finite frame angle
        self._first_t = math.nan
        self._first_max = -math.inf  # highest angle since the log started (phase "start")
        self._first_top_t = math.nan  # last time within hold_band_rad of it
        self._clear_rest()
        self._clear_lift()

    def _clear_rest(self) -> None:
        self._window: deque[tuple[float, float, float]] = deque()  # (t, angle, pressure)
        self._lows: deque[tuple[float, float]] = deque()  # increasing angles: trailing min
        self._still = False
        self._onset_t = math.nan
        self._ref_angle = math.nan  # rest level, set when the boom leaves it
        self._ref_pressure = math.nan
        self._p_lows: deque[tuple[float, float]] = deque()  # trailing min of the pressure
        self._rise_foot_t = math.nan  # the current steady pressure rise started here
        self._rise_max_p = math.nan
        self._onset_foot_t = math.nan  # ... as it was at the last still sample

    def _clear_lift(self) -> None:
        self._start_t = math.nan
        self._rest_level = math.nan  # NaN: the lift was open when the log started
        self._rest_pressure = math.nan
        self._required_pa = self.settings.min_support_pressure_pa
        self._peak = -math.inf
        self._top = self._low_min = self._low_anchor = -math.inf
        self._top_t = self._low_t = math.nan
        self._p_t: list[float] = []  # times of the lift's finite pressures
        self._p_v: list[float] = []
        self._p_ok: list[int] = [0]  # cumulative count of pressures >= required

    @property
    def phase(self) -> str:
        """``start`` (nothing known yet), ``rest``, ``lift`` (open) or ``done`` (finished)."""
        return self._phase

    @property
    def in_lift(self) -> bool:
        """True while a lift is open and, so far, passes the duration and pressure checks."""
        if self._phase != "lift":
            return False
        n = len(self._p_v)
        long_enough = self._t_last - self._start_t >= self.settings.min_lift_s
        return long_enough and n > 0 and 2 * self._p_ok[-1] >= n

    def step(
        self,
        t_s: float,
        boom_frame_angle_rad: float,
        boom_velocity_rad_s: float,
        positive_pressure_pa: float,
        pitch_velocity_rad_s: float = 0.0,
    ) -> LiftEvent | None:
        """Consume one sample; the lift completed by it, if any (back-dated, see the class).

        The boom's rate relative to the frame is ``boom_velocity_rad_s - pitch_velocity_rad_s``
        (boom and body gyros); without the body's rate (the default 0) the body's pitching,
        e.g. driving onto a slope, passes into the filtered angle for ``fusion_tau_s``."""
        t = float(t_s)
        if self._phase == "done":
            raise RuntimeError("finish() was called: reset() before streaming another log")
        if not math.isfinite(t) or t <= self._t_last:
            raise ValueError(f"t_s must increase from sample to sample (got {t_s!r})")
        self._t_last = t
        rate = float(boom_velocity_rad_s) - float(pitch_velocity_rad_s)
        a = self._fuse(t, float(boom_frame_angle_rad), rate)
        p = float(positive_pressure_pa)
        if self._phase == "lift":
            self._add_pressure(t, p)
            return self._lift_step(t, a) if math.isfinite(a) else None
        if math.isfinite(p):
            self._track_pressure(t, p)
        return self._rest_step(t, a, p) if math.isfinite(a) else None

    def finish(self, t_s: float) -> LiftEvent | None:
        """The log has ended at ``t_s``: a lift still open is closed there (``complete=False``)
        if it passes the checks; afterwards ``step`` refuses samples until ``reset``."""
        t = float(t_s)
        if math.isfinite(self._t_last) and t < self._t_last:
            raise ValueError(f"finish at t_s {t_s!r} before the last sample {self._t_last!r}")
        event = None
        if self._phase == "lift":
            event = self._close(t, t, False, self._rest_level)
        self._phase = "done"
        return event

    # ------------------------------------------------------------------ internals

    def _fuse(self, t: float, angle: float, rate: float) -> float:
        """Complementary filter: frame angle (IMUs, slow) with frame rate (gyros, fast); NaN
        where the angle is missing (the rate alone carries the state over short gaps)."""
        s = self.settings
        if s.fusion_tau_s <= 0:
            return angle
        if math.isfinite(self._fused):
            dt = t - self._t_fused
            if math.isfinite(rate):
                self._fused += rate * dt
            if math.isfinite(angle):
                k = s.fusion_tau_s / (s.fusion_tau_s + dt)
                self._fused = k * self._fused + (1.0 - k) * angle
            elif t - self._t_angle > s.max_gap_s:
                self._fused = math.nan  # too long on the gyros alone: restart at the IMU angle
        if math.isnan(self._fused) and math.isfinite(angle):
            self._fused = angle
        self._t_fused = t
        if math.isfinite(angle):
            self._t_angle = t
            return self._fused
        return math.nan

    def _track_pressure(self, t: float, p: float) -> None:
        """The foot of the current steady rise of head pressure: the last sample at which the
        pressure was within ``pressure_band_pa`` of its low of the last ``onset_window_s``, or
        fell that far below the rise's max (a ripple, not a rise)."""
        s = self.settings
        lows = self._p_lows
        while lows and lows[-1][1] >= p:
            lows.pop()
        lows.append((t, p))
        while lows[0][0] < t - s.onset_window_s:
            lows.popleft()
        if p <= lows[0][1] + s.pressure_band_pa or p < self._rise_max_p - s.pressure_band_pa:
            self._rise_foot_t, self._rise_max_p = t, p
        else:
            self._rise_max_p = max(self._rise_max_p, p)

    def _rest_step(self, t: float, a: float, p: float) -> LiftEvent | None:
        s = self.settings
        if math.isnan(self._first_t):
            self._first_t = t
        while self._lows and self._lows[-1][1] >= a:
            self._lows.pop()
        self._lows.append((t, a))
        while self._lows[0][0] < t - s.onset_window_s:
            self._lows.popleft()
        self._window.append((t, a, p))
        while self._window[0][0] < t - s.rest_window_s:
            self._window.popleft()
        if a <= self._lows[0][1] + s.onset_rad:  # still, at its recent low
            self._onset_t = t
            self._onset_foot_t = self._rise_foot_t
            self._still = True
        else:
            if self._still:  # the boom has just left its recent low: that was its rest level
                self._freeze()
            if a >= self._ref_angle + s.open_rise_rad:
                self._open(t, a, self._start_time(), self._ref_angle)
                return None
        if self._phase == "start":
            self._first_max = max(self._first_max, a)
            if a >= self._first_max - s.hold_band_rad:
                self._first_top_t = t
            if a <= self._first_max - s.open_rise_rad:  # the log began inside a lift
                self._open(t, a, self._first_t, math.nan)
                self._peak = self._top = self._first_max
                self._top_t = self._first_top_t
                return self._lift_step(t, a)
        return None

    def _freeze(self) -> None:
        """Rest level and pressure: medians over the window up to the last still sample."""
        self._still = False
        angles = [x for tp, x, _ in self._window if tp <= self._onset_t]
        pressures = [v for tp, _, v in self._window if tp <= self._onset_t and math.isfinite(v)]
        self._ref_angle = statistics.median(angles) if angles else math.nan
        self._ref_pressure = statistics.median(pressures) if pressures else math.nan

    def _start_time(self) -> float:
        """The raise's start: the last still sample, or the foot of a steady rise of head
        pressure that was under way there (the raise began before the boom moved)."""
        s = self.settings
        start = self._onset_t
        lead = start - self._onset_foot_t
        if s.pressure_lead_min_s <= lead <= s.pressure_lead_max_s:
            start = self._onset_foot_t
        return start

    def _open(self, t: float, a: float, start_t: float, rest_level: float) -> None:
        s = self.settings
        window = list(self._window)
        rest_pressure = self._ref_pressure if math.isfinite(rest_level) else math.nan
        self._clear_lift()
        self._clear_rest()
        self._phase = "lift"
        self._start_t = start_t
        self._rest_level = rest_level
        if math.isfinite(rest_pressure):
            self._rest_pressure = rest_pressure
            self._required_pa = max(
                s.min_support_pressure_pa, s.support_pressure_ratio * rest_pressure
            )
        for tp, _, v in window:
            if tp >= start_t:
                self._add_pressure(tp, v)
        self._peak = a
        self._top = self._low_min = self._low_anchor = a
        self._top_t = self._low_t = t

    def _add_pressure(self, t: float, p: float) -> None:
        if math.isfinite(p):
            self._p_t.append(t)
            self._p_v.append(p)
            self._p_ok.append(self._p_ok[-1] + (p >= self._required_pa))

    def _lift_step(self, t: float, a: float) -> LiftEvent | None:
        s = self.settings
        self._peak = max(self._peak, a)
        rest_known = math.isfinite(self._rest_level)
        if rest_known and a <= self._rest_level + s.close_rise_rad:
            return self._close(self._top_t, t, True, self._rest_level)
        if a >= self._top - s.hold_band_rad:  # holding at (or rising past) the top
            self._top = max(self._top, a)
            self._top_t = t
            self._low_min = self._low_anchor = a
            self._low_t = t
            return None
        self._low_min = min(self._low_min, a)
        if a < self._low_anchor - s.hold_band_rad:  # still going down
            self._low_anchor, self._low_t = a, t
        turned_up = a > self._low_min + s.hold_band_rad
        if turned_up or t - self._low_t >= s.settle_s:  # the descent has ended here
            if rest_known and a <= self._rest_level + s.settled_close_rad:
                return self._close(self._top_t, t, True, self._rest_level)
            if not rest_known and a <= self._peak - s.open_rise_rad:
                return self._close(self._top_t, t, False, a)
            self._top = self._low_min = self._low_anchor = a
            self._top_t = self._low_t = t
        return None

    def _close(self, end_t: float, t: float, complete: bool, rest_angle: float) -> LiftEvent | None:
        """End the open lift at ``end_t`` (known at ``t``); emit it if it passes the checks."""
        s = self.settings
        start_t = self._start_t
        i = bisect.bisect_right(self._p_t, end_t)
        ok = self._p_ok[i]
        event = None
        if end_t - start_t >= s.min_lift_s and i > 0 and 2 * ok >= i:
            event = LiftEvent(
                lift=self._n_lifts,
                start_s=float(start_t),
                end_s=float(end_t),
                emitted_s=float(t),
                complete=bool(
                    complete
                    and math.isfinite(self._rest_level)
                    and start_t - self._first_t >= s.onset_window_s
                ),
                peak_angle_rad=float(self._peak),
                rise_rad=float(self._peak - rest_angle),
                rest_angle_rad=float(rest_angle),
                rest_pressure_pa=float(self._rest_pressure),
                lift_pressure_pa=float(np.median(self._p_v[:i])),
            )
            self._n_lifts += 1
        else:
            self.rejected += 1
        self._clear_lift()
        self._clear_rest()
        self._phase = "rest"
        return event


# --------------------------------------------------------------------------- batch


def _check_columns(table: pd.DataFrame, columns: Sequence[str]) -> None:
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise ValueError(
            f"the table lacks column(s) {missing} (lift segmentation reads {list(columns)})"
        )


def frame_boom_angle_rad(table: pd.DataFrame) -> np.ndarray:
    """Boom angle relative to the front frame (IMU boom angle minus body pitch), rad: as
    ``lib.mechanics.frame_boom_angle_rad``, without importing the model stack."""
    _check_columns(table, ("boom_angle_rad", "pitch_angle_rad"))
    return (table["boom_angle_rad"] - table["pitch_angle_rad"]).to_numpy(float)


def events_table(events: Iterable[LiftEvent]) -> pd.DataFrame:
    """Lift events as a table with ``EVENT_COLUMNS`` (typed, also when there are none)."""
    rows = [asdict(e) for e in events]
    table = pd.DataFrame(rows, columns=list(EVENT_COLUMNS))
    types = {c: "float64" for c in EVENT_COLUMNS}
    types.update(lift="int64", complete="bool")
    return table.astype(types)


def segment_lifts(table: pd.DataFrame, settings: SegmenterSettings | None = None) -> pd.DataFrame:
    """Every lift of one decoded log (``EVENT_COLUMNS``), by running ``LiftSegmenter`` over its
    samples in order and finishing at the last one: the same events as streaming it.

    Reads ``REQUIRED_COLUMNS`` and, where the table has it, ``BODY_RATE_COLUMN``."""
    _check_columns(table, REQUIRED_COLUMNS)
    segmenter = LiftSegmenter(settings)
    t = table["t_s"].to_numpy(float)
    angle = frame_boom_angle_rad(table)
    velocity = table["boom_velocity_rad_s"].to_numpy(float)
    pressure = table["positive_pressure_pa"].to_numpy(float)
    if BODY_RATE_COLUMN in table.columns:
        body = table[BODY_RATE_COLUMN].to_numpy(float)
    else:
        body = np.zeros_like(t)
    events = []
    columns = (t, angle, velocity, pressure, body)
    for sample in zip(*(c.tolist() for c in columns), strict=True):
        event = segmenter.step(*sample)
        if event is not None:
            events.append(event)
    if t.size:
        last = segmenter.finish(float(t[-1]))
        if last is not None:
            events.append(last)
    return events_table(events)


def lift_mask(table: pd.DataFrame, lifts: pd.DataFrame) -> np.ndarray:
    """Per sample of ``table``, True inside a lift's weighing interval (``start_s <= t_s <=
    end_s``): the samples a scale would weigh."""
    _check_columns(table, ("t_s",))
    missing = [c for c in ("start_s", "end_s") if c not in lifts.columns]
    if missing:
        raise ValueError(f"the lifts table lacks column(s) {missing}")
    t = table["t_s"].to_numpy(float)
    mask = np.zeros(t.shape, dtype=bool)
    starts, ends = lifts["start_s"].to_numpy(float), lifts["end_s"].to_numpy(float)
    for start, end in zip(starts, ends, strict=True):
        mask[np.searchsorted(t, start, "left") : np.searchsorted(t, end, "right")] = True
    return mask


# --------------------------------------------------------------------------- agreement


def match_lifts(
    detected: pd.DataFrame, planned: pd.DataFrame, tolerance_s: float, by: str | None = None
) -> pd.DataFrame:
    """One-to-one pairs of detected and planned lifts whose starts and ends both lie within
    ``tolerance_s`` (within the same ``by`` group, e.g. ``log_id``), matched greedily, the
    closest pairs (smallest |start error| + |end error|) first.

    Rows: ``detected`` and ``planned`` (their index labels), ``start_error_s`` and
    ``end_error_s`` (detected minus planned)."""
    if not math.isfinite(tolerance_s) or tolerance_s <= 0:
        raise ValueError(f"tolerance_s must be a positive number, not {tolerance_s!r}")
    for name, frame in (("detected", detected), ("planned", planned)):
        need = ["start_s", "end_s", *([by] if by else [])]
        missing = [c for c in need if c not in frame.columns]
        if missing:
            raise ValueError(f"the {name} table lacks column(s) {missing}")
        if not frame.index.is_unique:
            raise ValueError(f"the {name} table's index must be unique (pairs name its labels)")
    pairs: list[tuple[float, Any, Any, float, float]] = []
    groups = detected.groupby(by, sort=False) if by else [(None, detected)]
    for key, found in groups:
        plan = planned[planned[by] == key] if by else planned
        if plan.empty or found.empty:
            continue
        d_start = found["start_s"].to_numpy(float)[:, None] - plan["start_s"].to_numpy(float)
        d_end = found["end_s"].to_numpy(float)[:, None] - plan["end_s"].to_numpy(float)
        close = (np.abs(d_start) <= tolerance_s) & (np.abs(d_end) <= tolerance_s)
        for i, j in zip(*np.nonzero(close), strict=True):
            cost = abs(d_start[i, j]) + abs(d_end[i, j])
            pairs.append((cost, found.index[i], plan.index[j], d_start[i, j], d_end[i, j]))
    pairs.sort(key=lambda p: p[0])
    used_d: set[Any] = set()
    used_p: set[Any] = set()
    rows = []
    for _, i, j, ds, de in pairs:
        if i in used_d or j in used_p:
            continue
        used_d.add(i)
        used_p.add(j)
        rows.append({"detected": i, "planned": j, "start_error_s": ds, "end_error_s": de})
    return pd.DataFrame(rows, columns=["detected", "planned", "start_error_s", "end_error_s"])


def agreement(
    detected: pd.DataFrame, planned: pd.DataFrame, tolerance_s: float, by: str | None = "log_id"
) -> dict[str, float]:
    """How well detected lifts agree with the planned (reference) ones: counts, precision and
    recall (%, of one-to-one matches: ``match_lifts``) and their harmonic mean ``f1_pct``, the
    median and 95th percentile of the matched pairs' absolute start and end errors (s), and their
    signed medians (the bias).

    ``by``: the column that names a log in both tables (``None``: one log); matches never
    cross logs. Undefined figures (nothing detected, planned or matched) are NaN."""
    if by is not None and (detected.empty or planned.empty):
        by = None  # nothing can match; an empty table need not name its logs
    pairs = match_lifts(detected, planned, tolerance_s, by)
    n_det, n_plan, n_match = len(detected), len(planned), len(pairs)
    start = pairs["start_error_s"].to_numpy(float)
    end = pairs["end_error_s"].to_numpy(float)

    def pct(x: np.ndarray, q: float) -> float:
        return float(np.percentile(np.abs(x), q)) if x.size else math.nan

    return {
        "detected": n_det,
        "planned": n_plan,
        "matched": n_match,
        "precision_pct": 100.0 * n_match / n_det if n_det else math.nan,
        "recall_pct": 100.0 * n_match / n_plan if n_plan else math.nan,
        "f1_pct": 200.0 * n_match / (n_det + n_plan) if n_det + n_plan else math.nan,
        "start_abs_median_s": pct(start, 50),
        "start_abs_p95_s": pct(start, 95),
        "end_abs_median_s": pct(end, 50),
        "end_abs_p95_s": pct(end, 95),
        "start_bias_s": float(np.median(start)) if start.size else math.nan,
        "end_bias_s": float(np.median(end)) if end.size else math.nan,
    }
