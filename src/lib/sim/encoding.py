"""The simulated fleet's CAN encoding: its J1939 DBC, source addresses, frame packing, bus timing.

Identifiers, frame blocks and log files are ``lib.bus``'s (shared with the decode stage); this
module is the simulator's side only: what the sensor suite sends and how it is packed. The
simulated sensors (``lib.sim.sensors``) speak J1939 on one bus, as the thesis's logs: 29-bit
identifiers ``priority(3) | EDP | DP | PF | PS | SA``. The three IMUs are the same part,
so they send the *same PGNs* from different source addresses; the two pressure transducers
likewise. The DBC gives each (PGN, SA) its own message (``SSI2_BOOM``, ``HYDP_HEAD``, ...)
because cantools matches frame ids exactly; **a decoder must match frames by (PGN, SA) and
ignore the priority bits** (``lib.decode`` does; J1939 lets a node change priority).

Layout (Intel/little-endian, unsigned offset-binary, unused bits = 1; raw all-ones =
"not available", J1939 valid range ends at 0xFA.. / 0xFAFF / 0xFAFFFF, values beyond are
saturated there):

=========  =====  ==========  =========================  ================================
message    PGN    SA          signals (start bit/len)    scaling
=========  =====  ==========  =========================  ================================
SSI2_x     61481  E2/E3/E4    PitchAngle 0/24,           1/32768 deg/bit, -250 deg
                              RollAngle 24/24            (same)
                              compens./FOM 48,50,52/2    state, 0 = ok, 3 = n/a
                              PitchRollLatency 56/8      0.5 ms/bit
ARI_x      61482  E2/E3/E4    Pitch/Roll/YawRate         1/128 deg/s/bit, -250 deg/s
                              0,16,32/16; FOM 48..52/2;
                              RateLatency 56/8           0.5 ms/bit
ACCS_x     61485  E2/E3/E4    Lateral/Longitudinal/      0.01 m/s^2/bit, -320 m/s^2
                              VerticalAcc 0,16,32/16;    (specific force, gravity incl.)
                              FOM 48..52/2
ANGACC_x   65344  E2/E3/E4    Pitch/Roll/YawAngAcc       1/32 deg/s^2/bit, -1000 deg/s^2
           (FF40, prop. B)    0,16,32/16
HYDP_x     65360  A0 / A1     Pressure 0/16              2 kPa/bit, 0 (0..128.5 MPa)
           (FF50, prop. B)    SensorTemp 16/8            1 degC/bit, -40 degC
EEC1       61444  00          EngSpeed 24/16 (+ torque   0.125 rpm/bit (J1939-71)
                              fields, n/a)
ET1        65262  00          coolant 0/8, fuel 8/8,     1 degC, -40; oil 0.03125, -273
                              oil temp 16/16
=========  =====  ==========  =========================  ================================

x = BODY (0xE2), BOOM (0xE3), TILT (0xE4) for the IMUs; HEAD (0xA0), ROD (0xA1) for pressure.
EEC1/ET1 are unrelated engine traffic that the decoding stage must skip.

Timing: frames are queued when the sensor has them ready (``MessageStream.t_tx_s``) and
serialised on the bus at ``bitrate_bps`` (FIFO by ready time, ties to the lower id - an
approximation of arbitration); the logger stamps each frame at its end of reception, in
integer microseconds since the epoch (as SocketCAN does), so timestamps strictly increase.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import cantools
import numpy as np
from cantools.database.can import Database, Message, Node, Signal
from cantools.database.can.attribute import Attribute
from cantools.database.can.attribute_definition import AttributeDefinition
from cantools.database.can.formats.dbc_specifics import DbcSpecifics
from cantools.database.conversion import BaseConversion

from lib import bus
from lib.sim import sensors

# --------------------------------------------------------------------------- message layout

PGN_SSI2 = 61481  # 0xF029 slope sensor information 2
PGN_ARI = 61482  # 0xF02A angular rate information
PGN_ACCS = 61485  # 0xF02D acceleration sensor
PGN_ANGACC = 0xFF40  # proprietary B: angular acceleration (this suite's IMU)
PGN_HYDP = 0xFF50  # proprietary B: hydraulic pressure transducer
PGN_EEC1 = 61444  # 0xF004 electronic engine controller 1
PGN_ET1 = 65262  # 0xFEEE engine temperature 1

SOURCE_ADDRESSES: dict[str, int] = {
    sensors.BODY_IMU: 0xE2,
    sensors.BOOM_IMU: 0xE3,
    sensors.TILT_IMU: 0xE4,
    sensors.HEAD_PRESSURE: 0xA0,
    sensors.ROD_PRESSURE: 0xA1,
    sensors.ENGINE_ECU: 0x00,
}
_TAGS = {
    sensors.BODY_IMU: "BODY",
    sensors.BOOM_IMU: "BOOM",
    sensors.TILT_IMU: "TILT",
    sensors.HEAD_PRESSURE: "HEAD",
    sensors.ROD_PRESSURE: "ROD",
}
NODE_NAMES = {
    sensors.BODY_IMU: "BodyIMU",
    sensors.BOOM_IMU: "BoomIMU",
    sensors.TILT_IMU: "TiltIMU",
    sensors.HEAD_PRESSURE: "HeadPressure",
    sensors.ROD_PRESSURE: "RodPressure",
    sensors.ENGINE_ECU: "EngineECU",
}


@dataclass(frozen=True)
class SignalSpec:
    """One signal: Intel start bit and length, physical = raw * scale + offset."""

    name: str
    start: int
    length: int
    scale: float = 1.0
    offset: float = 0.0
    unit: str = ""
    comment: str = ""


@dataclass(frozen=True)
class KindSpec:
    """One PGN layout (the same for every source that sends it)."""

    kind: str
    pgn: int
    priority: int
    cycle_ms: int
    signals: tuple[SignalSpec, ...]
    comment: str


def _fom(prefix: str, start: int) -> SignalSpec:
    return SignalSpec(f"{prefix}FOM", start, 2, comment="figure of merit: 0 ok, 3 n/a")


IMU_SPECS: dict[str, KindSpec] = {
    sensors.SSI2: KindSpec(
        sensors.SSI2, PGN_SSI2, 6, 10,
        (
            SignalSpec("PitchAngle", 0, 24, 1 / 32768, -250.0, "deg",
                       "inclination of the sensor x axis, + nose up"),
            SignalSpec("RollAngle", 24, 24, 1 / 32768, -250.0, "deg"),
            SignalSpec("PitchRollCompensated", 48, 2, comment="0 compensated, 3 n/a"),
            _fom("PitchAngle", 50),
            _fom("RollAngle", 52),
            SignalSpec("PitchRollLatency", 56, 8, 0.5, 0.0, "ms"),
        ),
        "Slope sensor information 2 (J1939-71 SSI2).",
    ),
    sensors.ARI: KindSpec(
        sensors.ARI, PGN_ARI, 6, 10,
        (
            SignalSpec("PitchRate", 0, 16, 1 / 128, -250.0, "deg/s"),
            SignalSpec("RollRate", 16, 16, 1 / 128, -250.0, "deg/s"),
            SignalSpec("YawRate", 32, 16, 1 / 128, -250.0, "deg/s"),
            _fom("PitchRate", 48),
            _fom("RollRate", 50),
            _fom("YawRate", 52),
            SignalSpec("RateLatency", 56, 8, 0.5, 0.0, "ms"),
        ),
        "Angular rate information (J1939 ARI).",
    ),
    sensors.ACCS: KindSpec(
        sensors.ACCS, PGN_ACCS, 6, 10,
        (
            SignalSpec("LateralAcc", 0, 16, 0.01, -320.0, "m/s^2"),
            SignalSpec("LongitudinalAcc", 16, 16, 0.01, -320.0, "m/s^2",
                       "specific force along x: kinematic a_x + g sin(pitch)"),
            SignalSpec("VerticalAcc", 32, 16, 0.01, -320.0, "m/s^2"),
            _fom("LateralAcc", 48),
            _fom("LongitudinalAcc", 50),
            _fom("VerticalAcc", 52),
        ),
        "Acceleration sensor (J1939 ACCS); specific force, gravity included.",
    ),
    sensors.ANGACC: KindSpec(
        sensors.ANGACC, PGN_ANGACC, 6, 10,
        (
            SignalSpec("PitchAngAcc", 0, 16, 1 / 32, -1000.0, "deg/s^2",
                       "on-sensor difference of the filtered gyro"),
            SignalSpec("RollAngAcc", 16, 16, 1 / 32, -1000.0, "deg/s^2"),
            SignalSpec("YawAngAcc", 32, 16, 1 / 32, -1000.0, "deg/s^2"),
        ),
        "Angular acceleration (proprietary B 0xFF40).",
    ),
}  # fmt: skip

HYDP_SPEC = KindSpec(
    sensors.HYDP, PGN_HYDP, 6, 10,
    (
        SignalSpec("Pressure", 0, 16, 2.0, 0.0, "kPa", "hose pressure at the transducer"),
        SignalSpec("SensorTemp", 16, 8, 1.0, -40.0, "degC"),
    ),
    "Hydraulic pressure transducer (proprietary B 0xFF50).",
)  # fmt: skip

EEC1_SPEC = KindSpec(
    sensors.EEC1, PGN_EEC1, 3, 20,
    (
        SignalSpec("EngTorqueMode", 0, 4),
        SignalSpec("DriversDemandEngPercentTorque", 8, 8, 1.0, -125.0, "%"),
        SignalSpec("ActualEngPercentTorque", 16, 8, 1.0, -125.0, "%"),
        SignalSpec("EngSpeed", 24, 16, 0.125, 0.0, "rpm"),
        SignalSpec("SrcAddrssOfCntrllngDvcFrEngCtrl", 40, 8),
        SignalSpec("EngStarterMode", 48, 4),
        SignalSpec("EngDemandPercentTorque", 56, 8, 1.0, -125.0, "%"),
    ),
    "Electronic engine controller 1 (J1939-71); not a payload signal.",
)  # fmt: skip

ET1_SPEC = KindSpec(
    sensors.ET1, PGN_ET1, 6, 1000,
    (
        SignalSpec("EngCoolantTemp", 0, 8, 1.0, -40.0, "degC"),
        SignalSpec("EngFuelTemp1", 8, 8, 1.0, -40.0, "degC"),
        SignalSpec("EngOilTemp1", 16, 16, 0.03125, -273.0, "degC"),
    ),
    "Engine temperature 1 (J1939-71); not a payload signal.",
)  # fmt: skip


def message_name(source: str, kind: str) -> str:
    """DBC message name of one source's PGN (e.g. ``SSI2_BOOM``; ``EEC1`` for the engine)."""
    return kind if source == sensors.ENGINE_ECU else f"{kind}_{_TAGS[source]}"


