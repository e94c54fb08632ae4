"""Decode stage library: raw CAN logs + DBC + signal mapping -> one 40 Hz SI table per log.

This is where a user's own machine data enters, so every reader tolerates and *counts* what a
field log contains (cut lines, garbage, foreign traffic, n/a values, time jumps, gaps, bus-off)
instead of silently dropping or crashing; a file that is not a log at all is a ``LogParseError``.

Pipeline per log: ``read_frames`` (fast vectorized candump parser; python-can for ASC/BLF) ->
``decode_signals`` (vectorized bit extraction, J1939 matching by (PGN, SA), DBC scaling, unit
conversion to SI) -> ``resample`` (one common grid, never interpolating across a gap).
The ``*_reference`` functions are slow, obviously-correct twins used by tests and benchmarks.

Bad-frame kinds (``BadFrames.counts``), each counted once per occurrence:

* ``truncated_line``: a text line whose structure is incomplete or malformed (cut line, garbage
  outside the hex fields, odd number of data hex digits). Dropped.
* ``bad_hex``: structure fine but the id or data field holds non-hex characters. Dropped.
* ``wrong_dlc``: a well-formed frame whose payload is not 8 bytes (this suite's J1939 messages
  are all 8-byte single frames; other-length traffic is dropped here too). Dropped.
* ``unknown_id``: frames that no mapped message uses (other bus traffic such as EEC1, and unused
  messages of the DBC), plus error and remote frames seen by the reader. Ignored.
* ``not_available``: mapped signal *values* (one per frame and signal) whose raw bits are all
  ones (J1939 "not available") or, for unsigned signals of >= 8 bits, in the J1939
  reserved/error range beyond 0xFA.. -> NaN.
* ``non_monotonic``: frames stamped earlier than an earlier line (logger clock jumps, merged
  files); kept, and the frames are stably sorted by time.
* ``gap``: intervals longer than ``max_gap_s`` between consecutive samples of one feature
  (summed over features); grid instants inside get NaN and the gap mask.
* ``bus_off``: intervals longer than ``max_gap_s`` with no frame at all on the bus (any id).
"""

from __future__ import annotations

import difflib
import gzip
import math
import re
import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import can as pycan
import numpy as np
import pandas as pd
from cantools.database.can import Database, Message, Signal

from lib import can as lcan

FEATURES: tuple[str, ...] = (
    "roll_angle_rad",
    "pitch_angle_rad",
    "pitch_velocity_rad_s",
    "pitch_acceleration_rad_s2",
    "linear_acceleration_m_s2",
    "tilt_angle_rad",
    "boom_angle_rad",
    "boom_velocity_rad_s",
    "boom_acceleration_rad_s2",
    "positive_pressure_pa",
    "negative_pressure_pa",
)
"""The thesis's 11 sensor features, SI; the thesis's names are these without the unit suffix."""

BAD_KINDS: tuple[str, ...] = (
    "truncated_line",
    "bad_hex",
    "wrong_dlc",
    "unknown_id",
    "not_available",
    "non_monotonic",
    "gap",
    "bus_off",
)
TEXT_SUFFIXES = (".log", ".log.gz")
PYTHON_CAN_SUFFIXES = (".asc", ".asc.gz", ".blf")
INDEX_NAME = "index.csv"  # one row per decoded log, joined with manifest and machine table
BAD_FRAMES_NAME = "bad_frames.csv"  # one row per log, every bad-input kind counted
LOG_SUFFIXES = TEXT_SUFFIXES + PYTHON_CAN_SUFFIXES
CAN_ERR_FLAG = 0x20000000  # SocketCAN: the id of an error frame carries this bit
CAN_EFF_MASK = 0x1FFFFFFF
MAX_UNPARSEABLE_FRACTION = 0.5  # more malformed than good lines: not a candump log
G_M_S2 = 9.80665

# name suffix -> SI unit, longest suffix first: the study's naming convention (boom_angle_rad ...)
SI_SUFFIXES: tuple[tuple[str, str], ...] = (
    ("_rad_s2", "rad/s2"),
    ("_rad_s", "rad/s"),
    ("_rad", "rad"),
    ("_m_s2", "m/s2"),
    ("_pa", "Pa"),
    ("_kg", "kg"),
)


def si_unit(name: str) -> str:
    """The SI unit a feature name declares by its suffix (``boom_velocity_rad_s`` -> ``rad/s``)."""
    for suffix, unit in SI_SUFFIXES:
        if name.endswith(suffix):
            return unit
    raise ValueError(f"{name!r} has no unit suffix ({[s for s, _ in SI_SUFFIXES]})")


# feature -> SI unit it must end up in (checked against the DBC unit of the mapped signal)
_FEATURE_SI: dict[str, str] = {f: si_unit(f) for f in FEATURES}

