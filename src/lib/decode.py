"""Decode stage library: raw CAN logs + DBC + signal mapping -> one 40 Hz SI table per log.

This is where a user's own machine data enters, so every reader tolerates and *counts* what a
field log contains (cut lines, garbage, foreign traffic, n/a values, time jumps, gaps, bus-off)
instead of silently dropping or crashing; a file that is not a log is a ``bus.LogParseError``.

Pipeline per log: ``bus.read_frames`` (fast vectorized candump parser; python-can for ASC/BLF) ->
``decode_signals`` (vectorized bit extraction, J1939 matching by (PGN, SA), DBC scaling, unit
conversion to SI) -> ``resample`` (one common grid, never interpolating across a gap) ->
``add_derived`` (an angular acceleration the mapping lacks, from its mapped rate: standard J1939
IMU messages carry none; ``derive_angular_acceleration``, causal, marked in the table's
``attrs["derived_columns"]``). The stage refuses a mapping that lacks any other feature
(``complete_mapping``). The ``*_reference`` functions are slow, obviously-correct twins used by
tests and benchmarks.

What is counted and how is ``lib.bus``'s docstring: the reader counts malformed input, this
module adds frames of unmapped ids (``unknown_id``), "not available" values, signal gaps and
bus-off periods. The signal mapping comes from ``params.yaml`` (``decode.signals``) only.
"""

from __future__ import annotations

import difflib
import functools
import math
import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from cantools.database.can import Database, Message, Signal
from scipy.signal import lfilter

from lib import bus, cluster
from lib import manifest as tables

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

INDEX_NAME = "index.csv"  # one row per decoded log, joined with manifest and machine table
BAD_FRAMES_NAME = "bad_frames.csv"  # one row per log, every bad-input kind counted
BAD_FRAMES_COLUMNS = (*bus.BAD_KINDS, "frames", "frames_unaccounted")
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


@dataclass(frozen=True)
class SignalSpec:
    """One feature's source: DBC message and signal names (units come from the DBC)."""

    feature: str
    message: str
    signal: str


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


DERIVABLE: dict[str, str] = {
    "pitch_acceleration_rad_s2": "pitch_velocity_rad_s",
    "boom_acceleration_rad_s2": "boom_velocity_rad_s",
}
"""Angular acceleration -> the angular rate it is derived from when the mapping lacks it."""
DERIVED_CUTOFF_HZ = 5.0  # low-pass of a derived acceleration: above the lifts' boom/body motion
DERIVED_ATTR = "derived_columns"  # table.attrs / index.attrs key: {feature: how it was derived}


def complete_mapping(specs: Sequence[SignalSpec]) -> dict[str, str]:
    """The accelerations to derive ({feature: rate}); an error listing every feature the later
    stages need (all of ``FEATURES``) that is neither mapped nor derivable from a mapped rate."""
    mapped = {s.feature for s in specs}
    derive = {a: r for a, r in DERIVABLE.items() if a not in mapped and r in mapped}
    missing = [f for f in FEATURES if f not in mapped and f not in derive]
    if missing:
        stuck = [f"{a} (needs {DERIVABLE[a]})" for a in missing if a in DERIVABLE]
        note = f"; these could be derived if their rate were mapped: {stuck}" if stuck else ""
        raise ValueError(
            f"decode.signals maps no DBC signal to feature(s) {missing}: the later stages need "
            f"all {len(FEATURES)} features {list(FEATURES)}. Map each in params.yaml "
            "decode.signals as {message: ..., signal: ...}; only an angular acceleration may be "
            f"left out, as it is then derived from its mapped angular rate {DERIVABLE}{note}"
        )
    return derive


def derived_description(rate: str, rate_hz: float, cutoff_hz: float = DERIVED_CUTOFF_HZ) -> str:
    """How ``derive_angular_acceleration`` made a column: for the table's and index's attrs."""
    return (
        f"derived from {rate}: backward difference at {rate_hz:g} Hz, causal first-order "
        f"low-pass {cutoff_hz:g} Hz"
    )


def _check_cutoff(cutoff_hz: float) -> None:
    if not (isinstance(cutoff_hz, int | float) and math.isfinite(cutoff_hz) and cutoff_hz > 0):
        raise ValueError(f"cutoff_hz must be a positive finite number, not {cutoff_hz!r}")


