"""Stage 07 (thesis 3.4): reliability classifiers of the fine-tuned estimator's input windows.

Labels (``labelled``): a window's label is the estimator's normalized error on it (1 = 1 % of
full scale), always from a model that never saw its log: the target machine's test windows from
the stage-06 estimator itself, every other window cross-fitted (``lib.reliability.
out_of_fold_errors``) with the stage-06 recipe (``LabelRecipe``: the general model fine-tuned
with the chosen variant, fixed epochs). Classifiers: the CNN (``cnn_classifier``), the AE
trained on reliable windows only (``ae_classifier``), and the TL-CNN (``tl_cnn_classifier``): a
CNN on two machines, then fine-tuned on the target, the variant of higher validation accuracy
reported. Each score gets the threshold of best validation accuracy (``judge``). ``gating``
passes only the windows a classifier calls reliable to the estimator (thesis 5.6).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from sklearn.metrics import roc_auc_score
from torch import nn

from lib import datasets, metrics, models, reliability, splits, targets, thesis, training, verdicts
from lib.artifacts import EstimatorBundle, fresh_dir
from lib.datasets import SequenceData
from lib.protocols import TrainSettings, machine_logs
from lib.splits import SplitPolicy

PARTS = ("train", "val", "test")
CLASSIFIERS = {"cnn": "CNN", "ae": "AE", "tl_cnn": "TL-CNN"}  # key -> label
GATE_REFERENCE = verdicts.GATE_REFERENCE  # the estimator on every window


# --------------------------------------------------------------------------- labels


def check_machines(index: pd.DataFrame, machine: str, tl_machine: str) -> None:
    """Both machines have decoded logs and differ (the TL-CNN trains on two machines)."""
    for name in (machine, tl_machine):
        machine_logs(index, name)
    if tl_machine == machine:
        raise ValueError("tl_machine must differ from machine (the TL-CNN trains on two machines)")


@dataclass(frozen=True)
class LabelRecipe:
    """How each cross-fitted label estimator is trained: the stage-06 recipe (general model,
    the chosen fine-tuning variant), for fixed epochs (``patience`` = ``epochs``)."""

    general: models.PayloadRegressor
    variant: str  # lib.models.TRAINABLE_VARIANTS
    settings: TrainSettings  # no early stopping wanted: patience >= epochs
    seed: int

    def fit(self, train_part: SequenceData) -> nn.Module:
        """A label estimator trained on ``train_part`` (also its "validation": label-only use)."""
        training.seed_everything(self.seed)
        model = models.fine_tune_copy(self.general, self.variant, self.seed)
        self.settings.fit(model, train_part, train_part, self.seed)
        return model


@dataclass
class LabelledPart:
    """Windows with their estimator error (normalized: 1 = the allowed 1 % of full scale)."""

    data: SequenceData
    error: np.ndarray

    @property
    def reliable(self) -> np.ndarray:
        """True where the estimator's error is within the allowed error."""
        return reliability.reliable(self.error)


@dataclass
class LabelledWindows:
    """One machine's labelled train/val (and test, where its logs allow) windows."""

    machine: str
    parts: dict[str, LabelledPart]

    def __getitem__(self, part: str) -> LabelledPart:
        return self.parts[part]

    def table(self) -> pd.DataFrame:
        """Windows, reliable share and median normalized error per part."""
        return pd.DataFrame.from_dict(
            {
                f"{self.machine} {name}": {
                    "windows": len(p.data),
                    "reliable %": 100 * p.reliable.mean(),
                    "median normalized error": float(np.median(p.error)),
                }
                for name, p in self.parts.items()
            },
            orient="index",
        )  # one row per part; counts stay integers


