"""The study on one page: collect every stage's outputs and render ``reports/index.html``.

``collect`` reads what the stages left under ``reports/`` (results, timings, figures, stage
reports, findings); ``thesis_tables`` sets this study's numbers beside the thesis's Tables 3.1 and
4.1-4.4; ``scale_facts`` says at what scale the run worked and what its data-scaling studies show;
``run_facts`` records what produced the page (commit, working-tree changes, ``dvc.lock`` state);
``render_index`` writes a self-contained, offline HTML page of it all; ``check_links`` finds local
links of a page that point nowhere. A stage that has not run (no results file) is shown as "not
run", never an error, so the page can be built at any point of the pipeline.

Results: a stage's full results (numbers, texts, verdicts) are ``reports/results/<stage>.json``;
``reports/metrics/<stage>.json`` holds only its numeric headline. A tree written before results
moved out of the metrics has no results file: its metrics file is read instead (it then holds
everything).

Findings: a stage may judge thesis findings in its results (``"findings": {id: {"verdict",
"evidence"}}``). Every judgement is kept with its stage. When two stages judge one finding
differently, the finding's verdict is ``"conflicting"`` and both judgements are shown (listed in
``StudyResults.conflicts``): a report should show disagreement, not crash on it or hide one side.
Unknown finding ids and verdicts are errors (a typo would otherwise vanish silently).
"""

from __future__ import annotations

import hashlib
import html
import json
import math
import os
import re
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from html.parser import HTMLParser
from pathlib import Path
from typing import Any
from urllib.parse import quote, unquote, urlsplit

import numpy as np
import pandas as pd
import yaml

from lib import draws, lifts, paths
from lib.stage import STAGE_BUDGET_MIN, load_params
from lib.thesis import (
    THESIS_CITATION,
    THESIS_FEATURE_NAMES,
    THESIS_FINDINGS,
    THESIS_MACHINES,
    THESIS_SLIDING_WINDOW_STRIDE,
    THESIS_TABLE_3_1,
    THESIS_TABLE_4_1,
    THESIS_TABLE_4_2,
    THESIS_TABLE_4_3,
    THESIS_TABLE_4_4,
    Finding,
    finding,
)

# The pipeline's stages in order, with their notebook numbers (reports/NN_<stage>.html)
STAGES: Mapping[str, str] = {
    "simulate": "00",
    "decode": "01",
    "autocorrelation": "02",
    "feature_importance": "03",
    "mechanical": "04",
    "specific": "05",
    "transfer": "06",
    "classifiers": "07",
    "lifts": "08",
    "universal": "09",
    "report": "10",
}

SELF_STAGE = "report"  # the stage that renders this page
NOT_RUN = "not run"  # the stage has no results file (nor, in an older tree, a metrics file)
NOT_REPORTED = "not reported"  # the stage ran but its metrics lack this value
VERDICTS = ("reproduced", "partly reproduced", "not reproduced", "not tested")
CONFLICTING = "conflicting"  # two stages judged one finding differently
DRAW_DEPENDENT = "draw-dependent"  # another fleet draw (lib.draws) gave another verdict
FIGURE_SUFFIXES = (".png", ".svg", ".jpg", ".jpeg", ".gif", ".webp")

# Table 4.1-4.3 metric keys -> row labels
ERROR_METRICS: Mapping[str, str] = {
    "mae_kg": "MAE kg",
    "mape_pct": "MAPE %",
    "mape_max_pct": "MAPE_max %",
    "rer1_pct": "1%RER %",
}
# Table 4.4: classifier key -> row label prefix; metric key -> row label suffix
CLASSIFIERS: Mapping[str, str] = {"cnn": "CNN", "ae": "AE", "tl_cnn": "TL-CNN"}
CLASSIFIER_METRICS: Mapping[str, str] = {"fpr_pct": "FPR %", "accuracy_pct": "accuracy %"}

# Which stage produces each thesis table, and what the thesis table shows
TABLE_SOURCES: Mapping[str, tuple[str, str]] = {
    "Table 3.1": ("feature_importance", "Correlation of each sensor feature with the payload mass"),
    "Table 4.1": ("mechanical", "Mechanical model, L120H test set"),
    "Table 4.2": ("specific", "Deep-learning model trained for the L120H only, L120H test set"),
    "Table 4.3": (
        "transfer",
        "General model fine-tuned on the L120H (best configuration by validation), L120H test set",
    ),
    "Table 4.4": ("classifiers", "Reliability classifiers: false-positive rate and accuracy"),
}

DATA_SOURCE = (
    "Every number on this page comes from a simulated fleet: this project's physics-based "
    "simulator of eight wheel loaders sized after the thesis's Volvo models (L60H to L350H), "
    "writing raw CAN logs of weighing sessions. No real machine data is used."
)
PHYSICS_DOC = "docs/physics.md"  # the simulator's physical figures and their sources
# One sentence on what docs/physics.md rests on
PHYSICS_BASIS = (
    f"Its parameters come from {PHYSICS_DOC} in this repository, which rests on public sources and "
    "estimates, each marked by confidence (H: read in a public source, M: several sources agree "
    "or a close proxy, L: physically consistent estimate): tipping loads and rated payloads by "
    "the ISO 14397-1 convention, linkage, cylinder and mass estimates, boom-suspension "
    "accumulator gas-law figures, Stribeck seal and pin friction, hose losses, weighing patents "
    "and sensor datasheets; no Volvo datasheet values for cylinders or geometry were available, "
    "so the fleet is sized after the thesis's machines, not claimed to be them."
)


@dataclass(frozen=True)
class Judgement:
    """One stage's verdict on a thesis finding, with the evidence that stage computed."""

    stage: str
    verdict: str
    evidence: str


@dataclass(frozen=True)
class FindingResult:
    """A thesis finding with every stage's judgement and the verdict they add up to."""

    finding: Finding
    judgements: tuple[Judgement, ...] = ()
    other_draws: tuple[tuple[int, str], ...] = ()  # (seed, verdict) of each other fleet draw

    @property
    def this_draw(self) -> str:
        """``not tested`` if no stage judged it, the shared verdict, or ``conflicting``."""
        return draw_verdict([j.verdict for j in self.judgements])

    @property
    def verdict(self) -> str:
        """This draw's verdict, or ``draw-dependent`` when another fleet draw differs."""
        mine = self.this_draw
        if any(v != mine for _, v in self.other_draws):
            return DRAW_DEPENDENT
        return mine


def draw_verdict(stage_verdicts: Sequence[str]) -> str:
    """One draw's verdict on a finding from its stages': ``not tested`` if none, the shared
    verdict, or ``conflicting``."""
    verdicts = set(stage_verdicts)
    if not verdicts:
        return "not tested"
    return verdicts.pop() if len(verdicts) == 1 else CONFLICTING


@dataclass
class StudyResults:
    """What the stages left under ``reports/``; paths are relative to ``reports_dir``.

    ``metrics`` holds each stage's full results (its results file, or in an older tree its
    metrics file); ``result_files`` says which file each came from.
    """

    reports_dir: Path
    stages: list[str]
    metrics: dict[str, dict[str, Any]] = field(default_factory=dict)
    result_files: dict[str, str] = field(default_factory=dict)  # stage -> path under reports/
    timing: dict[str, float] = field(default_factory=dict)
    figures: dict[str, list[str]] = field(default_factory=dict)
    stage_reports: dict[str, str] = field(default_factory=dict)
    findings: dict[str, FindingResult] = field(default_factory=dict)
    draws: dict[int, dict[str, Any]] = field(default_factory=dict)  # seed -> draw.json
    params: dict[str, Any] = field(default_factory=dict)  # params.yaml when the run read it

    @property
    def conflicts(self) -> list[FindingResult]:
        """Findings that two stages judged differently."""
        return [f for f in self.findings.values() if f.verdict == CONFLICTING]

    def ran(self, stage: str) -> bool:
        """Whether ``stage`` has written its results."""
        return stage in self.metrics


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is not valid JSON: {error}") from None