def derive_angular_acceleration(
    rate_rad_s: np.ndarray, rate_hz: float, cutoff_hz: float = DERIVED_CUTOFF_HZ
) -> np.ndarray:
    """Angular acceleration (rad/s2) from an angular rate on the grid, by a CAUSAL filter.

    Backward difference low-passed at ``cutoff_hz`` (backward Euler of tau a' + a = d); with
    T = 1 / rate_hz, tau = 1 / (2 pi cutoff_hz), alpha = T / (T + tau):

        d[k] = (w[k] - w[k-1]) / T
        a[k] = a[k-1] + alpha (d[k] - a[k-1]),   a = d at the first finite d of a segment

    so a[k] uses w[0..k] only. Lag ~ tau + T/2 (37 ms at 5 Hz, 40 Hz). NaN where d is NaN (the
    first sample and next to a rate gap); the filter restarts after every gap.
    """
    _check_cutoff(cutoff_hz)
    w = np.asarray(rate_rad_s, dtype=float)
    out = np.full(w.shape, np.nan)
    if w.size < 2:
        return out
    d = np.full(w.shape, np.nan)
    d[1:] = np.diff(w) * rate_hz
    tau_s = 1.0 / (2.0 * math.pi * cutoff_hz)
    alpha = (1.0 / rate_hz) / (1.0 / rate_hz + tau_s)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], np.isfinite(d).astype(np.int8), [0]])))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        seg = d[start:stop]
        out[start:stop] = lfilter([alpha], [1.0, alpha - 1.0], seg, zi=[(1.0 - alpha) * seg[0]])[0]
    return out


def add_derived(
    table: pd.DataFrame,
    derive: Mapping[str, str],
    rate_hz: float,
    cutoff_hz: float = DERIVED_CUTOFF_HZ,
) -> pd.DataFrame:
    """``table`` with each ``derive`` feature computed from its rate column (placed after it,
    with its gap mask; ``gap_any`` updated) and listed in ``attrs[DERIVED_ATTR]``."""
    if not derive:
        return table
    values = [c for c in table.columns if c != "t_s" and not c.startswith("gap_")]
    clash = sorted(set(derive) & set(values))
    if clash:
        raise ValueError(f"{clash} are mapped: a mapped feature is never derived")
    columns: dict[str, np.ndarray] = {}
    for name in values:
        columns[name] = table[name].to_numpy()
        for feature, rate in derive.items():
            if rate == name:
                columns[feature] = derive_angular_acceleration(columns[name], rate_hz, cutoff_hz)
    absent = sorted(set(derive.values()) - set(values))
    if absent:
        raise ValueError(f"cannot derive {sorted(derive)}: no rate column(s) {absent}")
    masks = {f"gap_{c}": np.isnan(v) for c, v in columns.items()}
    out = pd.DataFrame({"t_s": table["t_s"].to_numpy(), **columns, **masks})
    out["gap_any"] = np.logical_or.reduce(list(masks.values()))
    out.attrs = {
        **table.attrs,
        DERIVED_ATTR: {f: derived_description(r, rate_hz, cutoff_hz) for f, r in derive.items()},
    }
    return out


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


STANDARD_KEY = 1 << 40  # matching keys of 11-bit ids sit above every J1939 (PGN, SA) key
RULE_J1939 = "J1939: PGN and source address (priority ignored)"
RULE_STANDARD = "11-bit id: the full identifier"


def _pgn_sa(can_id: np.ndarray | int) -> np.ndarray:
    """Matching key (PGN << 8 | SA) of 29-bit ids: priority and (for PDU1) destination ignored."""
    _, pgn, sa, _ = bus.j1939_fields_array(np.atleast_1d(np.asarray(can_id, dtype=np.uint32)))
    return pgn.astype(np.int64) << 8 | sa.astype(np.int64)


def frame_keys(frames: bus.Frames) -> np.ndarray:
    """Matching key of every frame: J1939 (PGN, SA) for 29-bit ids, the full id for 11-bit."""
    if not len(frames):
        return np.zeros(0, np.int64)
    standard = STANDARD_KEY | frames.can_id.astype(np.int64)
    return np.where(frames.extended, _pgn_sa(frames.can_id), standard)


