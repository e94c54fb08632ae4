"""Decode library: readers vs python-can, vectorized vs cantools decode, bad input, resample."""

from __future__ import annotations

import functools
import gzip
import io
import math
from pathlib import Path

import can
import cantools
import numpy as np
import pandas as pd
import pytest
from _corpus import covers
from _mapping import params_signal_mapping
from cantools.database.conversion import BaseConversion
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lib import bus
from lib import decode as dec
from lib.sim import encoding as enc
from lib.sim import sensors as sens

DB = enc.build_database()
SPECS = dec.mapping_from_params(params_signal_mapping())
MAPPED = {s.message for s in SPECS}


@functools.cache
def session_frames(duration_s: float = 3.0, seed: int = 1) -> bus.Frames:
    """A few seconds of a moving machine through the sensor suite, as bus frames."""
    t = np.arange(0.0, duration_s, 1 / 500)
    w = 2 * np.pi * 0.8
    truth = {
        "t_s": t,
        "boom_angle_abs_rad": -0.3 + 0.4 * np.sin(w * t),
        "bucket_angle_abs_rad": 0.2 * np.cos(w * t),
        "body_pitch_rad": 0.02 * np.sin(2 * w * t),
        "body_pitch_rate_rad_s": 0.04 * w * np.cos(2 * w * t),
        "body_roll_rad": np.full(t.size, 0.01),
        "head_sensor_pressure_pa": 9e6 + 1e6 * np.sin(w * t),
        "rod_sensor_pressure_pa": np.full(t.size, 4e5),
        "engine_speed_rpm": np.full(t.size, 1000.0),
    }
    cfg = sens.SuiteConfig(bus=sens.BusConfig(frame_loss_rate=0.0))
    out = sens.SensorSuite(cfg).simulate(truth, seed)
    return enc.encode_streams(out.streams, DB)


def assert_frames_equal(a: bus.Frames, b: bus.Frames) -> None:
    np.testing.assert_array_equal(a.timestamp_us, b.timestamp_us)
    np.testing.assert_array_equal(a.can_id, b.can_id)
    np.testing.assert_array_equal(a.data, b.data)


def candump_lines(frames: bus.Frames) -> list[bytes]:
    return bus.format_candump(frames).splitlines(keepends=True)


def write_lines(path: Path, lines: list[bytes]) -> Path:
    path.write_bytes(b"".join(lines))
    return path


# --------------------------------------------------------------------------- readers


@pytest.mark.parametrize("suffix", [".log", ".log.gz"])
def test_fast_reader_equals_python_can(tmp_path: Path, suffix: str) -> None:
    frames = session_frames()
    path = bus.write_log(tmp_path / f"s{suffix}", frames)
    fast, bad = bus.read_frames(path)
    assert_frames_equal(fast, bus.read_frames_reference(path))
    assert_frames_equal(fast, frames)
    assert bad.as_dict() == dict.fromkeys(bus.BAD_KINDS, 0)
    assert bad.lines == bad.frames == len(frames)


def test_fast_reader_handles_other_layouts(tmp_path: Path) -> None:
    """No direction field, CRLF, short fraction, mixed channel names: same frames as python-can."""
    frames = session_frames().take(slice(0, 300))
    text = bus.format_candump(frames, channel="can0", direction=None).replace(b"\n", b"\r\n")
    text += b"(1700000009.5) vcan12 18F029E3#0011223344556677 T\n"
    path = tmp_path / "x.log"
    path.write_bytes(text)
    fast, bad = bus.read_frames(path)
    assert_frames_equal(fast, bus.read_frames_reference(path))
    assert fast.timestamp_us[-1] == 1_700_000_009_500_000 and len(fast) == 301
    assert bad.as_dict() == dict.fromkeys(bus.BAD_KINDS, 0)


