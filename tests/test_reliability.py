"""lib.reliability: labels, CNN relabelling and training, AE, thresholds, gating, TL copy."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import torch
from _fakes import FakeSequences
from hypothesis import given, settings
from hypothesis import strategies as st

from lib import reliability
from lib.datasets import FULL_SCALE_COLUMN, SequenceData
from lib.metrics import classification_metrics, reliability_labels
from lib.reliability import (
    DenseAutoencoder,
    ReliabilityCNN,
    best_threshold,
    classify,
    error_targets,
    gate_summary,
    normalized_error,
    predict_normalized_error,
    reconstruction_error,
    reliable,
    select_windows,
    train_autoencoder,
    transfer_classifier,
)
from lib.training import predict_kg, seed_everything, train_regressor

torch.set_num_threads(1)


def as_sequence_data(fake: FakeSequences) -> SequenceData:
    """The FakeSequences' samples and windows as a real SequenceData (one log per fake log)."""
    n_logs = len(fake.logs)
    per_log = fake.features.shape[0] // n_logs
    logs = pd.DataFrame(
        {
            "log_id": [f"log{i}" for i in range(n_logs)],
            "machine": fake.logs["machine"],
            FULL_SCALE_COLUMN: [float(fake._scale_kg[i * per_log]) for i in range(n_logs)],
        }
    )
    return SequenceData(
        features=fake.features,
        targets_kg=fake.targets_kg.astype(np.float32),
        log_pos=np.repeat(np.arange(n_logs, dtype=np.int32), per_log),
        starts=fake.starts,
        length=fake.length,
        feature_names=list(fake.feature_names),
        logs=logs,
    )


def signal_error(data: SequenceData) -> np.ndarray:
    """A normalized error the windows determine: 1 + 2 x (window mean of the sine feature)."""
    sine_mean = data.windows(np.arange(len(data)))[:, :, 1].astype(np.float64).mean(axis=1)
    return np.abs(1.0 + 2.0 * sine_mean)


@pytest.fixture(scope="module")
def sets() -> dict[str, SequenceData]:
    return {
        "train": as_sequence_data(FakeSequences(12, 100, 10, seed=1)),
        "val": as_sequence_data(FakeSequences(8, 100, 10, seed=2)),
        "test": as_sequence_data(FakeSequences(8, 100, 10, seed=3)),
    }


# --- labels ------------------------------------------------------------------------------------


def test_normalized_error_units_and_reliable_strict() -> None:
    err = normalized_error([1040.0, 980.0, 1000.0, 1160.0], [1000.0] * 4, 4000.0)
    np.testing.assert_allclose(err, [1.0, 0.5, 0.0, 1.0 * 160 / 40])
    assert reliable(err).tolist() == [False, True, True, False]
    per_window = normalized_error([100.0, 100.0], [0.0, 0.0], [4000.0, 16000.0])
    np.testing.assert_allclose(per_window, [2.5, 0.625])


def test_reliable_agrees_with_metrics_labels_bit_for_bit() -> None:
    rng = np.random.default_rng(0)
    true = rng.uniform(0, 5000, 2000)
    # half exactly on or next to the 1 % boundary
    delta = np.where(rng.random(2000) < 0.5, 40.0, rng.normal(0, 40, 2000))
    pred = np.nextafter(true + delta, rng.choice([-np.inf, np.inf], 2000))
    ours = reliable(normalized_error(pred, true, 4000.0))
    assert np.array_equal(ours, reliability_labels(true, pred, 4000.0))


@pytest.mark.parametrize(
    ("pred", "true", "fs"),
    [
        ([1.0, 2.0], [1.0], 100.0),
        ([], [], 100.0),
        ([1.0], [np.nan], 100.0),
        ([1.0], [1.0], 0.0),
        ([1.0, 2.0], [1.0, 2.0], [100.0]),
        ([[1.0]], [[1.0]], 100.0),
    ],
)
def test_normalized_error_rejects_bad_input(pred, true, fs) -> None:
    with pytest.raises(ValueError):
        normalized_error(pred, true, fs)


# --- error targets -----------------------------------------------------------------------------


