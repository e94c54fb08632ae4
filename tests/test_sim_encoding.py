"""CAN layer: J1939 ids, DBC, encoder round trips, bus timing, log writers and readers."""

from __future__ import annotations

import gzip
from pathlib import Path

import can as pycan
import cantools
import numpy as np
import pytest
from _mapping import params_signal_mapping
from hypothesis import given, settings
from hypothesis import strategies as st

from lib import bus
from lib import decode as dec
from lib.sim import encoding as enc
from lib.sim import sensors as sens

DB = enc.build_database()
SIGNALS = [(m.name, s.name) for m in DB.messages for s in m.signals]


def short_session(duration_s: float = 3.0, seed: int = 1, loss: float = 0.0) -> sens.SuiteOutput:
    """A few seconds of a moving machine (synthetic truth at 500 Hz)."""
    t = np.arange(0.0, duration_s, 1 / 500)
    w = 2 * np.pi * 0.8
    truth = {
        "t_s": t,
        "boom_angle_abs_rad": -0.3 + 0.4 * np.sin(w * t),
        "boom_imu_accel_tangential_m_s2": -1.2 * np.sin(w * t),
        "bucket_angle_abs_rad": 0.2 * np.cos(w * t),
        "body_pitch_rad": 0.02 * np.sin(2 * w * t),
        "body_pitch_rate_rad_s": 0.04 * w * np.cos(2 * w * t),
        "body_roll_rad": np.full(t.size, 0.01),
        "body_accel_x_m_s2": 0.5 * np.sin(0.3 * t),
        "body_accel_z_m_s2": np.zeros(t.size),
        "head_sensor_pressure_pa": 9e6 + 1e6 * np.sin(w * t),
        "rod_sensor_pressure_pa": np.full(t.size, 4e5),
        "engine_speed_rpm": 900 + 600 * t / duration_s,
    }
    cfg = sens.SuiteConfig(bus=sens.BusConfig(frame_loss_rate=loss))
    return sens.SensorSuite(cfg).simulate(truth, seed)


# --------------------------------------------------------------------------- J1939 ids


@given(
    priority=st.integers(0, 7),
    sa=st.integers(0, 0xFF),
    dp=st.integers(0, 3),
    pf=st.integers(0, 0xFF),
    ps=st.integers(0, 0xFF),
)
def test_j1939_id_compose_decompose(priority: int, sa: int, dp: int, pf: int, ps: int) -> None:
    pgn = (dp << 16) | (pf << 8) | (ps if pf >= 240 else 0)
    da = ps if pf < 240 else 0xFF
    cid = bus.j1939_can_id(pgn, sa, priority, destination_address=da)
    assert 0 <= cid < 1 << 29
    f = bus.j1939_fields(cid)
    assert (f.priority, f.pgn, f.source_address, f.destination_address) == (priority, pgn, sa, da)
    prio, pgn_a, sa_a, da_a = bus.j1939_fields_array(np.array([cid, cid], dtype=np.uint32))
    assert int(pgn_a[1]) == pgn and int(sa_a[0]) == sa and int(prio[0]) == priority
    assert int(da_a[0]) == da


def test_j1939_known_ids() -> None:
    assert bus.j1939_can_id(61482, 0xE3) == 0x18F02AE3
    assert bus.j1939_can_id(61444, 0x00, priority=3) == 0x0CF00400
    with pytest.raises(ValueError):
        bus.j1939_can_id(61482, 0x100)


# --------------------------------------------------------------------------- DBC