@pytest.mark.parametrize("suffix", [".log", ".log.gz", ".asc", ".blf"])
def test_vectorized_decode_equals_cantools(tmp_path: Path, suffix: str) -> None:
    path = bus.write_log(tmp_path / f"s{suffix}", session_frames())
    frames, _ = bus.read_frames(path)
    fast, bad_fast = dec.decode_signals(frames, DB, SPECS)
    ref, bad_ref = dec.decode_signals_reference(frames, DB, SPECS)
    assert set(fast) == set(dec.FEATURES) == set(ref)
    for feature in dec.FEATURES:
        np.testing.assert_array_equal(fast[feature][0], ref[feature][0])
        np.testing.assert_array_equal(fast[feature][1], ref[feature][1])
        assert fast[feature][0].size > 200
    assert bad_fast.as_dict() == bad_ref.as_dict()


def test_signed_and_motorola_signals_match_cantools() -> None:
    """A user DBC may have big-endian and signed signals: extraction matches cantools."""
    dbc = (
        'VERSION ""\n\nBS_:\n\nBU_: A\n\n'
        "BO_ 2566844643 USR: 8 A\n"
        ' SG_ Angle : 7|16@0- (0.01,0) [-300|300] "deg" A\n'
        ' SG_ Press : 16|12@1+ (1,0) [0|4000] "bar" A\n'
        ' SG_ Rate : 39|10@0- (0.5,1) [-300|300] "deg/s" A\n'
    )
    db = cantools.database.load_string(dbc, database_format="dbc")
    rng = np.random.default_rng(3)
    data = rng.integers(0, 256, size=(400, 8), dtype=np.uint8)
    frames = bus.Frames(
        np.arange(400, dtype=np.int64) * 10_000,
        np.full(400, db.messages[0].frame_id, np.uint32),
        data,
    )
    specs = [
        dec.SignalSpec("boom_angle_rad", "USR", "Angle"),
        dec.SignalSpec("positive_pressure_pa", "USR", "Press"),
        dec.SignalSpec("boom_velocity_rad_s", "USR", "Rate"),
    ]
    fast, bad_fast = dec.decode_signals(frames, db, specs)
    ref, bad_ref = dec.decode_signals_reference(frames, db, specs)
    for s in specs:
        np.testing.assert_allclose(fast[s.feature][1], ref[s.feature][1], rtol=1e-12)
    assert bad_fast.as_dict() == bad_ref.as_dict()
    assert (
        bad_fast["not_available"]
        == int((fast["positive_pressure_pa"][1] != fast["positive_pressure_pa"][1]).sum())
        > 0
    )  # 12-bit all-ones/0xFFE happen in random data


def stream(source: str, kind: str, t: np.ndarray, **signals: np.ndarray) -> sens.MessageStream:
    return sens.MessageStream(
        source, kind, t, t, {k: np.asarray(v, float) for k, v in signals.items()}
    )


def test_known_values_round_trip(tmp_path: Path) -> None:
    """A ramp angle and a constant pressure come back in SI within one quantization step."""
    t = np.arange(0.0, 2.0, 0.01)
    ramp_deg = -10.0 + 10.0 * t
    streams = [
        stream(sens.BOOM_IMU, sens.SSI2, t, PitchAngle=ramp_deg, RollAngle=np.full(t.size, 1.5)),
        stream(sens.HEAD_PRESSURE, sens.HYDP, t + 0.003, Pressure=np.full(t.size, 12_345.0)),
    ]
    frames = enc.encode_streams(streams, DB)
    path = bus.write_log(tmp_path / "k.log", frames)
    specs = dec.mapping_from_params(
        {
            "boom_angle_rad": {"message": "SSI2_BOOM", "signal": "PitchAngle"},
            "positive_pressure_pa": {"message": "HYDP_HEAD", "signal": "Pressure"},
        }
    )
    signals, bad = dec.decode_signals(bus.read_frames(path)[0], DB, specs)
    t_boom, boom = signals["boom_angle_rad"]
    np.testing.assert_allclose(boom, np.deg2rad(ramp_deg), atol=np.deg2rad(1 / 32768) / 2 + 1e-12)
    np.testing.assert_allclose(signals["positive_pressure_pa"][1], 12_345e3, atol=1e3)  # 2 kPa/bit
    assert bad["not_available"] == 0 and bad["unknown_id"] == 0
    table, _ = dec.resample(signals, rate_hz=40.0, method="linear")
    expected = np.deg2rad(np.interp(table["t_s"] + table.attrs["t0_epoch_s"], t_boom, ramp_deg))
    np.testing.assert_allclose(table["boom_angle_rad"], expected, atol=1e-6)