def test_error_targets_round_trip(sets) -> None:
    data = sets["val"]
    err = np.random.default_rng(1).uniform(0, 5, len(data))
    relabelled = error_targets(data, err)
    unit = relabelled.window_targets_kg() / relabelled.full_scale_kg()
    np.testing.assert_allclose(unit / 0.01, err, rtol=1e-6)
    # absolute error in kg, original untouched, features shared
    np.testing.assert_allclose(
        relabelled.window_targets_kg(), err * 0.01 * data.full_scale_kg(), rtol=1e-6
    )
    assert np.isfinite(data.targets_kg).all()
    assert relabelled.features is data.features
    # a subset of logs keeps the labels of its windows
    sub = relabelled.subset_logs(["log1"])
    n0 = int(np.count_nonzero(data.window_log_pos() == 0))
    np.testing.assert_allclose(
        sub.window_targets_kg() / sub.full_scale_kg() / 0.01, err[n0 : n0 + len(sub)], rtol=1e-6
    )


def test_error_targets_rejects_bad_input(sets) -> None:
    data = sets["val"]
    with pytest.raises(ValueError, match="values for"):
        error_targets(data, np.ones(len(data) - 1))
    with pytest.raises(ValueError, match=">= 0"):
        error_targets(data, -np.ones(len(data)))
    with pytest.raises(ValueError, match="NaN"):
        error_targets(data, np.full(len(data), np.nan))
    dup = SequenceData(**{**data.__dict__, "starts": np.array([0, 0, 5], dtype=np.int64)})
    with pytest.raises(ValueError, match="last row"):
        error_targets(dup, np.ones(3))


def test_select_windows(sets) -> None:
    data = sets["val"]
    mask = np.arange(len(data)) % 3 == 0
    sub = select_windows(data, mask)
    assert len(sub) == int(mask.sum())
    np.testing.assert_array_equal(sub.windows([1]), data.windows([3]))
    with pytest.raises(ValueError, match="keeps no window"):
        select_windows(data, np.zeros(len(data), dtype=bool))
    with pytest.raises(ValueError):
        select_windows(data, mask[:-1])


# --- models ------------------------------------------------------------------------------------


def test_cnn_forward_shape_and_units() -> None:
    model = ReliabilityCNN(10, length=20).eval()
    out = model(torch.randn(5, 20, 10))
    assert out.shape == (5,)
    assert torch.all(out > 0)
    with torch.no_grad():  # zero weights: output 0.01 * softplus(0), normalized error ln 2
        for p in model.parameters():
            p.zero_()
        np.testing.assert_allclose(model(torch.randn(2, 20, 10)).numpy(), 0.01 * np.log(2))
    small = ReliabilityCNN(3, length=7, width=0.25)
    assert small(torch.randn(2, 7, 3)).shape == (2,)
    assert [m.out_features for m in small.dense] == [16, 12, 8]
    with pytest.raises(ValueError):
        ReliabilityCNN(3, length=6)
    with pytest.raises(ValueError):
        model(torch.randn(2, 19, 10))


def test_autoencoder_forward_shape() -> None:
    model = DenseAutoencoder(10, length=20).eval()
    x = torch.randn(4, 20, 10)
    assert model(x).shape == x.shape
    assert model.encoder[0].in_features == 200 and model.decoder[-1].out_features == 200
    with pytest.raises(ValueError):
        model(torch.randn(4, 20, 9))


def test_transfer_classifier_is_independent_and_trainable() -> None:
    general = ReliabilityCNN(3, length=10, width=0.25)
    for p in general.parameters():
        p.requires_grad_(False)
    tuned = transfer_classifier(general)
    assert all(p.requires_grad for p in tuned.parameters())
    with torch.no_grad():
        next(tuned.parameters()).add_(1.0)
    assert not torch.equal(next(tuned.parameters()), next(general.parameters()))


