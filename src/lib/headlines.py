"""Each stage's headline: the few numbers of its results that DVC shows as its metrics.

A stage's notebook hands everything it found to ``lib.stage.write_metrics``, which writes it
whole to ``reports/results/<stage>.json`` (what the report reads) and only the numbers named
here to ``reports/metrics/<stage>.json``, so ``dvc metrics show``/``dvc exp show`` stay
readable. A key is dotted (``test_views.random.mae_kg``); a ``*`` part stands for every key at
that level (``raise_time_s.*``: one number per machine, whatever the fleet). Keys name only
results every profile and every data set produce (no machine names, no values that may be
undefined such as ``mape_pct`` or an AUC), because a listed key that is missing or not a
number stops the stage: a headline never loses a number silently.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from lib.stage import StageError

_ERRORS = ("mae_kg", "rer1_pct", "mape_max_pct")  # the thesis's three figures of merit
_VIEWS = ("random", "held_out_loadings")  # lib.splits's two test views


def _per_view(prefix: str) -> tuple[str, ...]:
    return tuple(f"{prefix}.{view}.{m}" for view in _VIEWS for m in _ERRORS)


_BOTH_VIEWS_AND_BASELINES = (
    *_per_view("test_views"),
    *_per_view("baselines.mechanical"),
    *_per_view("baselines.trees"),
)

HEADLINES: dict[str, tuple[str, ...]] = {
    "simulate": (
        "logs",
        "hours",
        "frames",
        "planned_vs_delivered_travel.*",
        "raise_time_s.*",
        "hold_hysteresis_pct.*",
        "bss_cycles_with_friction.*",
        "lowering_time_span_s.*",
        "lift_segmentation.all.f1_pct",  # one number: the headline holds 40 at most
    ),
    "decode": (
        "logs",
        "hours",
        "samples",
        "frames",
        "frames_unaccounted",
        "gap_fraction",
        "bad_frames.*",
    ),
    "autocorrelation": ("peak_lag.*", "thesis_peak_lag"),
    "feature_importance": (
        "baseline_mae_kg",
        "correlation.positive_pressure",
        "shuffling.*.increase_pct",
    ),
    "mechanical": (
        "mae_kg",
        "rer1_pct",
        "mape_max_pct",
        "median_error_kg",
        "weighable_pct_mean",
        "n",
        "fleet.*.mae_kg",
        "per_lift_within_1pct_fs_pct",
        *(f"v2.{m}" for m in (*_ERRORS, "median_error_kg", "per_lift_within_1pct_fs_pct")),
    ),
    "specific": (*_BOTH_VIEWS_AND_BASELINES, "n_trials"),
    "transfer": (
        *_BOTH_VIEWS_AND_BASELINES,
        "scratch_all_payloads.mae_kg",
        "scratch_all_payloads.rer1_pct",
        "best.val_mae_kg",
    ),
    "classifiers": (
        *(f"{c}.{m}" for c in ("cnn", "ae", "tl_cnn") for m in ("fpr_pct", "accuracy_pct")),
        "reliable_test_pct",
        "majority_class_accuracy_pct",
        "gating.*.coverage_pct",
    ),
    "lifts": (
        *(
            f"per_lift.{e}.{m}"
            for e in ("mechanical", "specific", "finetuned", "residual")
            for m in ("within_1pct_fs_pct", "within_0_5pct_fs_pct", "mae_kg?")
        ),
        "per_lift.residual.worst_kg?",
        "per_lift.residual.n_lifts",
        *(f"truck.{e}.mae_kg?" for e in ("mechanical", "residual")),
        "residual.mae_kg",
        "residual.rer1_pct",
        "residual.mape_max_pct",
        "uncertainty.coverage_90_pct",
        "uncertainty.gate.coverage_pct",
        "uncertainty.gate.rer1_kept_pct?",  # absent when the gate keeps no window
        "streaming.p99_ms",
        "streaming.onnx_max_rel_diff",
    ),
    "universal": (
        "machines.*.two_lift.mae_kg",
        "machines.*.two_lift.per_lift_within_1pct_fs_pct?",  # None for a target without a lift
        "machines.*.mechanical.mae_kg",
        "goal.machines_meeting_per_lift_goal",
        "goal.machines_below_mechanical_mae",
    ),
    "report": ("figures",),
}
"""Per stage, the dotted keys of its headline (a stage not listed has an empty headline;
tests/test_pipeline.py checks that every dvc.yaml stage is listed). A key ending in ``?`` is
optional: where the results lack it or hold None (e.g. no lift weighed), it is left out."""


def _is_number(value: Any) -> bool:
    return (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(float(value))
    )


def _select(
    node: Any, parts: list[str], done: list[str], key: str, optional: bool = False
) -> list[tuple[list, Any]]:
    """Every ``(path, leaf)`` that ``parts`` reaches from ``node`` (``*`` matches any key); an
    ``optional`` key skips the branches that do not reach a leaf instead of failing."""
    if not parts:
        return [(done, node)]
    head, rest = parts[0], parts[1:]
    if not isinstance(node, Mapping):
        if optional:
            return []
        raise StageError(f"headline key {key!r}: {'.'.join(done) or 'results'} is not a mapping")
    names = list(node) if head == "*" else [head]
    if head != "*" and head not in node:
        if optional:
            return []
        raise StageError(f"headline key {key!r}: {'.'.join([*done, head])} is not in the results")
    if not names and not optional:
        raise StageError(f"headline key {key!r}: {'.'.join(done)} is empty")
    found = []
    for name in names:
        found.extend(_select(node[name], rest, [*done, str(name)], key, optional))
    return found


def headline(stage: str, results: Mapping[str, Any]) -> dict[str, Any]:
    """The nested dict of ``results``' numbers that ``HEADLINES[stage]`` names.

    A key that reaches nothing, or a leaf that is not a finite number, is a ``StageError``.
    """
    out: dict[str, Any] = {}
    for key in HEADLINES.get(stage, ()):
        optional = key.endswith("?")
        dotted = key.removesuffix("?")
        for path, value in _select(results, dotted.split("."), [], dotted, optional):
            if optional and value is None:
                continue
            if not _is_number(value):
                where = ".".join(path)
                raise StageError(f"headline key {dotted!r}: {where} is {value!r}, not a number")
            node = out
            for part in path[:-1]:
                node = node.setdefault(part, {})
            node[path[-1]] = value
    return out