def message_key(message: Message) -> int:
    """The key frames of ``message`` carry (see ``frame_keys``)."""
    if message.is_extended_frame:
        return int(_pgn_sa(message.frame_id)[0])
    return STANDARD_KEY | int(message.frame_id)


def match_rules(db: Database, specs: Sequence[SignalSpec]) -> pd.DataFrame:
    """Each mapped message, its id and the rule that matches frames to it (decode report).

    Refuses a mapping in which two mapped messages share a key: their frames could not be told
    apart (e.g. two 29-bit messages with one PGN and source address but other priorities).
    """
    rows, owner = [], {}
    for spec in specs:
        msg, _ = _resolve(db, spec)
        key = message_key(msg)
        if owner.setdefault(key, msg.name) != msg.name:
            raise ValueError(
                f"messages {owner[key]} and {msg.name} of the mapping match the same frames "
                f"({RULE_J1939 if msg.is_extended_frame else RULE_STANDARD}): map only one"
            )
        rows.append(
            {
                "message": msg.name,
                "frame_id": f"0x{msg.frame_id:0{8 if msg.is_extended_frame else 3}X}",
                "rule": RULE_J1939 if msg.is_extended_frame else RULE_STANDARD,
            }
        )
    return pd.DataFrame(rows).drop_duplicates("message").reset_index(drop=True)


def lookup_message(db: Database, can_id: int, extended: bool = True) -> Message | None:
    """The DBC message a frame id belongs to, by the rule ``decode_signals`` matches it with."""
    one = bus.Frames(
        np.zeros(1, np.int64),
        np.asarray([can_id], np.uint32),
        np.zeros((1, 8), np.uint8),
        np.asarray([extended]),
    )
    key = int(frame_keys(one)[0])
    return next((m for m in db.messages if message_key(m) == key), None)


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
    limit = bus.raw_max_valid(sig.length) if sig.length >= 8 else (1 << sig.length) - 2
    return raw > np.uint64(limit)


def decode_signals(
    frames: bus.Frames, db: Database, specs: Sequence[SignalSpec]
) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], bus.BadFrames]:
    """Vectorized decode: feature -> (t_s epoch seconds, SI value); n/a raw -> NaN (counted).

    Frames are matched to messages by ``frame_keys`` (J1939 (PGN, SA) for 29-bit ids, priority
    ignored; the full id for 11-bit ones); unmatched frames count as ``unknown_id``.
    """
    bad = bus.BadFrames()
    match_rules(db, specs)  # refuses messages whose frames cannot be told apart
    keys = frame_keys(frames)
    t_s = frames.timestamp_s
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    used: set[int] = set()
    cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for spec in specs:
        msg, sig = _resolve(db, spec)
        factor = si_factor(msg.name, sig.name, sig.unit, spec.feature)
        key = message_key(msg)
        used.add(key)
        if key not in cache:
            sel = np.flatnonzero(keys == key)  # a few messages: one pass each, time-ordered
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
    frames: bus.Frames, db: Database, specs: Sequence[SignalSpec]
) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], bus.BadFrames]:
    """Per-frame cantools decode (matched as ``decode_signals`` does); tests and benchmark only."""
    bad = bus.BadFrames()
    resolved = [(s, *_resolve(db, s)) for s in specs]
    by_msg: dict[str, list] = {}
    for spec, msg, sig in resolved:
        by_msg.setdefault(msg.name, []).append((spec, sig))
    index = {message_key(m): m for m in db.messages if m.name in by_msg}
    keys = frame_keys(frames)
    rows: dict[str, tuple[list, list]] = {s.feature: ([], []) for s in specs}
    ts = frames.timestamp_s
    for i in range(len(frames)):
        msg = index.get(int(keys[i]))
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


MAX_LOG_SPAN_S = 24 * 3600.0  # a longer log is a broken clock, not a weighing session
GRID_METHODS = ("linear", "zoh")