def test_cnn_learns_the_error_and_beats_chance(sets) -> None:
    err = {k: signal_error(v) for k, v in sets.items()}
    train, val = error_targets(sets["train"], err["train"]), error_targets(sets["val"], err["val"])
    seed_everything(0)
    model = ReliabilityCNN(3, length=10, width=0.5)
    options = dict(epochs=2, batch_size=32, lr=3e-3, patience=5, seed=0, progress=None)
    train_regressor(model, train, val, device="cpu", **options)
    # predicted absolute error (kg) and normalized error agree; the original set works too
    pred_val = predict_normalized_error(model, sets["val"])
    np.testing.assert_allclose(
        predict_kg(model, val), pred_val * 0.01 * val.full_scale_kg(), rtol=1e-9
    )
    threshold, val_acc = best_threshold(pred_val, reliable(err["val"]))
    truth = reliable(err["test"])
    pred_test = classify(predict_normalized_error(model, sets["test"]), threshold)
    test_acc = classification_metrics(truth, pred_test)["accuracy_pct"]
    chance = 100.0 * max(truth.mean(), 1 - truth.mean())
    assert 0.2 < truth.mean() < 0.8
    assert test_acc > chance + 10, (test_acc, chance, val_acc)


def test_autoencoder_flags_out_of_distribution_windows(sets) -> None:
    train, val = sets["train"], sets["val"]
    keep = reliable(signal_error(train))  # trained on reliable windows only, as the thesis
    train_ok = select_windows(train, keep)
    requested: list[int] = []
    original = train_ok.windows

    def counting(idx):
        requested.append(len(np.atleast_1d(idx)))
        return original(idx)

    train_ok.windows = counting
    seed_everything(0)
    model = DenseAutoencoder(3, length=10)
    options = dict(epochs=3, batch_size=64, lr=3e-3, patience=5, seed=0, progress=None)
    result = train_autoencoder(model, train_ok, val, device="cpu", **options)
    assert max(requested) <= 64
    assert len(result["history"]) == 3 and 1 <= result["best_epoch"] <= 3
    assert result["best_val_mse"] == min(h["val_mse"] for h in result["history"])
    json.dumps(result)
    np.testing.assert_allclose(
        np.mean(reconstruction_error(model, val, batch_size=50)), result["best_val_mse"]
    )
    odd = SequenceData(**{**val.__dict__, "features": val.features * 4 + 2})
    in_dist, out_dist = reconstruction_error(model, val), reconstruction_error(model, odd)
    assert in_dist.shape == (len(val),)
    assert np.median(out_dist) > 3 * np.median(in_dist)
    with pytest.raises(ValueError):
        train_autoencoder(model, train_ok, val, epochs=0, batch_size=8, lr=1e-3, patience=1, seed=0)


# --- thresholds --------------------------------------------------------------------------------


def brute_force(score: np.ndarray, truth: np.ndarray) -> tuple[float, int]:
    """Best accuracy over all cuts and the fewest windows called reliable at that accuracy."""
    best = (-1.0, 0)
    for cut in [-np.inf, *np.unique(score), np.inf]:
        pred = score <= cut
        acc = float(np.mean(pred == truth))
        if acc > best[0]:
            best = (acc, int(pred.sum()))
    return best


@settings(max_examples=150, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(-4, 4) | st.floats(-1e3, 1e3), st.booleans()),
        min_size=1,
        max_size=25,
    ),
    st.booleans(),
)
def test_best_threshold_matches_brute_force(rows, higher_means_unreliable) -> None:
    score = np.array([float(s) for s, _ in rows])
    truth = np.array([t for _, t in rows])
    threshold, acc_pct = best_threshold(score, truth, higher_means_unreliable)
    pred = classify(score, threshold, higher_means_unreliable)
    oriented = score if higher_means_unreliable else -score
    best_acc, fewest = brute_force(oriented, truth)
    assert acc_pct == pytest.approx(100 * best_acc)
    assert 100 * np.mean(pred == truth) == pytest.approx(acc_pct)
    assert int(pred.sum()) == fewest
    assert np.isfinite(threshold)