def _layout() -> list[tuple[str, str, KindSpec]]:
    """(source, message name, spec) of every message on the bus."""
    out = [
        (src, message_name(src, k), IMU_SPECS[k]) for src in sensors.IMUS for k in sensors.IMU_KINDS
    ]
    out += [(src, message_name(src, sensors.HYDP), HYDP_SPEC) for src in sensors.PRESSURES]
    out += [(sensors.ENGINE_ECU, "EEC1", EEC1_SPEC), (sensors.ENGINE_ECU, "ET1", ET1_SPEC)]
    return out


# --------------------------------------------------------------------------- DBC


def _attr_defs() -> dict[str, AttributeDefinition]:
    vff = AttributeDefinition(
        "VFrameFormat", "StandardCAN", "BO_", "ENUM",
        choices=["StandardCAN", "ExtendedCAN", "reserved", "J1939PG"],
    )  # fmt: skip
    return {
        "BusType": AttributeDefinition("BusType", "CAN", None, "STRING"),
        "ProtocolType": AttributeDefinition("ProtocolType", "", None, "STRING"),
        "VFrameFormat": vff,
        "GenMsgCycleTime": AttributeDefinition("GenMsgCycleTime", 0, "BO_", "INT", 0, 65535),
    }


def _dbc_max(s: SignalSpec) -> float:
    """Physical value of the largest valid raw, rounded up to 1e-6 (cantools checks <= max)."""
    return math.ceil((bus.raw_max_valid(s.length) * s.scale + s.offset) * 1e6) / 1e6