_DEG = math.pi / 180.0
SI_FACTORS: dict[str, tuple[float, str]] = {
    "rad": (1.0, "rad"),
    "deg": (_DEG, "rad"),
    "°": (_DEG, "rad"),
    "rad/s": (1.0, "rad/s"),
    "deg/s": (_DEG, "rad/s"),
    "°/s": (_DEG, "rad/s"),
    "rad/s2": (1.0, "rad/s2"),
    "rad/s^2": (1.0, "rad/s2"),
    "rad/s²": (1.0, "rad/s2"),
    "deg/s2": (_DEG, "rad/s2"),
    "deg/s^2": (_DEG, "rad/s2"),
    "deg/s²": (_DEG, "rad/s2"),
    "°/s2": (_DEG, "rad/s2"),
    "°/s^2": (_DEG, "rad/s2"),
    "°/s²": (_DEG, "rad/s2"),
    "Pa": (1.0, "Pa"),
    "kPa": (1e3, "Pa"),
    "MPa": (1e6, "Pa"),
    "mbar": (1e2, "Pa"),
    "bar": (1e5, "Pa"),
    "psi": (6894.757293168361, "Pa"),
    "m/s2": (1.0, "m/s2"),
    "m/s^2": (1.0, "m/s2"),
    "m/s²": (1.0, "m/s2"),
    "g": (G_M_S2, "m/s2"),
    "mg": (G_M_S2 * 1e-3, "m/s2"),
}
"""DBC unit string -> (factor to SI, SI unit)."""


class LogParseError(ValueError):
    """A file that cannot be read as a CAN log; the message names the file and line."""


@dataclass(frozen=True)
class SignalSpec:
    """One feature's source: DBC message and signal names (units come from the DBC)."""

    feature: str
    message: str
    signal: str


@dataclass
class BadFrames:
    """Counts of every bad-frame kind (``BAD_KINDS``) plus reader bookkeeping.

    ``lines`` = text lines (or python-can messages) read, ``blank_lines`` = empty ones,
    ``frames`` = frames kept; for a text log ``lines == frames + blank_lines + truncated_line +
    bad_hex + wrong_dlc + reader_unknown`` (``reader_unknown``: error/remote frames).
    """

    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(BAD_KINDS, 0))
    lines: int = 0
    blank_lines: int = 0
    frames: int = 0
    reader_unknown: int = 0
    first_bad: str = ""

    def add(self, kind: str, n: int = 1) -> None:
        """Count ``n`` occurrences of ``kind`` (a typo'd kind is an error, not a new key)."""
        if kind not in self.counts:
            raise KeyError(f"unknown bad-frame kind {kind!r}; kinds: {BAD_KINDS}")
        self.counts[kind] += int(n)

    def __getitem__(self, kind: str) -> int:
        return self.counts[kind]

    def merged(self, other: BadFrames) -> BadFrames:
        """Sum of two stages' counts (bookkeeping taken from whichever has it)."""
        out = BadFrames({k: self.counts[k] + other.counts[k] for k in BAD_KINDS})
        out.lines = self.lines or other.lines
        out.blank_lines = self.blank_lines or other.blank_lines
        out.frames = self.frames or other.frames
        out.reader_unknown = self.reader_unknown + other.reader_unknown
        out.first_bad = self.first_bad or other.first_bad
        return out

    def as_dict(self) -> dict[str, int]:
        """Counts only, in ``BAD_KINDS`` order (one row of the bad-frames table)."""
        return {k: int(self.counts[k]) for k in BAD_KINDS}


# --------------------------------------------------------------------------- mapping


def mapping_from_params(signals: Mapping[str, Mapping[str, str]]) -> list[SignalSpec]:
    """``params.yaml`` ``decode.signals`` -> specs in ``FEATURES`` order; clear errors on typos."""
    if not signals:
        raise ValueError("decode.signals is empty: map at least one feature to a DBC signal")
    unknown = sorted(set(signals) - set(FEATURES))
    if unknown:
        raise ValueError(f"unknown feature name(s) {unknown}; features are {list(FEATURES)}")
    specs = []
    for feature in FEATURES:
        if feature not in signals:
            continue
        entry = signals[feature]
        if not isinstance(entry, Mapping):
            raise ValueError(f"decode.signals.{feature} must be {{message: ..., signal: ...}}")
        missing = sorted({"message", "signal"} - set(entry))
        extra = sorted(set(entry) - {"message", "signal"})
        if missing or extra:
            raise ValueError(
                f"decode.signals.{feature}: missing keys {missing}, unexpected keys {extra}"
                " (need exactly message and signal)"
            )
        specs.append(SignalSpec(feature, str(entry["message"]), str(entry["signal"])))
    return specs


_THESIS_TO_FEATURE = {
    "roll_angle_deg": "roll_angle_rad",
    "pitch_angle_deg": "pitch_angle_rad",
    "pitch_rate_deg_s": "pitch_velocity_rad_s",
    "pitch_acc_deg_s2": "pitch_acceleration_rad_s2",
    "linear_acc_m_s2": "linear_acceleration_m_s2",
    "tilt_angle_deg": "tilt_angle_rad",
    "boom_angle_deg": "boom_angle_rad",
    "boom_rate_deg_s": "boom_velocity_rad_s",
    "boom_acc_deg_s2": "boom_acceleration_rad_s2",
    "head_pressure_kpa": "positive_pressure_pa",
    "rod_pressure_kpa": "negative_pressure_pa",
}