def test_dbc_layout_and_file_round_trip(tmp_path: Path) -> None:
    path = enc.write_dbc(tmp_path / "suite.dbc")
    loaded = cantools.database.load_file(str(path))
    assert [m.name for m in loaded.messages] == [m.name for m in DB.messages]
    for a in DB.messages:
        b = loaded.get_message_by_name(a.name)
        assert a.frame_id == b.frame_id and a.is_extended_frame and a.protocol == "j1939"
        assert [(s.name, s.start, s.length, s.scale, s.offset) for s in a.signals] == [
            (s.name, s.start, s.length, s.scale, s.offset) for s in b.signals
        ]
    keys = [bus.j1939_fields(m.frame_id) for m in DB.messages]
    assert len({(k.pgn, k.source_address) for k in keys}) == len(DB.messages)
    # the three IMUs: same PGNs, different source addresses
    for kind, pgn in [("SSI2", 61481), ("ARI", 61482), ("ACCS", 61485), ("ANGACC", 0xFF40)]:
        sas = {bus.j1939_fields(DB.get_message_by_name(f"{kind}_{x}").frame_id).source_address
               for x in ("BODY", "BOOM", "TILT")}  # fmt: skip
        assert sas == {0xE2, 0xE3, 0xE4}
        assert bus.j1939_fields(DB.get_message_by_name(f"{kind}_BOOM").frame_id).pgn == pgn
    ssi2 = DB.get_message_by_name("SSI2_BOOM").get_signal_by_name("PitchAngle")
    assert (ssi2.length, ssi2.scale, ssi2.offset) == (24, 1 / 32768, -250.0)
    eec1 = DB.get_message_by_name("EEC1")
    assert eec1.frame_id == 0x0CF00400
    assert eec1.get_signal_by_name("EngSpeed").scale == 0.125
    assert DB.get_message_by_name("HYDP_HEAD").get_signal_by_name("Pressure").scale == 2.0


def test_lookup_ignores_priority_and_skips_foreign_ids() -> None:
    for m in DB.messages:
        f = bus.j1939_fields(m.frame_id)
        for prio in range(8):
            assert dec.lookup_message(DB, bus.j1939_can_id(f.pgn, f.source_address, prio)) is m
    assert dec.lookup_message(DB, bus.j1939_can_id(61481, 0x55)) is None  # same PGN, other SA


def test_params_mapping_names_signals_of_the_fleet_dbc() -> None:
    mapping = params_signal_mapping()
    for entry in mapping.values():
        DB.get_message_by_name(entry["message"]).get_signal_by_name(entry["signal"])
        assert not entry["message"].startswith(("EEC1", "ET1"))
    assert len(mapping) == 11  # section 3.5.1's features


# --------------------------------------------------------------------------- encoder


def _check_one(msg_name: str, sig_name: str, x: float, decoded: float, raw: int) -> None:
    sig = DB.get_message_by_name(msg_name).get_signal_by_name(sig_name)
    lo = float(sig.offset)
    hi = bus.raw_max_valid(sig.length) * float(sig.scale) + float(sig.offset)
    if np.isnan(x):
        assert raw == bus.raw_not_available(sig.length)
    elif x <= lo:
        assert raw == 0
    elif x >= hi:
        assert raw == bus.raw_max_valid(sig.length)
    else:
        assert abs(decoded - x) <= float(sig.scale) / 2 * (1 + 1e-9) + 1e-12


def _values(sig: cantools.database.can.Signal):
    lo = float(sig.offset)
    span = (1 << sig.length) * float(sig.scale)
    return st.one_of(
        st.floats(lo - 0.2 * span, lo + 1.2 * span, allow_nan=False),
        st.just(float("nan")),
        st.floats(lo, lo + float(sig.scale) * 3),
    )


@st.composite
def message_values(draw):
    msg = draw(st.sampled_from(DB.messages))
    vals = {s.name: draw(_values(s)) for s in msg.signals}
    return msg, vals


@settings(max_examples=300, deadline=None)
@given(message_values())
def test_encode_decode_round_trip_every_signal(case) -> None:
    msg, vals = case
    data = enc.encode_payload(msg, {k: np.array([v]) for k, v in vals.items()}, 1)
    assert data.shape == (1, 8) and data.dtype == np.uint8
    raw = DB.decode_message(msg.frame_id, data[0].tobytes(), decode_choices=False, scaling=False)
    phys = DB.decode_message(msg.frame_id, data[0].tobytes(), decode_choices=False)
    for name, x in vals.items():
        _check_one(msg.name, name, x, phys[name], raw[name])
    # unused bits are ones
    used = 0
    for s in msg.signals:
        used |= ((1 << s.length) - 1) << s.start
    word = int.from_bytes(data[0].tobytes(), "little")
    assert word | used == (1 << 64) - 1


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(DB.messages), st.data())
def test_encoder_matches_cantools_for_exact_values(msg, data) -> None:
    raws = {s.name: data.draw(st.integers(0, bus.raw_max_valid(s.length))) for s in msg.signals}
    phys = {s.name: raws[s.name] * float(s.scale) + float(s.offset) for s in msg.signals}
    mine = enc.encode_payload(msg, {k: np.array([v]) for k, v in phys.items()}, 1)[0].tobytes()
    ref = DB.encode_message(msg.frame_id, raws, scaling=False, padding=True)
    assert mine == ref