results_file = paths.results_file  # reports/results/<stage>.json: a stage's full results


def stage_results_file(stage: str, root: Path) -> Path | None:
    """The file holding a stage's full results: its results file, else (a tree written before
    results moved out of the metrics) its metrics file; None when the stage wrote neither."""
    for path in (results_file(stage, root), paths.metrics_file(stage, root)):
        if path.is_file():
            return path
    return None


def _stage_names(reports: Path) -> list[str]:
    """The known stages in pipeline order, then any other stage found under reports/."""
    found: set[str] = set()
    for sub in (Path(paths.RESULTS).name, "metrics", "timing"):
        found.update(p.stem for p in (reports / sub).glob("*.json"))
    if (reports / "figures").is_dir():
        found.update(p.name for p in (reports / "figures").iterdir() if p.is_dir())
    return [*STAGES, *sorted(found - set(STAGES))]


def _stage_report(reports: Path, stage: str) -> str | None:
    """``NN_<stage>.html`` relative to reports/, if one exists."""
    preferred = reports / f"{STAGES.get(stage, '')}_{stage}.html"
    if stage in STAGES and preferred.is_file():
        return preferred.name
    matches = sorted(reports.glob(f"[0-9][0-9]_{stage}.html"))
    return matches[0].name if matches else None


def _judgements(stage: str, metrics: Mapping[str, Any]) -> list[tuple[str, Judgement]]:
    raw = metrics.get("findings", {}) or {}
    if not isinstance(raw, Mapping):
        raise ValueError(f"results of stage {stage!r}: 'findings' must be a mapping")
    result = []
    for finding_id, entry in raw.items():
        finding(finding_id)  # ValueError listing the known ids
        if not isinstance(entry, Mapping) or entry.get("verdict") not in VERDICTS:
            raise ValueError(
                f"stage {stage!r}, finding {finding_id!r}: verdict must be one of "
                f"{', '.join(VERDICTS)}; got {entry!r}"
            )
        evidence = str(entry.get("evidence", ""))
        result.append((finding_id, Judgement(stage, entry["verdict"], evidence)))
    return result


def collect(root: Path) -> StudyResults:
    """Read every stage's results, timing, figures, report and findings under ``root/reports``.

    Stages that have not run are simply absent from ``metrics``; findings no stage judged are
    ``not tested``; conflicting judgements are kept (see the module docstring).
    """
    reports = paths.reports_dir(Path(root))
    has_params = (Path(root) / "params.yaml").is_file()
    results = StudyResults(
        reports_dir=reports,
        stages=_stage_names(reports),
        params=load_params(Path(root)) if has_params else {},
    )
    judged: dict[str, list[Judgement]] = {}
    for stage in results.stages:
        source = stage_results_file(stage, root)
        if source is not None:
            metrics = _read_json(source)
            if not isinstance(metrics, dict):
                raise ValueError(f"{source} must hold a JSON object")
            results.metrics[stage] = metrics
            results.result_files[stage] = source.relative_to(reports).as_posix()
            for finding_id, judgement in _judgements(stage, metrics):
                judged.setdefault(finding_id, []).append(judgement)
        timing_file = paths.timing_file(stage, root)
        if timing_file.is_file():
            wall_s = _read_json(timing_file).get("wall_s")
            if isinstance(wall_s, int | float):
                results.timing[stage] = float(wall_s)
        figure_dir = paths.figures_dir(stage, root)
        if figure_dir.is_dir():
            results.figures[stage] = sorted(
                p.relative_to(reports).as_posix()
                for p in figure_dir.rglob("*")
                if p.is_file() and p.suffix.lower() in FIGURE_SUFFIXES
            )
        report = _stage_report(reports, stage)
        if report is not None:
            results.stage_reports[stage] = report
    other = draws.load_draws(root)
    own_seed = results.params.get("seed") if has_params else None
    other = {seed: d for seed, d in other.items() if seed != own_seed}
    # each draw's code fingerprint, recomputed from its commit where it can be
    results.draws = {
        seed: {**d["draw"], "code": draws.draw_code(root, d["draw"])} for seed, d in other.items()
    }
    code = draws.code_fingerprint(root) if has_params else None
    # only a draw of this very code and profile can contradict this run's verdicts
    by_draw = {
        seed: draws.verdicts_of(d["metrics"])
        for seed, d in other.items()
        if results.draws[seed]["code"] == code
    }
    results.findings = {
        f.id: FindingResult(
            f,
            tuple(judged.get(f.id, ())),
            tuple(
                (seed, draw_verdict(list(v.get(f.id, {}).values())))
                for seed, v in sorted(by_draw.items())
            ),
        )
        for f in THESIS_FINDINGS
    }
    return results


def _value(results: StudyResults, stage: str, *keys: str) -> float | str:
    """A number from a stage's results, ``not run`` or ``not reported``."""
    if not results.ran(stage):
        return NOT_RUN
    node: Any = results.metrics[stage]
    for key in keys:
        if not isinstance(node, Mapping) or key not in node:
            return NOT_REPORTED
        node = node[key]
    if isinstance(node, bool) or not isinstance(node, int | float):
        return NOT_REPORTED
    return float(node)


def _comparison(rows: Sequence[tuple[str, float, float | str]], index_name: str) -> pd.DataFrame:
    labels = [label for label, _, _ in rows]
    thesis = [value for _, value, _ in rows]
    ours = [value for _, _, value in rows]
    difference = [
        o - t if isinstance(o, float) else o  # the status string when ours is missing
        for t, o in zip(thesis, ours, strict=True)
    ]
    return pd.DataFrame(
        {"thesis": thesis, "this study": ours, "difference": difference},
        index=pd.Index(labels, name=index_name),
        dtype=object,
    )


def excluding(scores: Mapping[str, Any], subset: str) -> dict[str, float] | None:
    """The mean metrics of all windows but ``scores[subset]``'s (mae_kg, rer1_pct,
    mape_max_pct: means, so ``(n * all - n_sub * sub) / (n - n_sub)`` is exact; MAPE, which
    skips zero payloads, is not derivable and left out); all windows' when the subset is
    empty, None when it is every window."""
    part = scores.get(subset)
    if not part:
        return {k: float(scores[k]) for k in ("mae_kg", "rer1_pct", "mape_max_pct", "n")}
    n, n_sub = float(scores["n"]), float(part["n"])
    if n - n_sub <= 0:
        return None
    out = {
        k: (n * float(scores[k]) - n_sub * float(part[k])) / (n - n_sub)
        for k in ("mae_kg", "rer1_pct", "mape_max_pct")
    }
    return {**out, "n": n - n_sub}


def view_columns(metrics: Mapping[str, Any]) -> dict[str, dict[str, float]]:
    """Extra columns of Tables 4.2 / 4.3 from a stage's ``test_views``: view (i) after the first
    weighing and on weighable windows only, and view (ii), the held-out loadings."""
    views = metrics.get("test_views") or {}
    columns: dict[str, dict[str, float]] = {}
    random = views.get("random")
    if random:
        after = excluding(random, "before_first_weighing")
        if after:
            columns["view (i), after the first weighing"] = after
        if random.get("weighable"):
            columns["view (i), weighable windows"] = dict(random["weighable"])
    held = views.get("held_out_loadings")
    if held:
        columns["view (ii): held-out loadings"] = dict(held)
    return columns


