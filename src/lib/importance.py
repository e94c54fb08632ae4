"""Feature importance by shuffling one feature at a time in the test set (thesis 3.5.3, Fig 3.6).

The baseline is the model's MAE (kg) on the unshuffled test windows. For a feature j and a
permutation ``perm`` of the test windows, window i keeps all its other features and takes
feature j's whole time sequence from window ``perm[i]``: the within-window dynamics of the
feature survive, its link to window i's payload and other signals is broken.

How: test windows are materialized in batches with ``SequenceData.windows(idx)``; for each
permutation the donor windows ``windows(perm[idx])`` are materialized once per batch and their
column j is written into the batch for one feature at a time (then restored), so memory stays at
a few batches and each permutation costs one extra materialization, whatever the feature count.
Repeat r of seed s uses ``np.random.default_rng([s, r]).permutation``; every feature sees the
same permutations (common random numbers: features differ by their effect, not by their luck).

Stage 03 also lives here: Table 3.1 (each feature's Pearson r with payload mass over every
sample), the shuffling repeated over several trained reference networks, and its summary.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import torch
from torch import nn

from lib import thesis, verdicts
from lib.models import ReferenceLSTM
from lib.training import (
    PREDICT_BATCH_SIZE,
    TargetScale,
    TrainResult,
    _predict_unit,
    batch_indices,
    inference,
    resolve_device,
    seed_everything,
    train_regressor,
)

if TYPE_CHECKING:
    from lib.datasets import SequenceData

COLUMNS = [
    "feature",
    "mae_kg_mean",
    "mae_kg_std",
    "increase_kg_mean",
    "increase_kg_std",
    "increase_pct_mean",
    "n",
]


def shuffle_permutations(n_windows: int, n_repeats: int, seeds: Sequence[int]) -> np.ndarray:
    """The (len(seeds) * n_repeats, n_windows) window permutations used by shuffle_importance."""
    return np.stack(
        [
            np.random.default_rng([int(seed), repeat]).permutation(n_windows)
            for seed in seeds
            for repeat in range(n_repeats)
        ]
    )


def _abs_err_sum_kg(
    model: nn.Module, x: np.ndarray, fs_kg: np.ndarray, y_kg: np.ndarray, device: torch.device
) -> float:
    pred_kg = _predict_unit(model, x, device).double().cpu().numpy() * fs_kg
    return float(np.abs(pred_kg - y_kg).sum())


def _std(values: np.ndarray) -> np.ndarray:
    """Std over permutations (axis 0), ddof=1; NaN with a single permutation."""
    if values.shape[0] < 2:
        return np.full(values.shape[1:], np.nan)
    return values.std(axis=0, ddof=1)


def shuffle_importance(
    model: nn.Module,
    test: SequenceData,
    n_repeats: int,
    seeds: Sequence[int],
    batch_size: int = PREDICT_BATCH_SIZE,
    device: torch.device | str | None = None,
) -> pd.DataFrame:
    """MAE (kg) with each feature shuffled across test windows, vs the unshuffled baseline.

    One row per feature (in ``test.feature_names`` order); stds use ddof=1 (NaN when n == 1).
    ``df.attrs["baseline_mae_kg"]`` holds the baseline.
    """
    if n_repeats < 1 or len(seeds) < 1:
        raise ValueError("need n_repeats >= 1 and at least one seed")
    n = len(test)
    if n < 2:
        raise ValueError("shuffling needs at least two test windows")
    device = resolve_device(model, device)
    model.to(device)
    perms = shuffle_permutations(n, n_repeats, seeds)
    names = list(test.feature_names)
    n_features = len(names)
    full_scale_kg = TargetScale.of(test).full_scale_kg
    truth_kg = np.asarray(test.window_targets_kg(), dtype=np.float64)

    base_err_sum = 0.0
    err_sum = np.zeros((len(perms), n_features))  # sum of |error| kg, per permutation x feature
    with inference(model):
        for idx in batch_indices(n, batch_size):
            fs_kg, y_kg = full_scale_kg[idx], truth_kg[idx]
            x = np.array(test.windows(idx), dtype=np.float32)  # own copy, edited below
            base_err_sum += _abs_err_sum_kg(model, x, fs_kg, y_kg, device)
            for p, perm in enumerate(perms):
                donor = test.windows(perm[idx])
                for j in range(n_features):
                    original = x[:, :, j].copy()
                    x[:, :, j] = donor[:, :, j]
                    err_sum[p, j] += _abs_err_sum_kg(model, x, fs_kg, y_kg, device)
                    x[:, :, j] = original

    baseline = base_err_sum / n
    mae = err_sum / n  # (n_perms, n_features)
    increase = mae - baseline
    df = pd.DataFrame(
        {
            "feature": names,
            "mae_kg_mean": mae.mean(axis=0),
            "mae_kg_std": _std(mae),
            "increase_kg_mean": increase.mean(axis=0),
            "increase_kg_std": _std(increase),
            "increase_pct_mean": 100.0 * increase.mean(axis=0) / baseline
            if baseline > 0
            else np.nan,
            "n": len(perms),
        },
        columns=COLUMNS,
    )
    df.attrs["baseline_mae_kg"] = float(baseline)
    return df


# --- Table 3.1: correlation with payload mass -------------------------------------------------

PAYLOAD = "payload_mass"  # the weighbridge label's column and row in Table 3.1


def payload_samples(logs: pd.DataFrame, decoded_dir: Path, features: Sequence[str]) -> pd.DataFrame:
    """Every sample of the regular (non-calibration) logs with its log's weighbridge payload as
    ``payload_mass``; samples with any NaN feature are dropped."""
    regular = logs[~logs.calibration]
    return pd.concat(
        [
            pd.read_parquet(Path(decoded_dir) / row.path, columns=list(features)).assign(
                payload_mass=row.weighbridge_payload_kg
            )
            for row in regular.itertuples()
        ],
        ignore_index=True,
    ).dropna()


def payload_correlation(samples: pd.DataFrame) -> pd.Series:
    """Pearson r of every column with ``payload_mass``, indexed by the thesis's feature keys."""
    correlation = samples.corr(method="pearson")[PAYLOAD]
    return correlation.rename(index=lambda f: f if f == PAYLOAD else thesis.thesis_key(f))