def default_mapping() -> dict[str, dict[str, str]]:
    """The simulated fleet's mapping (from ``lib.can.THESIS_SIGNALS``), in params form."""
    out = {}
    for key, (message, signal) in lcan.THESIS_SIGNALS.items():
        out[_THESIS_TO_FEATURE[key]] = {"message": message, "signal": signal}
    return {f: out[f] for f in FEATURES}


def si_factor(message: str, signal: str, unit: str | None, feature: str | None = None) -> float:
    """Factor from the DBC unit to SI; errors name the signal and the unit (and a unit clash)."""
    key = (unit or "").strip()
    if key not in SI_FACTORS:
        raise ValueError(
            f"{message}.{signal}: unknown unit {unit!r}; known units: {sorted(SI_FACTORS)}"
        )
    factor, si = SI_FACTORS[key]
    if feature is not None and _FEATURE_SI.get(feature, si) != si:
        raise ValueError(
            f"{message}.{signal} is in {unit!r} ({si}) but feature {feature} needs "
            f"{_FEATURE_SI[feature]}"
        )
    return factor


def _resolve(db: Database, spec: SignalSpec) -> tuple[Message, Signal]:
    """The DBC message and signal of a spec, with a did-you-mean error."""
    names = [m.name for m in db.messages]
    if spec.message not in names:
        close = difflib.get_close_matches(spec.message, names, n=3)
        raise ValueError(f"{spec.feature}: no message {spec.message!r} in the DBC; close: {close}")
    msg = db.get_message_by_name(spec.message)
    sig_names = [s.name for s in msg.signals]
    if spec.signal not in sig_names:
        raise ValueError(
            f"{spec.feature}: message {spec.message} has no signal {spec.signal!r}; "
            f"signals: {sig_names}"
        )
    sig = msg.get_signal_by_name(spec.signal)
    if sig.is_float or sig.is_multiplexer or sig.multiplexer_ids:
        raise ValueError(f"{spec.message}.{spec.signal}: float/multiplexed signals unsupported")
    if msg.length != 8:
        raise ValueError(f"{spec.message}: only 8-byte messages are supported (J1939 single)")
    return msg, sig


def _pgn_sa(can_id: np.ndarray | int) -> np.ndarray:
    """Matching key (PGN << 8 | SA) of ids: priority and (for PDU1) destination ignored."""
    _, pgn, sa, _ = lcan.j1939_fields_array(np.atleast_1d(np.asarray(can_id, dtype=np.uint32)))
    return pgn.astype(np.int64) << 8 | sa.astype(np.int64)


# --------------------------------------------------------------------------- readers


def _suffix(path: Path) -> str:
    s = [x.lower() for x in path.suffixes]
    return "".join(s[-2:]) if s[-1:] == [".gz"] else "".join(s[-1:])


_HEX_LUT = np.full(256, 255, dtype=np.uint8)
for _i, _c in enumerate(b"0123456789ABCDEF"):
    _HEX_LUT[_c] = _i
for _i, _c in enumerate(b"abcdef"):
    _HEX_LUT[_c] = 10 + _i
_LINE_RE = re.compile(rb"^\((\d+)\.(\d+)\)[ \t]+(\S+)[ \t]+([^\s#]*)#(\S*)(?:[ \t]+(\S+))?$")
_IS_HEX = re.compile(rb"^[0-9A-Fa-f]*$")