# --------------------------------------------------------------------------- bad input


@covers("truncated_line", "bad_hex", "wrong_dlc")
def test_bad_lines_each_counted(tmp_path: Path) -> None:
    frames = session_frames()
    lines = candump_lines(frames)
    n = len(lines)
    lines[10] = lines[10][:30] + b"\n"  # cut inside the id
    lines[20] = lines[20][:-8] + b"\n"  # cut inside the data (odd digits, no direction)
    lines[30] = lines[30].replace(b"#", b"#G", 1)[:-4] + b"R\n"  # non-hex data
    lines[40] = lines[40].replace(b"can0 1", b"can0 Z", 1)  # non-hex id
    lines[50] = lines[50][: lines[50].index(b"#") + 9] + b" R\n"  # 4-byte payload
    lines[60] = b"(1700000000.000000) can0 20000080#0000000000000000 R\n"  # error frame
    lines.insert(70, b"\n")
    path = write_lines(tmp_path / "bad.log", lines)
    got, bad = bus.read_frames(path)
    assert bad["truncated_line"] == 2 and bad["bad_hex"] == 2 and bad["wrong_dlc"] == 1
    assert bad["unknown_id"] == 1 and bad.blank_lines == 1 and bad["non_monotonic"] == 0
    keep = np.setdiff1d(np.arange(n), [10, 20, 30, 40, 50, 60])
    assert_frames_equal(got, frames.take(keep))
    assert bad.lines == n + 1


@covers("unknown_id")
def test_unknown_ids_counted_and_ignored() -> None:
    frames = session_frames()
    names = [getattr(dec.lookup_message(DB, int(c)), "name", None) for c in frames.can_id]
    expected = sum(name not in MAPPED for name in names)
    assert any(name == "EEC1" for name in names)
    signals, bad = dec.decode_signals(frames, DB, SPECS)
    assert bad["unknown_id"] == expected > 0
    assert sum(t.size for t, _ in signals.values()) == sum(
        sum(s.message == name for s in SPECS) for name in names
    )


def test_priority_bits_ignored() -> None:
    frames = session_frames()
    other_prio = (frames.can_id & np.uint32(~(7 << 26) & 0x1FFFFFFF)) | np.uint32(3 << 26)
    moved = bus.Frames(frames.timestamp_us, other_prio, frames.data)
    a, _ = dec.decode_signals(frames, DB, SPECS)
    b, _ = dec.decode_signals(moved, DB, SPECS)
    for f in dec.FEATURES:
        np.testing.assert_array_equal(a[f][1], b[f][1])


@covers("not_available")
def test_not_available_becomes_nan(tmp_path: Path) -> None:
    t = np.arange(0.0, 2.0, 0.01)
    p = np.full(t.size, 5000.0)
    p[50:60] = np.nan  # the encoder sends n/a as all ones
    streams = [stream(sens.HEAD_PRESSURE, sens.HYDP, t, Pressure=p)]
    path = bus.write_log(tmp_path / "na.log", enc.encode_streams(streams, DB))
    spec = [dec.SignalSpec("positive_pressure_pa", "HYDP_HEAD", "Pressure")]
    table, bad = dec.decode_log(path, DB, spec, rate_hz=100.0)
    assert bad["not_available"] == 10
    nan_rows = table["positive_pressure_pa"].isna()
    assert 9 <= nan_rows.sum() <= 12 and (table["gap_positive_pressure_pa"] == nan_rows).all()
    assert bad["gap"] == 0


