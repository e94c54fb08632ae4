"""lib.protocols: what stages 05-07 share (windows by log, scaled splits, settings, traces)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from _tiny_fleet import LENGTH, SENSORS, STRIDE, TINY, write_fleet, write_mechanical

from lib import datasets, mechanics, models, protocols, training
from lib.verdicts import NOT_REPRODUCED, REPRODUCED, Verdict

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("fleet")
    decoded = write_fleet(root / "decoded", ("M1", "M2"))
    return decoded, write_mechanical(decoded, root / "mechanical")


@pytest.fixture(scope="module")
def windows(fleet) -> protocols.LogWindows:
    decoded, mechanical = fleet
    return protocols.machine_windows(
        decoded, "M1", SENSORS, length=LENGTH, stride=STRIDE, seed=3, estimates_dir=mechanical
    )


def test_machine_logs_names_a_missing_machine(fleet) -> None:
    index = datasets.load_index(fleet[0])
    assert set(protocols.machine_logs(index, "M2").machine) == {"M2"}
    with pytest.raises(ValueError, match="no decoded log of machine 'L999'"):
        protocols.machine_logs(index, "L999")


def test_machine_windows_split_by_log_with_the_mechanical_feature(windows) -> None:
    split, ids = windows.split, set(windows.logs.log_id)
    parts = [set(split[k]) for k in ("train", "val", "test", "held_out")]
    assert set.union(*parts) == ids and sum(map(len, parts)) == len(ids)  # each log once
    assert split["held_out"]  # the default policy holds loadings out
    assert windows.data.feature_names == [*SENSORS, mechanics.FEATURE_NAME]
    assert windows.full_scale_kg == 10_000.0
    counts = "/".join(str(len(split[k])) for k in ("train", "val", "test", "held_out"))
    assert windows.describe().startswith(f"logs {counts} ")
    without = protocols.machine_windows(
        windows.decoded_dir, "M1", SENSORS, length=LENGTH, stride=STRIDE, seed=3
    )
    assert without.data.feature_names == SENSORS and without.extra is None
    assert without.weighable is None
    assert without.split == split  # the split does not depend on the features
    no_feature = protocols.machine_windows(
        windows.decoded_dir,
        "M1",
        SENSORS,
        length=LENGTH,
        stride=STRIDE,
        seed=3,
        estimates_dir=windows_estimates(windows),
        use_mechanical=False,
    )
    assert no_feature.data.feature_names == SENSORS and no_feature.weighable is not None


def windows_estimates(windows: protocols.LogWindows):
    return windows.decoded_dir.parent / "mechanical"


def test_test_views_hold_the_test_and_held_out_logs_with_window_classes(windows) -> None:
    views = windows.test_views()
    assert list(views) == ["random", "held_out_loadings"]
    for view, part in zip(views.values(), ("test", "held_out"), strict=True):
        assert sorted(view.data.logs.log_id) == windows.split[part]
        counts = view.classes.counts()
        assert sum(counts.values()) == len(view.data)
        assert view.composition()["windows"] == len(view.data)
    held = set(views["held_out_loadings"].data.logs.weighbridge_payload_kg)
    seen = windows.logs[windows.logs.log_id.isin(windows.split["train"] + windows.split["val"])]
    assert not held & set(seen.weighbridge_payload_kg)  # loadings never trained on
    table = windows.composition()
    assert table.loc["test", "windows"] == len(views["random"].data)
    with pytest.raises(ValueError, match="weighable"):
        protocols.machine_windows(
            windows.decoded_dir, "M1", SENSORS, length=LENGTH, stride=STRIDE, seed=3
        ).test_views()


def test_scaled_jitters_train_and_val_only_and_takes_other_training_logs(windows) -> None:
    jitter = protocols.Jitter(0.1, 0.005, seed=3)
    splits = windows.scaled(jitter)
    raw = {k: windows.data.subset_logs(windows.split[k]) for k in ("train", "val", "test")}
    assert splits.sizes() == {
        "train": 2 * len(raw["train"]),
        "val": 2 * len(raw["val"]),
        "test": len(raw["test"]),
    }
    assert splits.n_features == len(windows.data.feature_names)
    fewer = windows.split["train"][:2]
    again = windows.scaled(jitter, scaler=splits.scaler, train_ids=fewer)
    assert again.scaler is splits.scaler
    assert set(again.train.logs.log_id) == set(fewer)
    np.testing.assert_array_equal(again.test.features, splits.test.features)
    other = windows.scaled(jitter, train_ids=fewer)  # its own scaler, fitted on those logs
    assert not np.allclose(other.scaler.center_, splits.scaler.center_)


def test_train_settings_fit_passes_every_option(windows) -> None:
    splits = windows.scaled(protocols.Jitter(0.1, 0.005, seed=0))
    settings = protocols.TrainSettings(3, 16, 1e-3, 5, max_train_windows=20, progress=None)
    training.seed_everything(0)
    model = models.PayloadRegressor(TINY, splits.n_features, LENGTH)
    result = settings.fit(model, splits.train, splits.val, seed=0)
    assert [h["epoch"] for h in result.history] == [1, 2, 3]  # patience 5 > epochs: no stop
    assert settings.with_lr(0.5).lr == 0.5 and settings.lr == 1e-3
    training.seed_everything(0)
    twin = models.PayloadRegressor(TINY, splits.n_features, LENGTH)
    direct = training.train_regressor(
        twin,
        splits.train,
        splits.val,
        epochs=3,
        batch_size=16,
        lr=1e-3,
        patience=5,
        seed=0,
        max_train_windows=20,
        progress=None,
    )
    assert direct.best_val_mae_kg == result.best_val_mae_kg


def test_trace_log_predicts_every_stride_one_window(windows) -> None:
    splits = windows.scaled(protocols.Jitter(0.1, 0.005, seed=0))
    log_id = protocols.busiest_log(splits.test)
    assert log_id in windows.split["test"]
    torch.manual_seed(0)
    model = models.PayloadRegressor(TINY, splits.n_features, LENGTH)
    trace = protocols.trace_log(model, splits.scaler, windows, log_id)
    n_samples = len(trace.table)
    assert len(trace.estimate_kg) == n_samples - LENGTH + 1  # stride 1 over a clean log
    np.testing.assert_allclose(trace.t_end_s, trace.table.t_s.to_numpy()[LENGTH - 1 :])
    row = windows.logs[windows.logs.log_id == log_id].iloc[0]
    assert trace.truth_kg == row.weighbridge_payload_kg and trace.scenario == row.scenario
    one = splits.scaler.transform(windows.data.subset_logs([log_id]))
    np.testing.assert_allclose(trace.estimate_kg[::STRIDE], training.predict_kg(model, one))


def test_busiest_log_is_the_one_with_most_windows(windows) -> None:
    data = windows.data
    counts = data.window_logs().groupby("log_id").size()
    two = data.subset_logs(counts.index[:2].tolist())
    short = datasets.subsample_windows(two, 0.5, seed=0)
    expected = short.window_logs().groupby("log_id").size().idxmax()
    assert protocols.busiest_log(short) == expected


def test_findings_markdown_and_metrics() -> None:
    findings = {
        "specific_misses_1pct_target": Verdict(REPRODUCED, "MAPE_max 2 %"),
        "tl_cnn_beats_cnn": Verdict(NOT_REPRODUCED, "worse"),
    }
    lines = protocols.findings_markdown(findings).split("\n")
    assert len(lines) == 2
    assert lines[0].startswith("- **The specific model does not meet")
    assert lines[0].endswith("— reproduced: MAPE_max 2 %.")
    assert protocols.findings_metrics(findings)["tl_cnn_beats_cnn"] == {
        "verdict": "not reproduced",
        "evidence": "worse",
    }