def scaled_machine_windows(
    index: pd.DataFrame,
    machine: str,
    decoded_dir: Path,
    features: Sequence[str],
    estimator: EstimatorBundle,
    *,
    length: int,
    stride: int,
    extra: Mapping[str, Mapping[str, np.ndarray]] | None,
) -> tuple[pd.DataFrame, SequenceData]:
    """A machine's index rows and its windows, scaled with the estimator's scaler (whose
    features and window length they must have)."""
    if length != estimator.length:
        raise ValueError(f"windows of {length} samples for an estimator of {estimator.length}")
    logs = machine_logs(index, machine)
    data = datasets.build_sequences(
        logs, decoded_dir, features, length=length, stride=stride, extra_features=extra
    )
    if data.feature_names != estimator.feature_names:
        raise ValueError(
            f"features {data.feature_names} differ from the estimator's {estimator.feature_names}"
        )
    # labels in the estimator's target: a window's error is the same under either (lib.targets)
    return logs, estimator.scaler.transform(targets.as_target(data, estimator.target))


def labelled(
    logs: pd.DataFrame,
    data: SequenceData,
    recipe: LabelRecipe,
    n_folds: int,
    estimator: nn.Module | None = None,
    device: torch.device | str | None = None,
    policy: SplitPolicy | None = None,
) -> LabelledWindows:
    """Labels of one machine's windows (``data``, scaled) on its split by log: train and val
    cross-fitted over ``n_folds`` folds together; test from ``estimator`` (the target machine),
    else cross-fitted over two folds (no test part with a single test log). The split is the
    estimators' (same ``policy`` and seed), so no estimator-training log is ever a test log; the
    held-out loadings join the test part (the estimator never saw them either)."""
    seed = recipe.seed
    split = splits.split_logs(logs, policy or SplitPolicy(), seed=seed)
    split["test"] = sorted(split["test"] + split["held_out"])
    test = data.subset_logs(split["test"])
    fit_logs = data.subset_logs(split["train"] + split["val"])
    oof = reliability.out_of_fold_errors(fit_logs, recipe.fit, n_folds, seed, device=device)
    if estimator is not None:
        test_pred = training.predict_kg(estimator, test, device=device)
        test_err = reliability.normalized_error(
            test_pred, test.window_targets_kg(), test.full_scale_kg()
        )
    elif len(split["test"]) > 1:
        test_err = reliability.out_of_fold_errors(test, recipe.fit, 2, seed, device=device)
    else:
        test_err = None
    ids = fit_logs.window_logs().log_id.to_numpy()
    parts = {}
    for name in ("train", "val"):
        mask = np.isin(ids, split[name])
        parts[name] = LabelledPart(reliability.select_windows(fit_logs, mask), oof[mask])
    if test_err is not None:
        parts["test"] = LabelledPart(test, test_err)
    machine = str(logs.machine.iloc[0])
    return LabelledWindows(machine, parts)


# --------------------------------------------------------------------------- judging


@dataclass
class Judged:
    """A classifier score judged: threshold of best validation accuracy, applied to test."""

    threshold: float
    val_accuracy_pct: float
    auc: float | None  # threshold-free: unreliable ranked above reliable (0.5 = no pattern)
    pred: np.ndarray  # predicted reliable, per test window
    scores: dict[str, float]  # lib.metrics.classification_metrics on test

    @property
    def fpr_pct(self) -> float:
        """Share of unreliable test windows let through."""
        return self.scores["fpr_pct"]

    @property
    def accuracy_pct(self) -> float:
        """Share of test windows classified right."""
        return self.scores["accuracy_pct"]

    def verdict_scores(self) -> verdicts.ClassifierScores:
        """What the thesis verdicts read."""
        return verdicts.ClassifierScores(self.fpr_pct, self.accuracy_pct, self.auc)

    def row(self) -> dict[str, float | None]:
        """Threshold, validation accuracy, AUC and the test scores (no predictions)."""
        return {
            "threshold": float(self.threshold),
            "val_accuracy_pct": float(self.val_accuracy_pct),
            "auc": self.auc,
            **self.scores,
        }

    def headline(self) -> dict[str, float]:
        """Table 4.4's two numbers: FPR and accuracy."""
        return {"fpr_pct": float(self.fpr_pct), "accuracy_pct": float(self.accuracy_pct)}

    def metrics(self) -> dict[str, float | None]:
        """A classifier's entry of the stage's metrics."""
        return {
            "fpr_pct": float(self.fpr_pct),
            "accuracy_pct": float(self.accuracy_pct),
            "threshold": float(self.threshold),
            "val_accuracy_pct": float(self.val_accuracy_pct),
            "auc": self.auc,
        }


