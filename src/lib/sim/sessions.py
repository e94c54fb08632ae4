"""Generate the simulated fleet's weighing sessions as raw CAN logs (the ``simulate`` stage).

Plans (``lib.sim.planning``) -> truth (``lib.sim.dynamics``) -> sensor streams
(``lib.sim.sensors``) -> frames (``lib.sim.encoding``) and log files (``lib.bus``). Sessions
are integrated in batches and written one file each as soon as a batch is done, so memory stays
bounded however large the fleet is; batches run in parallel worker processes.

Outputs, under ``raw_dir`` (what a real machine would give, read by the decode stage):
``logs/<log_id>.<suffix>``, ``fleet.dbc``, ``manifest.csv`` and ``machines.csv``; under
``truth_dir`` (the simulator's ground truth, read by no downstream stage):
``<log_id>.parquet`` with the true states at ``truth_hz``, ``manifest.csv`` and
``schedule.csv``: every session's lift plan, one row per operator segment (``SCHEDULE_NAME``).
"""

from __future__ import annotations

import math
import shutil
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from lib import bus, cluster
from lib.sim import dynamics, encoding, fleet, planning, sensors

if TYPE_CHECKING:
    from lib.segmentation import SegmenterSettings

LOG_SUFFIXES = (".log", ".log.gz", ".asc", ".blf")
EPOCH_START_S = 1_700_000_000.0  # 2023-11-14: where the first machine's first log starts
GAP_BETWEEN_SESSIONS_S = 300.0  # logger off between sessions (weighbridge trips etc.)
TRUTH_KEYS = (
    "t_s",
    "boom_angle_rad",
    "boom_angle_abs_rad",
    "boom_rate_rad_s",
    "boom_acc_rad_s2",
    "bucket_angle_abs_rad",
    "body_pitch_rad",
    "body_roll_rad",
    "head_pressure_pa",
    "rod_pressure_pa",
    "head_sensor_pressure_pa",
    "rod_sensor_pressure_pa",
    "accumulator_pressure_pa",
    "cylinder_force_n",
    "lift_flow_m3_s",
    "engine_speed_rpm",
    "vehicle_speed_m_s",
    "bss_engaged",
    "payload_kg",
)


@dataclass(frozen=True)
class FleetConfig:
    """What to generate: the ``simulate`` section of ``params.yaml``."""

    machines: tuple[str, ...]
    hours_per_machine: float
    session_s: tuple[float, float]
    n_payloads: int
    hours_overrides: Mapping[str, float] = field(default_factory=dict)
    n_payloads_overrides: Mapping[str, int] = field(default_factory=dict)
    include_fig34: bool = True
    scenario_weights: Mapping[str, float] | None = None
    step_hz: float = 1000.0
    out_hz: float = 250.0
    truth_hz: float = 40.0
    log_suffix: str = ".log"
    batch_size: int = 32
    frame_loss_rate: float = 1e-4

    def __post_init__(self) -> None:
        for name in self.machines:
            fleet.get_machine(name)  # clear error for an unknown machine
        for name in ("hours_overrides", "n_payloads_overrides"):
            unknown = set(getattr(self, name)) - set(self.machines)
            if unknown:
                raise ValueError(f"{name} names machines not in machines: {sorted(unknown)}")
        if self.log_suffix not in LOG_SUFFIXES:
            raise ValueError(f"log_suffix must be one of {LOG_SUFFIXES}, not {self.log_suffix!r}")
        if self.batch_size < 1:
            raise ValueError("batch_size must be >= 1")
        if not 0.0 <= self.frame_loss_rate < 1.0:
            raise ValueError("frame_loss_rate must be in [0, 1)")
        if self.truth_hz <= 0 or self.out_hz < self.truth_hz:
            raise ValueError("truth_hz must be positive and at most out_hz")

    @classmethod
    def parameter_names(cls) -> tuple[str, ...]:
        """The keys of the ``simulate`` section, also the stage notebook's parameter names."""
        return tuple(cls.__dataclass_fields__)

    @classmethod
    def from_params(cls, section: Mapping[str, Any]) -> FleetConfig:
        """Build from the ``simulate`` section of ``params.yaml`` (unknown keys are an error)."""
        known = set(cls.__dataclass_fields__)
        unknown = set(section) - known
        if unknown:
            moved = " (worker counts moved to the cluster section: cluster.workers)"
            hint = moved if "workers" in unknown else ""
            raise ValueError(f"unknown simulate parameters: {sorted(unknown)}{hint}")
        values = dict(section)
        values["machines"] = tuple(values["machines"])
        values["session_s"] = tuple(values["session_s"])
        values["hours_overrides"] = dict(values.get("hours_overrides") or {})
        values["n_payloads_overrides"] = dict(values.get("n_payloads_overrides") or {})
        return cls(**values)

    def hours_for(self, machine: str) -> float:
        """Hours of sessions planned for one machine."""
        return float(self.hours_overrides.get(machine, self.hours_per_machine))

    def n_payloads_for(self, machine: str) -> int:
        """Distinct payload levels planned for one machine (0 kg included)."""
        return int(self.n_payloads_overrides.get(machine, self.n_payloads))