def _usec(frac: bytes) -> int:
    """Fraction digits -> microseconds (rounded half up beyond 6 digits)."""
    if len(frac) <= 6:
        return int(frac.ljust(6, b"0"))
    return (int(frac) * 10**6 + 10 ** len(frac) // 2) // 10 ** len(frac)


def _parse_line_slow(line: bytes) -> tuple[str, tuple[int, int, bytes] | None]:
    """One candump line -> (outcome, frame); outcome 'ok', 'blank', 'reader_unknown' or a kind."""
    s = line.strip()
    if not s:
        return "blank", None
    m = _LINE_RE.match(s)
    if m is None or (m.group(6) is not None and m.group(6) not in (b"R", b"T", b"r", b"t")):
        return "truncated_line", None
    sec, frac, _, cid_s, data = m.group(1, 2, 3, 4, 5)
    if not cid_s:
        return "truncated_line", None
    if not _IS_HEX.match(cid_s) or len(cid_s) > 8:
        return "bad_hex", None
    if data[:1] == b"#":  # CAN FD: '##<flags><data>'
        if len(data) < 2 or not _IS_HEX.match(data[1:2]):
            return "bad_hex", None
        data = data[2:]
    cid = int(cid_s, 16)
    if data[:1] in (b"R", b"r") or cid & CAN_ERR_FLAG:  # remote or error frame
        return "reader_unknown", None
    if not _IS_HEX.match(data):
        return "bad_hex", None
    if len(data) % 2:
        return "truncated_line", None
    if len(data) != 16:
        return "wrong_dlc", None
    t_us = int(sec) * 1_000_000 + _usec(frac)
    return "ok", (t_us, cid & CAN_EFF_MASK, bytes.fromhex(data.decode()))


def _fast_group(arr: np.ndarray, starts: np.ndarray, length: int, template: bytes) -> tuple:
    """Vectorized parse of lines of one length laid out like ``template`` (a valid 8-byte line).

    Returns (ok mask, t_us, can_id, data) for the rows; rows failing any check are left for
    the slow path.
    """
    close = template.index(b")")
    dot = template.index(b".")
    hash_ = template.index(b"#")
    rows = arr[starts[:, None] + np.arange(length)]
    ok = (rows[:, 0] == ord("(")) & (rows[:, dot] == ord(".")) & (rows[:, close] == ord(")"))
    ok &= (rows[:, close + 1] == ord(" ")) & (rows[:, hash_ - 9] == ord(" "))
    ok &= rows[:, hash_] == ord("#")
    digits_sec = rows[:, 1:dot].astype(np.int64) - 48
    digits_frac = rows[:, dot + 1 : close].astype(np.int64) - 48
    ok &= ((digits_sec >= 0) & (digits_sec <= 9)).all(axis=1)
    ok &= ((digits_frac >= 0) & (digits_frac <= 9)).all(axis=1)
    chan = rows[:, close + 2 : hash_ - 9]
    ok &= ((chan > 32) & (chan < 127)).all(axis=1)
    nib_id = _HEX_LUT[rows[:, hash_ - 8 : hash_]]
    nib_data = _HEX_LUT[rows[:, hash_ + 1 : hash_ + 17]]
    ok &= (nib_id < 16).all(axis=1) & (nib_data < 16).all(axis=1)
    if length > hash_ + 17:
        ok &= rows[:, hash_ + 17] == ord(" ")
        ok &= np.isin(rows[:, hash_ + 18], np.frombuffer(b"RTrt", np.uint8))
    sec = digits_sec @ (10 ** np.arange(dot - 2, -1, -1, dtype=np.int64))
    n_frac = close - dot - 1
    frac = digits_frac @ (10 ** np.arange(n_frac - 1, -1, -1, dtype=np.int64))
    if n_frac <= 6:
        usec = frac * 10 ** (6 - n_frac)
    else:
        usec = (frac * 10**6 + 10**n_frac // 2) // 10**n_frac
    cid = (nib_id.astype(np.uint32) << (4 * np.arange(7, -1, -1, dtype=np.uint32))).sum(
        axis=1, dtype=np.uint32
    )
    data = (nib_data[:, 0::2] << 4) | nib_data[:, 1::2]
    err = (cid & np.uint32(CAN_ERR_FLAG)) != 0
    ok &= ~err  # error frames go to the slow path, which classifies them
    return ok, sec * 1_000_000 + usec, cid & np.uint32(CAN_EFF_MASK), data.astype(np.uint8)


def _first_template(buf: bytes, starts: np.ndarray, ends: np.ndarray, idx: np.ndarray) -> bytes:
    """A line among ``idx`` that the slow parser accepts as an 8-byte frame (or b"")."""
    for i in idx[:20]:
        line = buf[starts[i] : ends[i]]
        outcome, _ = _parse_line_slow(line)
        if outcome == "ok" and line == line.strip() and line.count(b" ") in (2, 3):
            return line
    return b""


def parse_candump(buf: bytes, name: str = "<bytes>") -> tuple[lcan.Frames, BadFrames]:
    """Parse candump ``-l``/``-L`` text: vectorized for the common layout, per line otherwise.

    Frames are in file order (not yet sorted). Raises ``LogParseError`` when nothing or too
    little of the text is a CAN log.
    """
    arr = np.frombuffer(buf, dtype=np.uint8)
    nl = np.flatnonzero(arr == 10)
    starts = np.concatenate([[0], nl + 1]).astype(np.int64)
    ends = np.concatenate([nl, [arr.size]]).astype(np.int64)
    if starts[-1] == arr.size:  # text ends with a newline: no last segment
        starts, ends = starts[:-1], ends[:-1]
    if ends.size:
        has_cr = (ends > starts) & (arr[np.maximum(ends - 1, 0)] == 13)
        ends = ends - has_cr
    lengths = ends - starts
    n_lines = int(starts.size)
    bad = BadFrames(lines=n_lines)
    done = np.zeros(n_lines, dtype=bool)
    t_parts, id_parts, data_parts, line_parts = [], [], [], []
    values, counts = np.unique(lengths[lengths > 0], return_counts=True)
    for length in values[np.argsort(-counts)][:4]:
        idx = np.flatnonzero(lengths == length)
        if idx.size < 64:
            break
        template = _first_template(buf, starts, ends, idx)
        if not template:
            continue
        ok, t_us, cid, data = _fast_group(arr, starts[idx], int(length), template)
        done[idx[ok]] = True
        t_parts.append(t_us[ok])
        id_parts.append(cid[ok])
        data_parts.append(data[ok])
        line_parts.append(idx[ok])
    slow_t, slow_id, slow_data, slow_line = [], [], [], []
    first_bad = ""
    for i in np.flatnonzero(~done):
        line = buf[starts[i] : ends[i]]
        outcome, frame = _parse_line_slow(line)
        if outcome == "ok":
            slow_t.append(frame[0])
            slow_id.append(frame[1])
            slow_data.append(frame[2])
            slow_line.append(i)
        elif outcome == "blank":
            bad.blank_lines += 1
        elif outcome == "reader_unknown":
            bad.reader_unknown += 1
            bad.add("unknown_id")
        else:
            bad.add(outcome)
            if not first_bad and outcome in ("truncated_line", "bad_hex"):
                first_bad = f"line {i + 1}: {outcome}: {line[:80]!r}"
    if slow_t:
        t_parts.append(np.asarray(slow_t, np.int64))
        id_parts.append(np.asarray(slow_id, np.uint32))
        data_parts.append(np.frombuffer(b"".join(slow_data), np.uint8).reshape(-1, 8))
        line_parts.append(np.asarray(slow_line, np.int64))
    bad.first_bad = first_bad
    if not t_parts:
        where = first_bad or "line 1: empty file"
        raise LogParseError(f"{name}: not a candump log, no CAN frame found ({where})")
    line_no = np.concatenate(line_parts)
    order = np.argsort(line_no, kind="stable")  # back to file order
    frames = lcan.Frames(
        np.concatenate(t_parts)[order],
        np.concatenate(id_parts)[order],
        np.concatenate(data_parts)[order],
    )
    bad.frames = len(frames)
    unparseable = bad["truncated_line"] + bad["bad_hex"]
    if unparseable > MAX_UNPARSEABLE_FRACTION * (n_lines - bad.blank_lines):
        raise LogParseError(
            f"{name}: {unparseable} of {n_lines - bad.blank_lines} lines are not candump "
            f"frames; first: {first_bad}"
        )
    return frames, bad


def _read_bytes(path: Path) -> bytes:
    try:
        if _suffix(path).endswith(".gz"):
            with gzip.open(path, "rb") as f:
                return f.read()
        return path.read_bytes()
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise LogParseError(f"{path}: cannot read ({exc})") from exc


def _read_python_can(path: Path, bad: BadFrames | None) -> lcan.Frames:
    """Frames via ``can.LogReader``; non-8-byte and error/remote frames counted in ``bad``."""
    ts, ids, data = [], [], []
    n = 0
    try:
        reader = pycan.LogReader(str(path))
        for msg in reader:
            n += 1
            if msg.is_error_frame or msg.is_remote_frame:
                if bad is not None:
                    bad.reader_unknown += 1
                    bad.add("unknown_id")
                continue
            payload = bytes(msg.data)
            if len(payload) != 8:
                if bad is not None:
                    bad.add("wrong_dlc")
                continue
            ts.append(round(msg.timestamp * 1e6))
            ids.append(msg.arbitration_id & CAN_EFF_MASK)
            data.append(payload)
    except Exception as exc:  # python-can raises many types on junk; all mean "not a log"
        raise LogParseError(f"{path}: not a readable CAN log at message {n + 1} ({exc!r})") from exc
    if bad is not None:
        bad.lines = n
    if not ts:
        raise LogParseError(f"{path}: no CAN frame found (message 1)")
    arr = np.frombuffer(b"".join(data), np.uint8).reshape(-1, 8).copy()
    return lcan.Frames(np.asarray(ts, np.int64), np.asarray(ids, np.uint32), arr)


def _sort_counted(frames: lcan.Frames, bad: BadFrames) -> lcan.Frames:
    """Count frames stamped before an earlier frame, then stable-sort by time."""
    t = frames.timestamp_us
    if t.size > 1:
        backwards = t[1:] < np.maximum.accumulate(t)[:-1]
        n = int(backwards.sum())
        if n:
            bad.add("non_monotonic", n)
            return frames.sorted()
    return frames


def read_frames(path: Path) -> tuple[lcan.Frames, BadFrames]:
    """Frames of one log (time-sorted) and the reader's counts; format by suffix.

    ``.log``/``.log.gz``: fast vectorized candump parser; ``.asc``/``.asc.gz``/``.blf``:
    python-can. Unreadable files raise ``LogParseError`` naming the file and first bad line.
    """
    path = Path(path)
    suffix = _suffix(path)
    if suffix in TEXT_SUFFIXES:
        frames, bad = parse_candump(_read_bytes(path), str(path))
    elif suffix in PYTHON_CAN_SUFFIXES:
        bad = BadFrames()
        frames = _read_python_can(path, bad)
        bad.frames = len(frames)
    else:
        raise LogParseError(f"{path}: unsupported log suffix {suffix!r}; use {LOG_SUFFIXES}")
    return _sort_counted(frames, bad), bad


def read_frames_reference(path: Path) -> lcan.Frames:
    """Reference reader: python-can's ``LogReader``, any suffix; 8-byte data frames, file order."""
    return _read_python_can(Path(path), None)


# --------------------------------------------------------------------------- decoding


def _raw_bits(word_le: np.ndarray, word_be: np.ndarray, sig: Signal) -> np.ndarray:
    """Raw unsigned bits of one signal for all frames (Intel or Motorola layout)."""
    mask = np.uint64((1 << sig.length) - 1)
    if sig.byte_order == "little_endian":
        return (word_le >> np.uint64(sig.start)) & mask
    msb = 8 * (sig.start // 8) + (7 - sig.start % 8)  # bit index from the MSB of byte 0
    lsb = msb + sig.length - 1
    return (word_be >> np.uint64(63 - lsb)) & mask


def _not_available(raw: np.ndarray, sig: Signal) -> np.ndarray:
    """All-ones raw (J1939 n/a) and, for unsigned >= 8 bit, the reserved/error range."""
    if sig.is_signed:
        return np.zeros(raw.shape, dtype=bool)
    limit = lcan.raw_max_valid(sig.length) if sig.length >= 8 else (1 << sig.length) - 2
    return raw > np.uint64(limit)


def decode_signals(
    frames: lcan.Frames, db: Database, specs: Sequence[SignalSpec]
) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], BadFrames]:
    """Vectorized decode: feature -> (t_s epoch seconds, SI value); n/a raw -> NaN (counted).

    Frames are matched to messages by (PGN, SA), priority ignored; unmatched frames count as
    ``unknown_id``.
    """
    bad = BadFrames()
    keys = _pgn_sa(frames.can_id) if len(frames) else np.zeros(0, np.int64)
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    t_s = frames.timestamp_s
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    used: set[int] = set()
    cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for spec in specs:
        msg, sig = _resolve(db, spec)
        factor = si_factor(msg.name, sig.name, sig.unit, spec.feature)
        key = int(_pgn_sa(msg.frame_id)[0])
        used.add(key)
        if key not in cache:
            lo, hi = np.searchsorted(sorted_keys, [key, key + 1])
            sel = order[lo:hi]  # stable: still time-ordered
            data = np.ascontiguousarray(frames.data[sel])
            cache[key] = (
                sel,
                data.view("<u8").reshape(-1),
                data.view(">u8").reshape(-1),
            )
        sel, word_le, word_be = cache[key]
        raw = _raw_bits(word_le, word_be, sig)
        na = _not_available(raw, sig)
        if sig.is_signed:
            signed = raw.astype(np.int64)
            signed -= (signed >> (sig.length - 1) & 1) << sig.length
            values = signed.astype(float)
        else:
            values = raw.astype(float)
        phys = values * float(sig.scale) + float(sig.offset)
        value = np.where(na, np.nan, phys * factor)
        bad.add("not_available", int(na.sum()))
        out[spec.feature] = (t_s[sel], value)
    bad.add("unknown_id", int((~np.isin(keys, list(used))).sum()))
    return out, bad


def decode_signals_reference(
    frames: lcan.Frames, db: Database, specs: Sequence[SignalSpec]
) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], BadFrames]:
    """Per-frame cantools decode (``lookup_message`` by (PGN, SA)); tests and benchmark only."""
    bad = BadFrames()
    resolved = [(s, *_resolve(db, s)) for s in specs]
    by_msg: dict[str, list] = {}
    for spec, msg, sig in resolved:
        by_msg.setdefault(msg.name, []).append((spec, sig))
    index = {int(_pgn_sa(m.frame_id)[0]): m for m in db.messages if m.name in by_msg}
    rows: dict[str, tuple[list, list]] = {s.feature: ([], []) for s in specs}
    ts = frames.timestamp_s
    for i in range(len(frames)):
        msg = index.get(int(_pgn_sa(int(frames.can_id[i]))[0]))
        if msg is None:
            bad.add("unknown_id")
            continue
        payload = frames.data[i].tobytes()
        phys = db.decode_message(msg.frame_id, payload, decode_choices=False, scaling=True)
        raw = db.decode_message(msg.frame_id, payload, decode_choices=False, scaling=False)
        for spec, sig in by_msg[msg.name]:
            na = not sig.is_signed and bool(
                _not_available(np.asarray([raw[sig.name]], np.uint64), sig)[0]
            )
            factor = si_factor(msg.name, sig.name, sig.unit, spec.feature)
            bad.add("not_available", int(na))
            rows[spec.feature][0].append(ts[i])
            rows[spec.feature][1].append(np.nan if na else float(phys[sig.name]) * factor)
    out = {f: (np.asarray(t, float), np.asarray(v, float)) for f, (t, v) in rows.items()}
    return out, bad