def test_non_monotonic_sorted_and_counted(tmp_path: Path) -> None:
    frames = session_frames()
    lines = candump_lines(frames)
    lines[100], lines[101] = lines[101], lines[100]
    lines.append(lines[5])  # a late copy of an early frame: the clock jumps back ~3 s
    got, bad = bus.read_frames(write_lines(tmp_path / "nm.log", lines))
    assert bad["non_monotonic"] == 1 and len(got) == len(frames)
    assert bad["clock_jumps"] == 1 and bad["clock_jump_frames"] == 1
    assert (np.diff(got.timestamp_us) >= 0).all() and bad.unaccounted() == 0


@covers("gap")
def test_gap_is_nan_and_masked_not_interpolated(tmp_path: Path) -> None:
    frames = session_frames()
    t = frames.timestamp_s - frames.timestamp_s[0]
    head = np.asarray([dec.lookup_message(DB, int(c)) is not None for c in frames.can_id])
    head &= dec._pgn_sa(frames.can_id) == dec._pgn_sa(DB.get_message_by_name("HYDP_HEAD").frame_id)
    drop = head & (t > 1.0) & (t < 1.6)
    path = bus.write_log(tmp_path / "gap.log", frames.take(np.flatnonzero(~drop)))
    table, bad = dec.decode_log(path, DB, SPECS, max_gap_s=0.25)
    assert bad["gap"] == 1 and bad["bus_off"] == 0
    t_abs = table["t_s"] + table.attrs["t0_epoch_s"] - frames.timestamp_s[0]
    inside = (t_abs > 1.02) & (t_abs < 1.58)
    assert table.loc[inside, "positive_pressure_pa"].isna().all()
    assert (
        table.loc[inside, "gap_positive_pressure_pa"].all() and table.loc[inside, "gap_any"].all()
    )
    outside = (t_abs < 0.98) | (t_abs > 1.63)
    assert not table.loc[outside, "gap_positive_pressure_pa"].any()
    assert table.loc[inside, "negative_pressure_pa"].notna().all()
    assert table["gap_positive_pressure_pa"].sum() >= math.floor(0.55 * 40)


@covers("bus_off")
def test_bus_off_period_counted(tmp_path: Path) -> None:
    frames = session_frames()
    t = frames.timestamp_s - frames.timestamp_s[0]
    keep = np.flatnonzero((t < 1.0) | (t > 2.0))
    table, bad = dec.decode_log(bus.write_log(tmp_path / "off.log", frames.take(keep)), DB, SPECS)
    assert bad["bus_off"] == 1 and bad["gap"] == len(dec.FEATURES)
    t_abs = table["t_s"] + table.attrs["t0_epoch_s"] - frames.timestamp_s[0]
    assert table.loc[(t_abs > 1.05) & (t_abs < 1.95), "gap_any"].all()
    assert table.loc[(t_abs > 1.05) & (t_abs < 1.95), list(dec.FEATURES)].isna().all().all()


def _mutate(lines: list[bytes], ops: list[tuple[int, int, int, bytes]]) -> tuple[list, set]:
    """Apply (kind, line, pos, garbage) edits; returns new lines and the untouched originals."""
    out = list(lines)
    touched: set[int] = set()
    for kind, i, pos, junk in ops:
        i %= len(out)
        touched.add(i)
        if kind == 0:
            out[i] = b""  # deletion
        elif kind == 1:
            out[i] = out[i][: pos % max(1, len(out[i]))]  # truncation (newline lost)
        else:
            p = pos % max(1, len(out[i]))
            out[i] = out[i][:p] + junk + out[i][p:]
    return out, {i for i in range(len(lines)) if i not in touched}


def _edits(junk: st.SearchStrategy[bytes]) -> st.SearchStrategy[list]:
    """Up to 8 (kind, line, position, junk) edits for ``_mutate``."""
    return st.lists(
        st.tuples(st.integers(0, 2), st.integers(0, 10**6), st.integers(0, 80), junk),
        max_size=8,
    )


