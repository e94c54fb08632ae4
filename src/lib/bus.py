"""The CAN bus layer: J1939 identifiers, frame blocks, and candump/ASC/BLF logs read and written.

Shared by the simulator (which writes logs) and the decode stage (which reads them); it
imports nothing of ``lib``, so either side can change without touching the other.

* **Identifiers.** 29-bit J1939 ids ``priority(3) | EDP | DP | PF | PS | SA``; a decoder
  matches frames by (PGN, SA) and ignores the priority bits (J1939 lets a node change them).
* **Frames.** ``Frames``: a block of 8-byte frames as three numpy arrays (epoch microseconds,
  ids, payload bytes), the unit every reader returns and every writer takes.
* **Reading.** ``read_frames`` is the one reader path: a vectorized candump parser for
  ``.log``/``.log.gz`` and python-can for ``.asc``/``.blf``; it counts what a field log
  contains (cut lines, bad hex, wrong DLC, error/remote frames, time going backwards) in
  ``BadFrames`` instead of dropping it silently. ``read_frames_reference`` (python-can's
  ``LogReader`` for every format) is the obviously-correct twin the tests hold it to.
* **Writing.** ``write_log``: a vectorized candump writer byte-identical to python-can's
  ``CanutilsLogWriter`` (``write_log_python_can``, the reference), ASC/BLF via python-can.

Bad-frame kinds (``BadFrames.counts``), each counted once per occurrence; the reader fills the
first ones, ``lib.decode`` the rest:

* ``truncated_line``: a text line whose structure is incomplete or malformed (cut line, garbage
  outside the hex fields, odd number of data hex digits). Dropped.
* ``bad_hex``: structure fine but the id or data field holds non-hex characters. Dropped.
* ``wrong_dlc``: a well-formed frame whose payload is not 8 bytes (J1939 single frames are
  8 bytes; other-length traffic is dropped here too). Dropped.
* ``unknown_id``: error and remote frames seen by the reader, plus (counted by the decoder)
  frames that no mapped message uses. Ignored.
* ``not_available``: (decoder) mapped signal values whose raw bits are J1939 "not available"
  or error range -> NaN.
* ``non_monotonic``: frames stamped earlier than an earlier line (logger clock jumps, merged
  files); kept, and the frames are stably sorted by time.
* ``gap``: (decoder) intervals longer than ``max_gap_s`` between samples of one feature.
* ``bus_off``: (decoder) intervals longer than ``max_gap_s`` with no frame at all on the bus.
"""

from __future__ import annotations

import gzip
import io
import re
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import numba
import numpy as np
from can.io.blf import BLFParseError

# --------------------------------------------------------------------------- J1939 identifiers

PDU2_MIN_PF = 240  # PF >= 240: PDU2 (broadcast, PS = group extension)


def j1939_can_id(
    pgn: int, source_address: int, priority: int = 6, destination_address: int = 0xFF
) -> int:
    """29-bit J1939 identifier; for PDU1 PGNs (PF < 240) the PS byte is the destination."""
    if not (0 <= priority <= 7 and 0 <= pgn < 1 << 18 and 0 <= source_address <= 0xFF):
        raise ValueError("priority 0..7, PGN 18 bit, SA 8 bit")
    pf = (pgn >> 8) & 0xFF
    if pf < PDU2_MIN_PF:
        pgn = (pgn & 0x3FF00) | (destination_address & 0xFF)
    return (priority << 26) | (pgn << 8) | source_address


@dataclass(frozen=True)
class J1939Id:
    """Fields of a J1939 identifier (``destination_address`` is 0xFF for PDU2 = global)."""

    priority: int
    pgn: int
    source_address: int
    destination_address: int


def j1939_fields(can_id: int) -> J1939Id:
    """Decompose a 29-bit J1939 identifier."""
    prio, pgn, sa, da = j1939_fields_array(np.asarray([can_id], dtype=np.uint32))
    return J1939Id(int(prio[0]), int(pgn[0]), int(sa[0]), int(da[0]))