def thesis_tables(results: StudyResults) -> dict[str, pd.DataFrame]:
    """The thesis's Tables 3.1 and 4.1-4.4 beside this study's values.

    Columns ``thesis``, ``this study``, ``difference`` (this study - thesis); values are floats,
    or ``not run`` / ``not reported`` where this study has none.
    """
    tables = {
        "Table 3.1": _comparison(
            [
                (
                    THESIS_FEATURE_NAMES[key],
                    float(r),
                    _value(results, "feature_importance", "correlation", key),
                )
                for key, r in THESIS_TABLE_3_1.items()
            ],
            "feature",
        )
    }
    for name, thesis, stage in (
        ("Table 4.1", THESIS_TABLE_4_1, "mechanical"),
        ("Table 4.2", THESIS_TABLE_4_2, "specific"),
        ("Table 4.3", THESIS_TABLE_4_3, "transfer"),
    ):
        tables[name] = _comparison(
            [
                (label, float(thesis[key]), _value(results, stage, key))
                for key, label in ERROR_METRICS.items()
            ],
            "metric",
        )
    for name, stage in (("Table 4.2", "specific"), ("Table 4.3", "transfer")):
        for label, column in view_columns(results.metrics.get(stage, {})).items():
            tables[name][label] = pd.Series(
                {ERROR_METRICS[k]: v for k, v in column.items() if k in ERROR_METRICS}
            )
    tables["Table 4.4"] = _comparison(
        [
            (
                f"{model_label} {metric_label}",
                float(THESIS_TABLE_4_4[model][metric]),
                _value(results, "classifiers", model, metric),
            )
            for model, model_label in CLASSIFIERS.items()
            for metric, metric_label in CLASSIFIER_METRICS.items()
        ],
        "metric",
    )
    return tables


BEYOND_STAGE = "lifts"  # the stage beyond the thesis the page's "Beyond the thesis" section shows
BEYOND_ESTIMATORS: Mapping[str, str] = {  # key in the lifts results -> row label
    "mechanical": "mechanical (04)",
    "specific": "specific (05)",
    "finetuned": "fine-tuned (06)",
    "thesis_architecture": "thesis architecture (08)",
    "residual": "physics-residual ensemble (08)",
}
PER_LIFT_COLUMNS: Mapping[str, str] = {
    "within_1pct_fs_pct": "lifts within ±1 % FS %",
    "within_0_5pct_fs_pct": "lifts within ±0.5 % FS %",
    "mae_kg": "MAE per lift kg",
    "worst_kg": "worst lift kg",
    "n_lifts": "lifts",
}


def beyond_tables(results: StudyResults) -> dict[str, pd.DataFrame]:
    """The lifts stage's tables for the page (empty when it has not run): per-lift weighing and
    truck totals per estimator, and the residual model, intervals and streaming engine beside
    the issue's goals."""
    if not results.ran(BEYOND_STAGE):
        return {}
    m = results.metrics[BEYOND_STAGE]
    per_lift = pd.DataFrame(
        {
            label: {
                col: _value(results, BEYOND_STAGE, "per_lift", key, k)
                for k, col in PER_LIFT_COLUMNS.items()
            }
            | {"truck total MAE kg": _value(results, BEYOND_STAGE, "truck", key, "mae_kg")}
            for key, label in BEYOND_ESTIMATORS.items()
        }
    ).T
    per_lift.index.name = "estimator"

    def row(what: str, keys: Sequence[str], target: str) -> tuple[str, float | str, str]:
        return what, _value(results, BEYOND_STAGE, *keys), target

    goal = lifts.GOALS  # the goals (lib.lifts), not thesis numbers
    lo, hi = goal["coverage_90_pct"]
    rows = [
        row(
            "lifts within ±1 % FS, residual model %",
            ("per_lift", "residual", "within_1pct_fs_pct"),
            f">= {goal['per_lift_within_1pct_fs_pct']:g}",
        ),
        row("per-window MAE, residual ensemble kg", ("residual", "mae_kg"), ""),
        row(
            "one network's MAE, residual / thesis architecture",
            ("residual", "ratio_to_thesis_architecture"),
            f"<= {goal['residual_to_thesis_mae_ratio']:g}",
        ),
        row(
            "nominal 90 % interval: coverage %",
            ("uncertainty", "coverage_90_pct"),
            f"{lo:g}-{hi:g}",
        ),
        row("interval gate: windows kept %", ("uncertainty", "gate", "coverage_pct"), ""),
        row("interval gate: 1%RER of kept windows %", ("uncertainty", "gate", "rer1_kept_pct"), ""),
        row(
            "streaming: p99 latency per sample, onnxruntime ms",
            ("streaming", "p99_ms"),
            f"<= {goal['p99_latency_ms']:g}",
        ),
        row(
            "ONNX vs torch: max relative difference", ("streaming", "onnx_max_rel_diff"), "<= 1e-4"
        ),
    ]
    worse = m.get("residual", {}).get("scenarios_worse_than_mechanical")
    summary = pd.DataFrame(rows, columns=["quantity", "this study", "goal"]).set_index("quantity")
    if isinstance(worse, list):
        summary.loc["scenarios where the residual model's window MAE exceeds its base's"] = [
            ", ".join(worse) or "none",
            "none",
        ]
    return {
        "Per-lift weighing and truck totals, L120H test logs": per_lift,
        "The deployable estimator": summary,
    }


def _beyond_html(results: StudyResults, out_dir: Path) -> str:
    """The "Beyond the thesis" section's body."""
    tables = beyond_tables(results)
    if not tables:
        return f"<p>Stage {BEYOND_STAGE}: {NOT_RUN}.</p>"
    report = results.stage_reports.get(BEYOND_STAGE)
    where = (
        f'<a href="{_href(out_dir, results.reports_dir / report)}">{_e(report)}</a>'
        if report
        else _e(f"stage {BEYOND_STAGE}: no report")
    )
    parts = [
        "<p>Questions the thesis left open, answered on the same L120H test logs: per-lift "
        "weighing as a loader scale reports it, a network that corrects the torque balance "
        "instead of replacing it, predictive intervals in place of a classifier gate, and a "
        f"streaming estimator. Stage report: {where}.</p>"
    ]
    for name, frame in tables.items():
        parts.append(f"<h3>{_e(name)}</h3>{_table_html(frame)}")
    return "".join(parts)


UNIVERSAL_STAGE = "universal"  # leave one machine out (09): the universal claim, tested
_LIFT_SHARE = "per_lift_within_1pct_fs_pct"
UNIVERSAL_COLUMNS: Mapping[tuple[str, str], str] = {  # (budget, key) -> column of the table
    ("two_lift", "mae_kg"): "two lifts: MAE kg",
    ("two_lift", _LIFT_SHARE): "two lifts: lifts within ±1 % FS %",
    ("mechanical", "mae_kg"): "mechanical (04): MAE kg",
    ("mechanical", _LIFT_SHARE): "mechanical (04): lifts within ±1 % FS %",
    ("all", "mae_kg"): "all logs, fine-tuned: MAE kg",
    ("scratch", "mae_kg"): "from scratch: MAE kg",
}


def universal_table(results: StudyResults) -> pd.DataFrame | None:
    """The leave-one-machine-out stage's eight-row table (one row per machine, smallest
    first): the two-lift model beside its mechanical model, the all-logs ceiling and the
    from-scratch model (model points: mean over seeds); None when the stage has not run."""
    if not results.ran(UNIVERSAL_STAGE):
        return None
    machines = results.metrics[UNIVERSAL_STAGE].get("machines", {})
    rows = {}
    for name in machines:
        row = {"full scale kg": _value(results, UNIVERSAL_STAGE, "machines", name, "full_scale_kg")}
        for (budget, key), column in UNIVERSAL_COLUMNS.items():
            row[column] = _value(results, UNIVERSAL_STAGE, "machines", name, budget, key)
        rows[name] = row
    table = pd.DataFrame.from_dict(rows, orient="index")
    table.index.name = "target machine"
    size = pd.to_numeric(table["full scale kg"], errors="coerce")
    return table.loc[size.sort_values(kind="stable").index]