def check_grid_settings(rate_hz: float, max_gap_s: float, method: str) -> None:
    """``decode.rate_hz``, ``max_gap_s`` and ``method`` as usable values, else a clear error."""
    if method not in GRID_METHODS:
        raise ValueError(f"decode.method must be one of {list(GRID_METHODS)}, not {method!r}")
    for name, value in (("rate_hz", rate_hz), ("max_gap_s", max_gap_s)):
        if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
            raise ValueError(f"decode.{name} must be a positive finite number, not {value!r}")


def resample(
    signals: Mapping[str, tuple[np.ndarray, np.ndarray]],
    rate_hz: float = 40.0,
    max_gap_s: float = 0.25,
    method: str = "linear",
    breaks_s: Sequence[float] = (),
) -> tuple[pd.DataFrame, bus.BadFrames]:
    """All features on one grid ``t_s = k / rate_hz`` spanning the log (first to last sample).

    ``linear`` (default: no half-sample lag or staircase, the better estimate of smooth 100 Hz
    signals at 40 Hz) or ``zoh`` (causal: latest sample at or before the instant). Instants
    between samples more than ``max_gap_s`` apart get NaN, never interpolated (``gap``); so do
    the instants before a feature's first or after its last sample when that edge is longer
    than ``max_gap_s`` (``edge_gap``: a sensor that starts late or stops early), and every
    instant within ``max_gap_s`` of a break in the time base (``breaks_s``, epoch seconds: a
    clock jump). Shorter edges hold the nearest sample, as a short gap is interpolated.
    ``gap_<f>`` is True wherever ``<f>`` is NaN; ``attrs["t0_epoch_s"]`` = epoch of ``t_s = 0``.
    """
    check_grid_settings(rate_hz, max_gap_s, method)
    bad = bus.BadFrames()
    empty = [f for f, (t, _) in signals.items() if len(t) == 0]
    if not signals or empty:
        raise ValueError(f"no samples for feature(s) {empty}: is the mapping right for this log?")
    t0 = min(float(t[0]) for t, _ in signals.values())
    t1 = max(float(t[-1]) for t, _ in signals.values())
    if t1 - t0 > MAX_LOG_SPAN_S:
        raise ValueError(
            f"the log spans {t1 - t0:.3g} s (from epoch {t0:.6f} to {t1:.6f}), more than "
            f"{MAX_LOG_SPAN_S:g} s: a broken logger clock? (decode.MAX_LOG_SPAN_S)"
        )
    n = math.floor((t1 - t0) * rate_hz + 1e-6) + 1
    grid = np.arange(n) / rate_hz
    broken = np.zeros(n, dtype=bool)
    for t_break in breaks_s:
        broken |= np.abs(grid - (float(t_break) - t0)) <= max_gap_s
    table: dict[str, np.ndarray] = {"t_s": grid}
    masks = {}
    for feature, (t_abs, v) in signals.items():
        value, gaps, edges = _on_grid(
            np.asarray(t_abs, float) - t0, np.asarray(v, float), grid, max_gap_s, method
        )
        bad.add("gap", gaps)
        bad.add("edge_gap", edges)
        value[broken] = np.nan
        table[feature] = value
        masks[f"gap_{feature}"] = np.isnan(value)
    frame = pd.DataFrame({**table, **masks})
    frame["gap_any"] = np.logical_or.reduce(list(masks.values())) if masks else np.zeros(n, bool)
    frame.attrs["t0_epoch_s"] = t0
    return frame, bad


def _on_grid(
    t: np.ndarray, v: np.ndarray, grid: np.ndarray, max_gap_s: float, method: str
) -> tuple[np.ndarray, int, int]:
    """One feature's samples at the grid instants; (values, gaps, long edges) counted."""
    gaps = int((np.diff(t) > max_gap_s).sum())
    i = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, t.size - 1)
    j = np.minimum(i + 1, t.size - 1)
    span = t[j] - t[i]
    if method == "zoh":
        value = v[i]
    else:
        w = np.divide(grid - t[i], span, out=np.zeros_like(grid), where=span > 0)
        w = np.clip(w, 0.0, 1.0)
        value = np.where(w == 0.0, v[i], v[i] + (v[j] - v[i]) * w)
    value = np.where(span > max_gap_s, np.nan, value)
    edges = 0
    for outside, length in ((grid < t[0], t[0] - grid[0]), (grid > t[-1], grid[-1] - t[-1])):
        if length > max_gap_s:
            value = np.where(outside, np.nan, value)
            edges += 1
    return value, gaps, edges