def judge(
    score_val: np.ndarray,
    score_test: np.ndarray,
    val_reliable: np.ndarray,
    test_reliable: np.ndarray,
) -> Judged:
    """Threshold for the best validation accuracy (thesis 3.4.1), applied to test; plus the
    test AUC of the score (None when the test windows hold one class only)."""
    threshold, val_acc = reliability.best_threshold(score_val, val_reliable)
    pred = reliability.classify(score_test, threshold)
    two_classes = 0 < test_reliable.sum() < len(test_reliable)
    auc = float(roc_auc_score(~test_reliable, score_test)) if two_classes else None
    scores = metrics.classification_metrics(test_reliable, pred)
    return Judged(float(threshold), float(val_acc), auc, pred, scores)


# --------------------------------------------------------------------------- classifiers


@dataclass(frozen=True)
class ClassifierSettings:
    """Training of the reliability classifiers (thesis 3.4)."""

    cnn: TrainSettings  # CNN and the TL-CNN's general classifier
    cnn_width: float
    ae_epochs: int  # the AE otherwise trains like the CNN
    tl_finetune_epochs: int
    tl_finetune_lr: float
    seed: int


@dataclass
class Classifier:
    """A trained classifier, its score on the target's validation and test windows, judged."""

    model: nn.Module | None  # None: nothing could be trained (constant score)
    val_score: np.ndarray
    test_score: np.ndarray
    judged: Judged


def _fit_cnn(
    train: LabelledPart,
    val: LabelledPart,
    settings: TrainSettings,
    seed: int,
    width: float,
    init: reliability.ReliabilityCNN | None = None,
) -> reliability.ReliabilityCNN:
    """A CNN trained on the error labels: fresh, or a trainable copy of ``init`` (TL)."""
    training.seed_everything(seed)
    data = train.data
    if init is None:
        model = reliability.ReliabilityCNN(len(data.feature_names), data.length, width=width)
    else:
        model = reliability.transfer_classifier(init)
    settings.fit(
        model,
        reliability.error_targets(data, train.error),
        reliability.error_targets(val.data, val.error),
        seed,
    )
    return model


def _scored(
    model: nn.Module, target: LabelledWindows, device: torch.device | str | None
) -> Classifier:
    """A CNN's predicted normalized error on the target's validation and test windows."""
    val_score = reliability.predict_normalized_error(model, target["val"].data, device=device)
    test_score = reliability.predict_normalized_error(model, target["test"].data, device=device)
    judged = judge(val_score, test_score, target["val"].reliable, target["test"].reliable)
    return Classifier(model, val_score, test_score, judged)


def cnn_classifier(target: LabelledWindows, settings: ClassifierSettings) -> Classifier:
    """The CNN (3.4.1, Figure 4.6) on the target's training windows."""
    model = _fit_cnn(
        target["train"], target["val"], settings.cnn, settings.seed, settings.cnn_width
    )
    return _scored(model, target, settings.cnn.device)


def ae_classifier(target: LabelledWindows, settings: ClassifierSettings) -> Classifier:
    """The dense AE (3.4.2, Figure 4.8) on the reliable training windows, early-stopped on the
    reliable validation ones; with no reliable window in either, a constant score (an AE that
    learned nothing, ``model`` None)."""
    tr, va, te = target["train"], target["val"], target["test"]
    cnn = settings.cnn
    if not (tr.reliable.any() and va.reliable.any()):
        print(
            "WARNING: no reliable window in the training or validation logs; the AE cannot be "
            "trained and scores every window alike"
        )
        val_score, test_score = np.zeros(len(va.data)), np.zeros(len(te.data))
        return Classifier(
            None, val_score, test_score, judge(val_score, test_score, va.reliable, te.reliable)
        )
    training.seed_everything(settings.seed)
    model = reliability.DenseAutoencoder(len(tr.data.feature_names), tr.data.length)
    reliability.train_autoencoder(
        model,
        reliability.select_windows(tr.data, tr.reliable),
        reliability.select_windows(va.data, va.reliable),
        epochs=settings.ae_epochs,
        batch_size=cnn.batch_size,
        lr=cnn.lr,
        patience=cnn.patience,
        seed=settings.seed,
        max_train_windows=cnn.max_train_windows,
        device=cnn.device,
    )
    val_score = reliability.reconstruction_error(model, va.data, device=cnn.device)
    test_score = reliability.reconstruction_error(model, te.data, device=cnn.device)
    return Classifier(
        model, val_score, test_score, judge(val_score, test_score, va.reliable, te.reliable)
    )


