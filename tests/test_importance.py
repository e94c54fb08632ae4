"""lib.importance: feature shuffling (thesis 3.5.3, Fig 3.6) on data where only feature 0 matters.

Stand-in for lib.datasets.SequenceData: logs of constant payload over two machine sizes, feature
0 = payload / full scale + noise, features 1-2 carry no payload information.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch
from _fakes import FakeSequences
from torch import nn

from lib.importance import COLUMNS, shuffle_importance, shuffle_permutations
from lib.models import ReferenceLSTM
from lib.training import predict_kg, seed_everything, train_regressor

torch.set_num_threads(1)


class Feature0Oracle(nn.Module):
    """Normalized payload = time mean of feature 0; ignores every other feature."""

    def __init__(self) -> None:
        super().__init__()
        self.dummy = nn.Parameter(torch.zeros(()))  # gives the model a device

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x[:, :, 0].mean(dim=1).clamp_min(0.0) + 0.0 * self.dummy


class ReadsAll(nn.Module):
    """A fixed nonlinear function of every feature and time step (for the reference check)."""

    def __init__(self) -> None:
        super().__init__()
        self.dummy = nn.Parameter(torch.zeros(()))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        t = torch.linspace(0.5, 1.5, x.shape[1])
        mix = x[:, :, 0] * t + 0.3 * x[:, :, 1] ** 2 - 0.2 * x[:, :, 2] * x[:, :, 0]
        return torch.nn.functional.softplus(mix.mean(dim=1) + self.dummy)


@pytest.fixture(scope="module")
def test_set() -> FakeSequences:
    return FakeSequences(10, 40, 10, seed=11)


def test_only_feature_0_matters_for_the_oracle(test_set: FakeSequences) -> None:
    test_set.requested.clear()
    df = shuffle_importance(Feature0Oracle(), test_set, n_repeats=3, seeds=[0, 1], batch_size=64)
    assert max(test_set.requested) == 64  # batches, never all windows at once
    assert sum(test_set.requested) == (1 + 6) * len(test_set)  # test set + one donor per perm
    assert list(df.columns) == COLUMNS
    assert df["feature"].tolist() == test_set.feature_names
    baseline = df.attrs["baseline_mae_kg"]
    pred = predict_kg(Feature0Oracle(), test_set)
    assert baseline == pytest.approx(np.mean(np.abs(pred - test_set.window_targets_kg())))
    assert 0 < baseline < 100  # noise only
    f0, others = df.iloc[0], df.iloc[1:]
    assert f0["increase_kg_mean"] > 20 * baseline
    assert f0["increase_pct_mean"] == pytest.approx(100 * f0["increase_kg_mean"] / baseline)
    assert f0["mae_kg_mean"] == pytest.approx(baseline + f0["increase_kg_mean"])
    np.testing.assert_allclose(others["increase_kg_mean"], 0.0, atol=1e-6)
    np.testing.assert_allclose(others["increase_kg_std"], 0.0, atol=1e-6)
    assert f0["increase_kg_std"] > 0
    assert (df["n"] == 6).all()


def test_matches_a_direct_whole_window_shuffle(test_set: FakeSequences) -> None:
    model = ReadsAll()
    seeds, n_repeats = [3, 7], 2
    df = shuffle_importance(model, test_set, n_repeats=n_repeats, seeds=seeds, batch_size=37)
    n = len(test_set)
    everything = test_set.windows(np.arange(n))
    truth_kg, fs_kg = test_set.window_targets_kg(), test_set.full_scale_kg()

    def mae(x: np.ndarray) -> float:
        with torch.no_grad():
            unit = model(torch.from_numpy(x)).double().numpy()
        return float(np.mean(np.abs(unit * fs_kg - truth_kg)))

    baseline = mae(everything)
    perms = shuffle_permutations(n, n_repeats, seeds)
    assert perms.shape == (4, n)
    for j in range(3):
        maes = []
        for perm in perms:
            x = everything.copy()
            x[:, :, j] = everything[perm][:, :, j]  # whole sequences of feature j move together
            maes.append(mae(x))
        assert df.attrs["baseline_mae_kg"] == pytest.approx(baseline, rel=1e-6)
        assert df.loc[j, "mae_kg_mean"] == pytest.approx(np.mean(maes), rel=1e-6)
        assert df.loc[j, "mae_kg_std"] == pytest.approx(np.std(maes, ddof=1), rel=1e-5)
        assert df.loc[j, "increase_kg_mean"] == pytest.approx(np.mean(maes) - baseline, abs=0.01)


def test_deterministic_given_seeds(test_set: FakeSequences) -> None:
    model = ReadsAll()
    a = shuffle_importance(model, test_set, n_repeats=2, seeds=[5])
    b = shuffle_importance(model, test_set, n_repeats=2, seeds=[5])
    c = shuffle_importance(model, test_set, n_repeats=2, seeds=[6])
    pd.testing.assert_frame_equal(a, b)
    assert not np.allclose(a["mae_kg_mean"], c["mae_kg_mean"])
    single = shuffle_importance(model, test_set, n_repeats=1, seeds=[5])
    assert single["mae_kg_std"].isna().all() and (single["n"] == 1).all()
    with pytest.raises(ValueError):
        shuffle_importance(model, test_set, n_repeats=0, seeds=[5])


def test_trained_reference_lstm_ranks_feature_0_first() -> None:
    train, val = FakeSequences(12, 60, 10, seed=1), FakeSequences(6, 40, 10, seed=2)
    seed_everything(0)
    model = ReferenceLSTM(3)
    train_regressor(
        model, train, val, epochs=6, batch_size=64, lr=3e-3, patience=6, seed=0, progress=None
    )
    df = shuffle_importance(model, FakeSequences(8, 40, 10, seed=3), n_repeats=2, seeds=[0])
    increase = df.set_index("feature")["increase_kg_mean"]
    assert increase["f0_payload"] > 3 * df.attrs["baseline_mae_kg"]
    assert increase.drop("f0_payload").abs().max() < 0.1 * increase["f0_payload"]
