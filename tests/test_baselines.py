"""Trees baseline (lib.baselines): window summaries and the validation-chosen trees fit."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from threadpoolctl import threadpool_limits

from lib import baselines
from lib.baselines import SUMMARIES, fit_trees, summary_names, window_summaries
from lib.datasets import SequenceData
from lib.metrics import mae_kg

FULL_SCALE_KG = 10_000.0
NAMES = ["payload_hint", "noise"]


@pytest.fixture(autouse=True)
def _one_thread():
    """The trees use OpenMP: one thread keeps the tests polite on a busy machine."""
    with threadpool_limits(limits=1):
        yield


def _logs(payloads_kg) -> pd.DataFrame:
    n = len(payloads_kg)
    return pd.DataFrame(
        {
            "log_id": [f"L{k:03d}" for k in range(n)],
            "machine": "M1",
            "weighbridge_payload_kg": np.asarray(payloads_kg, dtype=np.float64),
            "calibration": False,
            "full_scale_load_kg": FULL_SCALE_KG,
            "scenario": "stationary",
        }
    )


def make_data(features_per_log, payloads_kg, length, names=NAMES) -> SequenceData:
    """SequenceData of the given per-log feature blocks, all stride-1 windows in each log."""
    feats, targets, pos, starts = [], [], [], []
    offset = 0
    for k, (block, payload) in enumerate(zip(features_per_log, payloads_kg, strict=True)):
        block = np.asarray(block, dtype=np.float32)
        n = block.shape[0]
        feats.append(block)
        targets.append(np.full(n, payload, dtype=np.float32))
        pos.append(np.full(n, k, dtype=np.int32))
        starts.append(offset + np.arange(max(n - length + 1, 0), dtype=np.int64))
        offset += n
    return SequenceData(
        features=np.concatenate(feats),
        targets_kg=np.concatenate(targets),
        log_pos=np.concatenate(pos),
        starts=np.concatenate(starts).astype(np.int64),
        length=length,
        feature_names=list(names),
        logs=_logs(payloads_kg),
    )


def easy_data(payloads_kg, seed, samples_per_log=30, length=5) -> SequenceData:
    """Payload = 1000 x the last value of ``payload_hint``; ``noise`` carries nothing."""
    rng = np.random.default_rng(seed)
    blocks = []
    for p in payloads_kg:
        hint = np.full(samples_per_log, p / 1000.0)
        blocks.append(np.stack([hint, rng.normal(size=samples_per_log)], axis=1))
    return make_data(blocks, payloads_kg, length)


def empty_like(data: SequenceData) -> SequenceData:
    return SequenceData(
        features=data.features,
        targets_kg=data.targets_kg,
        log_pos=data.log_pos,
        starts=np.zeros(0, dtype=np.int64),
        length=data.length,
        feature_names=list(data.feature_names),
        logs=data.logs,
    )


GOOD = {"max_iter": 40, "learning_rate": 0.3, "max_leaf_nodes": 15}
BAD = {"max_iter": 1, "learning_rate": 0.01, "max_leaf_nodes": 2}
TRAIN_PAYLOADS = [500.0, 1500.0, 2500.0, 3500.0, 4500.0, 5500.0, 6500.0, 7500.0]
VAL_PAYLOADS = [1500.0, 4500.0, 6500.0]


@pytest.fixture(scope="module")
def easy():
    return easy_data(TRAIN_PAYLOADS, seed=1), easy_data(VAL_PAYLOADS, seed=2)


# --------------------------------------------------------------------------- summaries


def test_summary_names_order():
    assert summary_names(["a", "b"]) == [
        "a.last",
        "b.last",
        "a.mean",
        "b.mean",
        "a.min",
        "b.min",
        "a.max",
        "b.max",
        "a.std",
        "b.std",
        "a.delta",
        "b.delta",
    ]
    assert len(summary_names(NAMES)) == len(SUMMARIES) * len(NAMES)


def test_window_summaries_hand_built_window():
    block = np.array([[1.0, 0.0], [3.0, 0.0], [2.0, 5.0], [6.0, -1.0]])
    data = make_data([block], [100.0], length=4)
    assert len(data) == 1
    out = window_summaries(data)
    assert out.shape == (1, 12)
    assert out.dtype == np.float32
    expected = {
        "payload_hint.last": 6.0,
        "noise.last": -1.0,
        "payload_hint.mean": 3.0,
        "noise.mean": 1.0,
        "payload_hint.min": 1.0,
        "noise.min": -1.0,
        "payload_hint.max": 6.0,
        "noise.max": 5.0,
        "payload_hint.std": np.sqrt(14.0 / 4.0),  # population std (ddof 0)
        "noise.std": np.sqrt(22.0 / 4.0),
        "payload_hint.delta": 5.0,
        "noise.delta": -1.0,
    }
    got = dict(zip(summary_names(NAMES), out[0], strict=True))
    for name, value in expected.items():
        assert got[name] == pytest.approx(value, rel=1e-6), name


def test_window_summaries_one_row_per_window_in_order():
    block = np.stack([np.arange(6.0), np.zeros(6)], axis=1)
    data = make_data([block], [0.0], length=3)
    out = window_summaries(data)
    # windows [0,1,2], [1,2,3], [2,3,4], [3,4,5]: last = start + 2, delta = 2
    np.testing.assert_allclose(out[:, 0], [2.0, 3.0, 4.0, 5.0])
    np.testing.assert_allclose(out[:, 2], [1.0, 2.0, 3.0, 4.0])  # mean
    np.testing.assert_allclose(out[:, 10], [2.0, 2.0, 2.0, 2.0])  # delta
    np.testing.assert_allclose(out[:, 1::2], 0.0)  # the zero feature


def test_window_summaries_chunks_match_one_block(monkeypatch):
    rng = np.random.default_rng(0)
    blocks = [rng.normal(size=(12, 2)), rng.normal(size=(9, 2))]
    data = make_data(blocks, [100.0, 200.0], length=4)
    assert len(data) == 9 + 6
    whole = window_summaries(data)
    for chunk in (1, 4, 7):  # 7: a shorter last block
        monkeypatch.setattr(baselines, "_CHUNK", chunk)
        np.testing.assert_array_equal(window_summaries(data), whole)


def test_window_summaries_empty_data():
    data = make_data([np.zeros((5, 2))], [0.0], length=2)
    assert window_summaries(empty_like(data)).shape == (0, 12)


# --------------------------------------------------------------------------- fit_trees


def test_fit_trees_learns_easy_target_and_keeps_best(easy):
    train, val = easy
    fitted = fit_trees(train, val, seed=0, grid=[BAD, GOOD])
    assert fitted.options == GOOD
    assert fitted.feature_names == NAMES
    truth = val.window_targets_kg().astype(np.float64)
    pred = fitted.predict_kg(val)
    assert pred.dtype == np.float64
    assert pred.shape == (len(val),)
    mean_mae = mae_kg(truth, np.full_like(truth, train.window_targets_kg().mean()))
    trees_mae = mae_kg(truth, pred)
    assert mean_mae > 1500.0
    assert trees_mae < 0.1 * mean_mae
    # choices: one row per option set, in grid order, with the validation MAE of each
    choices = fitted.choices
    assert len(choices) == 2
    assert list(choices["max_iter"]) == [1, 40]
    assert list(choices["max_leaf_nodes"]) == [2, 15]
    assert choices["val_mae_kg"].iloc[1] == pytest.approx(trees_mae, rel=1e-9)
    assert choices["val_mae_kg"].iloc[0] > 2 * choices["val_mae_kg"].iloc[1]
    assert choices["val_mae_kg"].min() == choices["val_mae_kg"].iloc[1]


def test_fit_trees_choice_independent_of_grid_order(easy):
    train, val = easy
    fitted = fit_trees(train, val, seed=0, grid=[GOOD, BAD])
    assert fitted.options == GOOD
    assert list(fitted.choices["max_iter"]) == [40, 1]


def test_fit_trees_first_on_ties(easy):
    train, val = easy
    twin = dict(GOOD)
    fitted = fit_trees(train, val, seed=0, grid=[GOOD, twin])
    assert fitted.choices["val_mae_kg"].iloc[0] == fitted.choices["val_mae_kg"].iloc[1]
    assert fitted.options == GOOD
    assert fitted.options is not GOOD  # a copy, not the grid's dict


def test_fit_trees_deterministic_for_a_seed(easy):
    train, val = easy
    first = fit_trees(train, val, seed=3, grid=[GOOD])
    second = fit_trees(train, val, seed=3, grid=[GOOD])
    np.testing.assert_array_equal(first.predict_kg(val), second.predict_kg(val))
    pd.testing.assert_frame_equal(first.choices, second.choices)


def test_fit_trees_errors_on_empty_data(easy):
    train, val = easy
    with pytest.raises(ValueError, match="needs training and validation windows"):
        fit_trees(empty_like(train), val, seed=0, grid=[BAD])
    with pytest.raises(ValueError, match="needs training and validation windows"):
        fit_trees(train, empty_like(val), seed=0, grid=[BAD])


def test_fit_trees_errors_on_feature_mismatch(easy):
    train, val = easy
    other = make_data([val.features], [1500.0], val.length, names=["payload_hint", "other"])
    with pytest.raises(ValueError, match="features differ"):
        fit_trees(train, other, seed=0, grid=[BAD])


def test_predict_errors_on_feature_mismatch(easy):
    train, val = easy
    fitted = fit_trees(train, val, seed=0, grid=[BAD])
    swapped = make_data([val.features], [1500.0], val.length, names=["noise", "payload_hint"])
    with pytest.raises(ValueError, match="feature mismatch"):
        fitted.predict_kg(swapped)


def test_fit_trees_on_a_seeded_subset_of_the_training_windows(easy, monkeypatch):
    train, val = easy
    seen = []
    real = baselines.window_summaries
    monkeypatch.setattr(baselines, "window_summaries", lambda d: seen.append(len(d)) or real(d))
    first = fit_trees(train, val, seed=3, grid=[GOOD], max_train_windows=len(train) // 2)
    assert seen[0] == len(train) // 2  # the training summaries: only the subset
    second = fit_trees(train, val, seed=3, grid=[GOOD], max_train_windows=len(train) // 2)
    np.testing.assert_array_equal(first.predict_kg(val), second.predict_kg(val))
    seen.clear()
    fit_trees(train, val, seed=3, grid=[GOOD])  # the default: every training window
    assert baselines.MAX_TRAIN_WINDOWS is None and seen[0] == len(train)