def j1939_fields_array(
    can_id: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised decomposition: (priority, PGN, SA, DA) arrays."""
    cid = np.asarray(can_id, dtype=np.uint32) & np.uint32(0x1FFFFFFF)
    prio = (cid >> 26) & 0x7
    sa = cid & 0xFF
    pf = (cid >> 16) & 0xFF
    ps = (cid >> 8) & 0xFF
    edp_dp = (cid >> 24) & 0x3
    pdu1 = pf < PDU2_MIN_PF
    pgn = (edp_dp << 16) | (pf << 8) | np.where(pdu1, 0, ps)
    da = np.where(pdu1, ps, 0xFF)
    return prio, pgn, sa, da


def raw_max_valid(length: int) -> int:
    """Largest J1939 valid raw value (0xFA, 0xFAFF, 0xFAFFFF...; all-ones-minus-one below 8 bit)."""
    if length < 8:
        return (1 << length) - 2
    return ((0xFA + 1) << (length - 8)) - 1


def raw_not_available(length: int) -> int:
    """All-ones raw value: J1939 "not available"."""
    return (1 << length) - 1


# --------------------------------------------------------------------------- frames


@dataclass(frozen=True)
class Frames:
    """A block of 8-byte CAN frames: epoch microseconds, ids, payload bytes, id kind.

    ``extended`` tells 29-bit from 11-bit (standard) ids, which decoders match by different
    rules; it defaults to all extended (J1939).
    """

    timestamp_us: np.ndarray  # int64, microseconds since the Unix epoch
    can_id: np.ndarray  # uint32, 29-bit (extended) or 11-bit (standard)
    data: np.ndarray  # uint8, shape (n, 8)
    extended: np.ndarray | None = None  # bool per frame; None: all extended

    def __post_init__(self) -> None:
        if self.extended is None:
            object.__setattr__(self, "extended", np.ones(self.can_id.shape[0], dtype=bool))

    def __len__(self) -> int:
        return int(self.can_id.shape[0])

    @property
    def timestamp_s(self) -> np.ndarray:
        """Timestamps as float seconds (exact to the microsecond below year 2242)."""
        return self.timestamp_us / 1e6

    @staticmethod
    def empty() -> Frames:
        """No frames."""
        return Frames(np.zeros(0, np.int64), np.zeros(0, np.uint32), np.zeros((0, 8), np.uint8))

    @staticmethod
    def concat(parts: Iterable[Frames]) -> Frames:
        """Concatenate blocks (no re-ordering)."""
        parts = list(parts)
        if not parts:
            return Frames.empty()
        return Frames(
            np.concatenate([p.timestamp_us for p in parts]),
            np.concatenate([p.can_id for p in parts]),
            np.concatenate([p.data for p in parts]),
            np.concatenate([p.extended for p in parts]),
        )

    def take(self, index: np.ndarray) -> Frames:
        """Subset / re-order."""
        return Frames(
            self.timestamp_us[index], self.can_id[index], self.data[index], self.extended[index]
        )

    def sorted(self) -> Frames:
        """Time order (stable: ties keep their order)."""
        return self.take(np.argsort(self.timestamp_us, kind="stable"))


# --------------------------------------------------------------------------- bad input

BAD_KINDS: tuple[str, ...] = (
    "truncated_line",
    "bad_hex",
    "wrong_dlc",
    "bad_time",
    "truncated_record",
    "unknown_id",
    "not_available",
    "non_monotonic",
    "time_outlier",
    "clock_jump_frames",
    "clock_jumps",
    "duplicate_time",
    "gap",
    "edge_gap",
    "bus_off",
)
DROPPED_KINDS: tuple[str, ...] = (  # frames in the file that are not kept, by why
    "truncated_line",
    "bad_hex",
    "wrong_dlc",
    "bad_time",
    "truncated_record",
    "time_outlier",
    "clock_jump_frames",
    "duplicate_time",
)
MAX_EXCURSION_FRAMES = 8  # a longer run off the time line is a clock jump, not a glitch
END_GLITCH_S = 3600.0  # a first/last frame this far from the rest of the log is a clock glitch
MAX_SECONDS_DIGITS = 11  # epoch seconds beyond year 5138: a broken clock, not a time
TEXT_SUFFIXES = (".log", ".log.gz")
PYTHON_CAN_SUFFIXES = (".asc", ".asc.gz", ".blf")
LOG_SUFFIXES = TEXT_SUFFIXES + PYTHON_CAN_SUFFIXES
CAN_ERR_FLAG = 0x20000000  # SocketCAN: the id of an error frame carries this bit
CAN_EFF_MASK = 0x1FFFFFFF
MAX_UNPARSEABLE_FRACTION = 0.5  # more malformed than good lines: not a candump log


class LogParseError(ValueError):
    """A file that cannot be read as a CAN log; the message names the file and line."""


@dataclass
class BadFrames:
    """Counts of every bad-frame kind (``BAD_KINDS``) plus reader bookkeeping.

    ``lines`` = records in the file (text lines, or python-can messages plus the lines it
    skipped), ``blank_lines`` = empty or header lines, ``frames`` = frames kept,
    ``reader_unknown`` = error/remote frames. Conservation: ``lines == blank_lines + frames +
    reader_unknown + sum(DROPPED_KINDS)``; ``unaccounted()`` is what breaks it (0 when every
    dropped frame is counted). ``breaks_s``: epoch times where the time base was broken (a
    clock jump), which the resampler masks.
    """

    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(BAD_KINDS, 0))
    lines: int = 0
    blank_lines: int = 0
    frames: int = 0
    reader_unknown: int = 0
    first_bad: str = ""
    breaks_s: list[float] = field(default_factory=list)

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
        out.breaks_s = [*self.breaks_s, *other.breaks_s]
        return out

    def unaccounted(self) -> int:
        """Records of the file neither kept nor counted as dropped (0 unless a reader is wrong)."""
        dropped = sum(self.counts[k] for k in DROPPED_KINDS)
        return self.lines - self.blank_lines - self.frames - self.reader_unknown - dropped

    def as_dict(self) -> dict[str, int]:
        """Counts only, in ``BAD_KINDS`` order (one row of the bad-frames table)."""
        return {k: int(self.counts[k]) for k in BAD_KINDS}


# --------------------------------------------------------------------------- readers


def log_suffix(path: Path) -> str:
    """The format suffix of a log name: ``.log``, ``.log.gz``, ``.asc``, ``.blf`` ..."""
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


def _parse_line_slow(line: bytes) -> tuple[str, tuple[int, int, bytes, bool] | None]:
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
    if len(sec.lstrip(b"0")) > MAX_SECONDS_DIGITS:
        return "bad_time", None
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
    extended = len(cid_s) > 3  # candump (and python-can): 3 hex digits = an 11-bit id
    return "ok", (t_us, cid & CAN_EFF_MASK, bytes.fromhex(data.decode()), extended)


@numba.njit(cache=True, nogil=True)
def _parse_fixed_lines(
    arr: np.ndarray, starts: np.ndarray, dot: int, close: int, hash_: int, has_dir: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Compiled per-line loop behind ``_fast_group``: the checks and fields of one layout.

    One pass over each line's bytes, no temporaries (the numpy version of the same checks cost
    ~0.6 us per frame in strided column operations, most of decode's time).
    """
    n = starts.size
    ok = np.zeros(n, dtype=np.bool_)
    t_us = np.zeros(n, dtype=np.int64)
    cid_out = np.zeros(n, dtype=np.uint32)
    data = np.zeros((n, 8), dtype=np.uint8)
    n_frac = close - dot - 1
    for r in range(n):
        s = starts[r]
        good = arr[s] == 40 and arr[s + dot] == 46 and arr[s + close] == 41
        good = good and arr[s + close + 1] == 32 and arr[s + hash_ - 9] == 32
        good = good and arr[s + hash_] == 35
        sec = np.int64(0)
        for j in range(1, dot):
            d = np.int64(arr[s + j]) - 48
            if d < 0 or d > 9:
                good = False
            sec = sec * 10 + d
        frac = np.int64(0)
        for j in range(dot + 1, close):
            d = np.int64(arr[s + j]) - 48
            if d < 0 or d > 9:
                good = False
            frac = frac * 10 + d
        for j in range(close + 2, hash_ - 9):
            c = arr[s + j]
            if c <= 32 or c >= 127:
                good = False
        cid = np.uint32(0)
        for j in range(hash_ - 8, hash_):
            h = _HEX_LUT[arr[s + j]]
            if h > 15:
                good = False
            cid = (cid << np.uint32(4)) | np.uint32(h & 15)
        for k in range(8):
            hi = _HEX_LUT[arr[s + hash_ + 1 + 2 * k]]
            lo = _HEX_LUT[arr[s + hash_ + 2 + 2 * k]]
            if hi > 15 or lo > 15:
                good = False
            data[r, k] = ((hi & 15) << 4) | (lo & 15)
        if has_dir:
            c = arr[s + hash_ + 18]
            if arr[s + hash_ + 17] != 32 or not (c == 82 or c == 84 or c == 114 or c == 116):
                good = False  # 'R', 'T', 'r', 't'
        if n_frac <= 6:
            usec = frac * 10 ** (6 - n_frac)
        else:
            scale = np.int64(10) ** n_frac
            usec = (frac * 1_000_000 + scale // 2) // scale
        if cid & np.uint32(CAN_ERR_FLAG):
            good = False  # error frames go to the slow path, which classifies them
        ok[r] = good
        t_us[r] = sec * 1_000_000 + usec
        cid_out[r] = cid & np.uint32(CAN_EFF_MASK)
    return ok, t_us, cid_out, data


def _fast_group(arr: np.ndarray, starts: np.ndarray, length: int, template: bytes) -> tuple:
    """Vectorized parse of lines of one length laid out like ``template`` (a valid 8-byte line).

    Returns (ok mask, t_us, can_id, data) for the rows; rows failing any check are left for
    the slow path.
    """
    close = template.index(b")")
    dot = template.index(b".")
    hash_ = template.index(b"#")
    if dot - 1 > MAX_SECONDS_DIGITS:  # would overflow int64 seconds: the slow path counts it
        n = starts.shape[0]
        empty = np.zeros(n, np.int64), np.zeros(n, np.uint32), np.zeros((n, 8), np.uint8)
        return (np.zeros(n, dtype=bool), *empty)
    has_dir = length > hash_ + 17
    return _parse_fixed_lines(
        arr, np.ascontiguousarray(starts, np.int64), dot, close, hash_, has_dir
    )


def _first_template(buf: bytes, starts: np.ndarray, ends: np.ndarray, idx: np.ndarray) -> bytes:
    """A line among ``idx`` that the slow parser accepts as an 8-byte frame (or b"")."""
    for i in idx[:20]:
        line = buf[starts[i] : ends[i]]
        outcome, _ = _parse_line_slow(line)
        if outcome == "ok" and line == line.strip() and line.count(b" ") in (2, 3):
            return line
    return b""


def _length_counts(lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct non-zero line lengths and how often each occurs (``np.unique``'s answer,
    by counting when the lines are short, as every candump line is)."""
    positive = lengths[lengths > 0]
    if positive.size and int(positive.max()) <= 4096:
        tally = np.bincount(positive)
        values = np.flatnonzero(tally)
        return values, tally[values]
    return np.unique(positive, return_counts=True)


def parse_candump(buf: bytes, name: str = "<bytes>") -> tuple[Frames, BadFrames]:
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
    t_parts, id_parts, data_parts, line_parts, ext_parts = [], [], [], [], []
    values, counts = _length_counts(lengths)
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
        ext_parts.append(np.ones(int(ok.sum()), dtype=bool))  # the template has an 8-digit id
    slow_t, slow_id, slow_data, slow_line, slow_ext = [], [], [], [], []
    first_bad = ""
    for i in np.flatnonzero(~done):
        line = buf[starts[i] : ends[i]]
        outcome, frame = _parse_line_slow(line)
        if outcome == "ok":
            slow_t.append(frame[0])
            slow_id.append(frame[1])
            slow_data.append(frame[2])
            slow_ext.append(frame[3])
            slow_line.append(i)
        elif outcome == "blank":
            bad.blank_lines += 1
        elif outcome == "reader_unknown":
            bad.reader_unknown += 1
            bad.add("unknown_id")
        else:
            bad.add(outcome)
            if not first_bad and outcome in DROPPED_KINDS:
                first_bad = f"line {i + 1}: {outcome}: {line[:80]!r}"
    if slow_t:
        t_parts.append(np.asarray(slow_t, np.int64))
        id_parts.append(np.asarray(slow_id, np.uint32))
        data_parts.append(np.frombuffer(b"".join(slow_data), np.uint8).reshape(-1, 8))
        line_parts.append(np.asarray(slow_line, np.int64))
        ext_parts.append(np.asarray(slow_ext, dtype=bool))
    bad.first_bad = first_bad
    if not t_parts:
        where = first_bad or "line 1: empty file"
        raise LogParseError(f"{name}: not a candump log, no CAN frame found ({where})")
    line_no = np.concatenate(line_parts)
    frames = Frames(
        np.concatenate(t_parts),
        np.concatenate(id_parts),
        np.concatenate(data_parts),
        np.concatenate(ext_parts),
    )
    if line_no.size > 1 and (np.diff(line_no) < 0).any():
        frames = frames.take(np.argsort(line_no, kind="stable"))  # back to file order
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
        if log_suffix(path).endswith(".gz"):
            with gzip.open(path, "rb") as f:
                return f.read()
        return path.read_bytes()
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise LogParseError(f"{path}: cannot read ({exc})") from exc


def _frames_of(messages: Iterable[can.Message], bad: BadFrames | None) -> Frames:
    """8-byte data frames of python-can messages; error/remote and other lengths counted."""
    ts, ids, data, ext = [], [], [], []
    for msg in messages:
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
        ext.append(bool(msg.is_extended_id))
    arr = np.frombuffer(b"".join(data), np.uint8).reshape(-1, 8).copy()
    return Frames(np.asarray(ts, np.int64), np.asarray(ids, np.uint32), arr, np.asarray(ext, bool))


def _read_python_can(path: Path, bad: BadFrames | None) -> Frames:
    """Frames via python-can: ``LogReader`` as is when ``bad`` is None (the reference), else
    the counted readers (ASC lines classified first, BLF checked against its header)."""
    suffix = log_suffix(path)
    messages: list[can.Message] = []
    try:
        if bad is not None and suffix in (".asc", ".asc.gz"):
            messages = _read_asc_counted(path, bad)
        elif bad is not None and suffix == ".blf":
            messages = _read_blf_counted(path, bad)
        else:
            messages.extend(can.LogReader(str(path)))
            if bad is not None:
                bad.lines = len(messages)
    except LogParseError:
        raise
    except Exception as exc:  # python-can raises many types on junk; all mean "not a log"
        at = len(messages) + 1
        raise LogParseError(f"{path}: not a readable CAN log at record {at} ({exc!r})") from exc
    frames = _frames_of(messages, bad)
    if not len(frames):
        raise LogParseError(f"{path}: no CAN frame found ({(bad and bad.first_bad) or 'record 1'})")
    return frames


# ASC lines (python-can's ASCWriter and Vector's format): what each one is
_ASC_META = re.compile(
    r"^(date\s|base\s|//|(no\s+)?internal\s+events|begin\s+triggerblock|end\s+triggerblock"
    r"|\d+\.\d+\s+start\s+of\s+measurement)",
    re.IGNORECASE,
)
_ASC_EVENT = re.compile(r"^(\d+\.\d+)\s+(\S+)\s+(.*)$")
_ASC_WORD = re.compile(r"^[A-Za-z][A-Za-z0-9]*:?(\s|$)")


def _asc_frame_outcome(rest: str, base: int) -> str:
    """'ok', a bad kind, or 'other' (a non-frame event) for an event line after the channel."""
    tokens = rest.split()
    if tokens and tokens[0].lower().startswith("errorframe"):
        return "ok"  # python-can yields an error frame: counted as reader_unknown
    if len(tokens) < 2 or tokens[1] not in ("Rx", "Tx"):
        return "other" if _ASC_WORD.match(rest) else "truncated_line"
    digits = "0123456789abcdefABCDEF" if base == 16 else "0123456789"
    ident = tokens[0][:-1] if tokens[0][-1:] in ("x", "X") else tokens[0]
    if not ident or any(c not in digits for c in ident):
        return "bad_hex"
    if len(tokens) < 3 or tokens[2].lower() not in ("d", "r"):
        return "truncated_line"
    if tokens[2].lower() == "r":
        return "ok"  # remote frame: reader_unknown
    if len(tokens) < 4 or any(c not in digits for c in tokens[3]):
        return "truncated_line" if len(tokens) < 4 else "bad_hex"
    dlc = int(tokens[3], base)
    payload = tokens[4 : 4 + dlc]
    if len(payload) < dlc:
        return "truncated_line"
    if any(len(b) > 2 or any(c not in digits for c in b) for b in payload):
        return "bad_hex"
    return "ok"


def _read_asc_counted(path: Path, bad: BadFrames) -> list[can.Message]:
    """ASC messages with every line accounted for: frames (to python-can), header and other
    events (``blank_lines``), malformed lines counted by kind with the first one named."""
    text = _read_bytes(path).decode("utf-8", errors="replace")
    lines = text.splitlines()
    base, passed, frame_lines, first_bad = 16, [], 0, ""
    for number, raw in enumerate(lines, start=1):
        line = raw.strip()
        event = _ASC_EVENT.match(line)
        if not line or _ASC_META.match(line):
            bad.blank_lines += 1
            if line.lower().startswith("base "):
                base = 10 if " dec" in line.lower() else 16
            passed.append(raw)
            continue
        if event is None:
            outcome = "truncated_line"
        elif event.group(2) == "CANFD":
            outcome = "ok"  # python-can reads it; a payload other than 8 bytes is wrong_dlc
        elif event.group(2).isdigit():
            outcome = _asc_frame_outcome(event.group(3), base)
        else:
            outcome = "other"
        if outcome == "ok":
            passed.append(raw)
            frame_lines += 1
        elif outcome == "other":
            bad.blank_lines += 1
        else:
            bad.add(outcome)
            first_bad = first_bad or f"line {number}: {outcome}: {line[:80]!r}"
    bad.lines, bad.first_bad = len(lines), first_bad
    unparseable = bad["truncated_line"] + bad["bad_hex"]
    if unparseable > MAX_UNPARSEABLE_FRACTION * max(len(lines) - bad.blank_lines, 1):
        raise LogParseError(f"{path}: {unparseable} lines are not ASC frames; first: {first_bad}")
    return list(can.ASCReader(io.StringIO("\n".join(passed) + "\n")))


def _read_blf_counted(path: Path, bad: BadFrames) -> list[can.Message]:
    """BLF messages, checked against the header: a file shorter than its header says is
    truncated, and the objects it lost are counted (``truncated_record``)."""
    reader = can.BLFReader(str(path))
    messages: list[can.Message] = []
    try:
        messages.extend(reader)
    except (BLFParseError, zlib.error, struct.error) as exc:
        bad.first_bad = f"record {len(messages) + 1}: {exc!r}"
    declared = int(reader.object_count)
    short = Path(path).stat().st_size < int(reader.file_size)
    if short or bad.first_bad:
        lost = max(declared - len(messages), 0)
        bad.add("truncated_record", lost)
        bad.first_bad = bad.first_bad or f"record {len(messages) + 1}: file ends early"
        bad.lines = len(messages) + lost
    else:  # objects python-can does not read (other event types) are not frames
        bad.lines = max(declared, len(messages))
        bad.blank_lines += bad.lines - len(messages)
    return messages


def _time_excursions(t: np.ndarray, jump_us: int) -> np.ndarray:
    """Indices of short runs (at most ``MAX_EXCURSION_FRAMES``) stamped more than ``jump_us``
    away from the frames around them, which agree with each other; at the ends of the log,
    runs ``END_GLITCH_S`` away from the rest."""
    breaks = np.flatnonzero(np.abs(np.diff(t)) > jump_us)  # a break lies between i and i + 1
    out: list[int] = []
    for a, b in zip(breaks[:-1], breaks[1:], strict=True):
        if b - a <= MAX_EXCURSION_FRAMES and abs(int(t[b + 1]) - int(t[a])) <= jump_us:
            out.extend(range(a + 1, b + 1))
    far_us = int(END_GLITCH_S * 1e6)  # a first/last frame after a long silence is real
    if breaks.size:
        first, last = int(breaks[0]), int(breaks[-1])
        if first + 1 <= MAX_EXCURSION_FRAMES and abs(int(t[first + 1]) - int(t[first])) > far_us:
            out.extend(range(0, first + 1))
        if (
            t.size - 1 - last <= MAX_EXCURSION_FRAMES
            and abs(int(t[last + 1]) - int(t[last])) > far_us
        ):
            out.extend(range(last + 1, t.size))
    return np.unique(np.asarray(out, np.int64))


def _backward_runs(t: np.ndarray, jump_us: int) -> list[tuple[int, int, int]]:
    """(start, stop, resume_us) of each run stamped more than ``jump_us`` before the time
    already reached: from the jump until the clock is back where it was."""
    runs, start = [], 0
    while start < t.size:
        reached = np.maximum.accumulate(t[start:])
        before = np.concatenate([[t[start]], reached[:-1]])
        jumps = np.flatnonzero(t[start:] < before - jump_us)
        if not jumps.size:
            break
        first = start + int(jumps[0])
        resume = int(before[jumps[0]])
        back = np.flatnonzero(t[first:] >= resume)
        stop = first + int(back[0]) if back.size else t.size
        runs.append((first, stop, resume))
        start = stop
    return runs


def repair_time(frames: Frames, bad: BadFrames, max_jump_s: float) -> Frames:
    """The time-base policy, in file order; every dropped frame counted, every break noted.

    1. A few frames (at most ``MAX_EXCURSION_FRAMES``) stamped more than ``max_jump_s`` away
       from the frames around them, which agree with each other, are a clock glitch: dropped
       (``time_outlier``), so one frame stamped in 2286 costs one frame, not the rest of the
       log; so are a first or last few frames ``END_GLITCH_S`` away from the rest.
    2. A clock that jumps back by more than ``max_jump_s``: the frames from the jump until the
       clock is back at the time it had reached are dropped (``clock_jump_frames``, events in
       ``clock_jumps``); their stamps overlap data already kept, so merging them would mix two
       moments. The seam goes to ``bad.breaks_s`` and the resampler masks it.
    3. Smaller reorderings (buffers of merged interfaces) are kept and stably sorted
       (``non_monotonic``: frames stamped before an earlier one).
    4. Frames of one id with one timestamp: the first is kept, the others dropped
       (``duplicate_time``), whatever their data.
    """
    jump_us = int(round(max_jump_s * 1e6))
    keep = np.ones(len(frames), dtype=bool)
    outliers = _time_excursions(frames.timestamp_us, jump_us)
    keep[outliers] = False
    bad.add("time_outlier", outliers.size)
    if outliers.size:
        frames = frames.take(np.flatnonzero(keep))
    keep = np.ones(len(frames), dtype=bool)
    runs = _backward_runs(frames.timestamp_us, jump_us)
    for start, stop, resume_us in runs:
        keep[start:stop] = False
        bad.add("clock_jump_frames", stop - start)
        bad.add("clock_jumps")
        bad.breaks_s.append(resume_us / 1e6)
    if runs:
        frames = frames.take(np.flatnonzero(keep))
    t = frames.timestamp_us
    if t.size > 1:
        backwards = int((t[1:] < np.maximum.accumulate(t)[:-1]).sum())
        if backwards:
            bad.add("non_monotonic", backwards)
            frames = frames.sorted()
    frames = _drop_duplicate_times(frames, bad)
    bad.frames = len(frames)
    return frames


def _drop_duplicate_times(frames: Frames, bad: BadFrames) -> Frames:
    """Keep the first frame of each (id, timestamp); count the others as ``duplicate_time``.

    ``frames`` is time-sorted, so a duplicate shares its stamp with its neighbour: only the
    frames in runs of one stamp are searched (none, in a healthy log).
    """
    if len(frames) < 2:
        return frames
    t = frames.timestamp_us
    tied = np.flatnonzero(t[1:] == t[:-1])
    if not tied.size:
        return frames
    candidates = np.unique(np.concatenate([tied, tied + 1]))
    sub = np.lexsort((t[candidates], frames.can_id[candidates]))
    order = candidates[sub]
    same = (np.diff(frames.can_id[order].astype(np.int64)) == 0) & (
        np.diff(frames.timestamp_us[order]) == 0
    )
    if not same.any():
        return frames
    drop = order[1:][same]
    bad.add("duplicate_time", drop.size)
    keep = np.ones(len(frames), dtype=bool)
    keep[drop] = False
    return frames.take(np.flatnonzero(keep))


def read_frames(path: Path, max_jump_s: float = 0.25) -> tuple[Frames, BadFrames]:
    """Frames of one log (time-sorted, ``repair_time`` applied) and the reader's counts.

    ``.log``/``.log.gz``: fast vectorized candump parser; ``.asc``/``.asc.gz``/``.blf``:
    python-can. Unreadable files raise ``LogParseError`` naming the file and first bad line.
    ``max_jump_s``: the time step beyond which the clock is broken (``decode.max_gap_s``).
    """
    path = Path(path)
    suffix = log_suffix(path)
    if suffix in TEXT_SUFFIXES:
        frames, bad = parse_candump(_read_bytes(path), str(path))
    elif suffix in PYTHON_CAN_SUFFIXES:
        bad = BadFrames()
        frames = _read_python_can(path, bad)
        bad.frames = len(frames)
    else:
        raise LogParseError(f"{path}: unsupported log suffix {suffix!r}; use {LOG_SUFFIXES}")
    return repair_time(frames, bad, max_jump_s), bad


def read_frames_reference(path: Path) -> Frames:
    """Reference reader: python-can's ``LogReader``, any suffix; 8-byte data frames, file order."""
    return _read_python_can(Path(path), None)


# --------------------------------------------------------------------------- log writing

_HEX = np.frombuffer(b"0123456789ABCDEF", dtype=np.uint8)
_DIGITS = np.frombuffer(b"0123456789", dtype=np.uint8)


def _text_table(table: np.ndarray, dtype: type[np.unsignedinteger]) -> np.ndarray:
    """Rows of ASCII bytes (k, itemsize) as one native ``dtype`` value each: writing the value
    into a line writes the row's text (its bytes in memory are the text), whatever the host's
    byte order."""
    return np.ascontiguousarray(table, dtype=np.uint8).view(dtype).ravel()


def _decimal_digits(n_values: int, n_digits: int) -> np.ndarray:
    """(n_values, n_digits) ASCII digits of 0 .. n_values - 1, zero-padded."""
    powers = 10 ** np.arange(n_digits - 1, -1, -1)
    return _DIGITS[(np.arange(n_values)[:, None] // powers) % 10]


_HEX_BYTE = _HEX[(np.arange(256)[:, None] >> np.array([4, 0])) & 0xF]  # (256, 2): "00".."FF"
_U16 = np.arange(1 << 16)
_U16_NATIVE_BYTES = _U16.astype(np.uint16).view(np.uint8).reshape(-1, 2)  # in memory order
# a 16-bit value -> its 4 hex digits; two payload bytes (as one native uint16) -> their 4
_HEX4_OF_U16 = _text_table(np.hstack([_HEX_BYTE[_U16 >> 8], _HEX_BYTE[_U16 & 0xFF]]), np.uint32)
_HEX4_OF_BYTE_PAIR = _text_table(_HEX_BYTE[_U16_NATIVE_BYTES].reshape(-1, 4), np.uint32)
_DEC2 = _text_table(_decimal_digits(100, 2), np.uint16)
_DEC4 = _text_table(_decimal_digits(10_000, 4), np.uint32)


def _column(lines: np.ndarray, offset: int, dtype: type[np.unsignedinteger]) -> np.ndarray:
    """A writable view of one ``dtype`` value at byte ``offset`` of every line (unaligned)."""
    n, width = lines.shape
    return np.ndarray((n,), dtype=dtype, buffer=lines, offset=offset, strides=(width,))


def _candump_text(frames: Frames, channel: str, direction: str | None) -> np.ndarray:
    """The text of ``format_candump`` as a flat uint8 array (a writer can pass it to
    ``file.write`` without the copy into ``bytes``).

    How (a few numpy passes, no per-digit column loops): every line starts as a template of
    its second (seconds change once per second of log, so each distinct second is formatted
    once in Python); the microseconds, id and payload are then written 2 or 4 characters at a
    time by gathering from digit/hex tables into unaligned integer views of the line buffer.
    """
    n = len(frames)
    if n == 0:
        return np.zeros(0, dtype=np.uint8)
    if not frames.extended.all():
        raise ValueError("format_candump writes 29-bit ids only; use write_log_python_can")
    data = np.ascontiguousarray(frames.data, dtype=np.uint8)
    if data.shape != (n, 8):
        raise ValueError(f"format_candump writes 8-byte frames; data has shape {data.shape}")
    # python-can stamps a frame older than its predecessor with the predecessor's time
    ts = np.maximum.accumulate(np.asarray(frames.timestamp_us, dtype=np.int64))
    if ts.min() < 0:
        raise ValueError("timestamps before the epoch")
    sec, usec = np.divmod(ts, 1_000_000)
    n_sec = max(1, len(str(int(sec.max()))))
    head = f") {channel} ".encode()
    end = (f" {direction}\n" if direction else "\n").encode()
    c_usec = 1 + n_sec + 1  # "(" seconds "."
    c_id = c_usec + 6 + len(head)
    c_data = c_id + 8 + 1  # id "#"
    width = c_data + 16 + len(end)
    # sec is non-decreasing: one template line per run; a shorter second is left-padded with
    # gap bytes (0), removed at the end
    first = np.empty(n, dtype=bool)
    first[0] = True
    np.not_equal(sec[1:], sec[:-1], out=first[1:])
    rest = b".000000" + head + b"00000000#" + b"0" * 16 + end
    templates = b"".join(
        b"(" + str(s).encode().rjust(n_sec, b"\0") + rest for s in sec[first].tolist()
    )
    lines = np.take(
        np.frombuffer(templates, dtype=np.uint8).reshape(-1, width), np.cumsum(first) - 1, axis=0
    )
    hi, lo = np.divmod(usec, 10_000)
    _column(lines, c_usec, np.uint16)[:] = _DEC2.take(hi)
    _column(lines, c_usec + 2, np.uint32)[:] = _DEC4.take(lo)
    cid = np.asarray(frames.can_id, dtype=np.uint32)
    _column(lines, c_id, np.uint32)[:] = _HEX4_OF_U16.take(cid >> 16)
    _column(lines, c_id + 4, np.uint32)[:] = _HEX4_OF_U16.take(cid & 0xFFFF)
    pairs = data.view(np.uint16)  # (n, 4): bytes 2k, 2k+1 as one native value
    for k in range(4):
        _column(lines, c_data + 4 * k, np.uint32)[:] = _HEX4_OF_BYTE_PAIR.take(pairs[:, k])
    flat = lines.reshape(-1)
    if n_sec > 1 and sec[0] < 10 ** (n_sec - 1):  # non-decreasing: the first is the shortest
        flat = flat[flat != 0]
    return flat


def format_candump(frames: Frames, channel: str = "can0", direction: str | None = "R") -> bytes:
    """Vectorised ``candump -L`` text, byte-identical to python-can's ``CanutilsLogWriter``.

    Lines look like ``(1699999999.123456) can0 18F02AE3#0011223344556677 R``; python-can
    appends the direction (``R`` received, ``T`` transmitted); ``direction=None`` omits it
    (older can-utils format; both are read by ``can.LogReader`` and ``canplayer``).
    Chunks must be passed in order (the out-of-order clamp is per call).
    """
    return _candump_text(frames, channel, direction).tobytes()


def write_candump(
    path: str | Path, frames: Frames, channel: str = "can0", chunk: int = 500_000
) -> Path:
    """Fast candump ``.log`` writer (gzip when the name ends in ``.gz``)."""
    p = Path(path)
    opener = gzip.open if p.suffix.lower() == ".gz" else open
    kwargs = {"compresslevel": 6} if opener is gzip.open else {}
    with opener(p, "wb", **kwargs) as f:
        for i in range(0, len(frames), chunk):
            f.write(format_candump(frames.take(slice(i, i + chunk)), channel))
    return p


def iter_messages(frames: Frames, channel: str = "can0") -> Iterator[can.Message]:
    """python-can messages of a frame block (received)."""
    ts = frames.timestamp_us.tolist()
    ids = frames.can_id.tolist()
    ext = frames.extended.tolist()
    for i in range(len(frames)):
        yield can.Message(
            timestamp=ts[i] / 1e6,
            arbitration_id=ids[i],
            is_extended_id=bool(ext[i]),
            is_rx=True,
            dlc=8,
            data=frames.data[i].tobytes(),
            channel=channel,
        )


def write_log_python_can(path: str | Path, frames: Frames, channel: str = "can0") -> Path:
    """Reference writer: python-can's ``can.Logger`` picks the format by suffix."""
    p = Path(path)
    with can.Logger(str(p)) as logger:
        for msg in iter_messages(frames, channel):
            logger.on_message_received(msg)
    return p


def write_log(
    path: str | Path, frames: Frames, fmt: str | None = None, channel: str = "can0"
) -> Path:
    """Write a log: ``.log``/``.log.gz`` with the fast writer, ``.asc``/``.blf`` via python-can.

    ``fmt`` overrides the suffix: "log", "log.gz", "asc", "blf" or "python-can" (the
    reference writer for the suffix's format).
    """
    p = Path(path)
    suffixes = [s.lower() for s in p.suffixes]
    fmt = fmt or "".join(suffixes[-2:] if suffixes[-1:] == [".gz"] else suffixes[-1:]).lstrip(".")
    if fmt in ("log", "log.gz") and frames.extended.all():
        return write_candump(p, frames, channel)
    if fmt in ("log", "log.gz"):  # 11-bit ids: python-can's writer (3-digit ids)
        return write_log_python_can(p, frames, channel)
    if fmt in ("asc", "blf", "asc.gz", "python-can"):
        return write_log_python_can(p, frames, channel)
    raise ValueError(f"unknown log format {fmt!r} for {p}")