def correlation_table(correlation: pd.Series) -> pd.DataFrame:
    """Table 3.1 side by side with this study's r (thesis labels), strongest |r| first."""
    table = thesis.side_by_side(thesis.THESIS_TABLE_3_1, correlation.to_dict())
    table["label"] = [thesis.THESIS_FEATURE_NAMES[k] for k in table.index]
    return table.reindex(correlation.abs().sort_values(ascending=False).index)


# --- Figure 3.6 over several trained networks -------------------------------------------------


@dataclass(frozen=True)
class SeedRuns:
    """Shuffling importance of one reference network per training seed."""

    per_model: pd.DataFrame  # shuffle_importance rows of every network + train_seed, baseline
    results: list[TrainResult]  # one per training seed, in order
    model: nn.Module  # the last network trained (for its parameter count)

    @property
    def baseline_mae_kg(self) -> float:
        """Unshuffled test MAE (kg), mean over the networks."""
        return float(self.per_model.baseline_mae_kg.mean())

    @property
    def best_val_mae_kg(self) -> float:
        """Best validation MAE (kg), mean over the networks."""
        return float(np.mean([r.best_val_mae_kg for r in self.results]))

    @property
    def sequences_per_s(self) -> float:
        """Training throughput, mean over the networks (wall-clock: varies run to run)."""
        return float(np.mean([r.sequences_per_s for r in self.results]))


def shuffle_over_seeds(
    train: SequenceData,
    val: SequenceData,
    test: SequenceData,
    train_seeds: Sequence[int],
    *,
    epochs: int,
    batch_size: int,
    lr: float,
    patience: int,
    max_train_windows: int | None,
    n_repeats: int,
    shuffle_seeds: Sequence[int],
) -> SeedRuns:
    """Train the thesis's reference network (its [7]) once per training seed and shuffle each
    feature of ``test`` through it: the seed-to-seed spread shows which effects are real."""
    tables, results = [], []
    model: nn.Module | None = None
    for train_seed in train_seeds:
        seed_everything(train_seed)  # before building: the seed fixes the initial weights
        model = ReferenceLSTM(len(train.feature_names))
        result = train_regressor(
            model,
            train,
            val,
            epochs=epochs,
            batch_size=batch_size,
            lr=lr,
            patience=patience,
            seed=train_seed,
            max_train_windows=max_train_windows,
        )
        results.append(result)
        table = shuffle_importance(model, test, n_repeats=n_repeats, seeds=shuffle_seeds)
        table["train_seed"] = train_seed
        table["baseline_mae_kg"] = table.attrs["baseline_mae_kg"]
        tables.append(table)
    if model is None:
        raise ValueError("need at least one training seed")
    return SeedRuns(pd.concat(tables, ignore_index=True), results, model)


def summarize_seeds(per_model: pd.DataFrame) -> pd.DataFrame:
    """Per feature, largest mean MAE increase first: ``increase_kg`` (mean over networks),
    ``between_models_std``, ``within_std`` (mean over networks of the std over permutations),
    ``increase_pct`` of the baseline, ``std_kg`` (both spreads combined) and the verdict flags
    ``dispensable`` / ``stable`` of ``lib.verdicts.negligible_shuffling``."""
    summary = per_model.groupby("feature", sort=False).agg(
        increase_kg=("increase_kg_mean", "mean"),
        between_models_std=("increase_kg_mean", "std"),
        within_std=("increase_kg_std", "mean"),
        increase_pct=("increase_pct_mean", "mean"),
    )
    summary["std_kg"] = np.sqrt(
        summary.within_std.fillna(0) ** 2 + summary.between_models_std.fillna(0) ** 2
    )
    summary = summary.sort_values("increase_kg", ascending=False)
    flags = verdicts.negligible_shuffling(summary)
    summary["dispensable"] = flags.dispensable
    summary["stable"] = flags.stable
    return summary


def recommendation(summary: pd.DataFrame, features: Sequence[str]) -> tuple[list[str], list[str]]:
    """(keep, drop) for ``params.yaml`` -> ``features``: drop the features both dispensable and
    stable (``summarize_seeds``; largest increase first), keep the rest in ``features`` order."""
    drop = summary.index[summary.dispensable & summary.stable].tolist()
    return [f for f in features if f not in drop], drop


def shuffling_metrics(summary: pd.DataFrame) -> dict[str, dict[str, float]]:
    """The stage's ``shuffling`` metrics per thesis feature key, in the summary's order."""
    return {
        thesis.thesis_key(f): {
            "increase_kg": float(r.increase_kg),
            "std_kg": float(r.std_kg),
            "increase_pct": float(r.increase_pct),
        }
        for f, r in summary.iterrows()
    }