def _decode_with_cantools(msg, data: np.ndarray) -> dict[str, np.ndarray]:
    """Physical values per signal, NaN where the raw value is beyond J1939's valid range."""
    out: dict[str, list[float]] = {s.name: [] for s in msg.signals}
    for row in data:
        raw = DB.decode_message(msg.frame_id, row.tobytes(), decode_choices=False, scaling=False)
        for s in msg.signals:
            valid = raw[s.name] <= bus.raw_max_valid(s.length)
            out[s.name].append(raw[s.name] * s.scale + s.offset if valid else np.nan)
    return {k: np.asarray(v) for k, v in out.items()}


def test_vectorised_encode_many_samples() -> None:
    msg = DB.get_message_by_name("ARI_BOOM")
    x = np.linspace(-300.0, 300.0, 10001)
    data = enc.encode_payload(msg, {"PitchRate": x, "YawRate": x[::-1]}, x.size)
    out = _decode_with_cantools(msg, data)
    inside = (x > -250) & (x < 251.99)
    assert np.max(np.abs(out["PitchRate"][inside] - x[inside])) <= msg.signals[0].scale / 2
    assert np.isnan(out["RollRate"]).all()  # not given -> not available
    assert out["PitchRate"][0] == -250.0 and out["PitchRate"][-1] == pytest.approx(251.9921875)


# --------------------------------------------------------------------------- frames, bus


def test_encode_streams_time_order_and_bus_spacing() -> None:
    out = short_session()
    frames = enc.encode_streams(out.streams, DB, start_epoch_s=1_699_999_999.0)
    assert len(frames) == sum(len(s) for s in out.streams)
    gaps = np.diff(frames.timestamp_us)
    frame_us = enc.FRAME_BITS_EXT8 / 500_000 * 1e6
    assert gaps.min() >= np.floor(frame_us)
    assert set(np.unique(frames.can_id).tolist()) <= {m.frame_id for m in DB.messages}
    t0 = frames.timestamp_s[0]
    assert 1_699_999_999.0 < t0 < 1_699_999_999.1


# --------------------------------------------------------------------------- logs


def _edge_frames() -> bus.Frames:
    """Timestamps with every digit count and leading zeros, ids and data at the extremes."""
    ts = np.array(
        [0, 1, 999_999, 1_000_000, 9_999_999, 10_000_000, 123_456_789_012, 1_699_999_999_123_456],
        dtype=np.int64,
    )
    ids = np.array([0, 0x1FFFFFFF, 0x0CF00400, 0x18F02AE3, 1, 0xFF, 0x100, 0x18FF50A0], np.uint32)
    data = np.arange(64, dtype=np.uint8).reshape(8, 8) * 4
    data[0] = 0
    data[1] = 0xFF
    return bus.Frames(ts, ids, data)


@pytest.mark.parametrize("which", ["session", "edges"])
def test_fast_candump_equals_python_can_byte_for_byte(tmp_path: Path, which: str) -> None:
    if which == "session":
        frames = enc.encode_streams(short_session(loss=0.01).streams, DB)
    else:
        frames = _edge_frames()
    fast = bus.write_log(tmp_path / "fast.log", frames)
    ref = bus.write_log_python_can(tmp_path / "ref.log", frames)
    assert fast.read_bytes() == ref.read_bytes()
    line = fast.read_text().splitlines()[-1]
    assert line.startswith("(") and " can0 " in line and "#" in line
    # gzip variant: same text inside
    gz = bus.write_log(tmp_path / "fast.log.gz", frames)
    ref_gz = bus.write_log_python_can(tmp_path / "ref.log.gz", frames)
    assert gzip.decompress(gz.read_bytes()) == ref.read_bytes()
    assert gzip.decompress(ref_gz.read_bytes()) == ref.read_bytes()


