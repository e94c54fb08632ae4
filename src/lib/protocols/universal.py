"""Stage 09 (beyond the thesis): the universal claim, tested leave-one-machine-out.

The thesis transferred to one target (the L120H) with up to 12 known payloads. Here every
machine of the fleet is the target in turn; recipe per target and per seed:

- **General model on the other machines** (``train_general``): stage 08's physics-residual
  model (a correction to the causal torque balance of each machine's own stage-04 calibration,
  ``lib.online_mechanics``), stage 05's architecture, on the pooled windows of the others. One
  scaler policy for every machine (``lib.relative_inputs``: kg inputs as fractions of each
  machine's full scale, head pressure relative to its calibration lifts, then one robust scaler
  fitted on the pooled training windows); the targets are fractions of full scale in
  ``lib.training``, so one network serves every size.
- **Adaptation budgets** (``BUDGETS``): ``two_lift``: the target's two calibration lifts only:
  they calibrate the torque balance the network corrects and give the pressure reference; the
  network's weights are the general model's, unchanged (no known payload beyond those two
  lifts is used). ``k_payloads``: the general model fine-tuned, every layer, warm-started with
  its own head, on the target's training logs of ``k`` known payloads. ``all``: the same on all
  its training logs (the ceiling).
- **References** on the same windows and lifts: the target's mechanical model (stage 04,
  calibrated on the same two lifts), its own specific model trained from scratch on all its
  training logs (same architecture, inputs and scaler policy), and gradient-boosted trees on
  window summaries of those logs.
- **Scores** on the target's test and held-out logs: per window (``score_windows``) and per
  lift (``lift_set``: ``lib.segmentation``'s lifts weighed by ``lib.lifts``, every estimator on
  the same usable samples).

Fine-tuning is early-stopped on the target's validation logs (at most ``max_val_windows``
windows), as stage 06 and the thesis do (4.3); a user with ``k`` known payloads has no such
logs, so the ``k_payloads`` points are an upper bound of what that budget gives. ``two_lift``
has no training and no validation.
"""

from __future__ import annotations

import copy
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from lib import (
    baselines,
    datasets,
    evaluation,
    lifts,
    mechanics,
    metrics,
    models,
    online_mechanics,
    protocols,
    segmentation,
    targets,
    training,
)
from lib.datasets import SequenceData
from lib.mechanics import FEATURE_NAME
from lib.protocols import Jitter, LogWindows, TrainSettings
from lib.protocols import lifts as lp
from lib.relative_inputs import MachineScale, RelativeScaler, pressure_reference_pa
from lib.splits import SplitPolicy

TWO_LIFT, ALL, SCRATCH, MECHANICAL, TREES = "two_lift", "all", "scratch", "mechanical", "trees"
K_PAYLOADS = "k_payloads"


def k_budget(k: int) -> str:
    """The budget name of ``k`` known payloads (``k1``, ``k2``, ...)."""
    return f"k{int(k)}"


LABELS = {  # budget -> reading in tables and figures
    TWO_LIFT: "two calibration lifts",
    ALL: "all training logs (fine-tuned)",
    SCRATCH: "from scratch, all training logs",
    MECHANICAL: "mechanical (04)",
    TREES: "trees on window summaries",
}
GOAL_WITHIN_1PCT_PCT = 95.0  # issue 17's goal: >= this share of each machine's lifts within 1 % FS
TEST_PARTS = ("test", "held_out")  # the target's test logs: both test views' logs


def label(budget: str) -> str:
    """A budget's reading (``k2`` -> "2 known payloads")."""
    if budget.startswith("k") and budget[1:].isdigit():
        n = int(budget[1:])
        return f"{n} known payload{'s' if n > 1 else ''}"
    return LABELS.get(budget, budget)


# --------------------------------------------------------------------------- the fleet


