"""The learned baseline every deep estimator stands beside: gradient-boosted trees on window
summaries.

A deep sequence model earns its cost only if it beats a model that sees the same windows
without their order. ``window_summaries`` reduces each window to per-feature statistics (last
sample, mean, min, max, standard deviation, last minus first); a scikit-learn
``HistGradientBoostingRegressor`` (absolute-error loss, like the MAE it is judged by) learns the
payload from them. Its few options are chosen on the validation logs, never on test.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from sklearn.ensemble import HistGradientBoostingRegressor

from lib.datasets import SequenceData, subsample_windows
from lib.metrics import mae_kg

SUMMARIES = ("last", "mean", "min", "max", "std", "delta")
"""Per-feature statistics of a window (``delta``: last minus first sample)."""

DEFAULT_GRID: tuple[dict[str, float | int], ...] = (
    {"max_iter": 300, "learning_rate": 0.1, "max_leaf_nodes": 31},
    {"max_iter": 600, "learning_rate": 0.05, "max_leaf_nodes": 63},
)
"""Candidate options, picked by validation MAE (two fits: cheap, and enough to show the choice)."""

MAX_TRAIN_WINDOWS: int | None = None
"""Training windows the trees see by default: all of them. A seeded subset (e.g. 25 000 of the
L120H's 56 000) halves the fit but weakened the baseline by 26 kg on test view (i): a baseline
is not where to save time."""

_CHUNK = 20_000  # windows summarized per block: bounds the (k, length, features) copy to ~35 MB


def summary_names(feature_names: Sequence[str]) -> list[str]:
    """Column names of ``window_summaries``: ``<feature>.<statistic>``."""
    return [f"{f}.{s}" for s in SUMMARIES for f in feature_names]


def window_summaries(data: SequenceData) -> np.ndarray:
    """``(n_windows, len(SUMMARIES) * n_features)`` float32 summaries of every window of ``data``
    (in ``summary_names`` order), computed in blocks so memory stays bounded."""
    n = len(data)
    n_features = len(data.feature_names)
    out = np.empty((n, len(SUMMARIES) * n_features), dtype=np.float32)
    for lo in range(0, n, _CHUNK):
        idx = np.arange(lo, min(lo + _CHUNK, n))
        w = data.windows(idx).astype(np.float64)
        parts = [w[:, -1], w.mean(1), w.min(1), w.max(1), w.std(1), w[:, -1] - w[:, 0]]
        out[idx] = np.concatenate(parts, axis=1)
    return out


@dataclass
class TreesBaseline:
    """A fitted trees model, the option set it was fitted with and the validation MAE of each
    candidate (``choices``)."""

    model: HistGradientBoostingRegressor
    options: dict[str, float | int]
    choices: pd.DataFrame = field(repr=False)
    feature_names: list[str] = field(default_factory=list)

    def predict_kg(self, data: SequenceData) -> np.ndarray:
        """Payload estimate (kg) of every window of ``data`` (same features as training)."""
        if list(data.feature_names) != self.feature_names:
            raise ValueError(
                f"feature mismatch: trees fitted on {self.feature_names}, data has "
                f"{data.feature_names}"
            )
        return self.model.predict(window_summaries(data)).astype(np.float64)


def fit_trees(
    train: SequenceData,
    val: SequenceData,
    seed: int,
    grid: Sequence[dict[str, float | int]] = DEFAULT_GRID,
    max_train_windows: int | None = MAX_TRAIN_WINDOWS,
) -> TreesBaseline:
    """Fit one ``HistGradientBoostingRegressor`` per option set on the raw training windows'
    summaries (a seeded subset of at most ``max_train_windows``) and keep the one of lowest
    validation MAE (first on ties)."""
    if len(train) == 0 or len(val) == 0:
        raise ValueError("fit_trees needs training and validation windows")
    if list(train.feature_names) != list(val.feature_names):
        raise ValueError("fit_trees: training and validation features differ")
    if max_train_windows is not None and len(train) > max_train_windows:
        train = subsample_windows(train, max_train_windows / len(train), seed)
    x_train, y_train = window_summaries(train), train.window_targets_kg().astype(np.float64)
    x_val, y_val = window_summaries(val), val.window_targets_kg()
    rows, best, best_mae, best_options = [], None, np.inf, {}
    for options in grid:
        model = HistGradientBoostingRegressor(
            loss="absolute_error", early_stopping=False, random_state=seed, **options
        )
        model.fit(x_train, y_train)
        val_mae = mae_kg(y_val, model.predict(x_val))
        rows.append({**options, "val_mae_kg": val_mae})
        if val_mae < best_mae:
            best, best_mae, best_options = model, val_mae, dict(options)
    assert best is not None
    return TreesBaseline(best, best_options, pd.DataFrame(rows), list(train.feature_names))