# --------------------------------------------------------------------------- resampling


def resample(
    signals: Mapping[str, tuple[np.ndarray, np.ndarray]],
    rate_hz: float = 40.0,
    max_gap_s: float = 0.25,
    method: str = "linear",
) -> tuple[pd.DataFrame, BadFrames]:
    """All features on one grid ``t_s = k / rate_hz`` from the latest first sample (overlap).

    ``linear`` (default: no half-sample lag or staircase, the better estimate of smooth 100 Hz
    signals at 40 Hz) or ``zoh`` (causal: latest sample at or before the instant). Instants
    between samples more than ``max_gap_s`` apart get NaN, never interpolated; ``gap_<f>`` is
    True wherever ``<f>`` is NaN (gap or n/a). ``attrs["t0_epoch_s"]`` = epoch of ``t_s = 0``.
    """
    if method not in ("linear", "zoh"):
        raise ValueError(f"method must be 'linear' or 'zoh', not {method!r}")
    if rate_hz <= 0 or max_gap_s <= 0:
        raise ValueError("rate_hz and max_gap_s must be positive")
    bad = BadFrames()
    empty = [f for f, (t, _) in signals.items() if len(t) == 0]
    if not signals or empty:
        raise ValueError(f"no samples for feature(s) {empty}: is the mapping right for this log?")
    t0 = max(float(t[0]) for t, _ in signals.values())
    t1 = min(float(t[-1]) for t, _ in signals.values())
    n = max(0, math.floor((t1 - t0) * rate_hz + 1e-6) + 1) if t1 >= t0 else 0
    grid = np.arange(n) / rate_hz
    table: dict[str, np.ndarray] = {"t_s": grid}
    masks = {}
    for feature, (t_abs, v) in signals.items():
        t = np.asarray(t_abs, float) - t0
        v = np.asarray(v, float)
        dt = np.diff(t)
        bad.add("gap", int((dt > max_gap_s).sum()))
        i = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, t.size - 1)
        j = np.minimum(i + 1, t.size - 1)
        span = t[j] - t[i]
        in_gap = span > max_gap_s
        if method == "zoh":
            value = v[i]
        else:
            w = np.divide(grid - t[i], span, out=np.zeros_like(grid), where=span > 0)
            w = np.clip(w, 0.0, 1.0)
            value = np.where(w == 0.0, v[i], v[i] + (v[j] - v[i]) * w)
        value = np.where(in_gap, np.nan, value)
        table[feature] = value
        masks[f"gap_{feature}"] = np.isnan(value)
    frame = pd.DataFrame({**table, **masks})
    frame["gap_any"] = np.logical_or.reduce(list(masks.values())) if masks else np.zeros(n, bool)
    frame.attrs["t0_epoch_s"] = t0
    return frame, bad