def _object_database() -> Database:
    """The database as cantools objects (before the DBC text round trip)."""
    defs = _attr_defs()
    messages = []
    for src, name, spec in _layout():
        sa = SOURCE_ADDRESSES[src]
        signals = [
            Signal(
                name=s.name,
                start=s.start,
                length=s.length,
                byte_order="little_endian",
                is_signed=False,
                raw_invalid=bus.raw_not_available(s.length),
                conversion=BaseConversion.factory(scale=s.scale, offset=s.offset),
                minimum=s.offset,
                maximum=_dbc_max(s),
                unit=s.unit or None,
                comment=s.comment or None,
                receivers=["Logger"],
                dbc_specifics=DbcSpecifics(),
            )
            for s in spec.signals
        ]
        comment = (
            f"{spec.comment} PGN {spec.pgn} (0x{spec.pgn:04X}), SA 0x{sa:02X}. "
            "Decoders must match (PGN, SA) and ignore the priority bits."
        )
        messages.append(
            Message(
                frame_id=bus.j1939_can_id(spec.pgn, sa, spec.priority),
                name=name,
                length=8,
                signals=signals,
                comment=comment,
                senders=[NODE_NAMES[src]],
                cycle_time=spec.cycle_ms,
                is_extended_frame=True,
                protocol="j1939",
                unused_bit_pattern=0xFF,
                dbc_specifics=DbcSpecifics(),
            )
        )
    nodes = [
        Node(NODE_NAMES[s], comment=f"J1939 source address 0x{SOURCE_ADDRESSES[s]:02X}")
        for s in SOURCE_ADDRESSES
    ] + [Node("Logger", comment="passive CAN logger (the thesis's data acquisition)")]
    dbc = DbcSpecifics(
        attributes={
            "BusType": Attribute("CAN", defs["BusType"]),
            "ProtocolType": Attribute("J1939", defs["ProtocolType"]),
        },
        attribute_definitions=defs,
    )
    return Database(messages=messages, nodes=nodes, version="1.0", dbc_specifics=dbc)