_FUZZ = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@_FUZZ
@given(ops=_edits(st.binary(min_size=1, max_size=6)))
def test_reader_property_corrupted_text(tmp_path: Path, ops: list) -> None:
    frames = session_frames().take(slice(0, 200))
    original = candump_lines(frames)
    lines, untouched = _mutate(original, ops)
    text = b"".join(lines)
    path = tmp_path / "fuzz.log"
    path.write_bytes(text)
    try:
        got, bad = bus.read_frames(path)
    except bus.LogParseError as exc:
        assert str(path) in str(exc)
        return
    n_lines = text.count(b"\n") + (not text.endswith(b"\n")) if text else 0
    assert bad.lines == n_lines and bad.unaccounted() == 0 and len(got) == bad.frames
    kept = set(
        zip(got.timestamp_us.tolist(), got.can_id.tolist(), map(bytes, got.data), strict=True)
    )
    for i in untouched:  # nothing silently lost: every intact line is a kept frame
        prefix = b"".join(lines[:i])
        if prefix and not prefix.endswith(b"\n"):
            continue  # an edited predecessor lost its newline and merged with this line
        assert (int(frames.timestamp_us[i]), int(frames.can_id[i]), bytes(frames.data[i])) in kept


# printable ASCII, space and tab: python-can's str.split() also splits on \x1c-\x1f and \x85,
# which candump never writes and this reader does not take for separators (the other property
# test feeds it arbitrary bytes)
_PRINTABLE = [9, *range(32, 127)]


def _python_can_line(line: bytes) -> tuple[int, int, bytes, bool] | None:
    """python-can's reading of one candump line: an 8-byte data frame, or None (it refuses the
    line, or reads an error/remote/FD frame or another length)."""
    try:
        text = line.decode("ascii")
        messages = list(can.CanutilsLogReader(io.StringIO(text + "\n")))
    except Exception:  # python-can raises many types on junk: not a frame for it
        return None
    if len(messages) != 1:
        return None
    m = messages[0]
    if m.is_error_frame or m.is_remote_frame or m.is_fd or len(m.data) != 8:
        return None
    return round(m.timestamp * 1e6), m.arbitration_id, bytes(m.data), m.is_extended_id


@_FUZZ
@given(ops=_edits(st.lists(st.sampled_from(_PRINTABLE), min_size=1, max_size=6).map(bytes)))
def test_fast_parser_keeps_only_what_python_can_reads_the_same(ops: list) -> None:
    """The compiled parser against python-can on corrupted text, line by line: every frame it
    keeps is a line python-can reads as the same 8-byte frame (id, data and id kind byte for
    byte; the time to the microsecond, python-can rounding a float). It may refuse more (it is
    stricter: python-can's ``int(x, 16)`` takes ``_`` and spaces), never keep other bytes."""
    frames = session_frames().take(slice(0, 120))
    lines, _ = _mutate(candump_lines(frames), ops)
    text = b"".join(lines)
    try:
        got, _ = bus.parse_candump(text)
    except bus.LogParseError:
        return
    reference = [_python_can_line(line) for line in text.split(b"\n")]
    kept = zip(
        got.timestamp_us.tolist(),
        got.can_id.tolist(),
        map(bytes, got.data),
        got.extended.tolist(),
        strict=True,
    )
    position = 0
    for t_us, can_id, data, extended in kept:  # in file order: a subsequence of the lines
        while position < len(reference):
            ref = reference[position]
            position += 1
            if ref is not None and ref[1:] == (can_id, data, extended) and abs(ref[0] - t_us) <= 1:
                break
        else:
            raise AssertionError(f"kept frame not read so by python-can: {t_us} {can_id:x} {data}")