@dataclass
class TransferClassifier:
    """The TL-CNN (3.4.3): the general classifier of two machines, as is and fine-tuned."""

    plain: Classifier  # the general classifier on the target's windows
    tuned: Classifier  # fine-tuned on the target's training windows
    choice: str = field(init=False)  # "fine-tuned" or "not fine-tuned"

    def __post_init__(self) -> None:
        better = self.tuned.judged.val_accuracy_pct >= self.plain.judged.val_accuracy_pct
        self.choice = "fine-tuned" if better else "not fine-tuned"

    @property
    def chosen(self) -> Classifier:
        """The variant of higher validation accuracy (fine-tuned on ties)."""
        return self.tuned if self.choice == "fine-tuned" else self.plain

    def table(self) -> pd.DataFrame:
        """Both variants' judged scores."""
        return pd.DataFrame.from_dict(
            {
                "TL-CNN without fine-tuning": self.plain.judged.row(),
                "TL-CNN fine-tuned": self.tuned.judged.row(),
            },
            orient="index",
        )  # one row per variant; counts (tp, fp, tn, fn, n) stay integers


def tl_cnn_classifier(
    target: LabelledWindows, other: LabelledWindows, settings: ClassifierSettings
) -> TransferClassifier:
    """A CNN on the target's and the other machine's training windows (validated on both
    machines' validation windows), then a copy fine-tuned on the target's training windows."""
    tr, va, otr, ova = target["train"], target["val"], other["train"], other["val"]
    both_train = LabelledPart(
        datasets.concat_sequences(tr.data, otr.data), np.concatenate([tr.error, otr.error])
    )
    both_val = LabelledPart(
        datasets.concat_sequences(va.data, ova.data), np.concatenate([va.error, ova.error])
    )
    cnn, seed = settings.cnn, settings.seed
    general = _fit_cnn(both_train, both_val, cnn, seed, settings.cnn_width)
    plain = _scored(general, target, cnn.device)
    tuned_settings = TrainSettings(
        epochs=settings.tl_finetune_epochs,
        batch_size=cnn.batch_size,
        lr=settings.tl_finetune_lr,
        patience=cnn.patience,
        max_train_windows=cnn.max_train_windows,
        device=cnn.device,
        progress=cnn.progress,
    )
    tuned = _fit_cnn(tr, va, tuned_settings, seed, settings.cnn_width, init=general)
    return TransferClassifier(plain, _scored(tuned, target, cnn.device))


# --------------------------------------------------------------------------- gating


def gating(
    estimator: nn.Module,
    test: LabelledPart,
    classifiers: Mapping[str, Judged],
    device: torch.device | str | None = None,
) -> dict[str, dict[str, float | int | None]]:
    """``reliability.gate_summary`` of the estimator alone and gated by each classifier
    (key -> "gated by <label>"), on the target's test windows."""
    data = test.data
    pred = training.predict_kg(estimator, data, device=device)
    true, full_scale = data.window_targets_kg(), data.full_scale_kg()
    gates = {
        GATE_REFERENCE: reliability.gate_summary(pred, true, full_scale, np.ones(len(data), bool))
    }
    for key, judged in classifiers.items():
        label = f"gated by {CLASSIFIERS[key]}"
        gates[label] = reliability.gate_summary(pred, true, full_scale, judged.pred)
    return gates