def bus_off_periods(frames: bus.Frames, max_gap_s: float) -> int:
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
    derive: Mapping[str, str] | None = None,
    cutoff_hz: float = DERIVED_CUTOFF_HZ,
) -> tuple[pd.DataFrame, bus.BadFrames]:
    """One log -> the resampled SI table and all its bad-frame counts.

    ``derive`` ({acceleration: rate}, from ``complete_mapping``) adds derived columns
    (``add_derived``); without it the table holds the mapped features only."""
    frames, bad_read = bus.read_frames(path, max_jump_s=max_gap_s)
    signals, bad_decode = decode_signals(frames, db, specs)
    try:
        table, bad_resample = resample(signals, rate_hz, max_gap_s, method, bad_read.breaks_s)
        table = add_derived(table, derive or {}, rate_hz, cutoff_hz)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    bad = bad_read.merged(bad_decode).merged(bad_resample)
    bad.add("bus_off", bus_off_periods(frames, max_gap_s))
    return table, bad


# --------------------------------------------------------------------------- dataset


LOG_RULE = f"{tables.FILE_RULE}, the suffix one of {list(bus.LOG_SUFFIXES)}"
"""The one rule for where logs are (``lib.manifest.FILE_RULE`` plus the suffixes read)."""


def raw_relative(path: Path, raw_dir: Path) -> str:
    """``path`` as the manifest's ``file`` column writes it: relative to ``raw_dir``, '/'-separated
    (the path itself where it is not under ``raw_dir``)."""
    try:
        return Path(path).relative_to(raw_dir).as_posix()
    except ValueError:
        return str(path)


def _manifest_paths(manifest: pd.DataFrame, logs_dir: Path) -> list[Path]:
    """Log file of each manifest row: ``file`` relative to the raw dir (``logs_dir``'s parent),
    else the first existing ``logs/<log_id><suffix>`` (``LOG_RULE``)."""
    raw_dir = logs_dir.parent
    out = []
    for _, row in manifest.iterrows():
        if "file" in manifest.columns and isinstance(row["file"], str) and row["file"]:
            out.append(raw_dir / row["file"])
        else:
            hits = [logs_dir / f"{row['log_id']}{s}" for s in bus.LOG_SUFFIXES]
            out.append(next((h for h in hits if h.exists()), hits[0]))
    return out


def check_manifest(manifest: pd.DataFrame, logs_dir: Path) -> None:
    """One ValueError listing manifest rows whose file is outside ``logs_dir`` or missing and
    log files not in the manifest; every path relative to the raw dir (``LOG_RULE``)."""
    logs_dir = Path(logs_dir)
    raw_dir = logs_dir.parent
    problems = []
    if "log_id" not in manifest.columns:
        raise ValueError("manifest has no log_id column")
    dup = sorted(manifest["log_id"][manifest["log_id"].duplicated()].astype(str).unique())
    if dup:
        problems.append(f"duplicate log_id(s) in the manifest: {dup}")
    paths = _manifest_paths(manifest, logs_dir)
    given = manifest["file"] if "file" in manifest.columns else pd.Series([""] * len(manifest))
    root = logs_dir.resolve()
    outside, missing = [], []
    for lid, file, path in zip(manifest["log_id"], given, paths, strict=True):
        file = file if isinstance(file, str) else ""
        if root not in path.resolve().parents:
            hint, inside = "", logs_dir / file
            if file and inside.is_file() and root in inside.resolve().parents:
                hint = f"; did you mean '{raw_relative(inside, raw_dir)}'?"
            outside.append(f"{lid}: file '{file}' (not under {tables.LOGS_DIR}/{hint})")
        elif not path.is_file():
            looked = f"file '{file}'" if file else f"no file, looked for {tables.LOGS_DIR}/{lid}.*"
            missing.append(f"{lid} ({looked}: no such file)")
    if outside:
        problems.append(f"manifest rows whose log is outside {tables.LOGS_DIR}/: {outside}")
    if missing:
        problems.append(f"manifest rows without a log file: {missing}")
    listed = {p.resolve() for p in paths}
    on_disk = [
        p
        for p in sorted(logs_dir.rglob("*"))
        if p.is_file() and bus.log_suffix(p) in bus.LOG_SUFFIXES
    ]
    extra = [raw_relative(p, raw_dir) for p in on_disk if p.resolve() not in listed]
    if extra:
        problems.append(
            f"log files not in the manifest (add a row with this `file`, or remove them): {extra}"
        )
    if problems:
        raise ValueError(
            f"manifest and logs of {raw_dir} disagree (paths relative to it):\n  "
            + "\n  ".join(problems)
            + f"\nRule: {LOG_RULE}."
        )