def universal_sentence(results: StudyResults) -> str:
    """Where the universal model holds and where it does not, from the stage's goal entry."""
    if not results.ran(UNIVERSAL_STAGE):
        return f"Stage {UNIVERSAL_STAGE}: {NOT_RUN}."
    goal = results.metrics[UNIVERSAL_STAGE].get("goal", {})
    per = goal.get("per_machine", {})
    if not per:
        return f"Stage {UNIVERSAL_STAGE}: {NOT_REPORTED}."
    per = {m: per[m] for m in _by_size(results, list(per))}
    holds = [m for m, v in per.items() if v.get("window_mae_below_mechanical")]
    lifts_ok = [m for m, v in per.items() if v.get("lifts_within_1pct_on_95pct")]
    share = goal.get("per_lift_within_1pct_fs_goal_pct", 95)
    below = ", ".join(holds) if holds else "no machine"
    not_below = ", ".join(m for m in per if m not in holds) or "none"
    return (
        f"With two calibration lifts only, the general model of the other machines has a lower "
        f"window MAE than the target's own mechanical model on {len(holds)} of {len(per)} "
        f"machines ({below}; not on {not_below}), and weighs at least {share:g} % of the "
        f"test lifts within ±1 % of full scale on {len(lifts_ok)} of {len(per)}"
        + (f" ({', '.join(lifts_ok)})" if lifts_ok else "")
        + _per_lift_clause(results, list(per))
        + ". The issue's goal (both on every machine) is "
        + ("met." if goal.get("met") else "not met.")
    )


def _by_size(results: StudyResults, machines: list[str]) -> list[str]:
    """Machine names smallest full scale first (names without a size last, in their order)."""

    def size(name: str) -> float:
        value = _value(results, UNIVERSAL_STAGE, "machines", name, "full_scale_kg")
        return value if isinstance(value, float) else float("inf")

    return sorted(machines, key=size)


def _per_lift_clause(results: StudyResults, machines: list[str]) -> str:
    """The two-lift model's share of lifts within ±1 % FS: its range over the machines and
    where it falls behind the mechanical model's share (empty where the shares are missing)."""
    pairs = {}
    for name in machines:
        model = _value(results, UNIVERSAL_STAGE, "machines", name, "two_lift", _LIFT_SHARE)
        mech = _value(results, UNIVERSAL_STAGE, "machines", name, "mechanical", _LIFT_SHARE)
        if isinstance(model, float) and isinstance(mech, float):
            pairs[name] = (model, mech)
    if not pairs:
        return ""
    shares = [model for model, _ in pairs.values()]
    behind = [name for name, (model, mech) in pairs.items() if model < mech]
    return (
        f"; its share of lifts within ±1 % FS runs from {min(shares):.0f} to {max(shares):.0f} %, "
        f"and per lift it falls behind the mechanical model's share on {len(behind)} of "
        f"{len(pairs)}" + (f" ({', '.join(behind)})" if behind else "")
    )


def universal_caveat(results: StudyResults) -> str:
    """What the run's reduced scale may hide, as the universal stage stated it."""
    if not results.ran(UNIVERSAL_STAGE):
        return ""
    return str(results.metrics[UNIVERSAL_STAGE].get("scale_caveat", ""))


def _universal_html(results: StudyResults, out_dir: Path) -> str:
    """The "universal claim" part of the "Beyond the thesis" section."""
    table = universal_table(results)
    if table is None:
        return f"<p>Stage {UNIVERSAL_STAGE}: {NOT_RUN}.</p>"
    report = results.stage_reports.get(UNIVERSAL_STAGE)
    where = (
        f'<a href="{_href(out_dir, results.reports_dir / report)}">{_e(report)}</a>'
        if report
        else _e(f"stage {UNIVERSAL_STAGE}: no report")
    )
    return (
        "<h3>The universal claim: leave one machine out, two calibration lifts</h3>"
        "<p>Each machine in turn is the target: a general physics-residual model is trained on "
        "the other machines (inputs and targets relative to each machine's size) and used on "
        "the target with only its two calibration lifts, beside the target's mechanical model "
        f"calibrated on the same lifts. Stage report: {where}.</p>"
        f"<p>{_e(universal_sentence(results))}</p>"
        f"{_table_html(table)}<p>{_e(universal_caveat(results))}</p>"
    )


