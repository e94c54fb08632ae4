"""The simulator's fast paths give the same numbers, bit for bit, as the plain code they replace.

Each test holds the plain version (a Python loop, the full-array expression) as a reference and
compares with ``==`` / ``array_equal``: the simulate stage's outputs must not change by a bit.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from lib import bus
from lib.sim import dynamics, operator, scenarios, sensors
from lib.sim import encoding as enc
from lib.sim.fleet import Machine, get_machine
from lib.sim.signals import ease, time_axis, uniform

# --------------------------------------------------------------------------- planning


@pytest.fixture(scope="module")
def rates() -> dict[tuple[str, float], dynamics.LiftRates]:
    """Lift rates of a small, a mid-size and the largest machine, empty and loaded."""
    out = {}
    for name in ("L60H", "L120H", "L350H"):
        m = get_machine(name)
        for payload in (0.0, m.rated_payload_kg):
            out[name, payload] = dynamics.lift_rates(m, payload)
    return out


@settings(max_examples=300, deadline=None)
@given(
    start=st.floats(-0.2, 1.2),
    end=st.floats(-0.2, 1.2),
    rpm_fraction=st.floats(0.2, 1.0),
    which=st.integers(0, 5),
)
def test_move_area_equals_the_lift_rates_loop(
    rates: dict, start: float, end: float, rpm_fraction: float, which: int
) -> None:
    r = list(rates.values())[which]
    assert operator.move_area_s(r, start, end, rpm_fraction) == r.move_area_s(
        start, end, rpm_fraction
    )


def test_planning_lift_rates_is_computed_once_per_machine_and_payload() -> None:
    m = get_machine("L90H")
    first = scenarios.planning_lift_rates(m, 1234.0)
    assert scenarios.planning_lift_rates(m, 1234.0) is first
    assert scenarios.planning_lift_rates(get_machine("L90H"), 1234) is first  # equal key
    fresh = dynamics.lift_rates(m, 1234.0)
    for f in dataclasses.fields(fresh):
        assert np.array_equal(getattr(first, f.name), getattr(fresh, f.name))
    assert scenarios.planning_lift_rates(m, 0.0) is not first


def test_planning_lift_rates_of_an_unhashable_machine_is_computed_each_time() -> None:
    class Unhashable(Machine):
        __hash__ = None  # type: ignore[assignment]

    m = get_machine("L60H")
    odd = Unhashable(**{f.name: getattr(m, f.name) for f in dataclasses.fields(m)})
    a, b = scenarios.planning_lift_rates(odd, 500.0), scenarios.planning_lift_rates(odd, 500.0)
    assert a is not b
    assert np.array_equal(a.raise_per_s, dynamics.lift_rates(m, 500.0).raise_per_s)


@settings(max_examples=200, deadline=None)
@given(
    lo=st.floats(-3.0, 2.0),
    span=st.floats(0.0, 4.0),
    n=st.integers(1, 300),
    exact=st.booleans(),
)
def test_ramp_step_equals_ease(lo: float, span: float, n: int, exact: bool) -> None:
    x = np.linspace(lo, lo + span, n)
    if exact:  # the ramp's ends hit exactly
        x = np.sort(np.concatenate([x, [0.0, 0.0, 1.0, 1.0, -0.0]]))
    assert np.array_equal(operator._ramp_step(x), ease(x))


def _bucket_tilt_reference(
    schedule: list, n: int, fs_hz: float, rng: np.random.Generator, base_rad: float
) -> np.ndarray:
    """``bucket_tilt`` as first written: the cosine over the whole session per adjustment."""
    t = time_axis(n, fs_hz)
    tilt = np.full(n, float(base_rad))
    current = 0.0
    for seg in schedule:
        if seg.kind not in ("raise", "hold") or rng.random() >= 0.3:
            continue
        new = uniform(rng, (-0.04, 0.06))
        ramp = uniform(rng, (0.4, 1.0))
        start = seg.start_s + uniform(rng, (0.0, 0.5)) * max(0.0, seg.duration_s - ramp)
        tilt += (new - current) * ease((t - start) / ramp)
        current = new
    return tilt


@pytest.mark.parametrize("seed", range(4))
def test_bucket_tilt_equals_the_full_array_version(seed: int) -> None:
    m = get_machine("L120H")
    policy = lambda i: (float(m.low_idle_rpm), float(m.high_idle_rpm))  # noqa: E731
    schedule = operator.lift_schedule(m, 90.0, np.random.default_rng(seed), policy)
    n = int(90.0 * 100.0)
    fast = operator.bucket_tilt(schedule, n, 100.0, np.random.default_rng(seed), base_rad=0.1)
    ref = _bucket_tilt_reference(schedule, n, 100.0, np.random.default_rng(seed), 0.1)
    assert np.array_equal(fast, ref)


# --------------------------------------------------------------------------- sensors


def _play_reference(x: np.ndarray, width: float) -> np.ndarray:
    """The play operator as a Python loop (the original implementation)."""
    if width <= 0.0 or x.size == 0:
        return x.copy()
    h = 0.5 * width
    y = np.empty_like(x)
    prev = float(x[0])
    for i, xi in enumerate(x.tolist()):
        if xi > prev + h:
            prev = xi - h
        elif xi < prev - h:
            prev = xi + h
        y[i] = prev
    return y


@settings(max_examples=200, deadline=None)
@given(
    x=hnp.arrays(
        st.sampled_from([np.float64, np.float32]),
        st.integers(0, 200),
        elements=st.floats(-1e6, 1e6, width=32),
    ),
    width=st.floats(-1.0, 1e5),
)
def test_play_hysteresis_equals_the_python_loop(x: np.ndarray, width: float) -> None:
    fast, ref = sensors.play_hysteresis(x, width), _play_reference(x, width)
    assert fast.dtype == ref.dtype
    assert np.array_equal(fast, ref)


def test_play_hysteresis_on_a_random_walk() -> None:
    x = np.cumsum(np.random.default_rng(3).standard_normal(20_000)) * 1e4
    assert np.array_equal(sensors.play_hysteresis(x, 8e3), _play_reference(x, 8e3))


@pytest.mark.parametrize("std", [0.0, 0.003])
def test_ornstein_uhlenbeck_equals_the_expression(std: float) -> None:
    from scipy.signal import lfilter

    fast = sensors.ornstein_uhlenbeck(np.random.default_rng(5), 5000, 0.004, std, 300.0)
    rng = np.random.default_rng(5)
    if std == 0.0:
        ref = np.zeros(5000)
    else:
        rho = float(np.exp(-0.004 / 300.0))
        e = rng.standard_normal(5000) * std * np.sqrt(1.0 - rho * rho)
        ref, _ = lfilter([1.0], [1.0, -rho], e, zi=[rho * rng.normal(0.0, std)])
    assert np.array_equal(fast, ref)


def test_grid_memoises_gradients_and_the_suite_does_not_depend_on_sharing_it() -> None:
    t = np.arange(0.0, 20.0, 1.0 / 250.0)
    truth = {
        "t_s": t,
        "boom_angle_abs_rad": 0.3 * np.sin(0.5 * t),
        "bucket_angle_abs_rad": 0.1 * np.sin(0.7 * t),
        "body_pitch_rad": 0.01 * np.sin(3.0 * t),
        "body_roll_rad": 0.02 * np.cos(2.0 * t),
        "head_sensor_pressure_pa": 8e6 + 1e6 * np.sin(5 * t),
        "rod_sensor_pressure_pa": np.full_like(t, 5e5),
        "engine_speed_rpm": np.full_like(t, 1200.0),
    }
    grid = sensors._Grid.of(truth)
    assert grid.dt == float(np.median(np.diff(t)))
    g = grid.gradient(truth, "body_roll_rad")
    assert grid.gradient(truth, "body_roll_rad") is g
    assert np.array_equal(g, np.gradient(truth["body_roll_rad"], t))
    suite = sensors.SensorSuite()
    state = suite.draw_states(7)[sensors.BOOM_IMU]
    mount = sensors.IMU_MOUNTS[sensors.BOOM_IMU]
    shared = sensors.simulate_imu(
        truth, mount, state, suite.config.imu, np.random.default_rng(1), grid=grid
    )
    alone = sensors.simulate_imu(truth, mount, state, suite.config.imu, np.random.default_rng(1))
    assert np.array_equal(shared[0], alone[0])
    for kind, signals in shared[1].items():
        for name, values in signals.items():
            assert np.array_equal(values, alone[1][kind][name]), (kind, name)


# --------------------------------------------------------------------------- encoding


def _encode_payload_reference(message, signals: dict, n: int) -> np.ndarray:  # noqa: ANN001
    """``encode_payload`` as first written (whole-array expressions)."""
    word = np.full(n, np.uint64(0xFFFFFFFFFFFFFFFF), dtype=np.uint64)
    for sig in message.signals:
        phys = signals.get(sig.name)
        if phys is None:
            raw = np.full(n, bus.raw_not_available(sig.length), dtype=np.uint64)
        else:
            x = np.broadcast_to(np.asarray(phys, dtype=float), (n,))
            r = np.rint((x - float(sig.offset)) / float(sig.scale))
            r = np.clip(r, 0.0, float(bus.raw_max_valid(sig.length)))
            r = np.where(np.isnan(x), float(bus.raw_not_available(sig.length)), r)
            raw = r.astype(np.uint64)
        mask = np.uint64(((1 << sig.length) - 1) << sig.start)
        word = (word & ~mask) | (raw << np.uint64(sig.start))
    return word.astype("<u8").view(np.uint8).reshape(n, 8)


DB = enc.build_database()


@settings(max_examples=100, deadline=None)
@given(
    which=st.integers(0, len(DB.messages) - 1),
    n=st.integers(1, 50),
    seed=st.integers(0, 2**32 - 1),
    drop=st.floats(0.0, 1.0),
)
def test_encode_payload_equals_the_expression(which: int, n: int, seed: int, drop: float) -> None:
    msg = DB.messages[which]
    rng = np.random.default_rng(seed)
    signals = {}
    for sig in msg.signals:
        if rng.random() < drop:
            continue  # absent: not available
        span = float(sig.scale) * 2.0**sig.length
        x = float(sig.offset) + rng.uniform(-0.2 * span, 1.2 * span, n)
        x[rng.random(n) < 0.1] = np.nan
        signals[sig.name] = x if rng.random() < 0.8 else float(x[0])  # scalars broadcast
    assert np.array_equal(
        enc.encode_payload(msg, signals, n), _encode_payload_reference(msg, signals, n)
    )


# --------------------------------------------------------------------------- candump text


def _candump_reference(frames: bus.Frames, channel: str, direction: str | None) -> bytes:
    """One line at a time with string formatting (python-can's layout, times clamped)."""
    out, latest = [], -1
    for ts, cid, data in zip(
        frames.timestamp_us.tolist(), frames.can_id.tolist(), frames.data, strict=True
    ):
        latest = max(latest, ts)
        sec, usec = divmod(latest, 1_000_000)
        tail = f" {direction}" if direction else ""
        out.append(f"({sec}.{usec:06d}) {channel} {cid:08X}#{bytes(data).hex().upper()}{tail}\n")
    return "".join(out).encode()


@st.composite
def frame_blocks(draw: st.DrawFn) -> bus.Frames:
    """Frames with any timestamps (ordered or not, any digit count), ids and payloads."""
    n = draw(st.integers(1, 60))
    top = draw(st.sampled_from([10, 10**6, 10**7, 10**12, 10**13, 2 * 10**15]))
    ts = np.array(draw(st.lists(st.integers(0, top), min_size=n, max_size=n)), dtype=np.int64)
    if draw(st.booleans()):
        ts = np.sort(ts)
    ids = np.array(draw(st.lists(st.integers(0, 0x1FFFFFFF), min_size=n, max_size=n)), np.uint32)
    data = np.frombuffer(draw(st.binary(min_size=8 * n, max_size=8 * n)), np.uint8).reshape(n, 8)
    return bus.Frames(ts, ids, data.copy())


@settings(max_examples=300, deadline=None)
@given(
    frames=frame_blocks(),
    channel=st.sampled_from(["can0", "vcan12", "x", "kanal-ä"]),
    direction=st.sampled_from([None, "R", "T"]),
)
def test_format_candump_equals_line_by_line_formatting(
    frames: bus.Frames, channel: str, direction: str | None
) -> None:
    text = bus.format_candump(frames, channel, direction)
    assert text == _candump_reference(frames, channel, direction)
    assert bus._candump_text(frames, channel, direction).tobytes() == text


def test_format_candump_rejects_what_it_cannot_write() -> None:
    ok = bus.Frames(np.array([5], np.int64), np.array([1], np.uint32), np.zeros((1, 8), np.uint8))
    assert bus.format_candump(bus.Frames.empty()) == b""
    with pytest.raises(ValueError, match="29-bit"):
        bus.format_candump(bus.Frames(ok.timestamp_us, ok.can_id, ok.data, np.array([False])))
    with pytest.raises(ValueError, match="epoch"):
        bus.format_candump(bus.Frames(np.array([-1], np.int64), ok.can_id, ok.data))
    with pytest.raises(ValueError, match="8-byte"):
        bus.format_candump(bus.Frames(ok.timestamp_us, ok.can_id, np.zeros((1, 4), np.uint8)))