def load_dbc(path: Path) -> Database:
    """The DBC file, or an error naming it (cantools' own errors do not say which file)."""
    import cantools

    try:
        return cantools.database.load_file(str(path))
    except (OSError, ValueError, cantools.database.UnsupportedDatabaseFormatError) as exc:
        raise ValueError(f"{path}: cannot read the DBC ({exc})") from exc


@dataclass(frozen=True)
class DecodeSettings:
    """What every log of a dataset is decoded with (sent to each cluster worker once)."""

    dbc_path: Path
    specs: tuple[SignalSpec, ...]
    rate_hz: float
    max_gap_s: float
    method: str
    derive: Mapping[str, str]
    cutoff_hz: float


@dataclass(frozen=True)
class DecodeJob:
    """One log to decode into one table: a task a cluster worker runs on its own."""

    path: Path
    out_path: Path


@dataclass(frozen=True)
class DecodeOutcome:
    """What a ``DecodeJob`` gives back: the table's summary and counts, or why it failed."""

    n_samples: int = 0
    duration_s: float = 0.0
    gap_fraction: float = 1.0
    bad: bus.BadFrames | None = None
    error: str | None = None


@functools.lru_cache(maxsize=4)
def _dbc_of(path: str, mtime_ns: int) -> Database:
    """The DBC, parsed once per worker process (a cluster's workers each load it once)."""
    return load_dbc(Path(path))


