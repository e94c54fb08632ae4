"""A corpus of bad field inputs, generated in code: each case asserts its exact outcome.

Every case is either a clear error naming the file and the line, row or column, or a named
counter with its exact count. ``COVERED`` records which bad-frame kind each case exercises;
``test_every_bad_kind_has_a_case`` fails when a kind has none, and the terminal summary
(``conftest.pytest_terminal_summary``) prints the table. Cases of tests/test_decode.py that
assert exact counts (gaps, bus-off, n/a values, cut lines) are registered there too.
"""

from __future__ import annotations

import gzip
from pathlib import Path

import cantools
import numpy as np
import pandas as pd
import pytest
from _corpus import COVERED, covers
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_decode import DB, SPECS, candump_lines, make_raw_dir, session_frames, write_lines

from lib import bus
from lib import decode as dec
from lib import manifest as mf


def _edit_csv(path: Path, column: str, row: int, value: object) -> None:
    table = pd.read_csv(path, dtype=str, keep_default_na=False)
    table.loc[row, column] = value
    table.to_csv(path, index=False)


# --------------------------------------------------------------------------- 1: strict booleans


@covers("table:calibration_flag")
@pytest.mark.parametrize("cell", ["no", "false ", "FALSE ", "", "nan", "yes", "2", "True!"])
def test_calibration_flag_is_parsed_strictly(tmp_path: Path, cell: str) -> None:
    raw = make_raw_dir(tmp_path)
    _edit_csv(raw / "manifest.csv", "calibration", 1, cell)
    if cell.strip().lower() in ("false",):
        manifest = mf.read_manifest(raw / "manifest.csv")
        assert manifest["calibration"].tolist() == [True, False]
        return
    with pytest.raises(mf.TableError, match=r"manifest\.csv, row 3, column calibration"):
        mf.read_manifest(raw / "manifest.csv")


def test_parse_flag_accepts_only_booleans() -> None:
    for value, want in (("True", True), (" false ", False), ("1", True), (0, False), (True, True)):
        assert mf.parse_flag(value, "x") is want
    for value in ("no", "", float("nan"), None, 2, "t"):
        with pytest.raises(ValueError, match="not a boolean"):
            mf.parse_flag(value, "x")


# --------------------------------------------------------------------------- 2: grid edges


@covers("edge_gap")
def test_late_sensor_start_and_early_stop_are_masked_not_cropped(tmp_path: Path) -> None:
    frames = session_frames()
    t = frames.timestamp_s - frames.timestamp_s[0]
    head = dec.frame_keys(frames) == dec.message_key(DB.get_message_by_name("HYDP_HEAD"))
    rod = dec.frame_keys(frames) == dec.message_key(DB.get_message_by_name("HYDP_ROD"))
    drop = (head & (t < 1.0)) | (rod & (t > 2.0))  # head starts 1 s late, rod stops 1 s early
    path = bus.write_log(tmp_path / "edges.log", frames.take(np.flatnonzero(~drop)))
    table, bad = dec.decode_log(path, DB, SPECS)
    assert bad["edge_gap"] == 2 and bad["gap"] == 0
    t_abs = table["t_s"] + table.attrs["t0_epoch_s"] - frames.timestamp_s[0]
    assert t_abs.iloc[0] < 0.02 and t_abs.iloc[-1] > 2.95  # the grid spans the log
    assert table.loc[t_abs < 0.98, "positive_pressure_pa"].isna().all()
    assert table.loc[t_abs > 1.02, "positive_pressure_pa"].notna().all()
    assert table.loc[t_abs > 2.02, "gap_negative_pressure_pa"].all()
    assert table.loc[t_abs < 1.98, "negative_pressure_pa"].notna().all()


# --------------------------------------------------------------------------- 3: id matching


def _standard_dbc() -> cantools.database.Database:
    """A DBC whose pressure message has the 11-bit id 0x123 (a CANopen-style transducer)."""
    text = """VERSION ""
BO_ 291 PRESS: 8 Vector__XXX
 SG_ Pressure : 0|16@1+ (2,0) [0|131070] "kPa" Vector__XXX
"""
    return cantools.database.load_string(text, database_format="dbc")


