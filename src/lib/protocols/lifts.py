"""Stage 08 (beyond the thesis): the estimator a site would run, weighed per lift.

Recipe, on the target machine's logs split as in stages 04-07 (same policy and seed):
- **Causal inputs** (``causal_inputs``): the v1 torque balance of stage 04's calibration run
  through a causal Kalman filter (``lib.online_mechanics``), giving per sample the mechanical
  estimate, its innovation and the causal weighable mask; no look-ahead anywhere.
- **Two networks on the same windows, data and budget** (``train_models``): the stage-05
  architecture with the thesis's target (the payload) and the physics-residual model (a
  correction to the causal mechanical estimate, ``lib.targets`` "residual"), each trained once
  per member seed; the residual members form the deep ensemble of ``lib.uncertainty``.
- **Per-window scores** beside the causal mechanical base, stage 04's mechanical model, the
  specific (05) and fine-tuned (06) models and trees on window summaries (``window_board``).
- **Per-lift weighing** on the test logs (``weigh_lifts``): lifts from ``lib.segmentation``,
  every estimator's stride-1 estimates, weights and truck totals from ``lib.lifts``.
- **Intervals and the gate** (``fit_uncertainty``, ``gate_table``): calibrated on validation
  logs, judged on the windows of the stage-07 classifier gate.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from lib import (
    artifacts,
    baselines,
    datasets,
    evaluation,
    lifts,
    mechanics,
    metrics,
    online_mechanics,
    protocols,
    reliability,
    segmentation,
    streaming,
    targets,
    uncertainty,
)
from lib.artifacts import EstimatorBundle
from lib.datasets import SequenceData, WindowScaler
from lib.mechanics import FEATURE_NAME
from lib.onnx_export import OnnxModel, export_onnx, max_relative_difference
from lib.protocols import Jitter, LogWindows, ScaledSplits, TrainSettings, log_windows
from lib.protocols import classifiers as clf
from lib.protocols.specific import SeedRuns, train_over_seeds
from lib.splits import SplitPolicy

INNOVATION = "mechanical_innovation_kg"  # measurement minus the filter's prediction, kg
CAUSAL_COLUMNS = (FEATURE_NAME, INNOVATION)
RESIDUAL, THESIS = "residual", "thesis architecture"
MECH_CAUSAL, MECH_04 = "mechanical (causal, the residual's base)", "mechanical (04)"
SPECIFIC, FINETUNED, TREES = "specific (05)", "fine-tuned (06)", "trees on window summaries"
KEYS = {  # estimator label -> key in the stage's metrics
    MECH_04: "mechanical",
    SPECIFIC: "specific",
    FINETUNED: "finetuned",
    RESIDUAL: "residual",
    THESIS: "thesis_architecture",
    MECH_CAUSAL: "mechanical_causal",
}
LIFT_ESTIMATORS = (MECH_04, MECH_CAUSAL, SPECIFIC, FINETUNED, THESIS, RESIDUAL)


# --------------------------------------------------------------------------- inputs


@dataclass
class CausalInputs:
    """Per log: the causal mechanical columns (``CAUSAL_COLUMNS``) and weighable mask."""

    extra: dict[str, dict[str, np.ndarray]]
    weighable: dict[str, np.ndarray]


def causal_inputs(
    logs: pd.DataFrame,
    decoded_dir: Path,
    calibration: mechanics.Calibration,
    settings: online_mechanics.OnlineMechanicsSettings,
    rate_hz: float,
) -> CausalInputs:
    """``online_mechanics.estimate_causal`` of every log of ``logs`` (one machine)."""
    extra, weighable = {}, {}
    for row in logs.itertuples():
        table = pd.read_parquet(Path(decoded_dir) / row.path)
        est = online_mechanics.estimate_causal(
            table, calibration, float(row.full_scale_load_kg), settings, rate_hz
        )
        extra[str(row.log_id)] = {
            FEATURE_NAME: est["filtered_kg"].to_numpy(np.float64),
            INNOVATION: est["innovation_kg"].to_numpy(np.float64),
        }
        weighable[str(row.log_id)] = est["weighable"].to_numpy(bool)
    return CausalInputs(extra, weighable)


def machine_windows(
    logs: pd.DataFrame,
    decoded_dir: Path,
    features: Sequence[str],
    inputs: CausalInputs,
    *,
    length: int,
    stride: int,
    seed: int,
    policy: SplitPolicy,
) -> LogWindows:
    """The machine's windows (the thesis's features plus ``CAUSAL_COLUMNS``), split by log as
    in stages 04-07, window classes from the causal weighable mask."""
    return log_windows(
        logs,
        decoded_dir,
        [*features, *CAUSAL_COLUMNS],
        length=length,
        stride=stride,
        seed=seed,
        policy=policy,
        extra=inputs.extra,
        weighable=inputs.weighable,
    )


def _first_rows(data: SequenceData) -> np.ndarray:
    """Global row of each log's first sample (every sample of a log is stored, contiguously
    and in order); -1 for a log without samples."""
    first = np.full(len(data.logs), -1, dtype=np.int64)
    pos = data.log_pos
    change = np.flatnonzero(np.r_[True, pos[1:] != pos[:-1]]) if pos.size else pos
    first[pos[change]] = change
    return first


def with_columns(
    data: SequenceData,
    columns: Sequence[str],
    replaced: Mapping[str, Mapping[str, np.ndarray]] | None = None,
) -> SequenceData:
    """``data`` with only ``columns`` (in that order), those named in ``replaced``
    (name -> log_id -> per-sample values) taken from there: another estimator's inputs on the
    very same windows (e.g. stage 04's mechanical feature in place of the causal one)."""
    missing = [c for c in columns if c not in data.feature_names and c not in (replaced or {})]
    if missing:
        raise ValueError(f"columns {missing} are neither in the data nor replaced")
    out = np.empty((data.features.shape[0], len(columns)), dtype=np.float32)
    first = _first_rows(data)
    ids = data.logs["log_id"].astype(str).tolist()
    for j, name in enumerate(columns):
        if replaced and name in replaced:
            for k, log_id in enumerate(ids):
                rows = np.flatnonzero(data.log_pos == k)
                values = np.asarray(replaced[name][log_id], dtype=np.float64)
                out[rows, j] = values[rows - first[k]]
        else:
            out[:, j] = data.features[:, data.feature_names.index(name)]
    return replace(data, features=out, feature_names=list(columns))


def bundle_estimator(
    bundle: EstimatorBundle,
    stage04: Mapping[str, Mapping[str, np.ndarray]],
    device: torch.device | str | None = None,
) -> evaluation.Estimator:
    """A stage-05/06 bundle as an estimator of this stage's windows: its own inputs (stage
    04's mechanical feature swapped in) on the same windows."""
    net = evaluation.deep_estimator(bundle.model, bundle.scaler, bundle.target, device)

    def estimate(data: SequenceData) -> np.ndarray:
        return net(with_columns(data, bundle.feature_names, stage04))

    return estimate


def stage04_estimator(stage04: Mapping[str, Mapping[str, np.ndarray]]) -> evaluation.Estimator:
    """Stage 04's published (filtered) mechanical estimate at each window's last sample."""

    def estimate(data: SequenceData) -> np.ndarray:
        return evaluation.mechanical_estimator(with_columns(data, [FEATURE_NAME], stage04))

    return estimate


# --------------------------------------------------------------------------- models


@dataclass
class ModelRuns:
    """One architecture trained once per member seed on one learning target."""

    name: str
    target: str
    runs: SeedRuns
    splits: ScaledSplits

    @property
    def models(self) -> list[torch.nn.Module]:
        """The trained members, in seed order."""
        return [r.model for r in self.runs.runs]

    @property
    def scaler(self) -> WindowScaler:
        """The scaler every member's inputs are scaled with (fitted on the training logs)."""
        return self.splits.scaler

    def members_kg(
        self, data: SequenceData, device: torch.device | str | None = None
    ) -> np.ndarray:
        """``(n, M)`` payload estimates (kg) of every member on unscaled windows."""
        return np.stack(
            [
                evaluation.deep_estimator(m, self.scaler, self.target, device)(data)
                for m in self.models
            ],
            axis=1,
        )

    def mean_estimator(self, device: torch.device | str | None = None) -> evaluation.Estimator:
        """The ensemble mean as an estimator."""
        return lambda data: self.members_kg(data, device).mean(axis=1)

    def member_table(self) -> pd.DataFrame:
        """Per member: best validation MAE, its epoch and the test scores (view i)."""
        return self.runs.table()


def train_models(
    windows: LogWindows,
    jitter: Jitter,
    config: Any,
    settings: TrainSettings,
    seeds: Sequence[int],
) -> dict[str, ModelRuns]:
    """The thesis's target and the residual target, same windows, jitter, seeds and budget."""
    out = {}
    test_raw = windows.raw("test")
    for name, target in ((THESIS, "absolute"), (RESIDUAL, "residual")):
        splits = windows.scaled(jitter, data=targets.as_target(windows.data, target))
        runs = train_over_seeds(
            splits,
            targets.model_config(config, target),
            settings,
            seeds,
            windows.full_scale_kg,
            f"{name}, seed",
            offset_kg=targets.offset_kg(test_raw, target),
        )
        out[name] = ModelRuns(name, target, runs, splits)
    return out


def window_board(
    windows: LogWindows,
    models: Mapping[str, ModelRuns],
    bundles: Mapping[str, EstimatorBundle],
    stage04: Mapping[str, Mapping[str, np.ndarray]],
    seed: int,
    device: torch.device | str | None = None,
) -> tuple[evaluation.Scoreboard, dict[str, dict[str, np.ndarray]]]:
    """Every estimator on the test views of ``windows`` (the same windows for all); and each
    network's ``(n, M)`` member estimates per view (``members[name][view]``), computed once."""
    board = evaluation.Scoreboard(windows.test_views())
    members = {
        name: {v: runs.members_kg(view.data, device) for v, view in board.views.items()}
        for name, runs in models.items()
    }
    for name in models:
        by_view = {id(board.views[v].data): m.mean(axis=1) for v, m in members[name].items()}
        board.add(name, lambda data, by_view=by_view: by_view[id(data)])
    board.add(MECH_CAUSAL, evaluation.mechanical_estimator)
    board.add(MECH_04, stage04_estimator(stage04))
    for name, bundle in bundles.items():
        board.add(name, bundle_estimator(bundle, stage04, device))
    trees = baselines.fit_trees(windows.raw("train"), windows.raw("val"), seed)
    board.add(TREES, trees.predict_kg)
    return board, members


def member_scores(
    board: evaluation.Scoreboard,
    members: Mapping[str, Mapping[str, np.ndarray]],
    seeds: Sequence[int],
) -> pd.DataFrame:
    """Each member's MAE and 1%RER per network and test view (``window_board``'s member
    estimates): the fair single-network comparison, the same budget per network."""
    rows = []
    for name, by_view in members.items():
        for view_name, values in by_view.items():
            view = board.views[view_name]
            truth = view.truth_kg()
            for m, seed in enumerate(seeds):
                s = metrics.regression_metrics(truth, values[:, m], view.full_scale_kg)
                rows.append(
                    {"model": name, "view": view_name, "seed": seed}
                    | {"mae_kg": s["mae_kg"], "rer1_pct": s["rer1_pct"]}
                )
    return pd.DataFrame(rows)


def by_scenario(board: evaluation.Scoreboard, names: Sequence[str]) -> pd.DataFrame:
    """Per-window MAE (kg) of ``names`` per scenario, both test views together."""
    rows = []
    for view_name, view in board.views.items():
        scen = view.data.window_logs()["scenario"].to_numpy()
        truth = view.truth_kg()
        for name in names:
            err = np.abs(board.predictions[name][view_name] - truth)
            for s in np.unique(scen):
                rows.append({"scenario": s, "estimator": name, "abs_kg": err[scen == s]})
    frame = pd.DataFrame(rows)
    frame = frame.groupby(["scenario", "estimator"])["abs_kg"].apply(
        lambda parts: float(np.mean(np.concatenate(parts.to_list())))
    )
    return frame.unstack("estimator")[list(names)]


# --------------------------------------------------------------------------- per lift


@dataclass
class LogEstimates:
    """One log's per-sample estimates (NaN where an estimator has no full window)."""

    log_id: str
    scenario: str
    payload_kg: float
    t_s: np.ndarray
    usable: np.ndarray  # causal weighable and estimated by every estimator
    estimates_kg: dict[str, np.ndarray]
    lower_kg: np.ndarray  # the residual ensemble's nominal interval
    upper_kg: np.ndarray
    table: pd.DataFrame  # the decoded log


def _per_sample(n: int, data: SequenceData, values: np.ndarray) -> np.ndarray:
    """Window-end estimates placed on the log's sample grid (NaN elsewhere)."""
    out = np.full(n, np.nan)
    out[data.starts + data.length - 1] = values
    return out


def log_estimates(
    row: Any,
    decoded_dir: Path,
    features: Sequence[str],
    inputs: CausalInputs,
    stage04: Mapping[str, Mapping[str, np.ndarray]],
    models: Mapping[str, ModelRuns],
    bundles: Mapping[str, EstimatorBundle],
    calibration: uncertainty.IntervalCalibration,
    length: int,
    device: torch.device | str | None = None,
) -> LogEstimates:
    """Every estimator at every sample of one log that ends a full, finite window (stride 1,
    lowering kept: a site estimates all the time), plus the causal mechanical estimates."""
    log_id = str(row.log_id)
    one = pd.DataFrame([row._asdict()]).drop(columns=["Index"], errors="ignore")
    data = datasets.build_sequences(
        one,
        decoded_dir,
        [*features, *CAUSAL_COLUMNS],
        length=length,
        stride=1,
        exclude_lowering=False,
        extra_features={log_id: inputs.extra[log_id]},
    )
    table = pd.read_parquet(Path(decoded_dir) / row.path)
    n = len(table)
    fs = float(row.full_scale_load_kg)
    est: dict[str, np.ndarray] = {
        MECH_04: np.asarray(stage04[FEATURE_NAME][log_id], dtype=np.float64),
        MECH_CAUSAL: inputs.extra[log_id][FEATURE_NAME],
    }
    for name, bundle in bundles.items():
        est[name] = _per_sample(n, data, bundle_estimator(bundle, stage04, device)(data))
    est[THESIS] = _per_sample(n, data, models[THESIS].mean_estimator(device)(data))
    members = models[RESIDUAL].members_kg(data, device)
    mean, spread = uncertainty.member_stats_kg(members)
    half = calibration.half_width_kg(spread, fs)
    est[RESIDUAL] = _per_sample(n, data, mean)
    lower, upper = _per_sample(n, data, mean - half), _per_sample(n, data, mean + half)
    finite = np.all(np.isfinite(np.vstack(list(est.values()))), axis=0)
    return LogEstimates(
        log_id=log_id,
        scenario=str(row.scenario),
        payload_kg=float(row.weighbridge_payload_kg),
        t_s=table["t_s"].to_numpy(np.float64),
        usable=inputs.weighable[log_id] & finite,
        estimates_kg=est,
        lower_kg=lower,
        upper_kg=upper,
        table=table,
    )


def weigh_lifts(
    estimates: Sequence[LogEstimates], settings: segmentation.SegmenterSettings | None = None
) -> pd.DataFrame:
    """Every lift of these logs (``lib.segmentation``) weighed by every estimator."""
    parts = []
    for e in estimates:
        found = segmentation.segment_lifts(e.table, settings)
        weights = lifts.lift_weights(e.t_s, e.estimates_kg, e.usable, found)
        parts.append(
            weights.assign(
                log_id=e.log_id, scenario=e.scenario, weighbridge_payload_kg=e.payload_kg
            )
        )
    return pd.concat(parts, ignore_index=True)


# --------------------------------------------------------------------------- uncertainty


@dataclass
class Uncertainty:
    """The residual ensemble's intervals: calibrated on validation, judged on ``windows``."""

    calibration: uncertainty.IntervalCalibration
    truth_kg: np.ndarray
    mean_kg: np.ndarray
    spread_kg: np.ndarray
    full_scale_kg: float
    windows: SequenceData  # the stage-07 gate's windows: test and held-out logs

    def half_width_kg(self, level: float = uncertainty.NOMINAL) -> np.ndarray:
        """Half-width of the ``level`` interval per window."""
        return self.calibration.half_width_kg(self.spread_kg, self.full_scale_kg, level)

    def coverage_pct(self, level: float = uncertainty.NOMINAL) -> float:
        """Empirical coverage of the nominal ``level`` interval."""
        return uncertainty.coverage_pct(self.truth_kg, self.mean_kg, self.half_width_kg(level))

    def curve(self) -> pd.DataFrame:
        """The reliability diagram's table."""
        return uncertainty.reliability_curve(
            self.truth_kg, self.mean_kg, self.spread_kg, self.full_scale_kg, self.calibration
        )

    def keep(self, max_half_width_fs: float = uncertainty.GATE_HALF_WIDTH_FS) -> np.ndarray:
        """The interval gate's decision per window."""
        return uncertainty.interval_gate(
            self.half_width_kg(), self.full_scale_kg, max_half_width_fs
        )


def fit_uncertainty(
    windows: LogWindows, residual: ModelRuns, device: torch.device | str | None = None
) -> Uncertainty:
    """Calibrate on the validation logs' (unjittered) windows; evaluate on the test and
    held-out logs' windows together (what stage 07 gates)."""
    val = windows.raw("val")
    if val is None:
        raise ValueError("the split has no validation log to calibrate the intervals on")
    mean, spread = uncertainty.member_stats_kg(residual.members_kg(val, device))
    fs = windows.full_scale_kg
    cal = uncertainty.fit_intervals(val.window_targets_kg(), mean, spread, fs)
    ids = windows.split.get("test", []) + windows.split.get("held_out", [])
    test = windows.data.subset_logs(sorted(ids))
    mean_t, spread_t = uncertainty.member_stats_kg(residual.members_kg(test, device))
    truth = test.window_targets_kg().astype(np.float64)
    return Uncertainty(cal, truth, mean_t, spread_t, fs, test)


def classifier_gates(unc: Uncertainty, decisions: pd.DataFrame) -> dict[str, np.ndarray]:
    """Stage 07's decision per window of ``unc``, found by (log, last-sample row): the same
    windows, or a clear error when stage 07 gated other windows."""
    data = unc.windows
    keys = pd.DataFrame(
        {"log_id": data.window_logs()["log_id"].astype(str), "end_row": clf._end_rows_in_log(data)}
    )
    names = [k for k in clf.CLASSIFIERS if k in decisions.columns]
    merged = keys.merge(decisions, on=["log_id", "end_row"], how="left", validate="one_to_one")
    if len(decisions) != len(keys) or merged[names].isna().any().any():
        raise ValueError(
            f"stage 07 gated {len(decisions)} windows, these are {len(keys)} and "
            f"{int(merged[names].isna().any(axis=1).sum())} of them are not among its windows: "
            "rerun the classifiers stage on the same windows and split"
        )
    return {clf.CLASSIFIERS[k]: merged[k].to_numpy(bool) for k in names}


def gate_table(
    unc: Uncertainty,
    estimates_kg: Mapping[str, np.ndarray],
    classifiers: Mapping[str, np.ndarray],
    max_half_width_fs: float = uncertainty.GATE_HALF_WIDTH_FS,
) -> pd.DataFrame:
    """Coverage, 1%RER and MAE of the kept windows, per (estimator, gate): each estimator alone,
    behind each stage-07 classifier, and behind the residual ensemble's interval gate, all on
    the same windows (the stage-07 gate's)."""
    fs = np.full(unc.truth_kg.size, unc.full_scale_kg)
    gates = {"none": np.ones(unc.truth_kg.size, dtype=bool)}
    gates |= {f"07 {name}": keep for name, keep in classifiers.items()}
    gates["interval (08)"] = unc.keep(max_half_width_fs)
    rows = {
        (estimator, gate): reliability.gate_summary(pred, unc.truth_kg, fs, keep)
        for estimator, pred in estimates_kg.items()
        for gate, keep in gates.items()
    }
    columns = ["n", "n_kept", "coverage_pct", "rer1_pct_kept", "mae_kg_kept"]
    table = pd.DataFrame.from_dict(rows, orient="index")[columns]
    table.index = pd.MultiIndex.from_tuples(table.index, names=["estimator", "gate"])
    return table


def busiest(estimates: Sequence[LogEstimates], weighed: pd.DataFrame) -> LogEstimates:
    """The log with most lifts (first log id on ties): the one the stage streams and shows."""
    counts = weighed.groupby("log_id").size()
    ordered = sorted(estimates, key=lambda e: e.log_id)
    return max(ordered, key=lambda e: int(counts.get(e.log_id, 0)))


# --------------------------------------------------------------------------- the stage


@dataclass
class StageInputs:
    """What the stage reads: the machine's logs, stage 04's calibration and estimates, the
    causal inputs and windows, and the stage-05/06 networks with the architecture."""

    logs: pd.DataFrame
    full_scale_kg: float
    calibration: mechanics.Calibration
    mechanics_settings: online_mechanics.OnlineMechanicsSettings
    inputs: CausalInputs
    windows: LogWindows
    stage04: dict[str, dict[str, np.ndarray]]
    bundles: dict[str, EstimatorBundle]
    architecture: artifacts.Architecture

    @property
    def regular(self) -> pd.DataFrame:
        """The non-calibration logs."""
        return self.logs[~self.logs.calibration]

    def test_logs(self) -> pd.DataFrame:
        """The test and held-out logs' index rows (stages 04-07's test logs)."""
        ids = self.windows.split.get("test", []) + self.windows.split.get("held_out", [])
        return self.regular[self.regular.log_id.isin(ids)]


def load_inputs(
    root: Path,
    machine: str,
    features: Sequence[str],
    dirs: Mapping[str, str],
    mechanics_settings: online_mechanics.OnlineMechanicsSettings,
    policy: SplitPolicy,
    *,
    length: int,
    stride: int,
    seed: int,
    rate_hz: float,
    device: torch.device | str | None = None,
) -> StageInputs:
    """Read everything under ``root`` (``dirs``: ``decoded``, ``estimates``, ``specific``,
    ``transfer``) and build the causal inputs and windows of ``machine``."""
    decoded_dir = root / dirs["decoded"]
    logs = protocols.machine_logs(datasets.load_index(decoded_dir), machine)
    regular = logs[~logs.calibration]
    estimates_dir = root / dirs["estimates"]
    calibrations = json.loads((estimates_dir / mechanics.CALIBRATION_FILE).read_text())
    calibration = mechanics.Calibration.from_dict(calibrations[machine])
    inputs = causal_inputs(regular, decoded_dir, calibration, mechanics_settings, rate_hz)
    windows = machine_windows(
        logs, decoded_dir, features, inputs, length=length, stride=stride, seed=seed, policy=policy
    )
    published = mechanics.load_feature(estimates_dir, regular.log_id.tolist())
    stage04 = {FEATURE_NAME: {k: v[FEATURE_NAME] for k, v in published.items()}}
    bundles = {
        SPECIFIC: artifacts.load_bundle(root / dirs["specific"] / "model.pt", device),
        FINETUNED: artifacts.load_bundle(root / dirs["transfer"] / "finetuned.pt", device),
    }
    architecture = artifacts.load_architecture(root / dirs["specific"] / "config.json")
    full_scale_kg = float(logs.full_scale_load_kg.iloc[0])
    return StageInputs(
        logs,
        full_scale_kg,
        calibration,
        mechanics_settings,
        inputs,
        windows,
        stage04,
        bundles,
        architecture,
    )


@dataclass
class StreamCheck:
    """One test log streamed through both runtimes, beside the batch pipeline."""

    log: LogEstimates
    streamed: dict[str, pd.DataFrame]  # runtime -> per-sample outputs
    events: pd.DataFrame  # the lifts the stream emitted
    latency_ms: dict[str, dict[str, float]]  # runtime -> step latency
    stream_vs_batch_kg: float  # max |streamed - batch| payload
    onnx_max_rel_diff: float  # onnxruntime against torch
    lifts_identical: bool  # streamed lift events == segment_lifts on the log
    onnx_bytes: int
    checkpoint_bytes: int


def stream_check(
    out_dir: Path,
    inputs: StageInputs,
    residual: ModelRuns,
    calibration: uncertainty.IntervalCalibration,
    log: LogEstimates,
    features: Sequence[str],
    length: int,
    rate_hz: float,
    latency_samples: int,
) -> StreamCheck:
    """Save the residual ensemble (``ensemble.pt``), export it (``ensemble.onnx``), stream
    ``log`` through torch and onnxruntime on one thread, compare with the batch pipeline, and
    time each runtime per sample."""
    ensemble_path = streaming.save_ensemble(
        out_dir / "ensemble.pt", residual.models, residual.scaler, calibration, features
    )
    ensemble, _ = streaming.load_ensemble(ensemble_path)
    n_inputs = len(features) + len(CAUSAL_COLUMNS)
    onnx_path = export_onnx(ensemble, length, n_inputs, out_dir / "ensemble.onnx")
    site = {
        "calibration": inputs.calibration,
        "mechanics_settings": inputs.mechanics_settings,
        "scaler": residual.scaler,
        "interval": calibration,
        "features": list(features),
        "length": length,
        "full_scale_kg": inputs.full_scale_kg,
        "rate_hz": rate_hz,
    }
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        runtimes = {
            "torch": streaming.torch_network(ensemble),
            "onnxruntime": OnnxModel(onnx_path, threads=1),
        }
        batch = streaming.batch_estimates(
            streaming.SiteModel(network=runtimes["torch"], **site), log.table
        )
        streamed, latency = {}, {}
        for name, net in runtimes.items():
            engine = streaming.SiteEstimator(streaming.SiteModel(network=net, **site))
            streamed[name], events = streaming.stream_log(engine, log.table)
            latency[name] = streaming.step_latency_ms(engine, log.table, latency_samples)
    finally:
        torch.set_num_threads(threads)
    ok = np.isfinite(batch.payload_kg.to_numpy())
    by_torch = streamed["torch"].payload_kg.to_numpy()[ok]
    found = segmentation.segment_lifts(log.table)
    same = len(found) == len(events) and bool(
        np.allclose(found[["start_s", "end_s"]].to_numpy(), events[["start_s", "end_s"]].to_numpy())
    )
    return StreamCheck(
        log=log,
        streamed=streamed,
        events=events,
        latency_ms=latency,
        stream_vs_batch_kg=float(np.max(np.abs(by_torch - batch.payload_kg.to_numpy()[ok]))),
        onnx_max_rel_diff=max_relative_difference(
            streamed["onnxruntime"].payload_kg.to_numpy()[ok], by_torch
        ),
        lifts_identical=same,
        onnx_bytes=int(onnx_path.stat().st_size),
        checkpoint_bytes=int(ensemble_path.stat().st_size),
    )


@dataclass
class StageResults:
    """Everything the stage found, for its summary and its metrics."""

    machine: str
    full_scale_kg: float
    board: evaluation.Scoreboard
    members: pd.DataFrame  # lib.protocols.lifts.member_scores
    scenarios: pd.DataFrame  # by_scenario
    unc: Uncertainty
    curve: pd.DataFrame
    gates: pd.DataFrame
    weighed: pd.DataFrame
    trucks: pd.DataFrame
    stream: StreamCheck
    seeds: Sequence[int]
    gate_half_width_fs: float

    @property
    def worse_scenarios(self) -> list[str]:
        """Scenarios where the residual model's window MAE exceeds its mechanical base's."""
        s = self.scenarios
        return [str(k) for k in s.index if s.loc[k, RESIDUAL] > s.loc[k, MECH_CAUSAL]]

    def member_mae_kg(self, name: str, view: str = "random") -> float:
        """Mean over member seeds of one network's MAE on a test view."""
        m = self.members
        return float(m[(m.model == name) & (m.view == view)].mae_kg.mean())

    def per_lift(self) -> pd.DataFrame:
        """``lib.lifts.metrics_table`` of every lift estimator."""
        return lifts.metrics_table(self.weighed, LIFT_ESTIMATORS, self.full_scale_kg)

    def interval_gate(self) -> pd.Series:
        """The residual ensemble behind its own interval gate (a row of ``gates``)."""
        return self.gates.loc[(RESIDUAL, "interval (08)")]

    def best_classifier_gate(self) -> pd.Series | None:
        """The residual ensemble behind the stage-07 classifier of highest kept 1%RER."""
        rows = self.gates.loc[RESIDUAL]
        rows = rows[rows.index.str.startswith("07 ")].dropna(subset=["rer1_pct_kept"])
        return None if rows.empty else rows.sort_values("rer1_pct_kept").iloc[-1]


def summary_markdown(r: StageResults) -> str:
    """What the stage found, in a few sentences beside the issue's goals (``lib.lifts.GOALS``)."""
    goal = lifts.GOALS
    per_lift = r.per_lift()
    res, thes, mech = (r.board.scores[k]["random"] for k in (RESIDUAL, THESIS, MECH_CAUSAL))
    res_mae, thes_mae = r.member_mae_kg(RESIDUAL), r.member_mae_kg(THESIS)
    gate, best = r.interval_gate(), r.best_classifier_gate()
    worse = r.worse_scenarios
    lo, hi = goal["coverage_90_pct"]
    latency = r.stream.latency_ms

    def within(name: str) -> str:
        return f"{per_lift.loc[name, 'within_1pct_fs_pct']:.1f} %"

    kept = (
        f"{gate['coverage_pct']:.1f} % of the windows with 1%RER {gate['rer1_pct_kept']:.1f} % "
        "among them"
        if gate["n_kept"]
        else "no window"
    )
    classifier = (
        f"; behind stage 07's best classifier for it ({best.name.removeprefix('07 ')}) it keeps "
        f"{best['coverage_pct']:.1f} % with 1%RER {best['rer1_pct_kept']:.1f} %"
        if best is not None
        else ""
    )
    return (
        f"**Per lift** the residual model weighs {within(RESIDUAL)} of the "
        f"{int(per_lift.loc[RESIDUAL, 'n_lifts'])} {r.machine} test lifts within ±1 % of full "
        f"scale (goal: ≥ {goal['per_lift_within_1pct_fs_pct']:g} %); stage 04's mechanical "
        f"model {within(MECH_04)}, the specific model {within(SPECIFIC)}, the fine-tuned model "
        f"{within(FINETUNED)}. Its worst lift is off by "
        f"{per_lift.loc[RESIDUAL, 'worst_kg']:.0f} kg.\n\n"
        f"**Per window** (test view i) the residual ensemble reaches {res['mae_kg']:.0f} kg MAE "
        f"and 1%RER {res['rer1_pct']:.1f} %, against {thes['mae_kg']:.0f} kg for the thesis "
        f"architecture's ensemble and {mech['mae_kg']:.0f} kg for the mechanical estimate it "
        f"corrects; one network each (mean over {len(r.seeds)} seeds): {res_mae:.0f} kg against "
        f"{thes_mae:.0f} kg, a ratio of {res_mae / thes_mae:.2f} (goal: at most "
        f"{goal['residual_to_thesis_mae_ratio']:g}). It is worse than its mechanical base in "
        f"{', '.join(worse) if worse else 'no'} scenario{'' if len(worse) == 1 else 's'}.\n\n"
        f"**Intervals**: the nominal 90 % interval covers {r.unc.coverage_pct():.1f} % of the "
        f"test windows (goal {lo:g}–{hi:g} %). Gated on it, the estimator keeps {kept}"
        f"{classifier}.\n\n"
        f"**Streaming**: the engine reproduces the batch pipeline to "
        f"{r.stream.stream_vs_batch_kg:.1e} kg and onnxruntime reproduces torch to a relative "
        f"{r.stream.onnx_max_rel_diff:.1e}; p99 latency per sample on one core: "
        f"{latency['onnxruntime']['p99_ms']:.3f} ms with onnxruntime, "
        f"{latency['torch']['p99_ms']:.3f} ms with torch (goal ≤ {goal['p99_latency_ms']:g} ms; "
        "wall clock, so it varies between runs)."
    )


def _finite_or_none(value: Any) -> float | None:
    return None if value is None or pd.isna(value) else float(value)


def stage_metrics(r: StageResults) -> dict[str, Any]:
    """The stage's results (``lib.stage.write_metrics``; its headline: ``lib.headlines``)."""
    gate = r.interval_gate()
    res = r.board.scores[RESIDUAL]["random"]
    res_mae, thes_mae = r.member_mae_kg(RESIDUAL), r.member_mae_kg(THESIS)
    by_scenario = {
        KEYS[e]: {
            str(s): lifts.per_lift_metrics(g, e, r.full_scale_kg)
            for s, g in r.weighed.groupby("scenario")
        }
        for e in (MECH_04, MECH_CAUSAL, RESIDUAL)
    }
    latency = r.stream.latency_ms
    return {
        "machine": r.machine,
        "per_lift": {
            KEYS[e]: lifts.per_lift_metrics(r.weighed, e, r.full_scale_kg) for e in LIFT_ESTIMATORS
        },
        "per_lift_by_scenario": by_scenario,
        "truck": {KEYS[e]: v for e, v in lifts.truck_metrics(r.trucks, LIFT_ESTIMATORS).items()},
        "residual": {
            **{k: res[k] for k in ("mae_kg", "rer1_pct", "mape_max_pct")},
            "member_mean_mae_kg": res_mae,
            "thesis_member_mean_mae_kg": thes_mae,
            "ratio_to_thesis_architecture": res_mae / thes_mae,
            "scenarios_worse_than_mechanical": r.worse_scenarios,
        },
        "window_scores": {
            name: {
                v: {k: s[k] for k in (*evaluation.HEADLINE[:3], "n")} for v, s in by_view.items()
            }
            for name, by_view in r.board.scores.items()
        },
        "by_scenario_mae_kg": {c: r.scenarios[c].to_dict() for c in r.scenarios.columns},
        "uncertainty": {
            "coverage_90_pct": r.unc.coverage_pct(),
            "tau_fs": r.unc.calibration.tau_fs,
            "curve": r.curve.to_dict("records"),
            "gate": {
                "coverage_pct": float(gate["coverage_pct"]),
                "rer1_kept_pct": _finite_or_none(gate["rer1_pct_kept"]),
                "mae_kept_kg": _finite_or_none(gate["mae_kg_kept"]),
                "max_half_width_fs": r.gate_half_width_fs,
            },
            "gates": {
                f"{e} | {g}": {c: _finite_or_none(v) for c, v in row.items()}
                for (e, g), row in r.gates.iterrows()
            },
        },
        "streaming": {
            "p99_ms": latency["onnxruntime"]["p99_ms"],
            "p50_ms": latency["onnxruntime"]["p50_ms"],
            "latency_ms": latency,
            "onnx_max_rel_diff": r.stream.onnx_max_rel_diff,
            "stream_vs_batch_max_abs_kg": r.stream.stream_vs_batch_kg,
            "lifts_identical": r.stream.lifts_identical,
            "log_id": r.stream.log.log_id,
            "onnx_bytes": r.stream.onnx_bytes,
            "checkpoint_bytes": r.stream.checkpoint_bytes,
        },
        "n_lifts": int(len(r.weighed)),
        "n_test_logs": int(r.weighed.log_id.nunique()),
    }
