"""lib.protocols.classifiers: cross-fitted labels, CNN / AE / TL-CNN judged, gating."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch
from _tiny_fleet import LENGTH, SENSORS, STRIDE, TINY, write_fleet

from lib import artifacts, datasets, models, protocols, reliability, splits, training
from lib.protocols import classifiers as clf

torch.set_num_threads(1)
FAST = protocols.TrainSettings(2, 32, 3e-3, 2, max_train_windows=64, progress=None)
SEED = 11
OPTIONS = {"length": LENGTH, "stride": STRIDE, "extra": None}


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory):
    decoded = write_fleet(tmp_path_factory.mktemp("classifiers") / "decoded", ("M1", "M2"))
    index = datasets.load_index(decoded)
    windows = protocols.log_windows(
        protocols.machine_logs(index, "M1"), decoded, SENSORS, length=LENGTH, stride=STRIDE, seed=1
    )
    splits = windows.scaled(protocols.Jitter(0.1, 0.005, seed=1))
    training.seed_everything(0)
    general = models.PayloadRegressor(TINY, splits.n_features, LENGTH)
    FAST.fit(general, splits.train, splits.val, seed=0)
    estimator = models.fine_tune_copy(general, "all", 0)
    FAST.fit(estimator, splits.train, splits.val, seed=0)
    bundle = artifacts.EstimatorBundle(estimator, splits.scaler, splits.train.feature_names, LENGTH)
    recipe = clf.LabelRecipe(general, "all", FAST, SEED)
    return index, decoded, bundle, recipe


@pytest.fixture(scope="module")
def labelled(fleet):
    index, decoded, bundle, recipe = fleet
    logs, data = clf.scaled_machine_windows(index, "M1", decoded, SENSORS, bundle, **OPTIONS)
    target = clf.labelled(logs, data, recipe, 3, estimator=bundle.model)
    logs2, data2 = clf.scaled_machine_windows(index, "M2", decoded, SENSORS, bundle, **OPTIONS)
    return target, clf.labelled(logs2, data2, recipe, 3), data


@pytest.fixture(scope="module")
def settings() -> clf.ClassifierSettings:
    return clf.ClassifierSettings(FAST, 0.25, 2, 1, 1e-3, SEED)


def test_check_machines() -> None:
    index = pd.DataFrame({"machine": ["A", "A", "B"]})
    clf.check_machines(index, "A", "B")
    with pytest.raises(ValueError, match="no decoded log of machine 'C'"):
        clf.check_machines(index, "A", "C")
    with pytest.raises(ValueError, match="must differ"):
        clf.check_machines(index, "A", "A")


def test_scaled_windows_must_have_the_estimators_features(fleet) -> None:
    index, decoded, bundle, _ = fleet
    with pytest.raises(ValueError, match="differ from the estimator's"):
        clf.scaled_machine_windows(index, "M1", decoded, SENSORS[:2], bundle, **OPTIONS)
    with pytest.raises(ValueError, match="windows of 12 samples for an estimator of 10"):
        clf.scaled_machine_windows(
            index, "M1", decoded, SENSORS, bundle, **{**OPTIONS, "length": 12}
        )


def test_label_recipe_fine_tunes_a_copy_of_the_general_model(fleet, labelled) -> None:
    _, _, _, recipe = fleet
    _, _, data = labelled
    before = [p.clone() for p in recipe.general.parameters()]
    part = data.subset_logs(data.logs.log_id[:4])
    first, second = recipe.fit(part), recipe.fit(part)
    assert first.fine_tune_hidden is not None
    assert all(torch.equal(a, b) for a, b in zip(before, recipe.general.parameters(), strict=True))
    np.testing.assert_array_equal(
        training.predict_kg(first, part), training.predict_kg(second, part)
    )


def test_labels_come_from_models_that_never_saw_the_log(fleet, labelled) -> None:
    _, _, bundle, _ = fleet
    target, other, data = labelled
    split = splits.split_logs(protocols.machine_logs(fleet[0], "M1"), seed=SEED)
    split["test"] = sorted(split["test"] + split["held_out"])  # no estimator saw either
    for name in ("train", "val", "test"):
        assert set(
            target[name].data.logs.log_id[np.unique(target[name].data.window_log_pos())]
        ) == set(split[name])
        assert np.all(np.isfinite(target[name].error)) and np.all(target[name].error >= 0)
    test = target["test"]  # the stage-06 estimator's own error on its test windows
    pred = training.predict_kg(bundle.model, test.data)
    expected = reliability.normalized_error(
        pred, test.data.window_targets_kg(), test.data.full_scale_kg()
    )
    np.testing.assert_array_equal(test.error, expected)
    n_fit = len(data.subset_logs(split["train"] + split["val"]))
    assert len(target["train"].data) + len(target["val"].data) == n_fit
    assert set(other.parts) == {"train", "val", "test"}  # two test logs: cross-fitted too
    assert other.machine == "M2"
    table = pd.concat([target.table(), other.table()])
    assert table.index.tolist()[:3] == ["M1 train", "M1 val", "M1 test"]
    assert table.loc["M1 test", "windows"] == len(test.data)


def test_judge_takes_the_threshold_from_validation() -> None:
    val_score = np.array([0.1, 0.2, 0.8, 0.9])
    val_rel = np.array([True, True, False, False])
    test_score = np.array([0.15, 0.6, 0.85])
    test_rel = np.array([True, True, False])
    judged = clf.judge(val_score, test_score, val_rel, test_rel)
    assert 0.2 < judged.threshold < 0.8 and judged.val_accuracy_pct == 100.0
    np.testing.assert_array_equal(judged.pred, test_score < judged.threshold)
    assert judged.auc == 1.0  # higher score, unreliable: a perfect ranking
    one_class = clf.judge(val_score, test_score, val_rel, np.ones(3, bool))
    assert one_class.auc is None
    assert judged.headline() == {"fpr_pct": judged.fpr_pct, "accuracy_pct": judged.accuracy_pct}
    assert set(judged.metrics()) == {
        "fpr_pct",
        "accuracy_pct",
        "threshold",
        "val_accuracy_pct",
        "auc",
    }
    assert "pred" not in judged.row() and judged.row()["tp"] == judged.scores["tp"]


def _mixed(target: clf.LabelledWindows) -> clf.LabelledWindows:
    """The same windows with every other one reliable (the tiny estimator rarely is)."""
    parts = {}
    for name, part in target.parts.items():
        error = np.where(np.arange(len(part.error)) % 2 == 0, 0.5, 2.0)
        parts[name] = clf.LabelledPart(part.data, error)
    return clf.LabelledWindows(target.machine, parts)


def test_cnn_and_ae_classifiers(labelled, settings) -> None:
    target = _mixed(labelled[0])
    cnn = clf.cnn_classifier(target, settings)
    assert isinstance(cnn.model, reliability.ReliabilityCNN)
    np.testing.assert_allclose(
        cnn.test_score, reliability.predict_normalized_error(cnn.model, target["test"].data)
    )
    assert cnn.judged.scores["n"] == len(target["test"].data)
    again = clf.cnn_classifier(target, settings)
    np.testing.assert_array_equal(again.test_score, cnn.test_score)
    ae = clf.ae_classifier(target, settings)
    assert isinstance(ae.model, reliability.DenseAutoencoder)
    np.testing.assert_allclose(
        ae.test_score, reliability.reconstruction_error(ae.model, target["test"].data)
    )


def test_ae_without_reliable_windows_scores_every_window_alike(labelled, settings) -> None:
    target, _, _ = labelled
    hopeless = clf.LabelledWindows(
        "M1", {k: clf.LabelledPart(p.data, p.error + 10.0) for k, p in target.parts.items()}
    )
    ae = clf.ae_classifier(hopeless, settings)
    assert ae.model is None and not ae.test_score.any()
    assert ae.judged.scores["tp"] + ae.judged.scores["fp"] == 0  # constant score: all rejected


def test_tl_cnn_reports_the_variant_of_higher_validation_accuracy(labelled, settings) -> None:
    target, other, _ = labelled
    tl = clf.tl_cnn_classifier(target, other, settings)
    plain_acc, tuned_acc = tl.plain.judged.val_accuracy_pct, tl.tuned.judged.val_accuracy_pct
    assert tl.choice == ("fine-tuned" if tuned_acc >= plain_acc else "not fine-tuned")
    assert tl.plain.model is not tl.tuned.model
    assert tl.table().index.tolist() == ["TL-CNN without fine-tuning", "TL-CNN fine-tuned"]

    def fake(acc: float) -> clf.Classifier:
        judged = clf.Judged(0.5, acc, None, np.ones(1, bool), {"fpr_pct": 0.0, "accuracy_pct": 1.0})
        return clf.Classifier(None, np.zeros(1), np.zeros(1), judged)

    assert clf.TransferClassifier(fake(80.0), fake(80.0)).choice == "fine-tuned"  # ties: tuned
    worse = clf.TransferClassifier(fake(80.0), fake(79.9))
    assert worse.choice == "not fine-tuned" and worse.chosen is worse.plain


def test_gating_summaries_and_their_metrics(fleet, labelled) -> None:
    _, _, bundle, _ = fleet
    target, _, _ = labelled
    test = target["test"]
    keep_none = clf.Judged(0.0, 0.0, None, np.zeros(len(test.data), bool), {})
    keep_all = clf.Judged(0.0, 0.0, None, np.ones(len(test.data), bool), {})
    gates = clf.gating(bundle.model, test, {"cnn": keep_all, "ae": keep_none})
    assert list(gates) == ["estimator alone", "gated by CNN", "gated by AE"]
    assert gates["gated by CNN"] == gates["estimator alone"]
    assert gates["gated by AE"]["coverage_pct"] == 0.0
    cleaned = clf.gate_metrics(gates)
    assert cleaned["gated by AE"]["rer1_pct_kept"] is None
    assert cleaned["gated by CNN"]["n"] == float(len(test.data))
    assert clf.gate_metrics({"x": {"a": float("nan"), "b": 2}}) == {"x": {"a": None, "b": 2.0}}


def test_majority_accuracy_table_4_4_and_findings() -> None:
    assert clf.majority_accuracy_pct(np.array([True, False, False, False])) == 75.0
    assert clf.majority_accuracy_pct(np.array([True, True, True, False])) == 75.0
    judged = {
        k: clf.Judged(0.5, 90.0, 0.7, np.ones(1, bool), {"fpr_pct": fpr, "accuracy_pct": acc})
        for k, fpr, acc in (("cnn", 60.0, 75.0), ("ae", 95.0, 30.0), ("tl_cnn", 40.0, 80.0))
    }
    table = clf.table_4_4(judged)
    assert table.loc[("TL-CNN", "fpr_pct"), "this study"] == 40.0
    assert table.loc[("CNN", "accuracy_pct"), "difference"] == pytest.approx(75.0 - 71.66)
    gates = {
        "estimator alone": {"rer1_pct_all": 50.0, "coverage_pct": 100.0, "rer1_pct_kept": 50.0},
        "gated by CNN": {"rer1_pct_all": 50.0, "coverage_pct": 60.0, "rer1_pct_kept": 45.0},
    }
    found = clf.findings(judged, "fine-tuned", gates, chance_pct=70.0)
    assert {k: v.verdict for k, v in found.items()} == {
        "cnn_classifier_finds_pattern": "reproduced",
        "ae_classifier_fails": "reproduced",
        "tl_cnn_beats_cnn": "reproduced",
        "classifier_gate_redundant": "reproduced",
    }


def test_gate_decisions_key_each_window_by_log_and_row(fleet, labelled, tmp_path) -> None:
    target, _, _ = labelled
    test = target["test"]
    keep = np.arange(len(test.data)) % 3 == 0
    judged = {"cnn": clf.Judged(0.0, 0.0, None, keep, {})}
    decisions = clf.gate_decisions(test, judged)
    assert list(decisions.columns) == ["log_id", "end_row", "cnn"]
    assert not decisions.duplicated(["log_id", "end_row"]).any()
    # the row of each window's last sample inside its own log
    first_log = test.data.logs.log_id.iloc[0]
    rows = decisions[decisions.log_id == first_log].end_row.to_numpy()
    assert rows[0] == test.data.starts[0] + test.data.length - 1
    path = clf.write_gate_decisions(tmp_path / "c", decisions)
    pd.testing.assert_frame_equal(clf.read_gate_decisions(path.parent), decisions)
    with pytest.raises(FileNotFoundError, match="classifiers stage"):
        clf.read_gate_decisions(tmp_path / "missing")