def bus_off_periods(frames: lcan.Frames, max_gap_s: float) -> int:
    """Intervals longer than ``max_gap_s`` without any frame on the bus (frames time-sorted)."""
    t = frames.timestamp_us
    return int((np.diff(t) > max_gap_s * 1e6).sum()) if t.size > 1 else 0


def decode_log(
    path: Path,
    db: Database,
    specs: Sequence[SignalSpec],
    rate_hz: float = 40.0,
    max_gap_s: float = 0.25,
    method: str = "linear",
) -> tuple[pd.DataFrame, BadFrames]:
    """One log -> the resampled SI table and all its bad-frame counts."""
    frames, bad_read = read_frames(path)
    signals, bad_decode = decode_signals(frames, db, specs)
    try:
        table, bad_resample = resample(signals, rate_hz, max_gap_s, method)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    bad = bad_read.merged(bad_decode).merged(bad_resample)
    bad.add("bus_off", bus_off_periods(frames, max_gap_s))
    return table, bad


# --------------------------------------------------------------------------- dataset


def _manifest_paths(manifest: pd.DataFrame, logs_dir: Path) -> list[Path]:
    """Log file of each manifest row: ``file`` relative to the raw dir, else ``<log_id>.*``."""
    raw_dir = logs_dir.parent
    out = []
    for _, row in manifest.iterrows():
        if "file" in manifest.columns and isinstance(row["file"], str) and row["file"]:
            out.append(raw_dir / row["file"])
        else:
            hits = [logs_dir / f"{row['log_id']}{s}" for s in LOG_SUFFIXES]
            out.append(next((h for h in hits if h.exists()), hits[0]))
    return out