def test_best_threshold_ties_and_constant_scores() -> None:
    # constant score: all-or-nothing; all reliable wins on a reliable majority
    t, acc = best_threshold([2.0, 2.0, 2.0], [True, True, False])
    assert acc == pytest.approx(200 / 3) and classify([2.0] * 3, t).all()
    t, acc = best_threshold([2.0, 2.0], [True, False])  # tie: fewest reliable
    assert acc == 50.0 and not classify([2.0, 2.0], t).any()
    t, acc = best_threshold([0.2, 0.8, 1.5, 3.0], [True, True, False, False])
    assert acc == 100.0 and t == pytest.approx(1.15)
    t, acc = best_threshold([0.2, 0.8, 1.5, 3.0], [False, False, True, True], False)
    assert acc == 100.0 and t == pytest.approx(1.15)
    adjacent = np.array([1.0, np.nextafter(1.0, 2.0)])
    t, acc = best_threshold(adjacent, [True, False])
    assert acc == 100.0 and classify(adjacent, t).tolist() == [True, False]


def test_best_threshold_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="empty"):
        best_threshold([], [])
    with pytest.raises(ValueError):
        best_threshold([1.0, 2.0], [True])
    with pytest.raises(ValueError, match="NaN"):
        best_threshold([1.0, np.nan], [True, False])
    with pytest.raises(ValueError):
        best_threshold([1.0, 2.0], [0.5, 1.0])


# --- gating ------------------------------------------------------------------------------------


def test_gate_summary_hand_example() -> None:
    # errors 10, 50, 30, 100 kg on a 4000 kg machine (allowed 40 kg): reliable T F T F
    pred, true = [1010.0, 950.0, 2030.0, 0.0], [1000.0, 1000.0, 2000.0, 100.0]
    summary = gate_summary(pred, true, 4000.0, [True, True, False, False])
    assert summary == {
        "n": 4,
        "n_kept": 2,
        "coverage_pct": 50.0,
        "rer1_pct_all": 50.0,
        "rer1_pct_kept": 50.0,
        "mae_kg_all": 47.5,
        "mae_kg_kept": 30.0,
    }
    assert gate_summary(pred, true, 4000.0, [1, 0, 1, 0])["rer1_pct_kept"] == 100.0


def test_gate_summary_nothing_kept_is_json_safe() -> None:
    summary = gate_summary([1.0, 2.0], [1.0, 100.0], [4000.0, 4000.0], [False, False])
    assert summary["n_kept"] == 0 and summary["coverage_pct"] == 0.0
    assert summary["rer1_pct_kept"] is None and summary["mae_kg_kept"] is None
    assert summary["rer1_pct_all"] == 50.0
    json.dumps(summary, allow_nan=False)
    with pytest.raises(ValueError):
        gate_summary([1.0, 2.0], [1.0, 2.0], 4000.0, [True])
    with pytest.raises(ValueError):
        gate_summary([], [], 4000.0, [])


def test_out_of_fold_errors_never_use_a_windows_own_log(sets) -> None:
    """Each fold's model is fitted without the held-out logs; errors land on the right windows."""
    data = sets["train"]
    seen: list[set[str]] = []

    class LogMean(torch.nn.Module):
        """Predicts the mean normalized payload of its training logs (a stand-in estimator)."""

        def __init__(self, value: float) -> None:
            super().__init__()
            self.value = torch.nn.Parameter(torch.tensor(value), requires_grad=False)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.value.expand(x.shape[0])

    def fit(train: SequenceData) -> torch.nn.Module:
        seen.append(set(train.logs["log_id"]))
        unit = train.window_targets_kg() / train.full_scale_kg()
        return LogMean(float(unit.mean()))

    errors = reliability.out_of_fold_errors(data, fit, n_folds=3, seed=0)
    assert errors.shape == (len(data),) and np.all(errors >= 0)
    all_logs = set(data.logs["log_id"])
    held_out = [all_logs - s for s in seen]
    assert len(seen) == 3 and set().union(*held_out) == all_logs
    assert all(not (a & b) for i, a in enumerate(held_out) for b in held_out[i + 1 :])
    again = reliability.out_of_fold_errors(data, fit, n_folds=3, seed=0)
    np.testing.assert_array_equal(errors, again)
    with pytest.raises(ValueError, match="folds"):
        reliability.out_of_fold_errors(data, fit, n_folds=1, seed=0)