def test_not_a_log_raises_with_file_and_line(tmp_path: Path) -> None:
    text = tmp_path / "notes.log"
    text.write_text("hello\nthis is a README\n")
    with pytest.raises(bus.LogParseError, match=r"notes\.log.*line 1"):
        bus.read_frames(text)
    junk = tmp_path / "junk.log.gz"
    junk.write_bytes(gzip.compress(np.random.default_rng(0).bytes(5000)))
    with pytest.raises(bus.LogParseError, match=r"junk\.log\.gz.*line \d+"):
        bus.read_frames(junk)
    empty = tmp_path / "empty.log"
    empty.write_bytes(b"")
    with pytest.raises(bus.LogParseError, match="empty"):
        bus.read_frames(empty)
    blf = tmp_path / "fake.blf"
    blf.write_bytes(b"LOGG" + bytes(200))
    with pytest.raises(bus.LogParseError, match=r"fake\.blf"):
        bus.read_frames(blf)
    gz = tmp_path / "broken.log.gz"
    gz.write_bytes(b"\x1f\x8bnot gzip")
    with pytest.raises(bus.LogParseError, match=r"broken\.log\.gz"):
        bus.read_frames(gz)


# --------------------------------------------------------------------------- mapping and units


def test_mapping_errors() -> None:
    assert [s.feature for s in SPECS] == list(dec.FEATURES)
    assert params_signal_mapping()["boom_angle_rad"] == {
        "message": "SSI2_BOOM",
        "signal": "PitchAngle",
    }
    with pytest.raises(ValueError, match="boom_angel_rad"):
        dec.mapping_from_params(
            {"boom_angel_rad": {"message": "SSI2_BOOM", "signal": "PitchAngle"}}
        )
    with pytest.raises(ValueError, match=r"missing keys \['signal'\]"):
        dec.mapping_from_params({"boom_angle_rad": {"message": "SSI2_BOOM"}})
    with pytest.raises(ValueError, match="SSI2_BOOM"):  # did-you-mean on a typo'd message
        dec.decode_signals(
            session_frames(), DB, [dec.SignalSpec("boom_angle_rad", "SSI2_BOM", "PitchAngle")]
        )


def test_units_to_si() -> None:
    assert dec.si_factor("M", "S", "deg/s^2") == dec.si_factor("M", "S", "°/s2") == math.pi / 180
    assert dec.si_factor("M", "S", "bar") == 1e5 and dec.si_factor("M", "S", "g") == 9.80665
    with pytest.raises(ValueError, match=r"HYDP_HEAD\.Pressure.*'psig'"):
        dec.si_factor("HYDP_HEAD", "Pressure", "psig")
    with pytest.raises(ValueError, match="needs Pa"):
        dec.si_factor("SSI2_BOOM", "PitchAngle", "deg", "positive_pressure_pa")


# --------------------------------------------------------------------------- resample


def test_resample_linear_vs_zoh_on_ramp() -> None:
    t = 1_700_000_000.0 + np.arange(0.0, 2.0, 0.01)  # 100 Hz ramp of 1 unit/s
    v = t - t[0]
    sig = {"boom_angle_rad": (t + 0.004, v), "tilt_angle_rad": (t, v)}
    lin, bad = dec.resample(sig, rate_hz=40.0, method="linear")
    zoh, _ = dec.resample(sig, rate_hz=40.0, method="zoh")
    k = np.arange(len(lin))
    np.testing.assert_array_equal(lin["t_s"].to_numpy(), k / 40.0)
    np.testing.assert_allclose(np.diff(lin["t_s"]), 1 / 40.0, rtol=0, atol=1e-12)
    assert lin.attrs["t0_epoch_s"] == t[0] and bad["gap"] == 0 and bad["edge_gap"] == 0
    # the grid starts at the first sample (tilt's); the boom's ramp value is t_s - 0.004,
    # held at its first value before its first sample (a 4 ms edge, shorter than max_gap_s)
    since = np.maximum(lin["t_s"] - 0.004, 0.0)
    np.testing.assert_allclose(lin["boom_angle_rad"], since, atol=1e-6)
    np.testing.assert_allclose(zoh["boom_angle_rad"], np.floor(since * 100 + 1e-6) / 100, atol=1e-6)
    assert (zoh["boom_angle_rad"] <= lin["boom_angle_rad"] + 1e-9).all()
    assert not lin["gap_any"].any()
    assert list(lin.columns) == [
        "t_s",
        "boom_angle_rad",
        "tilt_angle_rad",
        "gap_boom_angle_rad",
        "gap_tilt_angle_rad",
        "gap_any",
    ]