def check_manifest(manifest: pd.DataFrame, logs_dir: Path) -> None:
    """One ValueError listing manifest rows without a log and log files not in the manifest."""
    logs_dir = Path(logs_dir)
    problems = []
    if "log_id" not in manifest.columns:
        raise ValueError("manifest has no log_id column")
    dup = sorted(manifest["log_id"][manifest["log_id"].duplicated()].astype(str).unique())
    if dup:
        problems.append(f"duplicate log_id(s) in the manifest: {dup}")
    paths = _manifest_paths(manifest, logs_dir)
    root = logs_dir.resolve()
    outside = [str(p) for p in paths if root not in p.resolve().parents]
    if outside:
        problems.append(f"manifest files outside {logs_dir}: {outside}")
    missing = [
        f"{lid} ({p})" for lid, p in zip(manifest["log_id"], paths, strict=True) if not p.is_file()
    ]
    if missing:
        problems.append(f"manifest rows without a log file: {missing}")
    listed = {p.resolve() for p in paths}
    on_disk = [p for p in sorted(logs_dir.rglob("*")) if p.is_file() and _suffix(p) in LOG_SUFFIXES]
    extra = [str(p.relative_to(logs_dir)) for p in on_disk if p.resolve() not in listed]
    if extra:
        problems.append(f"log files not in the manifest: {extra}")
    if problems:
        raise ValueError("manifest and logs disagree:\n  " + "\n  ".join(problems))