@dataclass
class MachineInputs:
    """One machine: its windows (thesis features + causal mechanical columns, kg), split by log
    as in stages 04-08, its causal inputs, stage 04's estimates and its size references."""

    name: str
    scale: MachineScale
    inputs: lp.CausalInputs
    windows: LogWindows
    stage04: dict[str, dict[str, np.ndarray]]

    @property
    def full_scale_kg(self) -> float:
        """The machine's full-scale load."""
        return self.scale.full_scale_kg

    def test_ids(self) -> list[str]:
        """The test and held-out logs (both test views)."""
        return sorted(i for p in TEST_PARTS for i in self.windows.split.get(p, []))

    def n_train_payloads(self) -> int:
        """Distinct payloads of the training logs."""
        logs = self.windows.logs
        train = logs[logs.log_id.isin(self.windows.split["train"])]
        return int(train[datasets.LABEL_COLUMN].nunique())


def load_machine(
    index: pd.DataFrame,
    decoded_dir: Path,
    estimates_dir: Path,
    calibrations: Mapping[str, Any],
    machine: str,
    features: Sequence[str],
    mechanics_settings: online_mechanics.OnlineMechanicsSettings,
    policy: SplitPolicy,
    *,
    length: int,
    stride: int,
    seed: int,
    rate_hz: float,
) -> MachineInputs:
    """Read one machine: causal inputs from its stage-04 calibration, its windows, stage 04's
    published estimates and its pressure reference from its two calibration lifts."""
    logs = protocols.machine_logs(index, machine)
    regular = logs[~logs.calibration]
    if machine not in calibrations:
        raise ValueError(f"{machine}: no stage-04 calibration in {estimates_dir}")
    calibration = mechanics.Calibration.from_dict(calibrations[machine])
    inputs = lp.causal_inputs(regular, decoded_dir, calibration, mechanics_settings, rate_hz)
    windows = lp.machine_windows(
        logs, decoded_dir, features, inputs, length=length, stride=stride, seed=seed, policy=policy
    )
    published = mechanics.load_feature(estimates_dir, regular.log_id.tolist())
    stage04 = {FEATURE_NAME: {k: v[FEATURE_NAME] for k, v in published.items()}}
    p_ref = pressure_reference_pa(mechanics.calibration_lifts(index, decoded_dir, machine))
    scale = MachineScale(float(logs[datasets.FULL_SCALE_COLUMN].iloc[0]), p_ref)
    return MachineInputs(machine, scale, inputs, windows, stage04)


def load_fleet(
    root: Path,
    dirs: Mapping[str, str],
    features: Sequence[str],
    mechanics_settings: online_mechanics.OnlineMechanicsSettings,
    policy: SplitPolicy,
    *,
    length: int,
    stride: int,
    seed: int,
    rate_hz: float,
    machines: Sequence[str] | None = None,
) -> dict[str, MachineInputs]:
    """Every machine of the decoded index (or ``machines``), in index order; ``dirs``:
    ``decoded`` and ``estimates``. Fewer than two machines is an error: nothing to leave out."""
    decoded_dir = root / dirs["decoded"]
    estimates_dir = root / dirs["estimates"]
    index = datasets.load_index(decoded_dir)
    names = list(dict.fromkeys(index.machine.astype(str))) if machines is None else machines
    if len(set(names)) != len(names):
        raise ValueError(f"machines named twice: {names}")
    if len(names) < 2:
        raise ValueError(f"leave-one-machine-out needs >= 2 machines, the index holds {names}")
    calibrations = json.loads((estimates_dir / mechanics.CALIBRATION_FILE).read_text())
    return {
        m: load_machine(
            index,
            decoded_dir,
            estimates_dir,
            calibrations,
            m,
            features,
            mechanics_settings,
            policy,
            length=length,
            stride=stride,
            seed=seed,
            rate_hz=rate_hz,
        )
        for m in names
    }


def pooled(machines: Sequence[MachineInputs]) -> LogWindows:
    """The machines' windows as one data set (logs, splits and windows concatenated)."""
    if not machines:
        raise ValueError("pooled: no machine")
    data = machines[0].windows.data
    for m in machines[1:]:
        data = datasets.concat_sequences(data, m.windows.data)
    split: dict[str, list[str]] = {}
    for m in machines:
        for part, ids in m.windows.split.items():
            split.setdefault(part, []).extend(ids)
    first = machines[0].windows
    logs = pd.concat([m.windows.logs for m in machines], ignore_index=True)
    return LogWindows(logs, split, data, first.decoded_dir, first.features, None, None)


