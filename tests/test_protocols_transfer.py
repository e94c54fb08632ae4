"""lib.protocols.transfer: general variants by validation, fine-tuning curves, the best run."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from _tiny_fleet import LENGTH, SENSORS, STRIDE, TINY, write_fleet, write_mechanical

from lib import datasets, mechanics, metrics, models, protocols, targets, training
from lib.protocols import transfer

torch.set_num_threads(1)
SETTINGS = protocols.TrainSettings(2, 32, 3e-3, 2, max_train_windows=64, progress=None)
JITTER = protocols.Jitter(0.1, 0.005, seed=7)


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory):
    decoded = write_fleet(tmp_path_factory.mktemp("transfer") / "decoded", ("M1", "M2", "M3"))
    index = datasets.load_index(decoded)
    others = index[index.machine != "M1"]
    general_windows = protocols.log_windows(
        others, decoded, SENSORS, length=LENGTH, stride=STRIDE, seed=7
    )
    target = protocols.log_windows(
        protocols.machine_logs(index, "M1"), decoded, SENSORS, length=LENGTH, stride=STRIDE, seed=7
    )
    return general_windows, target


@pytest.fixture(scope="module")
def general(fleet) -> transfer.GeneralModels:
    return transfer.train_general_models(
        fleet[0].scaled(JITTER), TINY, ["original", "wide"], SETTINGS, seed=7
    )


@pytest.fixture(scope="module")
def tuning(fleet, general) -> transfer.FineTuning:
    return transfer.FineTuning(
        fleet[1], general.model, general.scaler, TINY, 2e-3, SETTINGS.with_lr(1e-3), JITTER
    )


@pytest.fixture(scope="module")
def curve(tuning) -> transfer.PayloadCurve:
    counts = transfer.payload_budgets(tuning.target, [1, 2, 50])
    return transfer.payload_curve(tuning, counts, ["all", "four"], [0, 1])


def test_general_variants_chosen_by_validation(general) -> None:
    table = general.table
    assert table.index.tolist() == ["original", "wide"]
    assert general.chosen == table["val MAE [kg]"].idxmin()
    assert general.model is general.models[general.chosen]
    assert {"test MAE M2 [kg]", "test MAE M3 [kg]"} <= set(table.columns)  # no M1: never seen
    wide = general.models["wide"]
    assert wide.config == models.general_config(TINY, "wide")
    assert general.metrics()["wide"]["parameters"] == models.count_parameters(wide)
    assert table.loc["wide", "parameters"] > table.loc["original", "parameters"]


def test_payload_budgets_always_end_with_every_training_payload(fleet) -> None:
    target = fleet[1]
    train = target.logs[target.logs.log_id.isin(target.split["train"])]
    n = train.weighbridge_payload_kg.nunique()
    assert transfer.payload_budgets(target, [1, 2, 50]) == [1, 2, n]
    assert transfer.payload_budgets(target, [n, 1]) == [1, n]


def test_prepared_scales_with_the_general_scaler_unless_from_scratch(tuning) -> None:
    ids = tuning.train_ids(2, seed=0)
    assert ids == datasets.payload_subset(
        tuning.target.logs, tuning.target.split["train"], 2, JITTER.seed
    )
    tuned = tuning.prepared(ids, own_scaler=False)
    assert tuned.scaler is tuning.general_scaler
    assert set(tuned.train.logs.log_id) == set(ids)
    assert set(tuned.val.logs.log_id) == set(tuning.target.split["val"])  # always the full split
    scratch = tuning.prepared(ids, own_scaler=True)
    assert scratch.scaler is not tuning.general_scaler
    fewer = tuning.prepared(ids, own_scaler=False, fraction=0.3, sub_seed=1)
    assert len(fewer.train) == round(0.3 * len(tuned.train))
    assert len(fewer.val) == len(tuned.val)


def test_run_fine_tunes_a_copy_or_trains_the_specific_architecture(tuning) -> None:
    before = {k: v.clone() for k, v in tuning.general.state_dict().items()}
    splits = tuning.prepared(tuning.train_ids(2, 0), own_scaler=False)
    tuned = tuning.run("four", splits, seed=0)
    assert tuned.model.fine_tune_hidden is not None  # the thesis's new head
    assert all(torch.equal(v, tuning.general.state_dict()[k]) for k, v in before.items())
    again = tuning.run("four", splits, seed=0)
    np.testing.assert_array_equal(again.pred_kg, tuned.pred_kg)
    scratch = tuning.run(transfer.SCRATCH, tuning.prepared(tuning.train_ids(2, 0), True), 0)
    assert scratch.model.fine_tune_hidden is None and scratch.model.config == TINY
    assert tuned.scores["train_windows"] == len(splits.train)
    assert set(tuned.scores) == {"val_mae_kg", "train_windows", *transfer.TABLE_METRICS}


def test_payload_curve_runs_every_point_and_keeps_the_best_by_validation(tuning, curve) -> None:
    runs = curve.runs
    assert len(runs) == len(curve.counts) * 2 * 3  # counts x seeds x (two variants + scratch)
    orders = runs.groupby(["n_unique_payloads", "seed"]).variant.apply(tuple).unique().tolist()
    assert orders == [("all", "four", transfer.SCRATCH)]  # every point: same order
    tuned = runs[runs.variant != transfer.SCRATCH]
    top = tuned.loc[tuned.val_mae_kg.idxmin()]
    best = curve.best
    assert (best.variant, best.n_unique_payloads, best.seed) == (
        top.variant,
        top.n_unique_payloads,
        top.seed,
    )
    assert best.scores["mae_kg"] == top.mae_kg
    assert best.train_log_ids == tuning.train_ids(best.n_unique_payloads, best.seed)
    np.testing.assert_allclose(
        training.predict_kg(best.outcome.model, best.outcome.test), best.outcome.pred_kg
    )
    assert best.metrics()["val_mae_kg"] == pytest.approx(top.val_mae_kg)


def test_payload_curve_tables(curve) -> None:
    summary = curve.summary
    assert summary.index.names == ["variant", "n_unique_payloads"]
    one = curve.runs[(curve.runs.variant == "all") & (curve.runs.n_unique_payloads == 1)]
    assert summary.loc[("all", 1), "mae_kg"] == pytest.approx(one.mae_kg.mean())
    assert summary.loc[("all", 1), "mae_sd"] == pytest.approx(one.mae_kg.std())
    plot = curve.plot_table()
    assert plot.columns.tolist() == ["n_unique_payloads", "all", "four", transfer.SCRATCH]
    variant, count = curve.best_mean()
    assert summary.drop(index=transfer.SCRATCH).val_mae_kg.idxmin() == (variant, count)
    scratch = curve.scratch_all_payloads()
    assert set(scratch.variant) == {transfer.SCRATCH} and len(scratch) == 2
    assert set(scratch.n_unique_payloads) == {curve.counts[-1]}
    assert transfer.scratch_metrics(curve)["mae_kg"] == pytest.approx(scratch.mae_kg.mean())
    assert curve.finetuned_mae().columns.tolist() == ["all", "four"]
    records = curve.curve_metrics()
    assert len(records) == len(summary) and {"variant", "x", "mae_kg", "mae_sd_kg"} == set(
        records[0]
    )
    table = transfer.table_4_3(curve)
    assert table.loc["mae_kg", "this study"] == curve.best.scores["mae_kg"]


def test_sequence_curve_more_windows_with_larger_fractions(tuning) -> None:
    seq = transfer.sequence_curve(tuning, "all", 2, [0.25, 1.0], [0])
    assert seq.runs.variant.tolist() == ["all", transfer.SCRATCH] * 2
    windows = seq.summary.n_sequences
    assert windows.loc[("all", 0.25)] < windows.loc[("all", 1.0)]
    plot = seq.plot_table()
    assert plot.columns.tolist() == ["fraction", "n_sequences", "fine_tuned", transfer.SCRATCH]
    assert plot.fine_tuned.tolist() == seq.summary.loc["all"].mae_kg.tolist()
    assert len(seq.curve_metrics()) == 4


def test_findings_of_the_curve(curve) -> None:
    found = transfer.findings(curve)
    assert list(found) == [
        "transfer_beats_specific",
        "transfer_needs_less_data",
        "more_finetune_data_lower_mae",
        "finetune_all_layers_best",
    ]  # the counts never reach 8 payloads: no plateau to judge
    assert f"on all {curve.counts[-1]} payloads" in found["transfer_beats_specific"].evidence
    assert "1 payloads" in found["transfer_needs_less_data"].evidence


@pytest.fixture(scope="module")
def residual_target(tmp_path_factory: pytest.TempPathFactory):
    """M1 windows with the mechanical feature and weighable masks, and a general model of
    M2, M3 trained on the residual target."""
    root = tmp_path_factory.mktemp("transfer_residual")
    decoded = write_fleet(root / "decoded", ("M1", "M2", "M3"))
    mechanical = write_mechanical(decoded, root / "mechanical")
    index = datasets.load_index(decoded)
    ids = index.log_id.tolist()
    extra = mechanics.load_feature(mechanical, ids)
    weighable = mechanics.load_weighable(mechanical, ids)
    others = protocols.log_windows(
        index[index.machine != "M1"],
        decoded,
        SENSORS,
        length=LENGTH,
        stride=STRIDE,
        seed=7,
        extra=extra,
    )
    target = protocols.log_windows(
        protocols.machine_logs(index, "M1"),
        decoded,
        SENSORS,
        length=LENGTH,
        stride=STRIDE,
        seed=7,
        extra=extra,
        weighable=weighable,
    )
    splits = others.scaled(JITTER, data=targets.as_target(others.data, "residual"))
    general = transfer.train_general_models(splits, TINY, ["original"], SETTINGS, seed=7)
    tuning = transfer.FineTuning(
        target,
        general.model,
        general.scaler,
        TINY,
        2e-3,
        SETTINGS.with_lr(1e-3),
        JITTER,
        "residual",
    )
    return target, tuning


def test_fine_tuning_on_the_residual_scores_the_payload(residual_target) -> None:
    target, tuning = residual_target
    outcome = tuning.run("all", tuning.prepared(target.split["train"], False), seed=0)
    raw = target.raw("test")
    mech = raw.features[raw.starts + LENGTH - 1, -1]
    np.testing.assert_allclose(
        outcome.pred_kg, training.predict_kg(outcome.model, outcome.test) + mech, rtol=1e-6
    )
    truth = raw.window_targets_kg()
    assert outcome.scores["mae_kg"] == pytest.approx(np.mean(np.abs(outcome.pred_kg - truth)))
    assert outcome.scores["mape_pct"] == pytest.approx(
        metrics.regression_metrics(truth, outcome.pred_kg, 10_000.0)["mape_pct"]
    )


def test_finetune_scaling_rows_per_fraction_seed_and_view(residual_target) -> None:
    target, tuning = residual_target
    views = target.test_views()
    table = transfer.finetune_scaling(tuning, "all", [0.5, 1.0], [0], views)
    assert len(table) == 2 * len(views) and set(table.view) == set(views)
    assert table.groupby("fraction").logs.first().tolist() == [
        max(1, round(0.5 * len(target.split["train"]))),
        len(target.split["train"]),
    ]
    assert (table.mae_kg > 0).all() and table.rer1_pct.between(0, 100).all()