# --------------------------------------------------------------------------- dataset


def make_raw_dir(root: Path, suffix: str = ".log", db: cantools.db.Database = DB) -> Path:
    """A two-log raw dir: logs, DBC, manifest (with a truth column) and machine table."""
    raw = root / "raw"
    (raw / "logs").mkdir(parents=True)
    rows = []
    for k, seed in enumerate((1, 2)):
        log_id = f"L60H_{k:03d}"
        bus.write_log(raw / "logs" / f"{log_id}{suffix}", session_frames(seed=seed))
        rows.append(
            {
                "log_id": log_id,
                "machine": "L60H",
                "file": f"logs/{log_id}{suffix}",
                "weighbridge_payload_kg": 1000.0 * k,
                "true_payload_kg": 999.0,
                "scenario": "static",
                "tags": "a;b",
                "calibration": k == 0,
            }
        )
    pd.DataFrame(rows).to_csv(raw / "manifest.csv", index=False)
    pd.DataFrame([{"machine": "L60H", "full_scale_load_kg": 6000.0, "linkage": "Z-bar"}]).to_csv(
        raw / "machines.csv", index=False
    )
    (raw / "fleet.dbc").write_text(db.as_dbc_string())
    return raw


def test_decode_dataset_index_and_bad_table(tmp_path: Path) -> None:
    raw = make_raw_dir(tmp_path)
    index, bad = dec.decode_dataset(raw, tmp_path / "out", SPECS, progress=None)
    assert list(index["log_id"]) == ["L60H_000", "L60H_001"]
    assert "true_payload_kg" not in index.columns
    assert list(index["weighbridge_payload_kg"]) == [0.0, 1000.0]
    assert (index["full_scale_load_kg"] == 6000.0).all() and (index["n_samples"] > 100).all()
    table = pd.read_parquet(tmp_path / "out" / index["path"][0])
    assert list(table.columns[: 1 + len(dec.FEATURES)]) == ["t_s", *dec.FEATURES]
    assert list(bad.columns) == ["log_id", *dec.BAD_FRAMES_COLUMNS]
    assert (bad["unknown_id"] > 0).all() and (bad["truncated_line"] == 0).all()


def test_manifest_mismatch_lists_both(tmp_path: Path) -> None:
    raw = make_raw_dir(tmp_path)
    manifest = pd.read_csv(raw / "manifest.csv")
    (raw / "logs" / "L60H_000.log").rename(raw / "logs" / "stray.log")
    with pytest.raises(
        ValueError, match=r"(?s)without a log file.*L60H_000.*not in the manifest.*'logs/stray.log'"
    ):
        dec.check_manifest(manifest, raw / "logs")
    manifest.loc[0, "file"] = "../truth/L60H_000.log"
    with pytest.raises(ValueError, match="outside"):
        dec.check_manifest(manifest, raw / "logs")


def test_unknown_machine_is_an_error(tmp_path: Path) -> None:
    raw = make_raw_dir(tmp_path)
    pd.DataFrame([{"machine": "L90H", "full_scale_load_kg": 1.0, "linkage": "Z-bar"}]).to_csv(
        raw / "machines.csv", index=False
    )
    with pytest.raises(ValueError, match="L60H"):
        dec.decode_dataset(raw, tmp_path / "out", SPECS, progress=None)


