"""lib.importance: feature shuffling (thesis 3.5.3, Fig 3.6) on data where only feature 0 matters.

Stand-in for lib.datasets.SequenceData: logs of constant payload over two machine sizes, feature
0 = payload / full scale + noise, features 1-2 carry no payload information.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from _fakes import FakeSequences
from torch import nn

from lib import importance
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


# --- Table 3.1 and the stage's summaries ---------------------------------------------------------

CORR_FEATURES = ["positive_pressure_pa", "tilt_angle_rad", "roll_angle_rad"]


def test_correlation_over_regular_logs_in_thesis_keys(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    rows = []
    for k, payload_kg in enumerate([0.0, 1000.0, 2000.0, 3000.0, 99_999.0]):
        n = 50
        table = pd.DataFrame(
            {
                "positive_pressure_pa": payload_kg + 100.0 * rng.standard_normal(n),
                "tilt_angle_rad": -payload_kg / 1000.0 + 2.0 * rng.standard_normal(n),
                "roll_angle_rad": rng.standard_normal(n),
            }
        )
        table.loc[3, "roll_angle_rad"] = np.nan  # dropped sample
        table.to_parquet(tmp_path / f"log{k}.parquet")
        rows.append(
            {"path": f"log{k}.parquet", "weighbridge_payload_kg": payload_kg, "calibration": k == 4}
        )
    logs = pd.DataFrame(rows)
    samples = importance.payload_samples(logs, tmp_path, CORR_FEATURES)
    assert len(samples) == 4 * 49  # calibration log and NaN rows left out
    assert set(samples.payload_mass) == {0.0, 1000.0, 2000.0, 3000.0}
    correlation = importance.payload_correlation(samples)
    assert list(correlation.index) == [
        "positive_pressure",
        "tilt_angle",
        "roll_angle",
        "payload_mass",
    ]
    assert correlation["payload_mass"] == 1.0
    assert correlation["positive_pressure"] == pytest.approx(
        np.corrcoef(samples.positive_pressure_pa, samples.payload_mass)[0, 1]
    )
    table = importance.correlation_table(correlation)
    assert list(table.index) == ["payload_mass", "positive_pressure", "tilt_angle", "roll_angle"]
    assert table.loc["tilt_angle", "label"] == "Tilt angle"
    assert table.loc["positive_pressure", "thesis"] == 0.6
    assert table.loc["roll_angle", "difference"] == pytest.approx(
        correlation["roll_angle"] - (-0.027)
    )


def per_model_rows(rows: list[tuple[int, str, float, float, float]]) -> pd.DataFrame:
    """(train_seed, feature, increase_kg_mean, increase_kg_std, increase_pct_mean) rows."""
    cols = ["train_seed", "feature", "increase_kg_mean", "increase_kg_std", "increase_pct_mean"]
    return pd.DataFrame(rows, columns=cols).assign(baseline_mae_kg=lambda t: 100.0 + t.train_seed)


def test_summarize_seeds_combines_both_spreads_and_flags() -> None:
    per_model = per_model_rows(
        [
            (0, "pitch_acceleration_rad_s2", 0.2, 0.1, 0.2),
            (0, "positive_pressure_pa", 50.0, 3.0, 50.0),
            (0, "roll_angle_rad", 2.0, 1.0, 2.0),
            (1, "pitch_acceleration_rad_s2", 0.4, 0.3, 0.4),
            (1, "positive_pressure_pa", 70.0, 5.0, 70.0),
            (1, "roll_angle_rad", -2.0, 1.0, -2.0),
        ]
    )
    summary = importance.summarize_seeds(per_model)
    assert list(summary.index) == [
        "positive_pressure_pa",
        "pitch_acceleration_rad_s2",
        "roll_angle_rad",
    ]
    row = summary.loc["positive_pressure_pa"]
    assert row.increase_kg == 60.0 and row.within_std == 4.0 and row.increase_pct == 60.0
    assert row.between_models_std == pytest.approx(np.std([50.0, 70.0], ddof=1))
    assert row.std_kg == pytest.approx(np.hypot(4.0, np.std([50.0, 70.0], ddof=1)))
    assert summary.dispensable.to_dict() == {
        "positive_pressure_pa": False,
        "pitch_acceleration_rad_s2": True,
        "roll_angle_rad": True,
    }
    assert summary.stable.to_dict() == {
        "positive_pressure_pa": True,
        "pitch_acceleration_rad_s2": True,  # 0.3 ± 0.14
        "roll_angle_rad": False,  # 0 ± 2.8
    }
    keep, drop = importance.recommendation(summary, ["roll_angle_rad", "positive_pressure_pa",
                                                     "pitch_acceleration_rad_s2"])  # fmt: skip
    assert drop == ["pitch_acceleration_rad_s2"]
    assert keep == ["roll_angle_rad", "positive_pressure_pa"]
    metrics = importance.shuffling_metrics(summary)
    assert list(metrics) == ["positive_pressure", "pitch_acceleration", "roll_angle"]
    assert metrics["positive_pressure"] == {
        "increase_kg": 60.0,
        "std_kg": pytest.approx(row.std_kg),
        "increase_pct": 60.0,
    }


def test_one_network_falls_back_to_the_within_network_spread() -> None:
    per_model = per_model_rows([(0, "roll_angle_rad", 2.0, 1.0, 0.5)])
    summary = importance.summarize_seeds(per_model)
    assert np.isnan(summary.loc["roll_angle_rad", "between_models_std"])
    assert summary.loc["roll_angle_rad", "std_kg"] == 1.0
    assert summary.loc["roll_angle_rad", "stable"] and summary.loc["roll_angle_rad", "dispensable"]


def test_shuffle_over_seeds_is_the_seeded_train_then_shuffle_loop() -> None:
    train, val = FakeSequences(6, 40, 10, seed=1), FakeSequences(4, 30, 10, seed=2)
    test = FakeSequences(4, 30, 10, seed=3)
    fit = {"epochs": 1, "batch_size": 64, "lr": 1e-3, "patience": 1, "max_train_windows": 100}
    runs = importance.shuffle_over_seeds(
        train, val, test, [4, 5], **fit, n_repeats=1, shuffle_seeds=[0]
    )
    expected = []
    for seed in (4, 5):
        seed_everything(seed)
        model = ReferenceLSTM(3)
        train_regressor(model, train, val, seed=seed, progress=None, **fit)
        expected.append(shuffle_importance(model, test, n_repeats=1, seeds=[0]))
    assert runs.per_model.train_seed.tolist() == [4] * 3 + [5] * 3
    pd.testing.assert_frame_equal(
        runs.per_model[COLUMNS], pd.concat(expected, ignore_index=True)[COLUMNS]
    )
    baselines = [e.attrs["baseline_mae_kg"] for e in expected]
    assert runs.per_model.baseline_mae_kg.tolist() == [baselines[0]] * 3 + [baselines[1]] * 3
    assert runs.baseline_mae_kg == pytest.approx(np.mean(baselines))
    assert len(runs.results) == 2 and isinstance(runs.model, ReferenceLSTM)
    assert runs.best_val_mae_kg == pytest.approx(np.mean([r.best_val_mae_kg for r in runs.results]))
    with pytest.raises(ValueError, match="training seed"):
        importance.shuffle_over_seeds(train, val, test, [], **fit, n_repeats=1, shuffle_seeds=[0])