def fleet_scaler(fleet: Mapping[str, MachineInputs]) -> RelativeScaler:
    """The study's scaler policy over every machine's size references (each from its own two
    calibration lifts), not yet fitted."""
    return RelativeScaler({m.name: m.scale for m in fleet.values()}, lp.CAUSAL_COLUMNS)


# --------------------------------------------------------------------------- training


@dataclass(frozen=True)
class StudySettings:
    """What every target's runs share."""

    config: models.RegressorConfig  # stage 05's architecture (its output set by the target)
    general: TrainSettings
    finetune: TrainSettings
    scratch: TrainSettings
    jitter: Jitter
    payload_counts: tuple[int, ...]
    seeds: tuple[int, ...]
    max_test_windows: int | None = None  # per-window scores: at most this many, evenly spaced
    lift_stride: int = 1  # per-lift weights from every lift_stride-th usable sample
    trees_max_train_windows: int | None = None  # the trees reference's training windows

    @property
    def residual_config(self) -> models.RegressorConfig:
        """The architecture with the residual target's linear output."""
        return targets.model_config(self.config, "residual")


def residual_data(windows: LogWindows) -> SequenceData:
    """The windows with labels turned into the residual over the causal mechanical estimate."""
    return targets.as_target(windows.data, "residual")


def train_general(
    others: LogWindows, scaler: RelativeScaler, settings: StudySettings, seed: int
) -> tuple[models.PayloadRegressor, training.TrainResult]:
    """The general residual model on the pooled windows of the other machines (``scaler``
    already fitted on their training windows), early-stopped on their validation logs."""
    splits = others.scaled(settings.jitter, scaler=scaler, data=residual_data(others))
    training.seed_everything(seed)
    model = models.PayloadRegressor(
        settings.residual_config, splits.n_features, splits.train.length
    )
    result = settings.general.fit(model, splits.train, splits.val, seed)
    return model, result


def adapt(
    general: models.PayloadRegressor,
    target: MachineInputs,
    train_ids: Sequence[str],
    scaler: RelativeScaler,
    settings: StudySettings,
    seed: int,
) -> tuple[models.PayloadRegressor, training.TrainResult]:
    """A copy of ``general`` (never modified) fine-tuned, every layer and its own head, on the
    target's logs ``train_ids``, with the general model's scaler."""
    splits = target.windows.scaled(
        settings.jitter,
        scaler=scaler,
        train_ids=list(train_ids),
        data=residual_data(target.windows),
    )
    training.seed_everything(seed)
    model = copy.deepcopy(general)
    models.set_trainable(model, "all")
    result = settings.finetune.fit(model, splits.train, splits.val, seed)
    return model, result


def from_scratch(
    target: MachineInputs, scaler: RelativeScaler, settings: StudySettings, seed: int
) -> tuple[models.PayloadRegressor, RelativeScaler, training.TrainResult]:
    """The target's own residual model from scratch on all its training logs, with a scaler of
    the same policy fitted on them."""
    own = RelativeScaler(scaler.scales, scaler.kg_columns, scaler.pressure_columns)
    own.fit(target.windows.raw("train"))
    splits = target.windows.scaled(settings.jitter, scaler=own, data=residual_data(target.windows))
    training.seed_everything(seed)
    model = models.PayloadRegressor(
        settings.residual_config, splits.n_features, splits.train.length
    )
    result = settings.scratch.fit(model, splits.train, splits.val, seed)
    return model, own, result


def payload_logs(target: MachineInputs, k: int, seed: int) -> list[str]:
    """The target's training logs of ``k`` known payloads, drawn for ``seed``."""
    return datasets.payload_subset(target.windows.logs, target.windows.split["train"], k, seed)


# --------------------------------------------------------------------------- scoring