def test_bring_your_own_logs_asc_renamed_dbc(tmp_path: Path) -> None:
    """ASC logs + a DBC with other names and units decode to the default set's values."""
    own = cantools.database.load_string(enc.dbc_text(), database_format="dbc")
    boom = own.get_message_by_name("SSI2_BOOM")
    boom.name = "BoomIMU_Slope"
    boom.get_signal_by_name("PitchAngle").name = "BoomPitch"
    head = own.get_message_by_name("HYDP_HEAD")
    head.name = "LiftCylHead"
    pressure = head.get_signal_by_name("Pressure")
    pressure.unit, pressure.conversion = "bar", BaseConversion.factory(scale=0.02, offset=0.0)
    own = cantools.database.load_string(own.as_dbc_string(), database_format="dbc")
    mapping = params_signal_mapping()
    mapping["boom_angle_rad"] = {"message": "BoomIMU_Slope", "signal": "BoomPitch"}
    mapping["positive_pressure_pa"] = {"message": "LiftCylHead", "signal": "Pressure"}
    default_idx, _ = dec.decode_dataset(
        make_raw_dir(tmp_path / "a"), tmp_path / "oa", SPECS, progress=None
    )
    own_raw = make_raw_dir(tmp_path / "b", ".asc", own)
    own_idx, _ = dec.decode_dataset(
        own_raw, tmp_path / "ob", dec.mapping_from_params(mapping), progress=None
    )
    for name in default_idx["path"]:
        a = pd.read_parquet(tmp_path / "oa" / name)
        b = pd.read_parquet(tmp_path / "ob" / name)
        assert len(a) == len(b)
        for f in dec.FEATURES:
            # epoch float stamps carry ~0.2 us rounding; ASC ones are relative
            np.testing.assert_allclose(b[f], a[f], rtol=0, atol=1e-5 * max(1.0, a[f].abs().max()))


def test_decode_dataset_writes_index_and_bad_frames_and_clears_stale(tmp_path) -> None:
    """The index and bad-frame tables land next to the parquet files; old outputs go."""
    from lib.sim import sessions

    raw = tmp_path / "raw"
    config = sessions.FleetConfig.from_params(
        {
            "machines": ["L60H"],
            "hours_per_machine": 0.001,
            "session_s": [30.0, 40.0],
            "n_payloads": 2,
            "include_fig34": False,
        }
    )
    sessions.generate(config, 2, raw, tmp_path / "truth", progress=None)
    out = tmp_path / "decoded"
    out.mkdir()
    (out / "GONE_0001.parquet").write_text("stale")
    index, bad = dec.decode_dataset(
        raw, out, dec.mapping_from_params(params_signal_mapping()), progress=None
    )
    assert not (out / "GONE_0001.parquet").exists()
    written = pd.read_csv(out / dec.INDEX_NAME)
    assert written.log_id.tolist() == index.log_id.tolist()
    assert pd.read_csv(out / dec.BAD_FRAMES_NAME).log_id.tolist() == bad.log_id.tolist()
    assert all((out / p).is_file() for p in written.path)
    assert "true_payload_kg" not in written.columns


def test_si_unit_from_the_name_suffix():
    from lib.decode import FEATURES, si_unit

    assert si_unit("boom_acceleration_rad_s2") == "rad/s2"
    assert si_unit("boom_velocity_rad_s") == "rad/s"
    assert si_unit("mechanical_payload_kg") == "kg"
    assert {si_unit(f) for f in FEATURES} == {"rad", "rad/s", "rad/s2", "m/s2", "Pa"}
    with pytest.raises(ValueError, match="no unit suffix"):
        si_unit("speed")


def test_machine_summary_per_machine() -> None:
    index = pd.DataFrame(
        {
            "log_id": ["a", "b", "c"],
            "machine": ["L60H", "L60H", "L90H"],
            "duration_s": [1800.0, 1800.0, 360.0],
            "weighbridge_payload_kg": [0.0, 500.0, 0.0],
            "full_scale_load_kg": [7600.0, 7600.0, 10200.0],
            "linkage": ["TP", "TP", "TP"],
        }
    )
    table = dec.machine_summary(index)
    assert list(table.columns) == ["logs", "hours", "payloads", "full_scale_kg", "linkage"]
    assert table.loc["L60H", "hours"] == 1.0 and table.loc["L60H", "payloads"] == 2
    assert table.loc["L90H", "logs"] == 1 and table.loc["L90H", "hours"] == 0.1