def test_candump_without_direction_is_plain_candump() -> None:
    f = bus.Frames(
        np.array([1_699_999_999_123_456], np.int64),
        np.array([0x18F02AE3], np.uint32),
        np.arange(8, dtype=np.uint8).reshape(1, 8) * 0x11,
    )
    text = bus.format_candump(f, direction=None)
    assert text == b"(1699999999.123456) can0 18F02AE3#0011223344556677\n"


def test_read_back_and_decode_recovers_sensor_values(tmp_path: Path) -> None:
    out = short_session(loss=0.01)
    frames = enc.encode_streams(out.streams, DB)
    path = bus.write_log(tmp_path / "session.log", frames)
    decoded: dict[str, dict[str, list[float]]] = {}
    stamps: dict[str, list[float]] = {}
    n = 0
    for msg in pycan.LogReader(str(path)):
        n += 1
        m = dec.lookup_message(DB, msg.arbitration_id)
        assert m is not None
        vals = DB.decode_message(m.frame_id, bytes(msg.data), decode_choices=False)
        for k, v in vals.items():
            decoded.setdefault(m.name, {}).setdefault(k, []).append(float(v))
        stamps.setdefault(m.name, []).append(msg.timestamp)
    assert n == len(frames)
    for stream in out.streams:
        name = enc.message_name(stream.source, stream.kind)
        msg = DB.get_message_by_name(name)
        got = decoded[name]
        assert len(stamps[name]) == len(stream)
        assert np.all(np.diff(stamps[name]) > 0)
        for sig in msg.signals:
            x = stream.signals.get(sig.name, np.full(len(stream), np.nan))
            y = np.asarray(got[sig.name])
            na = np.isnan(x)
            na_value = bus.raw_not_available(sig.length) * sig.scale + sig.offset
            assert np.allclose(y[na], na_value)
            hi = bus.raw_max_valid(sig.length) * sig.scale + sig.offset
            xc = np.clip(x[~na], sig.offset, hi)
            assert np.max(np.abs(y[~na] - xc), initial=0.0) <= sig.scale / 2 + 1e-9
    # the decode stage's vectorised decoder agrees with cantools
    specs = dec.mapping_from_params(params_signal_mapping())
    vec, _ = dec.decode_signals(bus.read_frames_reference(path), DB, specs)
    boom_deg = np.degrees(vec["boom_angle_rad"][1])
    np.testing.assert_allclose(boom_deg, decoded["SSI2_BOOM"]["PitchAngle"], rtol=1e-12)


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_asc_and_blf_via_python_can(tmp_path: Path, suffix: str) -> None:
    frames = enc.encode_streams(short_session(1.0).streams, DB)
    path = bus.write_log(tmp_path / f"session{suffix}", frames)
    back = bus.read_frames_reference(path)
    assert len(back) == len(frames)
    np.testing.assert_array_equal(back.can_id, frames.can_id)
    np.testing.assert_array_equal(back.data, frames.data)
    # ASC stores times relative to its start line, BLF to 1 ms resolution headers: compare gaps
    rel_back = back.timestamp_us - back.timestamp_us[0]
    rel = frames.timestamp_us - frames.timestamp_us[0]
    assert np.max(np.abs(rel_back - rel)) <= 1


def test_write_log_rejects_unknown_suffix(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown log format"):
        bus.write_log(tmp_path / "x.csv", bus.Frames.empty())


def test_out_of_order_timestamps_clamped_like_python_can(tmp_path: Path) -> None:
    f = _edge_frames()
    shuffled = bus.Frames(f.timestamp_us[::-1].copy(), f.can_id, f.data)
    fast = bus.write_log(tmp_path / "a.log", shuffled)
    ref = bus.write_log_python_can(tmp_path / "b.log", shuffled)
    assert fast.read_bytes() == ref.read_bytes()
