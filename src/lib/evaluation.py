"""Scoring estimators on the test views, under the window policy, side by side.

Two test views (``lib.splits``): ``random``, the thesis's random split by log, whose payload
levels also occur in training; ``held_out_loadings``, logs whose payload levels never occur in
training or validation (a new loading, as in the field). Every estimator - a deep model, the
mechanical model, the trees baseline - is a function from unscaled windows to kg and is scored
on the very same windows: all of them (the thesis's reference), the weighable ones, and the
windows before the first weighing apart (``lib.window_policy``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import torch
from torch import nn

from lib import metrics, targets, training
from lib.datasets import SequenceData, WindowScaler
from lib.mechanics import FEATURE_NAME
from lib.window_policy import WindowClasses

VIEWS = ("random", "held_out_loadings")
HEADLINE = ("mae_kg", "rer1_pct", "mape_max_pct", "mape_pct")
Estimator = Callable[[SequenceData], np.ndarray]


@dataclass(frozen=True)
class TestView:
    """One test view: its unscaled windows, their window classes and the machine's full scale."""

    __test__ = False  # not a pytest class

    name: str
    data: SequenceData
    classes: WindowClasses
    full_scale_kg: float

    def truth_kg(self) -> np.ndarray:
        """Weighbridge payload of every window."""
        return self.data.window_targets_kg().astype(np.float64)

    def composition(self) -> dict[str, int]:
        """Logs, distinct loadings and windows per class, for the split report."""
        logs = self.data.logs
        return {
            "logs": len(logs),
            "loadings": int(logs["weighbridge_payload_kg"].nunique()),
            "windows": len(self.data),
            **self.classes.counts(),
        }


def _scores(truth: np.ndarray, pred: np.ndarray, mask: np.ndarray, fs: float) -> dict | None:
    if not mask.any():
        return None
    return metrics.regression_metrics(truth[mask], pred[mask], fs)


def score_view(view: TestView, pred_kg: np.ndarray) -> dict[str, object]:
    """The thesis's metrics on all windows of ``view``, plus ``weighable`` and
    ``before_first_weighing`` (None when that class is empty)."""
    pred = metrics.finite_1d("pred_kg", pred_kg)
    truth = view.truth_kg()
    if pred.shape != truth.shape:
        raise ValueError(f"{view.name}: {pred.size} estimates for {truth.size} windows")
    everything = np.ones(truth.size, dtype=bool)
    fs = view.full_scale_kg
    return {
        **(_scores(truth, pred, everything, fs) or {}),
        "weighable": _scores(truth, pred, view.classes.mask("weighable"), fs),
        "before_first_weighing": _scores(
            truth, pred, view.classes.mask("before_first_weighing"), fs
        ),
    }


@dataclass
class Scoreboard:
    """Scores of several estimators on the same views: ``scores[estimator][view]``."""

    views: dict[str, TestView]
    scores: dict[str, dict[str, dict[str, object]]] = field(default_factory=dict)
    predictions: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)

    def add(self, name: str, estimator: Estimator) -> dict[str, dict[str, object]]:
        """Score ``estimator`` on every view (and keep its estimates)."""
        preds = {v: np.asarray(estimator(w.data), dtype=np.float64) for v, w in self.views.items()}
        self.predictions[name] = preds
        self.scores[name] = {v: score_view(self.views[v], p) for v, p in preds.items()}
        return self.scores[name]

    def table(self, subset: str | None = None) -> pd.DataFrame:
        """One row per (estimator, view): the headline metrics on all windows, or on ``subset``
        (``weighable`` / ``before_first_weighing``)."""
        rows = {}
        for name, by_view in self.scores.items():
            for view, s in by_view.items():
                part = s if subset is None else s.get(subset)
                if part:
                    rows[(name, view)] = {k: part[k] for k in (*HEADLINE, "n")}
        index = pd.MultiIndex.from_tuples(list(rows), names=["estimator", "view"])
        return pd.DataFrame(list(rows.values()), index=index, columns=[*HEADLINE, "n"])

    def beats(self, first: str, second: str, view: str, key: str = "mae_kg") -> bool:
        """Whether ``first`` has a lower ``key`` than ``second`` on ``view``."""
        return float(self.scores[first][view][key]) < float(self.scores[second][view][key])


def mechanical_estimator(data: SequenceData) -> np.ndarray:
    """The mechanical model's filtered estimate (stage 04) at each window's last sample."""
    if FEATURE_NAME not in data.feature_names:
        raise ValueError(f"the data lack the mechanical feature {FEATURE_NAME!r}")
    column = data.feature_names.index(FEATURE_NAME)
    return data.features[data.starts + data.length - 1, column].astype(np.float64)


def deep_estimator(
    model: nn.Module,
    scaler: WindowScaler,
    target: str = "absolute",
    device: torch.device | str | None = None,
) -> Estimator:
    """A trained network as an estimator of unscaled windows: scale, predict, and add back
    what its ``target`` left out (``lib.targets``)."""

    def estimate(data: SequenceData) -> np.ndarray:
        pred = training.predict_kg(model, scaler.transform(data), device=device)
        return np.asarray(pred, dtype=np.float64) + targets.offset_kg(data, target)

    return estimate


def view_metrics(scores: Mapping[str, Mapping[str, object]]) -> dict[str, dict[str, object]]:
    """``scores[view]`` as the stage metrics' ``test_views`` entry (floats, None kept)."""
    return {v: metrics.json_ready(dict(s)) for v, s in scores.items()}


def comparison_markdown(board: Scoreboard, deep: str) -> str:
    """One sentence per view: ``deep``'s MAE and 1%RER beside every other estimator's, and
    whether it beats each on MAE (what a reader must know before reading the thesis tables)."""
    sentences = []
    for view in board.views:
        ours = board.scores[deep][view]
        parts = []
        for name, by_view in board.scores.items():
            if name == deep:
                continue
            other = by_view[view]
            word = "beats" if board.beats(deep, name, view) else "**loses to**"
            parts.append(f"{word} {name} ({other['mae_kg']:.0f} kg, {other['rer1_pct']:.1f} %)")
        sentences.append(
            f"On *{view}* ({board.views[view].composition()['logs']} logs) it reaches "
            f"{ours['mae_kg']:.0f} kg and 1%RER {ours['rer1_pct']:.1f} %: " + "; ".join(parts) + "."
        )
    return " ".join(sentences)