MANIFEST_REQUIRED = (
    "log_id",
    "machine",
    "file",
    "weighbridge_payload_kg",
    "scenario",
    "tags",
    "calibration",
)
MACHINES_REQUIRED = ("machine", "full_scale_load_kg", "linkage")


def decode_dataset(
    raw_dir: Path,
    out_dir: Path,
    specs: Sequence[SignalSpec],
    rate_hz: float = 40.0,
    max_gap_s: float = 0.25,
    method: str = "linear",
    dbc_name: str = "fleet.dbc",
    manifest_name: str = "manifest.csv",
    machines_name: str = "machines.csv",
    progress: Callable[[str], None] | None = print,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Decode every manifest log to ``out_dir/<log_id>.parquet``; returns (index, bad frames).

    Reads only ``raw_dir`` (DBC, manifest, machine table, logs); the manifest's simulator-only
    columns (e.g. ``true_payload_kg``) are never carried over. All failing logs in one error.
    """
    import cantools

    raw_dir, out_dir = Path(raw_dir), Path(out_dir)
    db = cantools.database.load_file(str(raw_dir / dbc_name))
    manifest = pd.read_csv(raw_dir / manifest_name, dtype={"log_id": str, "tags": str})
    machines = pd.read_csv(raw_dir / machines_name)
    for table, required, name in (
        (manifest, MANIFEST_REQUIRED, manifest_name),
        (machines, MACHINES_REQUIRED, machines_name),
    ):
        missing = [c for c in required if c not in table.columns]
        if missing:
            raise ValueError(f"{raw_dir / name}: missing column(s) {missing}")
    unknown = sorted(set(manifest["machine"].astype(str)) - set(machines["machine"].astype(str)))
    if unknown:
        raise ValueError(f"machine(s) {unknown} of the manifest are not in {machines_name}")
    check_manifest(manifest, raw_dir / "logs")
    for spec in specs:  # mapping/DBC errors once, before any log
        msg, sig = _resolve(db, spec)
        si_factor(msg.name, sig.name, sig.unit, spec.feature)
    if out_dir.exists():  # a rerun must not leave tables of logs that are gone
        shutil.rmtree(out_dir)
    out_dir.mkdir(parents=True)
    mach = machines.set_index(machines["machine"].astype(str))
    rows, bad_rows, failures = [], [], []
    paths = _manifest_paths(manifest, raw_dir / "logs")
    for k, (row, path) in enumerate(zip(manifest.to_dict("records"), paths, strict=True)):
        try:
            table, bad = decode_log(path, db, specs, rate_hz, max_gap_s, method)
        except ValueError as exc:  # LogParseError included
            failures.append(f"{row['log_id']}: {exc}")
            continue
        out_path = out_dir / f"{row['log_id']}.parquet"
        table.to_parquet(out_path, index=False)
        m = mach.loc[str(row["machine"])]
        rows.append(
            {
                "log_id": row["log_id"],
                "machine": row["machine"],
                "weighbridge_payload_kg": float(row["weighbridge_payload_kg"]),
                "scenario": row["scenario"],
                "tags": "" if pd.isna(row["tags"]) else str(row["tags"]),
                "calibration": bool(row["calibration"]),
                "full_scale_load_kg": float(m["full_scale_load_kg"]),
                "linkage": m["linkage"],
                "n_samples": len(table),
                "duration_s": float(table["t_s"].iloc[-1]) if len(table) else 0.0,
                "gap_fraction": float(table["gap_any"].mean()) if len(table) else 1.0,
                "path": out_path.name,
            }
        )
        bad_rows.append({"log_id": row["log_id"], **bad.as_dict(), "frames": bad.frames})
        if progress and (k + 1) % 20 == 0:
            progress(f"  {k + 1}/{len(paths)} logs decoded")
    if failures:
        raise ValueError(
            f"{len(failures)} log(s) could not be decoded:\n  " + "\n  ".join(failures)
        )
    index = pd.DataFrame(rows)
    bad_table = pd.DataFrame(bad_rows, columns=["log_id", *BAD_KINDS, "frames"])
    index.to_csv(out_dir / INDEX_NAME, index=False)
    bad_table.to_csv(out_dir / BAD_FRAMES_NAME, index=False)
    if progress:
        progress(f"{len(index)} logs decoded to {out_dir}")
    return index, bad_table