def _git(root: Path, *args: str, strip: bool = True) -> str | None:
    try:
        done = subprocess.run(
            ["git", *args], cwd=root, capture_output=True, text=True, timeout=30, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if done.returncode != 0:
        return None
    return done.stdout.strip() if strip else done.stdout


def _seeds(node: Any, prefix: str = "") -> dict[str, Any]:
    """Every ``*seed`` / ``*seeds`` parameter, by dotted key."""
    found: dict[str, Any] = {}
    if isinstance(node, Mapping):
        for key, value in node.items():
            dotted = f"{prefix}{key}"
            if str(key).endswith(("seed", "seeds")) and not isinstance(value, Mapping):
                found[dotted] = value
            else:
                found.update(_seeds(value, f"{dotted}."))
    return found


DVC_LOCK = "dvc.lock"


def declared_outputs(root: Path) -> list[str]:
    """Every ``outs`` / ``metrics`` / ``plots`` path of ``dvc.yaml``'s stages (``${key}``
    templates filled from ``params.yaml``), and ``dvc.lock``: what a pipeline run rewrites."""
    root = Path(root)
    spec_file = root / "dvc.yaml"
    spec = yaml.safe_load(spec_file.read_text()) if spec_file.is_file() else None
    params = load_params(root) if (root / "params.yaml").is_file() else {}
    found = {DVC_LOCK}
    for stage in ((spec or {}).get("stages") or {}).values():
        for kind in ("outs", "metrics", "plots"):
            for entry in stage.get(kind) or []:
                name = str(entry if isinstance(entry, str) else next(iter(entry)))
                found.add(_resolve(name, params).rstrip("/"))
    return sorted(found)


def _is_output(path: str, outputs: Sequence[str]) -> bool:
    return any(path == out or path.startswith(f"{out}/") for out in outputs)


def working_tree_changes(root: Path) -> dict[str, list[str]] | None:
    """Files whose working-tree state differs from HEAD (modified, added, deleted, untracked
    and not ignored), split into ``outputs`` (what ``declared_outputs`` names: a run rewrites
    them) and ``inputs`` (everything else); None without git or a commit."""
    listed = _git(root, "status", "--porcelain=v1", "-z", "--untracked-files=all", strip=False)
    if listed is None or _git(root, "rev-parse", "HEAD") is None:
        return None
    entries = listed.split("\0")
    changed: list[str] = []
    i = 0
    while i < len(entries):
        entry = entries[i]
        i += 1
        if len(entry) < 4:
            continue
        changed.append(entry[3:])
        if entry[0] in "RC":  # a rename or copy: the next field is the old name
            changed.append(entries[i])
            i += 1
    outputs = declared_outputs(root)
    changed = sorted(set(changed))
    return {
        "inputs": [p for p in changed if not _is_output(p, outputs)],
        "outputs": [p for p in changed if _is_output(p, outputs)],
    }


def _md5(path: Path, legacy: bool) -> str:
    data = path.read_bytes()
    if legacy and b"\0" not in data[:8192]:  # DVC 2's md5 of a text file: CRLF read as LF
        data = data.replace(b"\r\n", b"\n")
    return hashlib.md5(data, usedforsecurity=False).hexdigest()


def _param(params: Mapping[str, Any], dotted: str) -> Any:
    node: Any = params
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return _MISSING
        node = node[part]
    return node


_MISSING = object()
_TEMPLATE = re.compile(r"\$\{\s*([^}\s]+)\s*\}")


def _resolve(text: str, params: Mapping[str, Any]) -> str:
    """A ``dvc.yaml`` path with its ``${key}`` templates filled from ``params.yaml``."""

    def value(match: re.Match[str]) -> str:
        found = _param(params, match.group(1))
        return match.group(0) if found is _MISSING else str(found)

    return _TEMPLATE.sub(value, text)


def dvc_lock_state(root: Path, skip: Sequence[str] = (SELF_STAGE,)) -> dict[str, Any] | None:
    """What ``dvc.lock`` says against the workspace, cheaply: its SHA-256 and, per locked stage
    but ``skip``, what is stale: the file dependencies whose MD5 differs from the lock (or that
    are missing), the ``params.yaml`` values that differ (``param <key>``), and the dependencies
    ``dvc.yaml`` declares that the lock lacks.

    Not checked (too slow or not cheap to do right): directory dependencies (data folders,
    figure folders) and outputs. None without ``dvc.lock``.
    """
    root = Path(root)
    lock_file = root / DVC_LOCK
    if not lock_file.is_file():
        return None
    content = lock_file.read_bytes()
    locked = (yaml.safe_load(content) or {}).get("stages", {}) or {}
    spec_file = root / "dvc.yaml"
    declared = (
        (yaml.safe_load(spec_file.read_text()) or {}).get("stages", {})
        if spec_file.is_file()
        else {}
    )
    params = load_params(root) if (root / "params.yaml").is_file() else {}
    stale: dict[str, list[str]] = {}
    n_files = n_params = n_dirs = 0
    for stage in [s for s in declared if s not in skip and s not in locked]:
        stale[stage] = ["not in dvc.lock"]
    checked = []
    for stage, entry in locked.items():
        if stage in skip:
            continue
        checked.append(stage)
        reasons: list[str] = []
        deps = entry.get("deps") or []
        locked_paths = {str(d.get("path")) for d in deps}
        for dep in (declared.get(stage) or {}).get("deps") or []:
            if _resolve(str(dep), params) not in locked_paths:
                reasons.append(f"{dep} (declared in dvc.yaml, not locked)")
        for dep in deps:
            digest = str(dep.get("md5", ""))
            path = root / str(dep.get("path"))
            if digest.endswith(".dir"):
                n_dirs += 1
                continue
            n_files += 1
            if not path.is_file():
                reasons.append(f"{dep.get('path')} (missing)")
            elif _md5(path, legacy=dep.get("hash") != "md5") != digest:
                reasons.append(str(dep.get("path")))
        for values in (entry.get("params") or {}).values():
            for key, value in (values or {}).items():
                n_params += 1
                if _param(params, str(key)) != value:
                    reasons.append(f"param {key}")
        if reasons:
            stale[stage] = reasons
    return {
        "sha256": hashlib.sha256(content).hexdigest(),
        "stages_checked": checked,
        "skipped": [s for s in skip if s in locked or s in declared],
        "file_deps": n_files,
        "dir_deps_not_checked": n_dirs,
        "params": n_params,
        "stale": stale,
    }


def run_facts(root: Path, generated_at: str | None = None) -> dict[str, Any]:
    """Facts about this run for the page: profile, seeds, what produced it (HEAD, the working
    tree's changes against it, ``dvc.lock``'s state), wall times, when.

    ``generated_at`` defaults to now (UTC, ISO 8601); pass one to make the page reproducible.
    Without git (or outside a repository) the commit is ``unknown``, ``git_dirty`` None and
    ``git_changes`` None; without ``dvc.lock``, ``dvc_lock`` is None.
    """
    root = Path(root)
    params = load_params(root)
    commit = _git(root, "rev-parse", "HEAD")
    changes = working_tree_changes(root) if commit else None
    wall_s: dict[str, float] = {}
    for path in sorted((root / paths.TIMING).glob("*.json")):
        value = _read_json(path).get("wall_s")
        if isinstance(value, int | float):
            wall_s[path.stem] = float(value)
    order = {stage: i for i, stage in enumerate(STAGES)}
    wall_s = dict(sorted(wall_s.items(), key=lambda kv: (order.get(kv[0], len(order)), kv[0])))
    wall_s.pop(SELF_STAGE, None)  # the report stage's own time is a previous run's
    if generated_at is None:
        generated_at = datetime.now(UTC).replace(microsecond=0).isoformat()
    return {
        "profile": params.get("profile", "unknown"),
        "seed": params.get("seed", "unknown"),
        "seeds": _seeds(params),
        "git_commit": commit or "unknown",
        "git_dirty": None if changes is None else bool(changes["inputs"] or changes["outputs"]),
        "git_changes": changes,
        "dvc_lock": dvc_lock_state(root),
        "code": draws.code_fingerprint(root),
        "wall_s": wall_s,
        "total_wall_s": float(sum(wall_s.values())),
        "generated_at": generated_at,
    }


# ---------------------------------------------------------------------------------------------
# Scale: how large this run is against the thesis, and what its data-scaling studies show

SCALING_STAGES = ("specific", "transfer")  # stages whose results hold a data-scaling study
FALLING = "still falling"
FLAT = "no trend beyond the seed noise"
RISING = "rising"


@dataclass(frozen=True)
class ScalingTrend:
    """Test MAE against training hours in one stage's data-scaling study, for one test view.

    The slope is a least-squares fit of MAE on log2(hours) over every (seed, fraction) run, in
    kg per doubling of the training hours, with its standard error.
    """

    stage: str
    view: str
    hours: tuple[float, ...]  # mean training hours per training-log fraction
    mae_kg: tuple[float, ...]  # mean test MAE per fraction, over seeds
    slope_kg_per_doubling: float
    slope_se_kg: float

    @property
    def trend(self) -> str:
        """``still falling`` / ``rising`` when the slope is two standard errors off zero, else
        ``no trend beyond the seed noise``."""
        if self.slope_kg_per_doubling + 2.0 * self.slope_se_kg < 0.0:
            return FALLING
        if self.slope_kg_per_doubling - 2.0 * self.slope_se_kg > 0.0:
            return RISING
        return FLAT


def scaling_trends(results: StudyResults) -> list[ScalingTrend]:
    """Each scaling stage's ``scaling`` rows (fraction, hours, mae_kg, seed, view) as one trend
    per test view; a view with fewer than three runs or one training size is left out."""
    trends = []
    for stage in SCALING_STAGES:
        rows = results.metrics.get(stage, {}).get("scaling") or []
        frame = pd.DataFrame(
            [
                r
                for r in rows
                if isinstance(r, Mapping)
                and all(isinstance(r.get(k), int | float) for k in ("hours", "mae_kg", "fraction"))
                and r["hours"] > 0
            ]
        )
        if frame.empty:
            continue
        if "view" not in frame:
            frame["view"] = "test"
        for view, runs in frame.groupby("view", sort=False):
            x = np.log2(runs["hours"].to_numpy(float))
            y = runs["mae_kg"].to_numpy(float)
            if len(x) < 3 or np.ptp(x) == 0:
                continue
            slope, intercept = np.polyfit(x, y, 1)
            residual = y - (slope * x + intercept)
            se = math.sqrt(
                float(residual @ residual) / (len(x) - 2) / float(((x - x.mean()) ** 2).sum())
            )
            means = runs.groupby("fraction")[["hours", "mae_kg"]].mean().sort_index()
            trends.append(
                ScalingTrend(
                    stage,
                    str(view),
                    tuple(float(h) for h in means["hours"]),
                    tuple(float(m) for m in means["mae_kg"]),
                    float(slope),
                    se,
                )
            )
    return trends


def _number_at(node: Any, *keys: str) -> float | None:
    for key in keys:
        if not isinstance(node, Mapping) or key not in node:
            return None
        node = node[key]
    return None if isinstance(node, bool) or not isinstance(node, int | float) else float(node)


def scale_facts(results: StudyResults) -> dict[str, Any]:
    """The scale this run worked at, from the stage results (and params.yaml for the window
    stride and requested hours): None where a value is not reported."""
    specific = results.metrics.get("specific", {})
    transfer = results.metrics.get("transfer", {})
    simulate = results.metrics.get("simulate", {})
    general = transfer.get("general_variant")
    full = [
        r
        for r in specific.get("scaling") or []
        if isinstance(r, Mapping) and r.get("fraction") == 1.0
    ]
    windows = results.params.get("windows") or {}
    requested = results.params.get("simulate") or {}
    logs = simulate.get("machines")
    if isinstance(logs, Mapping):  # the thesis's machine order, then any other
        order = {m: i for i, m in enumerate(THESIS_MACHINES)}
        logs = dict(sorted(logs.items(), key=lambda kv: (order.get(kv[0], len(order)), kv[0])))
    return {
        "width": _number_at(specific, "chosen_config", "width"),
        "parameters": _number_at(specific, "parameters", "chosen"),
        "thesis_parameters": _number_at(specific, "parameters", "thesis_full_width"),
        "general_variant": general,
        "general_parameters": _number_at(transfer, "general", str(general), "parameters"),
        "simulated_hours": _number_at(simulate, "hours"),
        "simulated_logs": _number_at(simulate, "logs"),
        "logs_per_machine": dict(logs) if isinstance(logs, Mapping) else None,
        "requested_hours_per_machine": _number_at(requested, "hours_per_machine"),
        "requested_hours_overrides": dict(requested.get("hours_overrides") or {}),
        "machine": specific.get("machine"),
        "training_hours": max((float(r["hours"]) for r in full if "hours" in r), default=None),
        "training_logs": max((int(r["logs"]) for r in full if "logs" in r), default=None),
        "window_length": _number_at(windows, "length"),
        "stride": _number_at(windows, "stride"),
        "thesis_stride": float(THESIS_SLIDING_WINDOW_STRIDE),
        "trends": scaling_trends(results),
    }


def scale_effects(results: StudyResults) -> list[tuple[str, str, list[str]]]:
    """Which verdicts the data-scaling studies cannot rule out as scale effects: one
    (stage, why, finding ids) per stage that judged findings, with or without such a study."""
    trends = scaling_trends(results)
    width = _number_at(results.metrics.get("specific", {}), "chosen_config", "width")
    out = []
    for stage in results.stages:
        judged = [
            f.finding.id
            for f in results.findings.values()
            if any(j.stage == stage for j in f.judgements)
        ]
        if not judged:
            continue
        own = [t for t in trends if t.stage == stage]
        if not own:
            why = (
                "its results hold no data-scaling study: this page cannot say whether they "
                "depend on scale"
            )
        elif any(t.trend == FALLING for t in own):
            why = "its test MAE still falls with training hours: more data could change them"
        elif any(t.trend == RISING for t in own):
            why = (
                "its test MAE rises with training hours, which the study does not explain: a "
                "scale effect is not ruled out"
            )
        else:
            hours = [h for t in own for h in t.hours]
            noise = max(2.0 * t.slope_se_kg for t in own)
            why = (
                "its test MAE shows no trend in training hours beyond the seed noise (up to "
                f"±{noise:.0f} kg per doubling) over the range studied ({min(hours):.2f}-"
                f"{max(hours):.2f} h): no data-scale effect larger than that noise is seen "
                "there; the study varies data only"
            )
            if width is not None and width < 1.0:
                why += f", at width {width:g} of the thesis's layers"
            why += ", so an effect of model size, or of far more data, is not ruled out"
        out.append((stage, why, judged))
    return out


# ---------------------------------------------------------------------------------------------
# HTML

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 0 auto;
  max-width: 1100px; padding: 1.5em; color: #222; line-height: 1.45; }
h1 { margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; margin-top: 2em; }
.source { background: #fff8e1; border-left: 4px solid #f0b400; padding: 0.6em 1em; }
table { border-collapse: collapse; margin: 0.5em 0 1em; font-size: 0.92em; }
th, td { border: 1px solid #ddd; padding: 0.25em 0.7em; text-align: right; }
th:first-child, td:first-child, table.facts td, table.facts th { text-align: left; }
thead th { background: #f2f2f2; }
td.missing { color: #999; font-style: italic; }
p.caption { margin: 0.2em 0; color: #555; font-size: 0.92em; }
.badge { display: inline-block; border-radius: 0.8em; padding: 0.05em 0.65em; font-size: 0.85em;
  font-weight: 600; white-space: nowrap; }
.v-reproduced { background: #d4edda; color: #155724; }
.v-partly-reproduced { background: #fff3cd; color: #856404; }
.v-not-reproduced { background: #f8d7da; color: #721c24; }
.v-not-tested { background: #e2e3e5; color: #383d41; }
.v-conflicting { background: #5a2d82; color: #fff; }
.v-draw-dependent { background: #fff3cd; color: #856404; }
ul.findings { list-style: none; padding-left: 0; }
ul.findings > li { margin: 0.8em 0; }
ul.findings .evidence { margin: 0.2em 0 0 1em; color: #333; }
.section-ref { color: #777; font-size: 0.9em; }
.gallery { display: grid; gap: 1em; align-items: start;
  grid-template-columns: repeat(auto-fill, minmax(min(100%, 480px), 1fr)); }
figure { margin: 0; }
figure img { display: block; width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #555; word-break: break-all; }
""".strip()


def _e(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _href(from_dir: Path, target: Path) -> str:
    """A relative, percent-encoded URL from ``from_dir`` to ``target``, HTML-escaped."""
    relative = Path(os.path.relpath(target, from_dir)).as_posix()
    return _e(quote(relative))


def _number(value: float) -> str:
    if abs(value) >= 1.0:
        return f"{value:.2f}"
    return np.format_float_positional(value, precision=2, unique=True, fractional=False, trim="-")


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"<td>{_e(_number(value))}</td>"
    return f'<td class="missing">{_e(value)}</td>'


def _table_html(frame: pd.DataFrame) -> str:
    head = "".join(f"<th>{_e(c)}</th>" for c in [frame.index.name or "", *frame.columns])
    rows = "".join(
        f'<tr><th scope="row">{_e(label)}</th>{"".join(_cell(v) for v in row)}</tr>'
        for label, row in zip(frame.index, frame.itertuples(index=False), strict=True)
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>"


def _badge(verdict: str) -> str:
    return f'<span class="badge v-{_e(verdict.replace(" ", "-"))}">{_e(verdict)}</span>'


def verdict_summary(results: StudyResults) -> str:
    """The findings' verdicts counted, e.g. ``4 reproduced, 3 not reproduced``."""
    counts = {v: 0 for v in (*VERDICTS, CONFLICTING, DRAW_DEPENDENT)}
    for result in results.findings.values():
        counts[result.verdict] += 1
    return ", ".join(f"{n} {v}" for v, n in counts.items() if n)


def _findings_html(results: StudyResults) -> str:
    items = []
    for result in results.findings.values():
        f = result.finding
        conflicting = result.verdict == CONFLICTING
        evidence = "".join(
            f'<div class="evidence">{_badge(j.verdict) + " " if conflicting else ""}'
            f"<strong>{_e(j.stage)}</strong>: {_e(j.evidence or 'no evidence given')}</div>"
            for j in result.judgements
        )
        if result.other_draws:
            others = "; ".join(f"seed {seed}: {v}" for seed, v in result.other_draws)
            evidence += (
                f'<div class="evidence"><strong>fleet draws</strong>: this run '
                f"{_e(result.this_draw)}; {_e(others)}</div>"
            )
        items.append(
            f'<li id="finding-{_e(f.id)}">{_badge(result.verdict)} {_e(f.statement)} '
            f'<span class="section-ref">(thesis section {_e(f.section)}; id {_e(f.id)})</span>'
            f"{evidence}</li>"
        )
    return f'<p>{_e(verdict_summary(results))}.</p><ul class="findings">{"".join(items)}</ul>'


def _seconds(value: float) -> str:
    return f"{value:.1f} s" if value < 120 else f"{value:.1f} s ({value / 60:.1f} min)"


def draws_text(records: Mapping[int, Mapping[str, Any]], code: str | None) -> str:
    """The other fleet draws in one line: seed, and whether their code is this run's
    (``lib.draws.code_fingerprint``)."""
    if not records:
        return "none (python -m lib.draws run --seed N adds one)"
    parts = []
    for seed, record in sorted(records.items()):
        same = code is not None and record.get("code") == code
        source = str(record.get("commit") or "unknown commit")[:12]
        note = "same code" if same else f"OTHER code or profile, from {source}: not compared"
        parts.append(f"seed {seed} ({note})")
    return "; ".join(parts)


LISTED_FILES = 5  # changed files named on the page; the rest are counted


def _files(names: Sequence[str], listed: int = LISTED_FILES) -> str:
    shown = ", ".join(names[:listed])
    more = len(names) - listed
    return shown + (f" and {more} more" if more > 0 else "")


def _plural(n: int, word: str, verb: str = "") -> str:
    """``1 file differs``, ``2 files differ`` (``verb`` in its plural form, may be empty)."""
    many = word[:-1] + "ies" if word.endswith("y") else word + "s"
    text = f"{n} {word if n == 1 else many}"
    return text + (f" {verb}" + ("s" if n == 1 else "") if verb else "")


def provenance_rows(facts: Mapping[str, Any]) -> list[tuple[str, str]]:
    """What produced the page, as (fact, text) rows: the commit checked out, how the working
    tree differed from it, what ``dvc.lock`` says, and that the page's own commit is unknown."""
    commit = str(facts.get("git_commit", "unknown"))
    changes = facts.get("git_changes")
    if commit == "unknown":
        commit_text = "unknown (no git repository or no commit)"
    else:
        commit_text = f"{commit} (HEAD of the checkout when this page was generated)"
    if changes is None:
        tree = "unknown (no git repository or no commit)"
    elif not changes["inputs"] and not changes["outputs"]:
        tree = "identical to that commit (no tracked file changed, no untracked file)"
    else:
        inputs, outputs = changes["inputs"], changes["outputs"]
        tree = (
            f"{_plural(len(inputs), 'input file', 'differ')}: {_files(inputs)}; these changes are "
            "not in that commit"
            if inputs
            else "no input file differs"
        )
        if outputs:
            tree += (
                f"; {_plural(len(outputs), 'pipeline output', 'differ')} (paths dvc.yaml declares "
                f"as outputs, and dvc.lock: rewritten by a run since that commit): "
                f"{_files(outputs)}"
            )
    return [
        ("commit the pipeline ran from", commit_text),
        ("working tree against that commit", tree),
        ("dvc.lock", dvc_lock_text(facts.get("dvc_lock"))),
        (
            "commit holding this page",
            "not known to the page: it is written before any commit of it, so a later commit "
            "may hold it, with or without the changes above",
        ),
    ]


def dvc_lock_text(state: Mapping[str, Any] | None) -> str:
    """``dvc_lock_state`` in words: its hash, which stages match the workspace, what was not
    checked."""
    if state is None:
        return "absent: no stage has been locked by dvc repro"
    stale = state.get("stale") or {}
    checked = [s for s in state.get("stages_checked", []) if s not in stale]
    text = (
        f"sha256 {str(state.get('sha256', ''))[:16]}… (of its content when the page was written). "
    )
    if checked:
        text += (
            f"For {', '.join(checked)}, the MD5 of every file dependency and every parameter it "
            "records match the workspace: their results were made from the workspace's code and "
            "parameters. "
        )
    if stale:
        parts = "; ".join(f"{stage} ({_files(why, 3)})" for stage, why in stale.items())
        text += (
            f"It does not match the workspace for {parts}: those stages' results on this page "
            "may come from other files or parameters than the workspace holds (dvc status lists "
            "what is stale). "
        )
    skipped = state.get("skipped") or []
    text += (
        f"Checked: {_plural(state.get('file_deps', 0), 'file dependency')}, "
        f"{_plural(state.get('params', 0), 'parameter')}; not checked: "
        f"{_plural(state.get('dir_deps_not_checked', 0), 'directory dependency')} (data and "
        "figure folders) and all outputs"
    )
    if skipped:
        text += f"; the {', '.join(skipped)} stage's own entry is written after this page"
    return text + "."


def _count(value: float | None) -> str:
    return NOT_REPORTED if value is None else f"{int(value):,}"


def scaling_text(trend: ScalingTrend) -> str:
    """One data-scaling trend in words, e.g. ``specific, view random: 274 -> 262 kg ...``."""
    maes = " -> ".join(f"{m:.0f}" for m in trend.mae_kg)
    hours = " -> ".join(f"{h:.2f}" for h in trend.hours)
    return (
        f"{trend.stage}, test view {trend.view}: mean test MAE {maes} kg at {hours} h of "
        f"training logs (slope {round(trend.slope_kg_per_doubling):+d} ± "
        f"{2 * trend.slope_se_kg:.0f} kg per doubling, ±2 standard errors): {trend.trend}"
    )


def scale_rows(scale: Mapping[str, Any]) -> list[tuple[str, str]]:
    """``scale_facts`` as (fact, text) rows for the page."""
    width, n, thesis_n = scale["width"], scale["parameters"], scale["thesis_parameters"]
    parts = [f"width {width:g} of the thesis's layer widths"] if width is not None else []
    parts += [f"{_count(n)} parameters"] if n is not None else []
    model = ": ".join(parts) or NOT_REPORTED
    if n is not None and thesis_n:
        model += (
            f", against {_count(thesis_n)} for the thesis's architecture at full width "
            f"({100 * n / thesis_n:.2g} % of it)"
        )
    general = (
        f"variant {scale['general_variant']}: {_count(scale['general_parameters'])} parameters"
        if scale["general_variant"]
        else NOT_REPORTED
    )
    hours = scale["simulated_hours"]
    logs = scale["logs_per_machine"] or {}
    simulated = (
        f"{hours:.2f} h in {_count(scale['simulated_logs'])} logs over {len(logs)} machines "
        f"({', '.join(f'{m} {k}' for m, k in logs.items())} logs)"
        if hours is not None
        else NOT_REPORTED
    )
    requested = scale["requested_hours_per_machine"]
    if requested is not None:
        overrides = "".join(
            f", {m} {h:g} h" for m, h in (scale["requested_hours_overrides"] or {}).items()
        )
        simulated += (
            f"; requested: {requested:g} h per machine{overrides} (params.yaml "
            "simulate.hours_per_machine, hours_overrides)"
        )
    training = (
        f"{scale['training_hours']:.2f} h in {scale['training_logs']} logs of the "
        f"{scale['machine']} (the specific stage's full training set)"
        if scale["training_hours"] is not None
        else NOT_REPORTED
    )
    stride, thesis_stride = scale["stride"], scale["thesis_stride"]
    windows = (
        f"{scale['window_length']:g} samples at stride {stride:g} (params.yaml windows; thesis: "
        f"stride {thesis_stride:g}), so about 1/{stride / thesis_stride:g} of the thesis's "
        "windows per hour of log"
        if stride is not None and scale["window_length"] is not None
        else NOT_REPORTED
    )
    return [
        ("model of the specific stage", model),
        ("general model of the transfer stage", general),
        ("simulated logs (simulate results)", simulated),
        ("training logs", training),
        ("windows", windows),
    ]


def _finding_link(finding_id: str) -> str:
    return f'<a href="#finding-{_e(finding_id)}">{_e(finding_id)}</a>'


def _scale_html(results: StudyResults) -> str:
    scale = scale_facts(results)
    rows = "".join(
        f'<tr><th scope="row">{_e(k)}</th><td>{_e(v)}</td></tr>' for k, v in scale_rows(scale)
    )
    trends = "".join(f"<li>{_e(scaling_text(t))}</li>" for t in scale["trends"])
    effects = "".join(
        f"<li><strong>{_e(stage)}</strong> ({', '.join(map(_finding_link, ids))}): {_e(why)}.</li>"
        for stage, why, ids in scale_effects(results)
    )
    return (
        '<table class="facts"><thead><tr><th>fact</th><th>value</th></tr></thead>'
        f"<tbody>{rows}</tbody></table>"
        "<p>Data-scaling studies (the stage results' <code>scaling</code>: the same model "
        "trained on shares of the training logs, each share drawn per seed):</p>"
        f"<ul>{trends or '<li>none in the stage results</li>'}</ul>"
        "<p>Verdicts that may be scale effects, by the stage that judged them (every verdict "
        "on this page was judged at this run's scale):</p>"
        f"<ul>{effects or '<li>no stage judged a finding</li>'}</ul>"
    )


def _facts_html(results: StudyResults, facts: Mapping[str, Any], out_dir: Path) -> str:
    seeds = facts.get("seeds") or {}
    seed_text = ", ".join(f"{k} = {json.dumps(v)}" for k, v in seeds.items()) or str(
        facts.get("seed", "unknown")
    )
    total = facts.get("total_wall_s")
    rows = [
        ("profile", facts.get("profile", "unknown")),
        ("seeds", seed_text),
        *provenance_rows(facts),
        (
            "total wall time (the stages below)",
            _seconds(float(total)) if total is not None else "unknown",
        ),
        ("generated", facts.get("generated_at", "not recorded")),
        ("other fleet draws (lib.draws)", draws_text(results.draws, facts.get("code"))),
    ]
    facts_rows = "".join(f'<tr><th scope="row">{_e(k)}</th><td>{_e(v)}</td></tr>' for k, v in rows)
    wall_s = facts.get("wall_s") or {}
    stage_rows = []
    for stage in results.stages:
        if stage == SELF_STAGE:  # this page itself: its own timing is not known yet
            continue
        report = results.stage_reports.get(stage)
        name = (
            f'<a href="{_href(out_dir, results.reports_dir / report)}">{_e(report)}</a>'
            if report
            else _e(stage)
        )
        status = "run" if results.ran(stage) else NOT_RUN
        source = results.result_files.get(stage, "-")
        wall = _seconds(float(wall_s[stage])) if stage in wall_s else "-"
        budget = STAGE_BUDGET_MIN.get(stage)
        share = f"{float(wall_s[stage]) / 60 / budget:.0%}" if budget and stage in wall_s else "-"
        n_figures = len(results.figures.get(stage, []))
        stage_rows.append(
            f'<tr><th scope="row">{name}</th><td>{_e(status)}</td><td>{_e(source)}</td>'
            f"<td>{_e(wall)}</td><td>{_e(share)}</td><td>{n_figures}</td></tr>"
        )
    return (
        f'<table class="facts"><thead><tr><th>fact</th><th>value</th></tr></thead>'
        f"<tbody>{facts_rows}</tbody></table>"
        '<table class="stages"><thead><tr><th>stage report</th><th>status</th>'
        "<th>results read from (under reports/)</th><th>wall time</th>"
        "<th>of its budget (default profile, 2 cores)</th><th>figures</th>"
        f"</tr></thead><tbody>{''.join(stage_rows)}</tbody>"
        "</table>"
    )


def _figures_html(results: StudyResults, out_dir: Path) -> str:
    parts = []
    for stage in results.stages:
        figures = results.figures.get(stage, [])
        if not figures:
            continue
        report = results.stage_reports.get(stage)
        heading = f"Stage {stage}" + (f" ({report})" if report else " (no stage report)")
        report_link = (
            f'<a href="{_href(out_dir, results.reports_dir / report)}">{_e(report)}</a>'
            if report
            else "no stage report"
        )
        cells = []
        for figure in figures:
            image = _href(out_dir, results.reports_dir / figure)
            name = Path(figure).stem
            cells.append(
                f'<figure><a href="{image}"><img src="{image}" alt="{_e(f"{stage}: {name}")}" '
                f'loading="eager"></a><figcaption><a href="{image}">{_e(figure)}</a> · '
                f"{report_link}</figcaption></figure>"
            )
        parts.append(
            f'<h3 id="figures-{_e(stage)}">{_e(heading)}</h3>'
            f'<div class="gallery">{"".join(cells)}</div>'
        )
    return "".join(parts) or "<p>No figures yet.</p>"


def headline(results: StudyResults, facts: Mapping[str, Any]) -> str:
    """The study in three Markdown lines (stage 10's summary): verdicts, what produced the page,
    and the scale of the run."""
    changes = facts.get("git_changes")
    commit = str(facts.get("git_commit", "unknown"))[:12]
    if changes is None:
        tree = "working tree unknown"
    else:
        tree = f"{_plural(len(changes['inputs']), 'input file')} changed against it"
    lock = facts.get("dvc_lock")
    if lock is None:
        lock_text = "no dvc.lock"
    elif lock.get("stale"):
        lock_text = f"dvc.lock stale for {', '.join(lock['stale'])}"
    else:
        lock_text = "dvc.lock matches the workspace (file deps and params)"
    scale = scale_facts(results)
    n, thesis_n = scale["parameters"], scale["thesis_parameters"]
    size = (
        f"{_count(n)} of the thesis's {_count(thesis_n)} parameters"
        if n is not None and thesis_n is not None
        else "model size not reported"
    )
    hours = scale["simulated_hours"]
    stride = scale["stride"]
    return (
        f"**{len(results.findings)} thesis findings**: {verdict_summary(results)}.  \n"
        f"Commit `{commit}`, {tree}; {lock_text}.  \n"
        f"Scale: {size}, "
        + (f"{hours:.2f} h of simulated logs" if hours is not None else "hours not reported")
        + (f", window stride {stride:g} (thesis {scale['thesis_stride']:g})." if stride else ".")
    )


def render_index(results: StudyResults, run_facts: Mapping[str, Any], out_path: Path) -> Path:
    """Write the study's one-page summary to ``out_path`` and return it.

    Self-contained and offline (inline CSS, no scripts, no external URLs); figures and stage
    reports are linked by paths relative to ``out_path``. A pure function of its arguments: the
    only time on the page is ``run_facts["generated_at"]``.
    """
    out_path = Path(out_path)
    out_dir = out_path.parent.resolve()
    results = replace(results, reports_dir=results.reports_dir.resolve())
    tables = []
    for name, frame in thesis_tables(results).items():
        stage, caption = TABLE_SOURCES[name]
        report = results.stage_reports.get(stage)
        where = (
            f'<a href="{_href(out_dir, results.reports_dir / report)}">{_e(report)}</a>'
            if report
            else _e(f"stage {stage}: {NOT_RUN if not results.ran(stage) else 'no report'}")
        )
        tables.append(
            f'<h3 id="{_e(name.replace(" ", "-").lower())}">{_e(name)}</h3>'
            f'<p class="caption">{_e(caption)}. This study: {where}. Difference = this study '
            f"- thesis.</p>{_table_html(frame)}"
        )
    page = f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>Adaptive payload estimation: the study on one page</title>
<style>
{_CSS}
</style>
</head>
<body>
<header>
<h1>Adaptive payload estimation for wheel loaders: reproduction study</h1>
<p>A reproduction of the master's thesis: {_e(THESIS_CITATION)}</p>
<p class="source"><strong>Data source.</strong> {_e(DATA_SOURCE)} {_e(PHYSICS_BASIS)}</p>
</header>
<main>
<section id="run">
<h2>Run</h2>
{_facts_html(results, run_facts, out_dir)}
</section>
<section id="scale">
<h2>Scale of this run</h2>
{_scale_html(results)}
</section>
<section id="findings">
<h2>Thesis findings</h2>
{_findings_html(results)}
</section>
<section id="tables">
<h2>Thesis tables</h2>
{"".join(tables)}
</section>
<section id="beyond">
<h2>Beyond the thesis</h2>
{_beyond_html(results, out_dir)}
{_universal_html(results, out_dir)}
</section>
<section id="figures">
<h2>Figures</h2>
<p>Each thumbnail opens the figure itself at full size; the links under it open the figure
and its stage's report.</p>
{_figures_html(results, out_dir)}
</section>
</main>
</body>
</html>
"""
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(page, encoding="utf-8")
    return out_path


class _LinkParser(HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.links: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for name, value in attrs:
            if name in ("href", "src") and value is not None:
                self.links.append(value)


def local_links(html_path: Path) -> list[str]:
    """Every ``href`` / ``src`` of the page that names a local file (no URL scheme, no anchor)."""
    parser = _LinkParser()
    parser.feed(Path(html_path).read_text(encoding="utf-8"))
    local = []
    for link in parser.links:
        parts = urlsplit(link.strip())
        if parts.scheme or parts.netloc or not parts.path:  # http:, data:, //host, #anchor
            continue
        local.append(link)
    return local


def check_links(html_path: Path) -> list[str]:
    """The local links of the page (``href``/``src``) that do not resolve to an existing file,
    each once, in the order they first appear."""
    base = Path(html_path).parent
    broken = [
        link
        for link in local_links(html_path)
        if not (base / unquote(urlsplit(link.strip()).path)).exists()
    ]
    return list(dict.fromkeys(broken))