def plan_sessions(config: FleetConfig, seed: int, lazy: bool = False) -> list[planning.SessionPlan]:
    """Every session of the fleet, in machine order; per machine, as ``planning.plan_fleet``.

    ``lazy``: regular sessions without their input arrays (rebuilt where they are integrated,
    ``planning.materialize``), so planning is cheap and a cluster task carries a few numbers.
    """
    plans: list[planning.SessionPlan] = []
    for name in config.machines:
        plans.extend(
            planning.plan_fleet(
                [name],
                hours_per_machine=config.hours_for(name),
                session_s=config.session_s,
                n_payloads=config.n_payloads_for(name),
                seed=seed,
                scenario_weights=config.scenario_weights,
                include_fig34=config.include_fig34 and name == "L60H",
                lazy=lazy,
            )
        )
    return plans


def installation_seeds(machines: Sequence[str], seed: int) -> dict[str, int]:
    """Per machine, the seed of its installed sensors (``sensors.SensorSuite.draw_states``):
    keyed by the machine's name, so the same sensors serve all of its sessions."""
    return {
        name: int(planning.machine_seed_sequence(seed, f"{name}/sensors").generate_state(1)[0])
        for name in machines
    }


def start_epochs_s(plans: Sequence[planning.SessionPlan]) -> dict[str, float]:
    """Deterministic wall-clock start of each log: machines one after another, sessions in order."""
    starts: dict[str, float] = {}
    clock = EPOCH_START_S
    for plan in plans:
        starts[plan.log_id] = round(clock, 6)
        clock += plan.duration_s + GAP_BETWEEN_SESSIONS_S
    return starts


def batches(
    plans: Sequence[planning.SessionPlan], batch_size: int, workers: int = 1
) -> list[list[planning.SessionPlan]]:
    """Sessions of any machines grouped for vectorized integration.

    A batch costs about (its longest session) x (per-step overhead), nearly whatever its width,
    so: with one batch per worker, deal the length-sorted sessions out round-robin (every
    worker gets the same work); with more batches than workers, keep similar lengths together
    (less padding) and let the pool balance them. Batches hold at most ``batch_size`` sessions.
    """
    ordered = sorted(plans, key=lambda p: (p.n_steps, p.log_id))
    if not ordered:
        return []
    n_batches = min(len(ordered), max(workers, math.ceil(len(ordered) / batch_size)))
    if n_batches <= workers:
        return [ordered[k::n_batches] for k in range(n_batches)]
    size = math.ceil(len(ordered) / n_batches)
    return [ordered[i : i + size] for i in range(0, len(ordered), size)]


def truth_table(truth: Mapping[str, np.ndarray], out_hz: float, truth_hz: float) -> pd.DataFrame:
    """The kept truth signals, decimated from ``out_hz`` to ``truth_hz`` by sampling."""
    step = max(1, int(round(out_hz / truth_hz)))
    columns = {key: np.asarray(truth[key])[::step] for key in TRUTH_KEYS if key in truth}
    return pd.DataFrame(columns)