@covers("unknown_id")
def test_standard_ids_match_by_full_id_not_pgn(tmp_path: Path) -> None:
    db = _standard_dbc()
    n = 50
    t = 1_700_000_000_000_000 + np.arange(n, dtype=np.int64) * 10_000
    std_data = np.tile(np.array([0x10, 0x27, 0, 0, 0, 0, 0, 0], np.uint8), (n, 1))  # 20 000 kPa
    pgn0 = np.tile(np.array([0xFF, 0x00, 0, 0, 0, 0, 0, 0], np.uint8), (n, 1))
    frames = bus.Frames.concat(
        [
            bus.Frames(t, np.full(n, 0x123, np.uint32), std_data, np.zeros(n, bool)),
            # J1939 PGN 0 from SA 0x23: (PGN, SA) matching of 0x123 would alias onto it
            bus.Frames(t + 5_000, np.full(n, 0x0C000023, np.uint32), pgn0),
        ]
    ).sorted()
    path = bus.write_log(tmp_path / "std.log", frames)
    assert b" 123#" in path.read_bytes()  # written with a 3-digit (11-bit) id
    specs = dec.mapping_from_params(
        {"positive_pressure_pa": {"message": "PRESS", "signal": "Pressure"}}
    )
    read, _ = bus.read_frames(path)
    assert read.extended.sum() == n and (~read.extended).sum() == n
    signals, bad = dec.decode_signals(read, db, specs)
    _, value = signals["positive_pressure_pa"]
    assert value.size == n and np.allclose(value, 20e6)
    assert bad["unknown_id"] == n
    assert dec.match_rules(db, specs).rule.tolist() == [dec.RULE_STANDARD]
    assert dec.lookup_message(db, 0x123, extended=False).name == "PRESS"
    assert dec.lookup_message(db, 0x0C000023) is None


def test_mapping_whose_messages_share_a_key_is_refused() -> None:
    head = DB.get_message_by_name("HYDP_HEAD")
    clone_id = (head.frame_id & ~(0x7 << 26)) | (3 << 26)  # same PGN and SA, priority 3
    clone = (
        f"BO_ {clone_id | 0x80000000} HYDP_HEAD_P3: 8 Vector__XXX\n"
        ' SG_ Pressure : 0|16@1+ (2,0) [0|131070] "kPa" Vector__XXX\n\n'
    )
    text = DB.as_dbc_string()
    at = text.index("BO_ ")
    twin = cantools.database.load_string(text[:at] + clone + text[at:], database_format="dbc")
    specs = dec.mapping_from_params(
        {
            "positive_pressure_pa": {"message": "HYDP_HEAD", "signal": "Pressure"},
            "negative_pressure_pa": {"message": "HYDP_HEAD_P3", "signal": "Pressure"},
        }
    )
    with pytest.raises(ValueError, match="HYDP_HEAD and HYDP_HEAD_P3 .* match the same frames"):
        dec.match_rules(twin, specs)
    assert set(dec.match_rules(DB, SPECS).rule) == {dec.RULE_J1939}


# --------------------------------------------------------------------------- 4: log ids


@covers("table:log_id")
@pytest.mark.parametrize("log_id", ["../../escape", "a/b", "", "..", "x y", "-lead"])
def test_unsafe_log_ids_are_refused_with_row_and_column(tmp_path: Path, log_id: str) -> None:
    raw = make_raw_dir(tmp_path)
    _edit_csv(raw / "manifest.csv", "log_id", 0, log_id)
    with pytest.raises(mf.TableError, match=r"row 2, column log_id"):
        dec.decode_dataset(raw, tmp_path / "out", SPECS, progress=None)
    assert not (tmp_path / "escape.parquet").exists()


@covers("table:markup")
@pytest.mark.parametrize("column", ["machine", "scenario", "tags"])
def test_markup_in_names_is_refused_before_any_report_prints_it(
    tmp_path: Path, column: str
) -> None:
    raw = make_raw_dir(tmp_path)
    _edit_csv(raw / "manifest.csv", column, 0, "<img src=x onerror=alert(1)>")
    with pytest.raises(mf.TableError, match=rf"row 2, column {column}: .* may only use"):
        mf.read_manifest(raw / "manifest.csv")


def test_output_paths_stay_inside_their_folder(tmp_path: Path) -> None:
    assert (
        mf.output_path(tmp_path, "L60H_000", ".parquet")
        == (tmp_path / "L60H_000.parquet").resolve()
    )
    with pytest.raises(ValueError, match="log_id"):
        mf.output_path(tmp_path, "../x", ".parquet")


# --------------------------------------------------------------------------- 5: ASC and BLF


def _asc_text(frames: bus.Frames, tmp_path: Path) -> list[str]:
    return bus.write_log(tmp_path / "ref.asc", frames).read_text().splitlines()