@dataclass
class LiftSet:
    """The target's test logs at every usable in-lift sample (stride-1 windows ending there:
    all that per-lift weighing reads), and the lifts found in each log."""

    data: SequenceData  # unscaled, the causal columns included
    found: dict[str, pd.DataFrame]  # log_id -> lib.segmentation lifts
    tables_t_s: dict[str, np.ndarray]  # log_id -> sample times
    stage04_kg: np.ndarray  # stage 04's estimate at each window's last sample

    def weigh(self, estimates_kg: Mapping[str, np.ndarray]) -> pd.DataFrame:
        """Every lift weighed by every estimator (window estimates of ``data``), on the same
        usable samples (``lib.lifts.lift_weights``)."""
        ends = self.data.starts + self.data.length - 1
        pos = self.data.window_log_pos()
        parts = []
        for k, row in enumerate(self.data.logs.itertuples()):
            log_id = str(row.log_id)
            t = self.tables_t_s[log_id]
            first = int(np.flatnonzero(self.data.log_pos == k)[0])
            rows = ends[pos == k] - first
            usable = np.zeros(t.size, dtype=bool)
            usable[rows] = True
            per_sample = {}
            for name, values in estimates_kg.items():
                arr = np.full(t.size, np.nan)
                arr[rows] = np.asarray(values, dtype=np.float64)[pos == k]
                per_sample[name] = arr
            weights = lifts.lift_weights(t, per_sample, usable, self.found[log_id])
            parts.append(
                weights.assign(
                    log_id=log_id,
                    scenario=str(row.scenario),
                    weighbridge_payload_kg=float(row.weighbridge_payload_kg),
                )
            )
        return pd.concat(parts, ignore_index=True)


def lift_set(target: MachineInputs, features: Sequence[str], stride: int = 1) -> LiftSet:
    """``LiftSet`` of the target's test logs: lifts from ``lib.segmentation`` on the decoded
    log; usable samples inside a lift, causally weighable, ending a full finite window and
    carrying a stage-04 estimate; every ``stride``-th of the log's samples (stride 1: all, as a
    site weighs; the default profile weighs on the windows' stride to fit its budget)."""
    w = target.windows
    ids = target.test_ids()
    logs = w.logs[w.logs.log_id.isin(ids) & ~w.logs.calibration]
    extra = {i: target.inputs.extra[i] for i in ids}
    data = datasets.build_sequences(
        logs,
        w.decoded_dir,
        [*features, *lp.CAUSAL_COLUMNS],
        length=w.data.length,
        stride=stride,
        exclude_lowering=False,
        extra_features=extra,
    )
    found, times, keep_parts, mech_parts = {}, {}, [], []
    ends = data.starts + data.length - 1
    pos = data.window_log_pos()
    for k, row in enumerate(data.logs.itertuples()):
        log_id = str(row.log_id)
        table = pd.read_parquet(w.decoded_dir / row.path)
        found[log_id] = segmentation.segment_lifts(table)
        t = table["t_s"].to_numpy(np.float64)
        times[log_id] = t
        first = int(np.flatnonzero(data.log_pos == k)[0])
        local = ends[pos == k] - first
        in_lift = np.zeros(t.size, dtype=bool)
        for lift in found[log_id].itertuples():
            in_lift |= (t >= lift.start_s) & (t <= lift.end_s)
        mech = np.asarray(target.stage04[FEATURE_NAME][log_id], dtype=np.float64)
        ok = in_lift & target.inputs.weighable[log_id] & np.isfinite(mech)
        keep_parts.append(ok[local])
        mech_parts.append(mech[local])
    keep = np.concatenate(keep_parts) if keep_parts else np.zeros(0, dtype=bool)
    selected = replace(data, starts=data.starts[keep])
    return LiftSet(selected, found, times, np.concatenate(mech_parts)[keep])


def test_windows(target: MachineInputs, max_windows: int | None) -> SequenceData:
    """The target's test and held-out logs' windows (the stages' window policy), at most
    ``max_windows`` evenly spaced (every log kept)."""
    data = target.windows.data.subset_logs(target.test_ids())
    return datasets.evenly_spaced_windows(data, max_windows)