def decode_job(job: DecodeJob, settings: DecodeSettings) -> DecodeOutcome:
    """Decode one log and write its table (``job.out_path``); errors come back as text, so one
    bad log does not stop the others and all failures are listed together."""
    try:
        db = _dbc_of(str(settings.dbc_path), settings.dbc_path.stat().st_mtime_ns)
        table, bad = decode_log(
            job.path,
            db,
            settings.specs,
            settings.rate_hz,
            settings.max_gap_s,
            settings.method,
            settings.derive,
            settings.cutoff_hz,
        )
    except (ValueError, OSError, OverflowError, MemoryError) as exc:  # LogParseError too
        return DecodeOutcome(error=f"{type(exc).__name__}: {exc}")
    table.to_parquet(job.out_path, index=False)
    return DecodeOutcome(
        n_samples=len(table),
        duration_s=float(table["t_s"].iloc[-1]) if len(table) else 0.0,
        gap_fraction=float(table["gap_any"].mean()) if len(table) else 1.0,
        bad=bad,
    )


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
    cutoff_hz: float = DERIVED_CUTOFF_HZ,
    cluster_config: cluster.ClusterConfig | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Decode every manifest log to ``out_dir/<log_id>.parquet``; returns (index, bad frames).

    Reads only ``raw_dir`` (DBC, manifest, machine table, logs under ``logs/``: ``LOG_RULE``);
    the manifest's simulator-only columns (e.g. ``true_payload_kg``) are never carried over.
    All failing logs in one error. A mapping must give every feature (``complete_mapping``);
    accelerations derived from rates are listed in ``index.attrs[DERIVED_ATTR]`` ({feature:
    how}, empty when none) and in each table's ``attrs``. ``cluster_config``: where the
    per-log tasks run (``lib.cluster``; default this process); the outputs are the same.
    """
    raw_dir, out_dir = Path(raw_dir), Path(out_dir)
    check_grid_settings(rate_hz, max_gap_s, method)  # before anything is deleted
    derive = complete_mapping(specs)
    _check_cutoff(cutoff_hz)
    db = load_dbc(raw_dir / dbc_name)
    manifest = tables.read_manifest(raw_dir / manifest_name)
    machines = tables.read_machines(raw_dir / machines_name)
    unknown = sorted(set(manifest["machine"]) - set(machines["machine"]))
    if unknown:
        raise ValueError(f"machine(s) {unknown} of the manifest are not in {machines_name}")
    check_manifest(manifest, raw_dir / "logs")
    for spec in specs:  # mapping/DBC errors once, before any log
        msg, sig = _resolve(db, spec)
        si_factor(msg.name, sig.name, sig.unit, spec.feature)
    if out_dir.exists():  # a rerun must not leave tables of logs that are gone
        shutil.rmtree(out_dir)
    out_dir.mkdir(parents=True)
    mach = machines.set_index("machine")
    records = manifest.to_dict("records")
    paths = _manifest_paths(manifest, raw_dir / "logs")
    settings = DecodeSettings(
        raw_dir / dbc_name, tuple(specs), rate_hz, max_gap_s, method, dict(derive), cutoff_hz
    )
    jobs = [
        DecodeJob(path, tables.output_path(out_dir, row["log_id"], ".parquet"))
        for row, path in zip(records, paths, strict=True)
    ]
    config = cluster_config or cluster.ClusterConfig()
    if progress:
        progress(f"decoding {len(jobs)} logs on {config.describe()}")

    def report(done: int, total: int, elapsed_s: float) -> None:
        if progress and (done % 20 == 0 or done == total):
            progress(f"  {done}/{total} logs decoded after {elapsed_s:.1f} s")

    outcomes = cluster.run_tasks(decode_job, jobs, config, report, common=settings)
    rows, bad_rows, failures = [], [], []
    for row, job, outcome in zip(records, jobs, outcomes, strict=True):
        if outcome.error:
            where = raw_relative(job.path, raw_dir)
            failures.append(f"{row['log_id']} ({where}): {outcome.error}")
            continue
        m = mach.loc[str(row["machine"])]
        rows.append(
            {
                "log_id": row["log_id"],
                "machine": row["machine"],
                "weighbridge_payload_kg": row["weighbridge_payload_kg"],
                "scenario": row["scenario"],
                "tags": row["tags"],
                "calibration": row["calibration"],
                "full_scale_load_kg": float(m["full_scale_load_kg"]),
                "linkage": m["linkage"],
                "n_samples": outcome.n_samples,
                "duration_s": outcome.duration_s,
                "gap_fraction": outcome.gap_fraction,
                "path": job.out_path.name,
            }
        )
        bad = outcome.bad
        bad_rows.append(
            {
                "log_id": row["log_id"],
                **bad.as_dict(),
                "frames": bad.frames,
                "frames_unaccounted": bad.unaccounted(),
            }
        )
    if failures:
        raise ValueError(
            f"{len(failures)} log(s) of {raw_dir} could not be decoded (paths relative to it):"
            "\n  " + "\n  ".join(failures)
        )
    index = pd.DataFrame(rows)
    index.attrs[DERIVED_ATTR] = {
        f: derived_description(r, rate_hz, cutoff_hz) for f, r in derive.items()
    }
    bad_table = pd.DataFrame(bad_rows, columns=["log_id", *BAD_FRAMES_COLUMNS])
    lost = bad_table[bad_table["frames_unaccounted"] != 0]
    if not lost.empty:  # a reader dropped frames without counting them: a bug, never data
        raise ValueError(
            "frames neither kept nor counted (frames_unaccounted): "
            + ", ".join(f"{r.log_id}: {r.frames_unaccounted}" for r in lost.itertuples())
        )
    index.to_csv(out_dir / INDEX_NAME, index=False)
    bad_table.to_csv(out_dir / BAD_FRAMES_NAME, index=False)
    if progress:
        progress(f"{len(index)} logs decoded to {out_dir}")
    return index, bad_table


def machine_summary(index: pd.DataFrame) -> pd.DataFrame:
    """Per machine: logs, hours, distinct payloads, full scale and linkage of a decoded index."""
    table = index.groupby("machine").agg(
        logs=("log_id", "size"),
        seconds=("duration_s", "sum"),
        payloads=("weighbridge_payload_kg", "nunique"),
        full_scale_kg=("full_scale_load_kg", "first"),
        linkage=("linkage", "first"),
    )
    table.insert(1, "hours", table.pop("seconds") / 3600.0)
    return table