@covers("truncated_line", "bad_hex", "wrong_dlc")
def test_asc_bad_lines_are_counted_by_kind_with_the_first_named(tmp_path: Path) -> None:
    frames = session_frames().take(slice(0, 300))
    lines = _asc_text(frames, tmp_path)
    first = next(i for i, ln in enumerate(lines) if " Rx " in ln)
    garbage = [f"@@@ noise {k}" for k in range(40)]
    lines = lines[: first + 10] + garbage + lines[first + 10 :]
    k = first + 60
    lines[k] = lines[k].replace(" d 8 ", " d 8 ZZ ", 1)  # bad hex data byte
    lines[k + 1] = lines[k + 1].replace(" d 8 ", " d 7 ", 1)  # 7-byte frame
    lines[k + 2] = lines[k + 2].split(" d 8 ")[0] + " d 8 00 11"  # cut line
    path = tmp_path / "bad.asc"
    path.write_text("\n".join(lines) + "\n")
    got, bad = bus.read_frames(path)
    assert bad["truncated_line"] == 41 and bad["bad_hex"] == 1 and bad["wrong_dlc"] == 1
    assert len(got) == 300 - 3 and bad.unaccounted() == 0
    assert bad.first_bad.startswith(f"line {first + 11}: truncated_line")


def test_asc_of_mostly_garbage_is_not_a_log(tmp_path: Path) -> None:
    lines = _asc_text(session_frames().take(slice(0, 5)), tmp_path)
    path = tmp_path / "junk.asc"
    path.write_text("\n".join(lines + [f"junk {k}" for k in range(50)]) + "\n")
    with pytest.raises(bus.LogParseError, match=r"junk\.asc.*first: line \d+: truncated_line"):
        bus.read_frames(path)