def dbc_text() -> str:
    """The suite's DBC file content, generated from the layout tables above."""
    return _object_database().as_dbc_string()


def build_database() -> Database:
    """The DBC as a cantools database, loaded back from the generated text (what a user gets)."""
    return cantools.database.load_string(dbc_text(), database_format="dbc")


def write_dbc(path: str | Path) -> Path:
    """Write the DBC file; returns its path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(dbc_text(), encoding="utf-8")
    return p


def _spec_of(message: Message) -> list[tuple[int, int, float, float]]:
    return [
        (s.start, s.length, float(s.scale), float(s.offset))
        for s in message.signals
        if s.byte_order == "little_endian" and not s.is_signed
    ]


def encode_payload(message: Message, signals: Mapping[str, np.ndarray], n: int) -> np.ndarray:
    """Pack n samples of one message into (n, 8) uint8: round, saturate, NaN/missing -> n/a.

    Unused bits are 1 (J1939). Signals absent from ``signals`` are sent as not available.
    Each step runs in place on one scratch array per signal (the same values as the
    expression ``clip(rint((x - offset) / scale))``; NaN -> not available).
    """
    if message.length != 8:
        raise ValueError("J1939 single frames only (8 bytes)")
    word = np.full(n, np.uint64(0xFFFFFFFFFFFFFFFF), dtype=np.uint64)
    for sig in message.signals:
        if sig.byte_order != "little_endian" or sig.is_signed:
            raise ValueError(f"{message.name}.{sig.name}: only unsigned Intel signals")
        mask = np.uint64(((1 << sig.length) - 1) << sig.start)
        word &= ~mask
        phys = signals.get(sig.name)
        if phys is None:  # not available: all ones in the field
            word |= np.uint64(bus.raw_not_available(sig.length) << sig.start)
            continue
        x = np.broadcast_to(np.asarray(phys, dtype=float), (n,))
        r = x - float(sig.offset)
        r /= float(sig.scale)
        np.rint(r, out=r)
        np.clip(r, 0.0, float(bus.raw_max_valid(sig.length)), out=r)
        r[np.isnan(x)] = float(bus.raw_not_available(sig.length))
        raw = r.astype(np.uint64)
        raw <<= np.uint64(sig.start)
        word |= raw
    return word.astype("<u8").view(np.uint8).reshape(n, 8)


FRAME_BITS_EXT8 = 150  # 29-bit id, 8 data bytes: 131 bits + 3 IFS + ~16 stuff bits (typical)


def encode_streams(
    streams: Iterable[sensors.MessageStream],
    db: Database | None = None,
    start_epoch_s: float = 1_700_000_000.0,
    bitrate_bps: float = 500_000.0,
) -> bus.Frames:
    """Sensor streams -> time-ordered frames on one bus, logger-stamped in epoch microseconds.

    bus.Frames queue at their ready time and go out back to back (``bitrate_bps``; 0 = no bus
    model, stamps = ready times); FIFO with ties to the lower id.
    """
    db = db or build_database()
    ready, ids, payloads = [], [], []
    for st in streams:
        msg = db.get_message_by_name(message_name(st.source, st.kind))
        n = len(st)
        ready.append(np.asarray(st.t_tx_s, dtype=float))
        ids.append(np.full(n, msg.frame_id, dtype=np.uint32))
        payloads.append(encode_payload(msg, st.signals, n))
    if not ready:
        return bus.Frames.empty()
    t = np.concatenate(ready)
    cid = np.concatenate(ids)
    data = np.concatenate(payloads)
    order = np.lexsort((cid, t))
    t, cid = t[order], cid[order]
    data = np.take(data, order, axis=0)  # a row gather: several times faster than data[order]
    if bitrate_bps > 0 and t.size:
        frame_s = FRAME_BITS_EXT8 / bitrate_bps
        k = np.arange(t.size) * frame_s
        start = np.maximum.accumulate(t - k) + k  # t_i = max(ready_i, t_{i-1} + frame)
        t = start + frame_s  # stamped at the end of reception
    t_us = np.round(t * 1e6).astype(np.int64) + int(round(start_epoch_s * 1e6))
    return bus.Frames(t_us, cid, data)


# --------------------------------------------------------------------------- benchmark


def benchmark(seconds_of_log: float = 60.0, seed: int = 0, workdir: str | Path = "/tmp") -> dict:
    """bus.Frames/s of encoding and of the fast vs python-can candump writer (not a test)."""
    t = np.arange(0.0, seconds_of_log, 1 / 500)
    truth = {
        "t_s": t,
        "boom_angle_abs_rad": 0.3 * np.sin(0.5 * t),
        "bucket_angle_abs_rad": 0.1 * np.sin(0.5 * t),
        "body_pitch_rad": 0.01 * np.sin(7.0 * t),
        "body_pitch_rate_rad_s": 0.07 * np.cos(7.0 * t),
        "head_sensor_pressure_pa": 8e6 + 1e6 * np.sin(5 * t),
        "rod_sensor_pressure_pa": np.full_like(t, 5e5),
        "engine_speed_rpm": np.full_like(t, 1200.0),
    }
    db = build_database()
    t0 = time.perf_counter()
    out = sensors.SensorSuite().simulate(truth, seed)
    t1 = time.perf_counter()
    frames = encode_streams(out.streams, db)
    t2 = time.perf_counter()
    w = Path(workdir)
    bus.write_candump(w / "bench_fast.log", frames)
    t3 = time.perf_counter()
    bus.write_log_python_can(w / "bench_pycan.log", frames)
    t4 = time.perf_counter()
    n = len(frames)
    return {
        "frames": n,
        "sensors_s": t1 - t0,
        "encode_frames_per_s": n / (t2 - t1),
        "fast_writer_frames_per_s": n / (t3 - t2),
        "python_can_writer_frames_per_s": n / (t4 - t3),
    }
