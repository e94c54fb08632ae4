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
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import torch
from torch import nn

from lib.training import (
    PREDICT_BATCH_SIZE,
    TargetScale,
    _predict_unit,
    batch_indices,
    inference,
    resolve_device,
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