@covers("truncated_record")
def test_truncated_blf_counts_what_it_lost(tmp_path: Path) -> None:
    frames = session_frames()
    path = bus.write_log(tmp_path / "full.blf", frames)
    data = path.read_bytes()
    cut = tmp_path / "cut.blf"
    cut.write_bytes(data[: len(data) // 2])
    got, bad = bus.read_frames(cut)
    assert 0 < len(got) < len(frames)
    assert bad["truncated_record"] == len(frames) - len(got) and bad.unaccounted() == 0
    assert "ends early" in bad.first_bad or "record" in bad.first_bad
    whole, bad_whole = bus.read_frames(path)
    assert len(whole) == len(frames) and bad_whole["truncated_record"] == 0


# --------------------------------------------------------------------------- 6: errors with names


@covers("bad_time")
def test_a_twenty_digit_timestamp_is_a_counted_bad_time(tmp_path: Path) -> None:
    lines = candump_lines(session_frames().take(slice(0, 200)))
    lines[50] = b"(12345678901234567890.000000)" + lines[50].split(b")", 1)[1]
    got, bad = bus.read_frames(write_lines(tmp_path / "t20.log", lines))
    assert (
        bad["bad_time"] == 1 and len(got) == 199 and bad.first_bad.startswith("line 51: bad_time")
    )


def test_an_epoch_zero_logger_clock_is_refused_by_name(tmp_path: Path) -> None:
    frames = session_frames()
    half = len(frames) // 2
    t = frames.timestamp_us.copy()
    t[:half] -= t[0] - 1_000_000  # the logger ran from epoch 1 s until it synced its clock
    path = bus.write_log(tmp_path / "epoch0.log", bus.Frames(t, frames.can_id, frames.data))
    with pytest.raises(ValueError, match=r"epoch0\.log.*spans .* a broken logger clock"):
        dec.decode_log(path, DB, SPECS)


@covers("table:numbers")
@pytest.mark.parametrize(
    ("table", "column", "value", "message"),
    [
        ("manifest.csv", "weighbridge_payload_kg", "~1000 kg", "not a number"),
        ("manifest.csv", "weighbridge_payload_kg", "-5", "below 0"),
        ("manifest.csv", "weighbridge_payload_kg", "inf", "not a finite number"),
        ("machines.csv", "full_scale_load_kg", "0", "must be positive"),
        ("machines.csv", "linkage", "bar-Z", "not one of"),
    ],
)
def test_bad_numbers_and_names_in_the_tables(
    tmp_path: Path, table: str, column: str, value: str, message: str
) -> None:
    raw = make_raw_dir(tmp_path)
    _edit_csv(raw / table, column, 0, value)
    with pytest.raises(mf.TableError, match=rf"{table}, row 2, column {column}: .*{message}"):
        dec.decode_dataset(raw, tmp_path / "out", SPECS, progress=None)


def test_duplicate_machine_and_header_only_manifest(tmp_path: Path) -> None:
    raw = make_raw_dir(tmp_path)
    machines = pd.read_csv(raw / "machines.csv")
    pd.concat([machines, machines]).to_csv(raw / "machines.csv", index=False)
    with pytest.raises(mf.TableError, match=r"column machine: duplicated .* row 2 .* row 3"):
        mf.read_machines(raw / "machines.csv")
    pd.read_csv(raw / "manifest.csv").iloc[:0].to_csv(raw / "manifest.csv", index=False)
    with pytest.raises(mf.TableError, match="no rows"):
        mf.read_manifest(raw / "manifest.csv")


def test_every_failing_log_is_named_with_its_file(tmp_path: Path) -> None:
    raw = make_raw_dir(tmp_path)
    frames = session_frames()
    t = frames.timestamp_us.copy()
    t[: len(t) // 2] -= t[0] - 1_000_000  # an epoch-0 clock: refused by span
    bus.write_log(raw / "logs" / "L60H_000.log", bus.Frames(t, frames.can_id, frames.data))
    (raw / "logs" / "L60H_001.log").write_bytes(b"\x00\x01garbage\n" * 5)
    pattern = r"(?s)2 log\(s\).*L60H_000 \(.*L60H_000\.log\).*spans.*L60H_001 \(.*LogParseError"
    with pytest.raises(ValueError, match=pattern):
        dec.decode_dataset(raw, tmp_path / "out", SPECS, progress=None)


# --------------------------------------------------------------------------- 7: time base


@covers("clock_jump_frames", "clock_jumps")
def test_backward_clock_jump_drops_the_overlap_and_masks_the_seam(tmp_path: Path) -> None:
    frames = session_frames()
    t = frames.timestamp_us.copy()
    k = len(frames) // 2
    seam_us = t[k - 1]
    t[k:] -= 1_000_000  # the logger clock steps back 1 s
    shifted = bus.Frames(t, frames.can_id, frames.data)
    path = tmp_path / "jump.log"  # two writes: the writer clamps time within one call
    path.write_bytes(
        bus.format_candump(shifted.take(slice(0, k)))
        + bus.format_candump(shifted.take(slice(k, None)))
    )
    got, bad = bus.read_frames(path)
    overlap = int((t[k:] < seam_us).sum())
    assert bad["clock_jumps"] == 1 and bad["clock_jump_frames"] == overlap
    assert len(got) == len(frames) - overlap and bad.unaccounted() == 0
    assert bad.breaks_s == [seam_us / 1e6]
    table, _ = dec.decode_log(path, DB, SPECS)
    t_abs = table["t_s"] + table.attrs["t0_epoch_s"]
    near = np.abs(t_abs - seam_us / 1e6) <= 0.2
    assert near.any() and table.loc[near, "gap_any"].all()


@covers("duplicate_time")
def test_duplicated_timestamps_are_counted_and_only_the_first_used(tmp_path: Path) -> None:
    lines = candump_lines(session_frames().take(slice(0, 200)))
    twin = bytearray(lines[20])
    twin[-4] = ord("0") if twin[-4] != ord("0") else ord("1")  # same id and time, other data
    lines.insert(21, bytes(twin))
    lines.insert(40, lines[39])  # an exact copy
    got, bad = bus.read_frames(write_lines(tmp_path / "dup.log", lines))
    assert bad["duplicate_time"] == 2 and len(got) == 200 and bad.unaccounted() == 0
    assert bytes(got.data[20]) == bytes(session_frames().data[20])


@covers("time_outlier")
def test_one_frame_stamped_in_2286_costs_one_frame(tmp_path: Path) -> None:
    lines = candump_lines(session_frames().take(slice(0, 300)))
    lines[100] = b"(9999999999.000000)" + lines[100].split(b")", 1)[1]
    got, bad = bus.read_frames(write_lines(tmp_path / "future.log", lines))
    assert bad["time_outlier"] == 1 and bad["non_monotonic"] == 0 and len(got) == 299


@covers("non_monotonic")
def test_small_reordering_is_sorted_and_counted(tmp_path: Path) -> None:
    lines = candump_lines(session_frames())
    lines[100], lines[101] = lines[101], lines[100]
    got, bad = bus.read_frames(write_lines(tmp_path / "swap.log", lines))
    assert bad["non_monotonic"] == 1 and (np.diff(got.timestamp_us) >= 0).all()


# --------------------------------------------------------------------------- 11: smaller defects


def test_wrong_dlc_names_its_line(tmp_path: Path) -> None:
    lines = candump_lines(session_frames().take(slice(0, 100)))
    lines[7] = lines[7].replace(b"#", b"#00", 1).replace(b"00 R", b" R")  # 9 bytes
    lines[7] = lines[7][: lines[7].index(b"#") + 1] + b"0011223344" + b" R\n"
    _, bad = bus.read_frames(write_lines(tmp_path / "dlc.log", lines))
    assert bad["wrong_dlc"] == 1 and bad.first_bad.startswith("line 8: wrong_dlc")


@pytest.mark.parametrize(
    ("rate_hz", "method"), [(float("nan"), "linear"), (0.0, "linear"), (40.0, "cubic")]
)
def test_bad_grid_settings_fail_before_anything_is_deleted(
    tmp_path: Path, rate_hz: float, method: str
) -> None:
    raw = make_raw_dir(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.parquet").write_bytes(b"x")
    with pytest.raises(ValueError, match=r"decode\.(rate_hz|method)"):
        dec.decode_dataset(raw, out, SPECS, rate_hz=rate_hz, method=method, progress=None)
    assert (out / "keep.parquet").exists()


def test_counts_of_a_clean_dataset_and_the_conservation_column(tmp_path: Path) -> None:
    raw = make_raw_dir(tmp_path)
    _, bad = dec.decode_dataset(raw, tmp_path / "out", SPECS, progress=None)
    assert (bad["frames_unaccounted"] == 0).all()
    assert (bad[["not_available", "gap", "bus_off"]] == 0).all().all()


# --------------------------------------------------------------------------- conservation


def _corrupt_text(text: bytes, ops: list[tuple[int, int, bytes]]) -> bytes:
    lines = text.splitlines(keepends=True)
    for kind, i, junk in ops:
        i %= len(lines)
        if kind == 0:
            lines[i] = b""
        elif kind == 1:
            lines[i] = lines[i][: max(1, len(lines[i]) // 2)]
        else:
            lines[i] = lines[i][:5] + junk + lines[i][5:]
    return b"".join(lines)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    fmt=st.sampled_from([".log", ".log.gz", ".asc", ".blf"]),
    ops=st.lists(
        st.tuples(st.integers(0, 2), st.integers(0, 10**6), st.binary(min_size=1, max_size=5)),
        max_size=6,
    ),
    cut=st.floats(0.3, 1.0),
)
def test_conservation_kept_plus_counted_equals_records(
    tmp_path: Path, fmt: str, ops: list, cut: float
) -> None:
    """Frames kept + frames counted as dropped + non-frame records = records in the file."""
    frames = session_frames().take(slice(0, 150))
    path = bus.write_log(tmp_path / f"c{fmt}", frames)
    if fmt == ".blf":
        data = path.read_bytes()
        path.write_bytes(data[: max(200, int(len(data) * cut))])
    elif fmt == ".log.gz":
        path.write_bytes(gzip.compress(_corrupt_text(gzip.decompress(path.read_bytes()), ops)))
    else:
        path.write_bytes(_corrupt_text(path.read_bytes(), ops))
    try:
        got, bad = bus.read_frames(path)
    except bus.LogParseError as exc:
        assert str(path) in str(exc)
        return
    assert len(got) == bad.frames
    assert bad.unaccounted() == 0, (bad.as_dict(), bad.lines, bad.blank_lines, bad.frames)


# --------------------------------------------------------------------------- coverage


def test_every_bad_kind_has_a_case() -> None:
    missing = [k for k in bus.BAD_KINDS if k not in COVERED]
    assert not missing, f"bad-frame kinds without a corpus case: {missing}"


def test_an_os_error_on_one_log_is_listed_with_its_file(tmp_path: Path, monkeypatch) -> None:
    raw = make_raw_dir(tmp_path)
    real = bus.read_frames

    def flaky(path: Path, max_jump_s: float = 0.25):  # noqa: ANN202
        if path.name == "L60H_001.log":
            raise OSError(5, "Input/output error")
        return real(path, max_jump_s)

    monkeypatch.setattr(bus, "read_frames", flaky)
    with pytest.raises(ValueError, match=r"(?s)1 log\(s\).*L60H_001 \(.*L60H_001\.log\): OSError"):
        dec.decode_dataset(raw, tmp_path / "out", SPECS, progress=None)