def window_scores(truth_kg: np.ndarray, pred_kg: np.ndarray, fs: float) -> dict[str, float]:
    """MAE (kg) and 1%RER (%) of window estimates."""
    s = metrics.regression_metrics(truth_kg, pred_kg, fs)
    return {"mae_kg": float(s["mae_kg"]), "rer1_pct": float(s["rer1_pct"])}


def lift_scores(weighed: pd.DataFrame, name: str, fs: float) -> dict[str, float | None]:
    """Share of lifts within +/- 1 % FS (a lift not weighed is a miss) and the lifts' MAE."""
    m = lifts.per_lift_metrics(weighed, name, fs)
    return {"per_lift_within_1pct_fs_pct": m["within_1pct_fs_pct"], "per_lift_mae_kg": m["mae_kg"]}


# --------------------------------------------------------------------------- the study


@dataclass
class TargetResult:
    """One target's rows (one per budget and seed; references without a seed) and lifts."""

    machine: str
    full_scale_kg: float
    rows: list[dict[str, Any]]
    weighed: pd.DataFrame  # per lift and seed: every estimator's weight
    n_test_windows: int
    n_test_lifts: int
    seconds: float


def _estimator(model: torch.nn.Module, scaler: RelativeScaler, device: Any) -> evaluation.Estimator:
    return evaluation.deep_estimator(model, scaler, "residual", device)