def gate_metrics(gates: Mapping[str, Mapping[str, float | int | None]]) -> dict:
    """The ``gating`` entry of the stage's metrics: counts as integers, other numbers as floats,
    undefined ones None."""

    def plain(v: float | int | None) -> float | int | None:
        if v is None or (isinstance(v, float) and not np.isfinite(v)):
            return None
        is_count = isinstance(v, int | np.integer) and not isinstance(v, bool)
        return int(v) if is_count else float(v)

    return {name: {k: plain(v) for k, v in gate.items()} for name, gate in gates.items()}


def table_4_4(judged: Mapping[str, Judged]) -> pd.DataFrame:
    """Thesis Table 4.4 (FPR, accuracy per classifier) beside this study's."""
    rows = [
        {
            "classifier": label,
            "metric": m,
            "thesis": thesis.THESIS_TABLE_4_4[key][m],
            "this study": judged[key].scores[m],
        }
        for key, label in CLASSIFIERS.items()
        for m in ("fpr_pct", "accuracy_pct")
    ]
    table = pd.DataFrame(rows).set_index(["classifier", "metric"])
    return table.assign(difference=lambda t: t["this study"] - t.thesis)


def majority_accuracy_pct(reliable_true: np.ndarray) -> float:
    """Accuracy of always predicting the majority class (the yardstick accuracy must beat)."""
    return 100 * max(reliable_true.mean(), 1 - reliable_true.mean())


def findings(
    judged: Mapping[str, Judged],
    tl_choice: str,
    gates: Mapping[str, Mapping[str, float | int | None]],
    chance_pct: float,
) -> dict[str, verdicts.Verdict]:
    """The thesis's claims on the classifiers and the gate, judged."""
    cnn = judged["cnn"].verdict_scores()
    return {
        "cnn_classifier_finds_pattern": verdicts.cnn_classifier_finds_pattern(cnn, chance_pct),
        "ae_classifier_fails": verdicts.ae_classifier_fails(
            judged["ae"].verdict_scores(), chance_pct
        ),
        "tl_cnn_beats_cnn": verdicts.tl_cnn_beats_cnn(
            judged["tl_cnn"].verdict_scores(), cnn, chance_pct, tl_choice
        ),
        "classifier_gate_redundant": verdicts.classifier_gate_redundant(gates),
    }


GATES_FILE = (
    "gates.parquet"  # per target test window: each classifier's decision (stage 08 reads it)
)


def _end_rows_in_log(data: SequenceData) -> np.ndarray:
    """Row of each window's last sample within its own log (every sample of a log is stored,
    contiguously): the key that finds the same window in another stage's windows."""
    pos = data.log_pos
    change = np.flatnonzero(np.r_[True, pos[1:] != pos[:-1]])
    first = np.zeros(len(data.logs), dtype=np.int64)
    first[pos[change]] = change
    ends = data.starts + data.length - 1
    return ends - first[pos[ends]]


def gate_decisions(test: LabelledPart, classifiers: Mapping[str, Judged]) -> pd.DataFrame:
    """Per test window of the target: its log, the row of its last sample in that log and each
    classifier's decision (True: passed to the estimator), so that a later stage can gate
    another estimator on the very same windows."""
    data = test.data
    out = pd.DataFrame(
        {"log_id": data.window_logs()["log_id"].astype(str), "end_row": _end_rows_in_log(data)}
    )
    for key, judged in classifiers.items():
        out[key] = np.asarray(judged.pred, dtype=bool)
    return out


def write_gate_decisions(out_dir: Path, decisions: pd.DataFrame) -> Path:
    """``decisions`` as ``out_dir/GATES_FILE`` (``out_dir`` emptied first: a fresh output)."""
    path = fresh_dir(out_dir) / GATES_FILE
    decisions.to_parquet(path, index=False)
    return path


def read_gate_decisions(out_dir: Path) -> pd.DataFrame:
    """What ``write_gate_decisions`` wrote; a clear error when the stage has not run."""
    path = Path(out_dir) / GATES_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: run the classifiers stage first (dvc repro classifiers)")
    return pd.read_parquet(path)
