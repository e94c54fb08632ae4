"""Scoring on the test views (lib.evaluation): window classes, scoreboard, estimators."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import torch
from torch import nn

from lib import evaluation, targets
from lib.datasets import SequenceData, WindowScaler
from lib.evaluation import (
    HEADLINE,
    Scoreboard,
    comparison_markdown,
    deep_estimator,
    mechanical_estimator,
    score_view,
    view_metrics,
)
from lib.mechanics import FEATURE_NAME
from lib.metrics import regression_metrics
from lib.models import PayloadRegressor, RegressorConfig
from lib.window_policy import WindowClasses

W, R, B = "weighable", "resting", "before_first_weighing"
FS = 10_000.0
NAMES = ["positive_pressure_pa", FEATURE_NAME]


def make_data(payloads_kg, samples_per_log=6, length=3, full_scale_kg=FS, names=NAMES, seed=0):
    """Logs of constant payload; the mechanical feature is payload + 10 * row-in-log, the
    pressure feature random; all stride-1 windows."""
    rng = np.random.default_rng(seed)
    feats, tgts, pos, starts = [], [], [], []
    n = samples_per_log
    for k, payload in enumerate(payloads_kg):
        cols = {
            "positive_pressure_pa": 1e6 + 1e5 * rng.normal(size=n),
            FEATURE_NAME: payload + 10.0 * np.arange(n),
        }
        feats.append(np.stack([cols[f] for f in names], axis=1).astype(np.float32))
        tgts.append(np.full(n, payload, dtype=np.float32))
        pos.append(np.full(n, k, dtype=np.int32))
        starts.append(k * n + np.arange(n - length + 1, dtype=np.int64))
    logs = pd.DataFrame(
        {
            "log_id": [f"L{k}" for k in range(len(payloads_kg))],
            "machine": "M1",
            "weighbridge_payload_kg": np.asarray(payloads_kg, dtype=np.float64),
            "calibration": False,
            "full_scale_load_kg": full_scale_kg,
            "scenario": "stationary",
        }
    )
    return SequenceData(
        features=np.concatenate(feats),
        targets_kg=np.concatenate(tgts),
        log_pos=np.concatenate(pos),
        starts=np.concatenate(starts),
        length=length,
        feature_names=list(names),
        logs=logs,
    )


def make_view(name, data, labels):
    return evaluation.TestView(name, data, WindowClasses(np.asarray(labels)), FS)


def four_window_view():
    """One log of payload 1000 kg, 4 windows classed W, W, R, B."""
    return make_view("random", make_data([1000.0]), [W, W, R, B])


# --------------------------------------------------------------------------- TestView, score_view


def test_view_truth_and_composition():
    data = make_data([1000.0, 1000.0, 3000.0])
    view = make_view("held_out_loadings", data, [W] * 4 + [R] * 4 + [B] * 4)
    np.testing.assert_array_equal(view.truth_kg(), [1000.0] * 8 + [3000.0] * 4)
    assert view.truth_kg().dtype == np.float64
    assert view.composition() == {
        "logs": 3,
        "loadings": 2,
        "windows": 12,
        W: 4,
        R: 4,
        B: 4,
    }


def test_score_view_all_and_subsets():
    view = four_window_view()
    pred = np.array([1010.0, 1020.0, 1030.0, 1200.0])
    scores = score_view(view, pred)
    assert scores["mae_kg"] == pytest.approx(65.0)
    assert scores["rer1_pct"] == pytest.approx(75.0)  # 3 of 4 within 100 kg (1 % of 10 t)
    assert scores["mape_max_pct"] == pytest.approx(0.65)
    assert scores["mape_pct"] == pytest.approx(6.5)
    assert scores["n"] == 4
    assert scores["weighable"] == pytest.approx(
        {"mae_kg": 15.0, "rer1_pct": 100.0, "mape_max_pct": 0.15, "mape_pct": 1.5, "n": 2}
    )
    assert scores["before_first_weighing"] == pytest.approx(
        {"mae_kg": 200.0, "rer1_pct": 0.0, "mape_max_pct": 2.0, "mape_pct": 20.0, "n": 1}
    )
    assert set(scores) == {*HEADLINE, "n", W, B}  # resting is not scored apart


def test_score_view_empty_subsets_are_none():
    view = make_view("random", make_data([1000.0]), [R, R, R, R])
    scores = score_view(view, np.full(4, 900.0))
    assert scores["weighable"] is None
    assert scores["before_first_weighing"] is None
    assert scores["mae_kg"] == pytest.approx(100.0)
    assert scores["n"] == 4


def test_score_view_matches_regression_metrics():
    data = make_data([0.0, 2000.0, 5000.0], samples_per_log=8, length=4)
    labels = np.array([W, B, R, W, W] * 3)
    view = make_view("random", data, labels)
    pred = view.truth_kg() + np.linspace(-300, 300, len(data))
    scores = score_view(view, pred)
    truth = view.truth_kg()
    assert {k: scores[k] for k in (*HEADLINE, "n")} == pytest.approx(
        regression_metrics(truth, pred, FS)
    )
    assert scores[W] == pytest.approx(regression_metrics(truth[labels == W], pred[labels == W], FS))
    assert scores[B] == pytest.approx(regression_metrics(truth[labels == B], pred[labels == B], FS))


def test_score_view_length_mismatch_raises():
    view = four_window_view()
    with pytest.raises(ValueError, match="random: 3 estimates for 4 windows"):
        score_view(view, np.zeros(3))
    with pytest.raises(ValueError, match="pred_kg contains NaN"):
        score_view(view, np.array([1.0, np.nan, 1.0, 1.0]))


# --------------------------------------------------------------------------- Scoreboard


def two_views():
    random_view = make_view("random", make_data([1000.0, 3000.0]), [W, W, R, B] * 2)
    held_out = make_view("held_out_loadings", make_data([2000.0]), [R, R, R, B])
    return {"random": random_view, "held_out_loadings": held_out}


def board_of_three():
    board = Scoreboard(two_views())
    board.add("mechanical", mechanical_estimator)
    board.add("zero", lambda d: np.zeros(len(d)))
    board.add("truth_plus_50", lambda d: d.window_targets_kg() + 50.0)
    return board


def test_scoreboard_add_scores_every_view_and_keeps_estimates():
    board = Scoreboard(two_views())
    scores = board.add("zero", lambda d: np.zeros(len(d)))
    assert set(scores) == {"random", "held_out_loadings"}
    assert board.scores["zero"] is scores
    assert scores["random"]["mae_kg"] == pytest.approx(2000.0)
    assert scores["held_out_loadings"]["mae_kg"] == pytest.approx(2000.0)
    assert scores["held_out_loadings"][W] is None
    np.testing.assert_array_equal(board.predictions["zero"]["random"], np.zeros(8))
    assert board.predictions["zero"]["random"].dtype == np.float64


def test_scoreboard_table_all_windows():
    board = board_of_three()
    table = board.table()
    assert table.index.names == ["estimator", "view"]
    assert list(table.columns) == [*HEADLINE, "n"]
    assert len(table) == 6
    # mechanical: payload + 10 * row, last row of window s is s + 2: errors 20, 30, 40, 50
    assert table.loc[("mechanical", "random"), "mae_kg"] == pytest.approx(35.0)
    assert table.loc[("zero", "held_out_loadings"), "mae_kg"] == pytest.approx(2000.0)
    assert table.loc[("truth_plus_50", "random"), "rer1_pct"] == pytest.approx(100.0)
    assert table.loc[("zero", "random"), "n"] == 8


def test_scoreboard_table_subset_skips_empty_views():
    board = board_of_three()
    table = board.table("weighable")
    # held_out_loadings has no weighable window: only the random view's rows
    assert list(table.index) == [
        ("mechanical", "random"),
        ("zero", "random"),
        ("truth_plus_50", "random"),
    ]
    assert table.loc[("mechanical", "random"), "mae_kg"] == pytest.approx(25.0)  # 20, 30
    assert table.loc[("mechanical", "random"), "n"] == 4
    before = board.table("before_first_weighing")
    assert len(before) == 6
    assert before.loc[("mechanical", "held_out_loadings"), "mae_kg"] == pytest.approx(50.0)


def test_scoreboard_table_subset_empty_everywhere():
    views = {"random": make_view("random", make_data([1000.0]), [R, R, R, B])}
    board = Scoreboard(views)
    board.add("zero", lambda d: np.zeros(len(d)))
    table = board.table("weighable")
    assert len(table) == 0 and table.index.names == ["estimator", "view"]


def test_scoreboard_beats():
    board = board_of_three()
    assert board.beats("truth_plus_50", "zero", "random")
    assert not board.beats("zero", "truth_plus_50", "random")
    assert board.beats("mechanical", "truth_plus_50", "random")  # 35 < 50
    assert board.beats("mechanical", "truth_plus_50", "held_out_loadings")
    board.add("mechanical_again", mechanical_estimator)
    assert not board.beats("mechanical", "mechanical_again", "random")  # a tie is no win
    assert not board.beats("mechanical_again", "mechanical", "random")
    assert board.beats("zero", "mechanical", "random", key="rer1_pct")  # 0 % < 100 %


# --------------------------------------------------------------------------- estimators


def test_mechanical_estimator_reads_last_sample():
    data = make_data([1000.0, 3000.0])  # windows of length 3 starting at rows 0..3 of each log
    np.testing.assert_array_equal(
        mechanical_estimator(data), [1020, 1030, 1040, 1050, 3020, 3030, 3040, 3050]
    )
    assert mechanical_estimator(data).dtype == np.float64
    np.testing.assert_array_equal(mechanical_estimator(data), targets.offset_kg(data, "residual"))


def test_mechanical_estimator_without_feature_raises():
    data = make_data([1000.0], names=["positive_pressure_pa"])
    with pytest.raises(ValueError, match=f"lack the mechanical feature '{FEATURE_NAME}'"):
        mechanical_estimator(data)


class LastFeature(nn.Module):
    """Outputs the last time step of one (scaled) feature, in normalized units."""

    def __init__(self, column: int, factor: float = 0.0) -> None:
        super().__init__()
        self.column = column
        self.factor = nn.Parameter(torch.tensor(float(factor)))  # a parameter: a device to use

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.factor * x[:, -1, self.column]


def _scaler(data):
    return WindowScaler().fit(data)


def test_deep_estimator_zero_model_predicts_the_offset():
    data = make_data([1000.0, 3000.0])
    model = LastFeature(0, factor=0.0)
    scaler = _scaler(data)
    absolute = deep_estimator(model, scaler, "absolute")(data)
    residual = deep_estimator(model, scaler, "residual")(data)
    np.testing.assert_array_equal(absolute, np.zeros(len(data)))
    np.testing.assert_array_equal(residual, mechanical_estimator(data))
    assert residual.dtype == np.float64
    assert deep_estimator(model, scaler)(data) == pytest.approx(absolute)  # default: absolute


def test_deep_estimator_scales_inputs_and_returns_kg():
    data = make_data([1000.0, 3000.0], seed=4)
    scaler = _scaler(data)
    model = LastFeature(0, factor=1.0)
    last = data.features[data.starts + data.length - 1, 0].astype(np.float64)
    scaled = (last - scaler.center_[0]) / scaler.scale_[0]
    expected = scaled * FS  # normalized units times the machine's full scale
    np.testing.assert_allclose(deep_estimator(model, scaler, "absolute")(data), expected, rtol=1e-5)
    np.testing.assert_allclose(
        deep_estimator(model, scaler, "residual")(data),
        expected + mechanical_estimator(data),
        rtol=1e-5,
    )


def test_deep_estimator_with_payload_regressor():
    torch.manual_seed(0)
    data = make_data([1000.0, 3000.0], samples_per_log=10, length=5)
    model = PayloadRegressor(RegressorConfig(width=0.02), n_features=2, length=5)
    scaler = _scaler(data)
    absolute = deep_estimator(model, scaler, "absolute", device="cpu")(data)
    residual = deep_estimator(model, scaler, "residual", device="cpu")(data)
    assert absolute.shape == (len(data),)
    assert np.all(absolute >= 0)  # softplus output
    np.testing.assert_allclose(residual - absolute, targets.offset_kg(data, "residual"))


def test_deep_estimator_residual_needs_the_feature():
    data = make_data([1000.0], names=["positive_pressure_pa"])
    estimate = deep_estimator(LastFeature(0), _scaler(data), "residual")
    with pytest.raises(ValueError, match="residual target needs"):
        estimate(data)


def test_deep_estimator_in_a_scoreboard():
    views = two_views()
    board = Scoreboard(views)
    scaler = _scaler(views["random"].data)
    board.add("deep_zero_residual", deep_estimator(LastFeature(0), scaler, "residual"))
    board.add("mechanical", mechanical_estimator)
    for view in views:
        np.testing.assert_array_equal(
            board.predictions["deep_zero_residual"][view], board.predictions["mechanical"][view]
        )


# --------------------------------------------------------------------------- reporting


def _hand_scores(mae, rer):
    return {"mae_kg": mae, "rer1_pct": rer, "mape_pct": 1.0, "mape_max_pct": 1.0, "n": 4}


def test_comparison_markdown_beats_and_loses():
    views = two_views()
    board = Scoreboard(views)
    board.scores = {
        "deep": {"random": _hand_scores(100.0, 50.0), "held_out_loadings": _hand_scores(300, 10)},
        "mechanical": {
            "random": _hand_scores(150.0, 40.0),
            "held_out_loadings": _hand_scores(200.0, 20.25),
        },
        "trees": {
            "random": _hand_scores(100.0, 60.0),  # a tie is not a win
            "held_out_loadings": _hand_scores(400.4, 5.0),
        },
    }
    text = comparison_markdown(board, "deep")
    assert text == (
        "On *random* (2 logs) it reaches 100 kg and 1%RER 50.0 %: "
        "beats mechanical (150 kg, 40.0 %); **loses to** trees (100 kg, 60.0 %). "
        "On *held_out_loadings* (1 logs) it reaches 300 kg and 1%RER 10.0 %: "
        "**loses to** mechanical (200 kg, 20.2 %); beats trees (400 kg, 5.0 %)."
    )


def test_comparison_markdown_from_real_scores():
    board = board_of_three()
    board.add("mechanical_again", mechanical_estimator)
    text = comparison_markdown(board, "mechanical")
    part = (
        "it reaches 35 kg and 1%RER 100.0 %: beats zero (2000 kg, 0.0 %); "
        "beats truth_plus_50 (50 kg, 100.0 %); **loses to** mechanical_again (35 kg, 100.0 %)."
    )
    assert text == f"On *random* (2 logs) {part} On *held_out_loadings* (1 logs) {part}"


def test_view_metrics_is_json_serializable():
    views = {
        "random": make_view("random", make_data([0.0, 0.0]), [W, W, R, R] * 2),
        "held_out_loadings": make_view("held_out_loadings", make_data([2000.0]), [B, B, W, W]),
    }
    board = Scoreboard(views)
    scores = board.add("mechanical", mechanical_estimator)
    assert np.isnan(scores["random"]["mape_pct"])  # every truth is 0 kg
    out = view_metrics(scores)
    back = json.loads(json.dumps(out, allow_nan=False))
    assert back == out
    assert back["random"]["mape_pct"] is None
    assert back["random"][W]["mape_pct"] is None
    assert back["random"][B] is None
    assert back["random"]["mae_kg"] == pytest.approx(35.0)
    assert back["held_out_loadings"][B]["mae_kg"] == pytest.approx(25.0)
    assert back["held_out_loadings"]["mape_pct"] == pytest.approx(100 * 35.0 / 2000.0)