@dataclass(frozen=True)
class _BatchJob:
    plans: list[planning.SessionPlan]
    config: FleetConfig
    raw_dir: Path
    truth_dir: Path
    starts: dict[str, float]
    installation_seeds: dict[str, int] = field(default_factory=dict)


SCHEDULE_NAME = "schedule.csv"  # under truth_dir: the operator's plan of every session
SCHEDULE_COLUMNS = [
    "log_id",
    "segment",  # 0-based order of the segment in its session
    "kind",  # rest, raise, hold, lower or correction
    "lift",  # the plan's lift index (-1: the rest before the first lift)
    "start_s",  # session time: 0 at the session's start (the truth files' t_s)
    "end_s",
    "level",  # lever command of the pulse (0 for holds and rests)
    "engine_rpm",
    "boom_fraction_start",  # boom position, fraction of its range above the lower stop
    "boom_fraction_end",
    "boom_angle_end_rad",  # frame-relative boom angle aimed at
    "closed_loop",
]
"""Columns of ``SCHEDULE_NAME``: ``log_id``, ``segment``, then ``operator.schedule_records``'s."""


def schedule_rows(log_id: str, records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """A session's plan records (``plan.extra["schedule"]``) as rows of ``SCHEDULE_NAME``."""
    return [
        {"log_id": log_id, "segment": i, **{k: rec[k] for k in SCHEDULE_COLUMNS[2:]}}
        for i, rec in enumerate(records)
    ]


MIN_PLANNED_TRAVEL_FRACTION = 0.05  # pulses shorter than this (corrections) are not counted
TRAVEL_SETTLE_S = 0.3  # the boom's travel is read this long after the lever pulse ends


def raise_travel_rad(
    machine: fleet.Machine, schedule: Sequence[Mapping[str, Any]], truth: Mapping[str, np.ndarray]
) -> tuple[float, float]:
    """Planned and delivered boom travel (rad) summed over a session's raise pulses.

    Per pulse: planned = its target angle - the boom's true angle when the pulse starts;
    delivered = the true angle ``TRAVEL_SETTLE_S`` after it ends - that start angle. Pulses that
    plan less than ``MIN_PLANNED_TRAVEL_FRACTION`` of the range are left out. A check that the
    operator's plan and the hydraulics agree (the planner asks for what the machine delivers).
    """
    t, angle = np.asarray(truth["t_s"]), np.asarray(truth["boom_angle_rad"])
    span = machine.boom_angle_max_rad - machine.boom_angle_min_rad
    planned = delivered = 0.0
    for seg in schedule:
        if seg["kind"] != "raise":
            continue
        start = float(np.interp(seg["start_s"], t, angle))
        wanted = float(seg["boom_angle_end_rad"]) - start
        if wanted < MIN_PLANNED_TRAVEL_FRACTION * span:
            continue
        planned += wanted
        delivered += float(np.interp(seg["end_s"] + TRAVEL_SETTLE_S, t, angle)) - start
    return planned, delivered


def travel_ratios(manifest: pd.DataFrame, machines: Sequence[str]) -> dict[str, float]:
    """Delivered / planned raise travel per machine over all its sessions (0.9-1.1: the plan
    and the hydraulics agree)."""
    sums = manifest.groupby("machine")[["planned_travel_rad", "delivered_travel_rad"]].sum()
    return {
        name: float(sums.loc[name, "delivered_travel_rad"] / sums.loc[name, "planned_travel_rad"])
        for name in machines
        if name in sums.index and sums.loc[name, "planned_travel_rad"] > 0
    }


def _run_batch(job: _BatchJob) -> list[dict[str, Any]]:
    """Integrate one batch, then write each session's log and truth file; manifest rows back,
    each with its session's plan under ``"schedule"`` (``schedule_rows``)."""
    config = job.config
    plans = [planning.materialize(p) for p in job.plans]
    machines = [fleet.get_machine(p.machine) for p in plans]
    inputs = [p.inputs for p in plans]
    truths = dynamics.simulate_truth(machines, inputs, step_hz=config.step_hz, out_hz=config.out_hz)
    suite_config = sensors.SuiteConfig()
    bus_config = replace(suite_config.bus, frame_loss_rate=config.frame_loss_rate)
    suite_config = replace(suite_config, bus=bus_config)
    suite = sensors.SensorSuite(suite_config)
    database = encoding.build_database()
    rows = []
    for plan, truth in zip(plans, truths, strict=True):
        output = suite.simulate(
            truth,
            seed=plan.seed,
            oil_temp_c=plan.inputs.oil_temperature_c,
            installation_seed=job.installation_seeds.get(plan.machine),
        )
        frames = encoding.encode_streams(
            output.streams, database, start_epoch_s=job.starts[plan.log_id]
        )
        log_path = job.raw_dir / "logs" / f"{plan.log_id}{config.log_suffix}"
        bus.write_log(log_path, frames)
        truth_path = job.truth_dir / f"{plan.log_id}.parquet"
        truth_table(truth, config.out_hz, config.truth_hz).to_parquet(truth_path, index=False)
        machine = fleet.get_machine(plan.machine)
        planned, delivered = raise_travel_rad(machine, plan.extra.get("schedule", []), truth)
        rows.append(
            {
                "log_id": plan.log_id,
                "machine": plan.machine,
                "file": str(log_path.relative_to(job.raw_dir)),
                "weighbridge_payload_kg": round(float(plan.weighbridge_payload_kg), 1),
                "true_payload_kg": round(float(plan.inputs.payload_kg), 3),
                "scenario": plan.scenario,
                "tags": ";".join(plan.tags),
                "calibration": bool(plan.calibration),
                "seed": int(plan.seed),
                "duration_s": round(plan.inputs.duration_s, 3),
                "start_epoch_s": job.starts[plan.log_id],
                "n_frames": int(frames.timestamp_us.shape[0]),
                "planned_travel_rad": planned,
                "delivered_travel_rad": delivered,
                "schedule": schedule_rows(plan.log_id, plan.extra.get("schedule", [])),
            }
        )
    return rows


MANIFEST_COLUMNS = [
    "log_id",
    "machine",
    "file",
    "weighbridge_payload_kg",
    "true_payload_kg",
    "scenario",
    "tags",
    "calibration",
    "seed",
    "duration_s",
    "start_epoch_s",
    "n_frames",
]


@dataclass
class GenerationReport:
    """What ``generate`` did: the manifest and how fast."""

    manifest: pd.DataFrame
    simulated_s: float
    wall_s: float

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second for the whole generation."""
        return self.simulated_s / self.wall_s

    def summary(self) -> str:
        """One line for a reader: logs, simulated hours, wall time, speed, frames."""
        manifest = self.manifest
        return (
            f"{len(manifest)} logs, {self.simulated_s / 3600:.2f} h simulated in "
            f"{self.wall_s:.1f} s ({self.realtime_factor:.0f}x real time), "
            f"{manifest.n_frames.sum() / 1e6:.1f} M frames"
        )

    def metrics(self, machines: Sequence[str]) -> dict[str, Any]:
        """The generation's part of the stage metrics: logs per machine, hours, logs, frames
        (the realtime factor is wall clock, so it goes to ``timing``, not the metrics)."""
        manifest = self.manifest
        return {
            "machines": manifest.groupby("machine").size().reindex(list(machines)).to_dict(),
            "hours": self.simulated_s / 3600,
            "logs": len(manifest),
            "frames": int(manifest.n_frames.sum()),
        }

    def timing(self) -> dict[str, float]:
        """The generation's wall-clock figures (they vary between runs: not DVC metrics)."""
        return {
            "simulated_s": self.simulated_s,
            "generate_wall_s": self.wall_s,
            "realtime_factor": self.realtime_factor,
        }


def machine_table(names: Sequence[str]) -> pd.DataFrame:
    """The machine facts later stages need (a user supplies the same table for real machines)."""
    rows = []
    for name in names:
        m = fleet.get_machine(name)
        rows.append(
            {
                "machine": m.name,
                "full_scale_load_kg": m.full_scale_load_kg,
                "rated_payload_kg": m.rated_payload_kg,
                "linkage": m.linkage,
                "operating_mass_kg": m.operating_mass_kg,
            }
        )
    return pd.DataFrame(rows)


def generate(
    config: FleetConfig,
    seed: int,
    raw_dir: Path,
    truth_dir: Path,
    progress: Callable[[str], None] | None = print,
    cluster_config: cluster.ClusterConfig | None = None,
) -> GenerationReport:
    """Plan, integrate and write the whole fleet; returns the manifest and the timing.

    ``cluster_config``: where the batches run (``lib.cluster``: this process, a local Dask
    cluster or a scheduler's); its worker count also sets the batching. Same files either way.
    """
    where = cluster_config or cluster.ClusterConfig()
    started = time.perf_counter()
    raw_dir, truth_dir = Path(raw_dir), Path(truth_dir)
    for stale in (raw_dir, truth_dir):  # a rerun must not leave logs of an earlier plan behind
        if stale.exists():
            shutil.rmtree(stale)
    (raw_dir / "logs").mkdir(parents=True)
    truth_dir.mkdir(parents=True)
    plans = plan_sessions(config, seed, lazy=True)
    starts = start_epochs_s(plans)
    installed = installation_seeds(config.machines, seed)
    jobs = [
        _BatchJob(
            batch,
            config,
            raw_dir,
            truth_dir,
            {p.log_id: starts[p.log_id] for p in batch},
            installed,
        )
        for batch in batches(plans, config.batch_size, where.workers)
    ]
    simulated_s = float(sum(p.duration_s for p in plans))
    if progress:
        progress(
            f"{len(plans)} sessions, {simulated_s / 3600:.2f} h on {len(config.machines)} "
            f"machines, {len(jobs)} batches on {where.describe()}"
        )

    def report(done: int, total: int, elapsed_s: float) -> None:
        if progress:
            progress(f"  batch {done}/{total} done after {elapsed_s:.1f} s")

    rows = [
        row
        for batch_rows in cluster.run_tasks(_run_batch, jobs, where, report)
        for row in batch_rows
    ]
    plan_rows = [seg for row in sorted(rows, key=lambda r: r["log_id"]) for seg in row["schedule"]]
    manifest = pd.DataFrame(rows).drop(columns="schedule").sort_values("log_id")
    manifest = manifest.reset_index(drop=True)
    encoding.write_dbc(raw_dir / "fleet.dbc")
    manifest[MANIFEST_COLUMNS].to_csv(raw_dir / "manifest.csv", index=False)
    machine_table(config.machines).to_csv(raw_dir / "machines.csv", index=False)
    manifest.to_csv(truth_dir / "manifest.csv", index=False)
    pd.DataFrame(plan_rows, columns=SCHEDULE_COLUMNS).to_csv(truth_dir / SCHEDULE_NAME, index=False)
    return GenerationReport(manifest, simulated_s, time.perf_counter() - started)


# --------------------------------------------------------------------------- stage summaries


PAYLOAD_PCT_COLUMN = "payload % of full scale"
EXAMPLE_MACHINE = "L120H"  # the thesis's focus machine: one session per scenario is shown


def sessions_per_machine(manifest: pd.DataFrame, machines: Sequence[str]) -> pd.DataFrame:
    """Sessions per machine and scenario, the hours and the distinct weighbridge payloads of the
    regular (non-calibration) sessions; rows in ``machines`` order."""
    table = manifest.pivot_table(
        index="machine", columns="scenario", values="log_id", aggfunc="count", fill_value=0
    ).reindex(list(machines))
    table["hours"] = manifest.groupby("machine").duration_s.sum().reindex(table.index) / 3600
    table["distinct payloads"] = (
        manifest[~manifest.calibration].groupby("machine").weighbridge_payload_kg.nunique()
    )
    return table


def regular_payloads(manifest: pd.DataFrame) -> pd.DataFrame:
    """The regular sessions with their true payload as a share of the machine's full scale
    (column ``PAYLOAD_PCT_COLUMN``)."""
    payloads = manifest[~manifest.calibration].copy()
    full_scale_kg = payloads.machine.map(lambda name: fleet.get_machine(name).full_scale_load_kg)
    payloads[PAYLOAD_PCT_COLUMN] = 100 * payloads.true_payload_kg / full_scale_kg
    return payloads


def example_sessions(
    manifest: pd.DataFrame, truth_dir: Path, machine: str = EXAMPLE_MACHINE
) -> dict[str, pd.DataFrame]:
    """True signals of ``machine``'s first session per scenario and of every ``fig34`` session,
    keyed by a title "<scenario>\n<log_id>, <weighbridge> kg"."""
    shown: dict[str, str] = {}
    for scenario, group in manifest[manifest.machine == machine].groupby("scenario", sort=True):
        row = group.iloc[0]
        shown[f"{scenario}\n{row.log_id}, {row.weighbridge_payload_kg:.0f} kg"] = row.log_id
    for row in manifest[manifest.scenario == "fig34"].itertuples():
        shown[f"fig34\n{row.log_id}, {row.weighbridge_payload_kg:.0f} kg"] = row.log_id
    return {
        title: pd.read_parquet(Path(truth_dir) / f"{log_id}.parquet")
        for title, log_id in shown.items()
    }


# --------------------------------------------------------------------------- lifts vs the plan


LIFT_TOLERANCE_S = 1.0
"""A detected lift agrees with a planned one when its start and its end are both within this
of the plan's: more than the hydraulics' response to the lever (a few tenths of a second),
less than the shortest rest between two lifts (1.5 s), so neighbours never match."""
SEGMENTATION_SAMPLE_PER_MACHINE = 6  # seeded logs of every machine besides EXAMPLE_MACHINE
SEGMENTATION_SIGNALS = {
    feature: {"message": encoding.message_name(source, kind), "signal": signal}
    for feature, source, kind, signal in (
        ("pitch_angle_rad", sensors.BODY_IMU, sensors.SSI2, "PitchAngle"),
        ("pitch_velocity_rad_s", sensors.BODY_IMU, sensors.ARI, "PitchRate"),
        ("boom_angle_rad", sensors.BOOM_IMU, sensors.SSI2, "PitchAngle"),
        ("boom_velocity_rad_s", sensors.BOOM_IMU, sensors.ARI, "PitchRate"),
        ("positive_pressure_pa", sensors.HEAD_PRESSURE, sensors.HYDP, "Pressure"),
    )
}
"""Where this simulator's DBC carries the signals ``lib.segmentation`` reads (the decode
stage's mapping in ``params.yaml`` names the same messages)."""
SEGMENTATION_GRID = (40.0, 0.25, "linear")  # rate_hz, max_gap_s, method: the decode defaults


def planned_lifts(schedule: pd.DataFrame) -> pd.DataFrame:
    """The plan's weighing intervals: per session and plan lift, from its first raise to the
    start of the lowering that brings the boom back to the lift's base (the fraction it rose
    from). A lift that goes back to its base and rises again (the calibration lifts pause on
    the stop) gives one interval per visit: to the boom, each is a lift of its own.

    Columns: ``log_id``, ``lift`` (the plan's), ``part`` (0, 1, ...), ``start_s``, ``end_s``."""
    missing = sorted(set(SCHEDULE_COLUMNS) - set(schedule.columns) - {"segment"})
    if missing:
        raise ValueError(f"the schedule lacks column(s) {missing}")
    rows = []
    lifts = schedule[schedule["lift"] >= 0]
    for (log_id, lift), segs in lifts.groupby(["log_id", "lift"], sort=True):
        if "segment" in segs.columns:
            segs = segs.sort_values("segment")
        base = float(segs["boom_fraction_start"].iloc[0])
        start, part = math.nan, 0
        for seg in segs.itertuples(index=False):
            if seg.kind == "raise" and math.isnan(start):
                start = float(seg.start_s)
            back = seg.kind == "lower" and abs(float(seg.boom_fraction_end) - base) < 1e-9
            if back and not math.isnan(start):
                rows.append(
                    {
                        "log_id": log_id,
                        "lift": int(lift),
                        "part": part,
                        "start_s": start,
                        "end_s": float(seg.start_s),
                    }
                )
                start, part = math.nan, part + 1
    return pd.DataFrame(rows, columns=["log_id", "lift", "part", "start_s", "end_s"])


def segmentation_sample(
    manifest: pd.DataFrame,
    seed: int,
    machine: str = EXAMPLE_MACHINE,
    per_machine: int = SEGMENTATION_SAMPLE_PER_MACHINE,
) -> list[str]:
    """Logs to segment: all of ``machine``'s (every scenario) and a seeded draw of
    ``per_machine`` of each other machine's, in manifest order."""
    rng = np.random.default_rng(seed)
    chosen = set(manifest.loc[manifest["machine"] == machine, "log_id"])
    for _, group in manifest[manifest["machine"] != machine].groupby("machine", sort=True):
        ids = sorted(group["log_id"])
        chosen.update(rng.choice(ids, size=min(per_machine, len(ids)), replace=False).tolist())
    return [log_id for log_id in manifest["log_id"] if log_id in chosen]


def decoded_lifts(
    raw_dir: Path,
    manifest: pd.DataFrame,
    log_ids: Sequence[str],
    settings: SegmenterSettings | None = None,
) -> pd.DataFrame:
    """Decode ``log_ids`` from ``raw_dir`` (``lib.decode`` at its default grid, into a temporary
    directory) and segment them (``lib.segmentation``): the detected lifts with ``log_id``,
    ``machine`` and ``scenario``, their times moved onto the session time of the plan.

    A decoded table's ``t_s`` is 0 at the log's first frame (``attrs["t0_epoch_s"]``), the
    plan's at the session's start (the manifest's ``start_epoch_s``); the first frame comes a
    few milliseconds later, and that offset is added (column ``offset_s``; every log's, lifts
    or not, in ``attrs["offset_s"]``)."""
    import tempfile

    from lib import decode, segmentation

    raw_dir = Path(raw_dir)
    specs = decode.mapping_from_params(SEGMENTATION_SIGNALS)
    rows = manifest.set_index("log_id")
    rate_hz, max_gap_s, method = SEGMENTATION_GRID
    cutoff_hz = decode.DERIVED_CUTOFF_HZ  # unused: nothing is derived (no acceleration read)
    dbc = raw_dir / "fleet.dbc"
    decode_settings = decode.DecodeSettings(
        dbc, tuple(specs), rate_hz, max_gap_s, method, {}, cutoff_hz
    )
    parts, offsets = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for log_id in log_ids:
            row = rows.loc[log_id]
            job = decode.DecodeJob(raw_dir / row["file"], Path(tmp) / f"{log_id}.parquet")
            outcome = decode.decode_job(job, decode_settings)
            if outcome.error:
                raise ValueError(f"{log_id}: {outcome.error}")
            table = pd.read_parquet(job.out_path)
            offset = float(table.attrs["t0_epoch_s"]) - float(row["start_epoch_s"])
            offsets[log_id] = offset
            found = segmentation.segment_lifts(table, settings)
            for column in ("start_s", "end_s", "emitted_s"):
                found[column] += offset
            if found.empty:
                continue
            parts.append(
                found.assign(
                    log_id=log_id, machine=row["machine"], scenario=row["scenario"], offset_s=offset
                )
            )
    columns = ["log_id", "machine", "scenario", *segmentation.EVENT_COLUMNS, "offset_s"]
    found = pd.concat(parts, ignore_index=True)[columns] if parts else pd.DataFrame(columns=columns)
    found.attrs["offset_s"] = offsets
    return found


def lift_agreement(
    detected: pd.DataFrame,
    planned: pd.DataFrame,
    manifest: pd.DataFrame,
    log_ids: Sequence[str],
    tolerance_s: float = LIFT_TOLERANCE_S,
) -> pd.DataFrame:
    """Agreement of the lifts detected in ``log_ids`` with their planned ones
    (``lib.segmentation.agreement``: counts, precision, recall, timing errors), one row per
    scenario and a last row ``all``; column ``logs`` counts the logs of each."""
    from lib import segmentation

    scenario = manifest.set_index("log_id")["scenario"].loc[list(log_ids)]
    rows = {}
    groups = [(name, set(ids.index)) for name, ids in scenario.groupby(scenario, sort=True)]
    for name, ids in [*groups, ("all", set(scenario.index))]:
        found = detected[detected["log_id"].isin(ids)]
        plan = planned[planned["log_id"].isin(ids)]
        rows[name] = {"logs": len(ids), **segmentation.agreement(found, plan, tolerance_s)}
    return pd.DataFrame.from_dict(rows, orient="index")


def agreement_metrics(table: pd.DataFrame, tolerance_s: float = LIFT_TOLERANCE_S) -> dict:
    """``lift_agreement``'s table as stage metrics: ``all`` and ``by_scenario`` (undefined
    figures, e.g. timing errors with nothing matched, as None)."""

    def plain(row: pd.Series) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in row.items():
            value = float(value)
            if key in ("logs", "detected", "planned", "matched"):
                out[str(key)] = int(value)
            else:
                out[str(key)] = value if math.isfinite(value) else None
        return out

    return {
        "tolerance_s": float(tolerance_s),
        "all": plain(table.loc["all"]),
        "by_scenario": {str(name): plain(row) for name, row in table.drop("all").iterrows()},
    }


@dataclass
class LiftCheck:
    """The simulate stage's lift-segmentation check: per-scenario agreement and its metrics."""

    table: pd.DataFrame  # ``lift_agreement``'s: one row per scenario, then ``all``
    log_ids: list[str]
    machine: str
    offsets_s: dict[str, float]  # per log: its decoded clock's start in session time
    tolerance_s: float = LIFT_TOLERANCE_S

    @property
    def metrics(self) -> dict[str, Any]:
        """``agreement_metrics`` plus the number of logs segmented."""
        offsets = list(self.offsets_s.values())
        return {
            "logs": len(self.log_ids),
            "clock_offset_s": {"min": min(offsets), "max": max(offsets)} if offsets else {},
            **agreement_metrics(self.table, self.tolerance_s),
        }

    def summary(self) -> str:
        """One paragraph for a reader; every number from ``table``."""
        a = self.table.loc["all"]
        scenarios = self.table.drop("all")
        worst = scenarios["recall_pct"].astype(float).idxmin()
        n_machine = sum(log_id.startswith(f"{self.machine}_") for log_id in self.log_ids)
        offsets_ms = [1e3 * v for v in self.offsets_s.values()] or [math.nan]
        return (
            f"{len(self.log_ids)} logs decoded and segmented ({n_machine} of {self.machine}, "
            f"a seeded draw of the other machines'; their decoded clocks start "
            f"{min(offsets_ms):.1f}–{max(offsets_ms):.1f} ms into the sessions, added to the "
            f"detected times): {int(a.matched)} of {int(a.detected)} "
            f"detected lifts match one of the plan's {int(a.planned)} weighing intervals within "
            f"±{self.tolerance_s:g} s at both ends, precision {a.precision_pct:.1f} %, recall "
            f"{a.recall_pct:.1f} % (lowest: {scenarios.loc[worst, 'recall_pct']:.1f} %, "
            f"{worst}). The detected start follows the plan's lever by a median "
            f"{a.start_bias_s:.2f} s (95 % within {a.start_abs_p95_s:.2f} s), the end by "
            f"{a.end_bias_s:.2f} s (95 % within {a.end_abs_p95_s:.2f} s)."
        )


def lift_segmentation_check(
    raw_dir: Path,
    truth_dir: Path,
    manifest: pd.DataFrame,
    seed: int,
    machine: str = EXAMPLE_MACHINE,
) -> LiftCheck:
    """Segment a seeded sample of the logs (``segmentation_sample``) from their decoded signals
    and score the lifts against the plan written beside the truth (``SCHEDULE_NAME``)."""
    log_ids = segmentation_sample(manifest, seed, machine)
    planned = planned_lifts(pd.read_csv(Path(truth_dir) / SCHEDULE_NAME))
    detected = decoded_lifts(raw_dir, manifest, log_ids)
    table = lift_agreement(detected, planned, manifest, log_ids)
    return LiftCheck(table, log_ids, machine, detected.attrs["offset_s"])