def run_target(
    fleet: Mapping[str, MachineInputs],
    target_name: str,
    settings: StudySettings,
    features: Sequence[str],
    stage_seed: int,
    progress: Callable[[str], None] | None = print,
) -> TargetResult:
    """Every budget and reference for one target, over ``settings.seeds``."""
    started = time.time()
    target = fleet[target_name]
    others = [m for n, m in fleet.items() if n != target_name]
    fs = target.full_scale_kg
    device = settings.general.device
    other_windows = pooled(others)
    scaler = fleet_scaler(fleet).fit(other_windows.raw("train"))
    tests = test_windows(target, settings.max_test_windows)
    truth = tests.window_targets_kg().astype(np.float64)
    lift_data = lift_set(target, features, settings.lift_stride)
    stage04 = lp.stage04_estimator(target.stage04)
    fixed = {MECHANICAL: (stage04(tests), lift_data.stage04_kg)}
    trees = baselines.fit_trees(
        target.windows.raw("train"),
        target.windows.raw("val"),
        stage_seed,
        grid=baselines.DEFAULT_GRID[:1],
        max_train_windows=settings.trees_max_train_windows,
    )
    fixed[TREES] = (trees.predict_kg(tests), trees.predict_kg(lift_data.data))
    counts = [k for k in settings.payload_counts if k < target.n_train_payloads()]
    rows: list[dict[str, Any]] = []
    by_seed: dict[int, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    for seed in settings.seeds:
        general, result = train_general(other_windows, scaler, settings, seed)
        runs = {TWO_LIFT: (general, scaler, result, [])}
        for k in counts:
            ids = payload_logs(target, k, stage_seed + seed)
            model, res = adapt(general, target, ids, scaler, settings, seed)
            runs[k_budget(k)] = (model, scaler, res, ids)
        ids = target.windows.split["train"]
        model, res = adapt(general, target, ids, scaler, settings, seed)
        runs[ALL] = (model, scaler, res, ids)
        model, own, res = from_scratch(target, scaler, settings, seed)
        runs[SCRATCH] = (model, own, res, ids)
        by_seed[seed] = {}
        for budget, (model, sc, res, ids) in runs.items():
            est = _estimator(model, sc, device)
            by_seed[seed][budget] = (est(tests), est(lift_data.data))
            rows.append(
                {
                    "budget": budget,
                    "seed": seed,
                    "train_logs": len(ids),
                    "val_mae_kg": float(res.best_val_mae_kg),
                    "best_epoch": int(res.best_epoch),
                }
            )
        if progress is not None:
            line = ", ".join(
                f"{b} {metrics.mae_kg(truth, p[0]):.0f}" for b, p in by_seed[seed].items()
            )
            progress(f"{target_name} seed {seed}: window MAE [kg] {line}")
    weighed_parts = []
    for seed, preds in by_seed.items():
        estimates = {b: p[1] for b, p in preds.items()} | {b: p[1] for b, p in fixed.items()}
        weighed_parts.append(lift_data.weigh(estimates).assign(seed=seed))
    weighed = pd.concat(weighed_parts, ignore_index=True)
    seed_rows = {(r["budget"], r["seed"]): r for r in rows}
    for seed, preds in by_seed.items():
        lift_table = weighed[weighed.seed == seed]
        for budget, (window_pred, _) in preds.items():
            seed_rows[(budget, seed)] |= window_scores(truth, window_pred, fs)
            seed_rows[(budget, seed)] |= lift_scores(lift_table, budget, fs)
    first = weighed[weighed.seed == settings.seeds[0]]
    for budget, (window_pred, _) in fixed.items():
        rows.append(
            {"budget": budget, "seed": None}
            | window_scores(truth, window_pred, fs)
            | lift_scores(first, budget, fs)
        )
    for r in rows:
        r |= {"machine": target_name, "full_scale_kg": fs}
    return TargetResult(
        target_name, fs, rows, weighed, len(tests), len(first), time.time() - started
    )


def run_study(
    fleet: Mapping[str, MachineInputs],
    settings: StudySettings,
    features: Sequence[str],
    stage_seed: int,
    progress: Callable[[str], None] | None = print,
) -> StudyResult:
    """``run_target`` for every machine of ``fleet`` in turn (its order), one progress line per
    target and seed, and one per target with its wall time."""
    done = []
    for k, name in enumerate(fleet, start=1):
        result = run_target(fleet, name, settings, features, stage_seed, progress)
        done.append(result)
        if progress is not None:
            progress(f"[{k}/{len(fleet)}] {name} done in {result.seconds:.0f} s")
    return StudyResult(
        done, list(settings.seeds), list(settings.payload_counts), scale_caveat(settings)
    )


@dataclass
class StudyResult:
    """Every target's rows, as one table, and what the stage reports from it."""

    targets: list[TargetResult]
    seeds: list[int]
    payload_counts: list[int]
    caveat: str = ""  # what the run's scale may hide (scale_caveat)
    table: pd.DataFrame = field(init=False)  # one row per (machine, budget, seed)

    def __post_init__(self) -> None:
        self.table = pd.DataFrame([r for t in self.targets for r in t.rows])

    @property
    def machines(self) -> list[str]:
        """Targets by full scale, smallest first."""
        order = sorted(self.targets, key=lambda t: t.full_scale_kg)
        return [t.machine for t in order]

    def budgets(self) -> list[str]:
        """Adaptation budgets in order of data, then the references."""
        ks = [k_budget(k) for k in self.payload_counts]
        present = set(self.table.budget)
        return [b for b in (TWO_LIFT, *ks, ALL, SCRATCH, MECHANICAL, TREES) if b in present]

    def summary(self) -> pd.DataFrame:
        """Mean and seed sd per (machine, budget) of every score (sd NaN for one seed or a
        deterministic reference)."""
        keys = ["mae_kg", "rer1_pct", "per_lift_within_1pct_fs_pct", "per_lift_mae_kg"]
        grouped = self.table.groupby(["machine", "budget"], sort=False)[keys]
        mean = grouped.mean()
        sd = grouped.std(ddof=1).add_suffix("_sd")
        out = mean.join(sd)
        fs = self.table.groupby("machine").full_scale_kg.first()
        return out.join(fs, on="machine")

    def eight_rows(self) -> pd.DataFrame:
        """The report's table: one row per machine (smallest first) with the two-lift model,
        its mechanical model, the all-logs ceiling and the from-scratch model."""
        s = self.summary()
        rows = []
        for m in self.machines:
            row: dict[str, Any] = {
                "machine": m,
                "full scale [kg]": s.loc[(m, TWO_LIFT), "full_scale_kg"],
            }
            for budget, short in (
                (TWO_LIFT, "two-lift"),
                (MECHANICAL, "mechanical"),
                (ALL, "all logs"),
                (SCRATCH, "scratch"),
            ):
                if (m, budget) in s.index:
                    row[f"{short} MAE [kg]"] = s.loc[(m, budget), "mae_kg"]
                    row[f"{short} lifts within 1 % FS [%]"] = s.loc[
                        (m, budget), "per_lift_within_1pct_fs_pct"
                    ]
            rows.append(row)
        return pd.DataFrame(rows).set_index("machine")

    def goal(self) -> dict[str, Any]:
        """Issue 17's goal, per machine and over the fleet: the two-lift model within 1 % FS
        on >= 95 % of lifts, and its window MAE below its own mechanical model's."""
        s = self.summary()
        per_machine = {}
        for m in self.machines:
            lift_share = float(s.loc[(m, TWO_LIFT), "per_lift_within_1pct_fs_pct"])
            beats = float(s.loc[(m, TWO_LIFT), "mae_kg"]) < float(s.loc[(m, MECHANICAL), "mae_kg"])
            per_machine[m] = {
                "lifts_within_1pct_on_95pct": lift_share >= GOAL_WITHIN_1PCT_PCT,
                "window_mae_below_mechanical": beats,
            }
        n_lifts = sum(v["lifts_within_1pct_on_95pct"] for v in per_machine.values())
        n_beats = sum(v["window_mae_below_mechanical"] for v in per_machine.values())
        return {
            "per_lift_within_1pct_fs_goal_pct": GOAL_WITHIN_1PCT_PCT,
            "machines": len(per_machine),
            "machines_meeting_per_lift_goal": int(n_lifts),
            "machines_below_mechanical_mae": int(n_beats),
            "met": bool(n_lifts == len(per_machine) and n_beats == len(per_machine)),
            "per_machine": per_machine,
        }

    def figure_table(self) -> pd.DataFrame:
        """Mean window MAE (% of full scale) and share of lifts within 1 % FS per machine and
        budget, with the seed sd: what the figure draws."""
        s = self.summary().reset_index()
        s["mae_fs_pct"] = 100.0 * s.mae_kg / s.full_scale_kg
        s["mae_fs_pct_sd"] = 100.0 * s.mae_kg_sd / s.full_scale_kg
        return s


def _windows(limit: int | None) -> str:
    return "every training window" if limit is None else f"at most {limit:,} windows"


def scale_caveat(settings: StudySettings) -> str:
    """What this run's scale may hide, from its own settings (the report shows it beside the
    eight-row table): network width, training budgets, seeds and the lift sampling stride."""
    g, f, n_seeds = settings.general, settings.finetune, len(settings.seeds)
    width = float(settings.config.width)
    parts = [
        f"the networks are {width:g} of the thesis's layer widths"
        if width < 1.0
        else "the networks are at the thesis's widths",
        f"the general model sees {_windows(g.max_train_windows)} per epoch for at most "
        f"{g.epochs} epochs and each fine-tuning {_windows(f.max_train_windows)} for at most "
        f"{f.epochs}",
        f"every model point is the mean of {n_seeds} seed{'s' if n_seeds != 1 else ''}"
        + (" (a rough spread)" if n_seeds < 5 else ""),
    ]
    if settings.lift_stride > 1:
        parts.append(f"lifts are weighed on every {settings.lift_stride}th usable sample")
    return (
        "What this run's scale may hide: "
        + "; ".join(parts)
        + ". A larger general model may extrapolate in size differently and the fine-tuning "
        "budgets may separate more clearly; profiles/thesis.yaml runs the same protocol at full "
        "scale."
    )


def _number(value: Any) -> float | None:
    """A finite float, or None (a seed sd of one seed, a share of a target without lifts)."""
    return None if value is None or not np.isfinite(float(value)) else float(value)


def _entry(summary: pd.DataFrame, machine: str, budget: str, with_sd: bool) -> dict[str, Any]:
    row = summary.loc[(machine, budget)]
    out: dict[str, Any] = {}
    for key in ("mae_kg", "rer1_pct", "per_lift_within_1pct_fs_pct"):
        out[key] = _number(row[key])
        if with_sd:
            out[f"{key}_sd"] = _number(row[f"{key}_sd"])
    return out


def stage_metrics(result: StudyResult) -> dict[str, Any]:
    """The stage's results: ``machines.<name>`` with ``two_lift``, ``k_payloads.<k>``, ``all``,
    ``scratch`` (mean and seed sd), ``mechanical`` and ``trees``, ``n_test_windows``; the goal."""
    s = result.summary()
    machines: dict[str, Any] = {}
    for t in sorted(result.targets, key=lambda x: x.full_scale_kg):
        m = t.machine
        entry: dict[str, Any] = {
            "full_scale_kg": t.full_scale_kg,
            "n_test_windows": t.n_test_windows,
            "n_test_lifts": t.n_test_lifts,
        }
        for budget in (TWO_LIFT, ALL, SCRATCH):
            entry[budget] = _entry(s, m, budget, with_sd=True)
        entry[K_PAYLOADS] = {
            str(k): _entry(s, m, k_budget(k), with_sd=True)
            for k in result.payload_counts
            if (m, k_budget(k)) in s.index
        }
        for budget in (MECHANICAL, TREES):
            entry[budget] = _entry(s, m, budget, with_sd=False)
        machines[m] = entry
    return {
        "machines": machines,
        "seeds": list(result.seeds),
        "payload_counts": list(result.payload_counts),
        "goal": result.goal(),
        "scale_caveat": result.caveat,
    }


def summary_markdown(result: StudyResult) -> str:
    """What the study found, in plain sentences, every number from ``result``."""
    g = result.goal()
    s = result.summary()
    n = g["machines"]
    smallest, largest = result.machines[0], result.machines[-1]

    def share(m: str, b: str) -> float:
        return float(s.loc[(m, b), "per_lift_within_1pct_fs_pct"])

    def mae_fs(m: str, b: str) -> float:
        return 100.0 * float(s.loc[(m, b), "mae_kg"]) / float(s.loc[(m, b), "full_scale_kg"])

    def extreme(m: str, which: str) -> str:
        return (
            f"{m} ({which}): {mae_fs(m, TWO_LIFT):.2f} % FS window MAE and "
            f"{share(m, TWO_LIFT):.0f} % of lifts within ±1 % FS with two lifts, against "
            f"{mae_fs(m, MECHANICAL):.2f} % FS and {share(m, MECHANICAL):.0f} % for its mechanical "
            "model"
        )

    holds = [m for m in result.machines if g["per_machine"][m]["window_mae_below_mechanical"]]
    fails = [m for m in result.machines if m not in holds]
    lifts_ok = [m for m in result.machines if g["per_machine"][m]["lifts_within_1pct_on_95pct"]]
    rel = (s.mae_kg / s.full_scale_kg).groupby(level="budget").mean() * 100.0
    order = [b for b in result.budgets() if b in rel.index]
    lines = [
        f"- **Two calibration lifts only** (the general residual model of the other {n - 1} "
        "machines, on the target's own torque balance calibrated on those lifts): "
        f"{len(lifts_ok)} of {n} machines weigh >= {GOAL_WITHIN_1PCT_PCT:.0f} % of their test "
        f"lifts within ±1 % FS, {len(holds)} of {n} have a window MAE below their own mechanical "
        f"model's. The issue's goal (both, on every machine) is "
        f"{'met' if g['met'] else 'not met'}.",
        "- Window MAE below the mechanical model's: "
        + (", ".join(holds) if holds else "no machine")
        + "; not below: "
        + (", ".join(fails) if fails else "none")
        + ".",
        f"- The extremes, which every general model here reaches by extrapolation in size: "
        f"{extreme(smallest, 'smallest')}; {extreme(largest, 'largest')}.",
        "- Fleet mean window MAE (% FS) per budget: "
        + ", ".join(f"{label(b)} {rel[b]:.2f}" for b in order)
        + ".",
    ]
    return "\n".join(lines)
