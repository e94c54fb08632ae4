"""lib.protocols.lifts: causal inputs, the two networks on the same windows, the scoreboard,
intervals, per-lift weighing and the gate table, on a small fleet of realistic cycles."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch
from _cycles import CALIBRATION, RATE_HZ, SENSORS, SETTINGS, write_cycles

from lib import artifacts, datasets, evaluation, mechanics, models, protocols, training
from lib.protocols import classifiers as clf
from lib.protocols import lifts as lp

torch.set_num_threads(1)
LENGTH, STRIDE, SEED = 10, 4, 3
FAST = protocols.TrainSettings(2, 64, 3e-3, 2, max_train_windows=256, progress=None)
CONFIG = models.RegressorConfig(width=0.02)
POLICY = protocols.SplitPolicy(0.2, 0.15, 0.15)


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory):
    decoded = write_cycles(tmp_path_factory.mktemp("lifts") / "decoded")
    logs = datasets.load_index(decoded)
    inputs = lp.causal_inputs(logs, decoded, CALIBRATION, SETTINGS, RATE_HZ)
    windows = lp.machine_windows(
        logs, decoded, SENSORS, inputs, length=LENGTH, stride=STRIDE, seed=SEED, policy=POLICY
    )
    # stage 04's published estimate: here the causal one shifted by 10 kg (another column)
    stage04 = {
        mechanics.FEATURE_NAME: {
            k: v[mechanics.FEATURE_NAME] + 10.0 for k, v in inputs.extra.items()
        }
    }
    trained = lp.train_models(windows, protocols.Jitter(0.1, 0.005, SEED), CONFIG, FAST, [0, 1])
    # a stage-05-like bundle: the sensors plus stage 04's feature
    data04 = lp.with_columns(windows.data, [*SENSORS, mechanics.FEATURE_NAME], stage04)
    scaler = datasets.WindowScaler().fit(data04)
    training.seed_everything(0)
    net = models.PayloadRegressor(CONFIG, len(SENSORS) + 1, LENGTH)
    bundle = artifacts.EstimatorBundle(
        net.eval(), scaler, [*SENSORS, mechanics.FEATURE_NAME], LENGTH
    )
    return decoded, logs, inputs, windows, stage04, trained, {lp.SPECIFIC: bundle}


def test_causal_inputs_cover_every_log_and_sample(setup) -> None:
    decoded, logs, inputs, *_ = setup
    assert sorted(inputs.extra) == sorted(logs.log_id)
    for row in logs.itertuples():
        n = len(pd.read_parquet(decoded / row.path))
        assert set(inputs.extra[row.log_id]) == set(lp.CAUSAL_COLUMNS)
        assert inputs.extra[row.log_id][mechanics.FEATURE_NAME].shape == (n,)
        innovation = inputs.extra[row.log_id][lp.INNOVATION]
        assert np.all(innovation[~inputs.weighable[row.log_id]] == 0.0)


def test_with_columns_swaps_per_log_values_on_the_same_windows(setup) -> None:
    *_, windows, stage04, _, _ = setup
    data = windows.data
    swapped = lp.with_columns(data, [mechanics.FEATURE_NAME, SENSORS[0]], stage04)
    assert swapped.feature_names == [mechanics.FEATURE_NAME, SENSORS[0]]
    assert np.array_equal(swapped.starts, data.starts)
    own = evaluation.mechanical_estimator(data)
    assert np.allclose(evaluation.mechanical_estimator(swapped), own + 10.0, atol=1e-2)
    assert np.array_equal(
        swapped.features[:, 1], data.features[:, data.feature_names.index(SENSORS[0])]
    )
    with pytest.raises(ValueError, match="neither in the data"):
        lp.with_columns(data, ["no_such_column"])


def test_both_networks_train_on_the_same_windows_and_targets_differ(setup) -> None:
    *_, trained, _ = setup
    thesis, residual = trained[lp.THESIS], trained[lp.RESIDUAL]
    assert (thesis.target, residual.target) == ("absolute", "residual")
    assert len(thesis.models) == len(residual.models) == 2
    assert np.array_equal(thesis.splits.train.starts, residual.splits.train.starts)
    assert np.array_equal(thesis.splits.train.features, residual.splits.train.features)
    assert not np.array_equal(thesis.splits.train.targets_kg, residual.splits.train.targets_kg)


def test_board_scores_every_estimator_on_the_same_windows(setup) -> None:
    _, _, _, windows, stage04, trained, bundles = setup
    board, member_kg = lp.window_board(windows, trained, bundles, stage04, SEED)
    expected = {lp.THESIS, lp.RESIDUAL, lp.MECH_CAUSAL, lp.MECH_04, lp.SPECIFIC, lp.TREES}
    assert set(board.scores) == expected
    for view in board.views:
        sizes = {len(p[view]) for p in board.predictions.values()}
        assert sizes == {len(board.views[view].data)}
    scen = lp.by_scenario(board, [lp.RESIDUAL, lp.MECH_CAUSAL])
    assert list(scen.columns) == [lp.RESIDUAL, lp.MECH_CAUSAL] and not scen.isna().any().any()
    members = lp.member_scores(board, member_kg, [0, 1])
    assert set(members.seed) == {0, 1} and set(members.model) == {lp.THESIS, lp.RESIDUAL}
    direct = trained[lp.RESIDUAL].members_kg(board.views["random"].data)
    assert np.array_equal(member_kg[lp.RESIDUAL]["random"], direct)


def test_uncertainty_per_lift_and_gates(setup) -> None:
    decoded, logs, inputs, windows, stage04, trained, bundles = setup
    unc = lp.fit_uncertainty(windows, trained[lp.RESIDUAL])
    ids = windows.split["test"] + windows.split["held_out"]
    assert unc.truth_kg.size == len(windows.data.subset_logs(ids))
    assert 0 <= unc.coverage_pct() <= 100 and len(unc.curve()) >= 5
    bundles = {**bundles, lp.FINETUNED: bundles[lp.SPECIFIC]}
    rows = logs[logs.log_id.isin(ids)]
    per_log = [
        lp.log_estimates(
            r, decoded, SENSORS, inputs, stage04, trained, bundles, unc.calibration, LENGTH
        )
        for r in rows.itertuples()
    ]
    weighed = lp.weigh_lifts(per_log)
    assert len(weighed) == 2 * len(rows)  # two lifts per log, all found
    assert weighed[list(lp.LIFT_ESTIMATORS)].notna().all().all()
    mech = (weighed[lp.MECH_CAUSAL] - weighed.weighbridge_payload_kg).abs()
    assert mech.max() < 200.0  # the balance the cycles were built with weighs them
    # stage 07's decisions on the same windows (here: made up), found by log and row
    keys = unc.windows.window_logs()[["log_id"]].assign(end_row=clf._end_rows_in_log(unc.windows))
    decisions = keys.assign(cnn=np.arange(len(keys)) % 2 == 0)
    keep = lp.classifier_gates(unc, decisions.sample(frac=1.0, random_state=0))
    assert np.array_equal(keep["CNN"], decisions.cnn.to_numpy())
    with pytest.raises(ValueError, match="not among its windows"):
        lp.classifier_gates(unc, decisions.assign(end_row=decisions.end_row + 1))
    gates = lp.gate_table(unc, {lp.RESIDUAL: unc.mean_kg, "other": unc.mean_kg + 50.0}, keep)
    assert list(gates.index.get_level_values("gate").unique()) == [
        "none",
        "07 CNN",
        "interval (08)",
    ]
    assert gates.loc[(lp.RESIDUAL, "none"), "coverage_pct"] == 100.0
    assert gates.loc[(lp.RESIDUAL, "07 CNN"), "n_kept"] == decisions.cnn.sum()
    assert gates.loc[(lp.RESIDUAL, "interval (08)"), "n_kept"] == unc.keep().sum()
    assert (gates.n == unc.truth_kg.size).all()
