"""The study on one page: collect every stage's outputs and render ``reports/index.html``.

``collect`` reads what the stages left under ``reports/`` (metrics, timings, figures, stage
reports, findings); ``thesis_tables`` sets this study's numbers beside the thesis's Tables 3.1 and
4.1-4.4; ``render_index`` writes a self-contained, offline HTML page of it all; ``check_links``
finds local links of a page that point nowhere. A stage that has not run (no metrics file) is
shown as "not run", never an error, so the page can be built at any point of the pipeline.

Findings: a stage may judge thesis findings in its metrics (``"findings": {id: {"verdict",
"evidence"}}``). Every judgement is kept with its stage. When two stages judge one finding
differently, the finding's verdict is ``"conflicting"`` and both judgements are shown (listed in
``StudyResults.conflicts``): a report should show disagreement, not crash on it or hide one side.
Unknown finding ids and verdicts are errors (a typo would otherwise vanish silently).
"""

from __future__ import annotations

import html
import json
import os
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

from lib import draws, paths
from lib.stage import STAGE_BUDGET_MIN, load_params
from lib.thesis import (
    THESIS_FEATURE_NAMES,
    THESIS_FINDINGS,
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
    "report": "08",
}

SELF_STAGE = "report"  # the stage that renders this page
NOT_RUN = "not run"  # the stage has no metrics file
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
# One sentence on what shared/reference/physics.md rests on
PHYSICS_BASIS = (
    "Its parameters come from shared/reference/physics.md, which rests on public sources and "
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
    """What the stages left under ``reports/``; paths are relative to ``reports_dir``."""

    reports_dir: Path
    stages: list[str]
    metrics: dict[str, dict[str, Any]] = field(default_factory=dict)
    timing: dict[str, float] = field(default_factory=dict)
    figures: dict[str, list[str]] = field(default_factory=dict)
    stage_reports: dict[str, str] = field(default_factory=dict)
    findings: dict[str, FindingResult] = field(default_factory=dict)
    draws: dict[int, dict[str, Any]] = field(default_factory=dict)  # seed -> draw.json

    @property
    def conflicts(self) -> list[FindingResult]:
        """Findings that two stages judged differently."""
        return [f for f in self.findings.values() if f.verdict == CONFLICTING]

    def ran(self, stage: str) -> bool:
        """Whether ``stage`` has written its metrics."""
        return stage in self.metrics


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is not valid JSON: {error}") from None


def _stage_names(reports: Path) -> list[str]:
    """The known stages in pipeline order, then any other stage found under reports/."""
    found: set[str] = set()
    for sub in ("metrics", "timing"):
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
        raise ValueError(f"metrics of stage {stage!r}: 'findings' must be a mapping")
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
    """Read every stage's metrics, timing, figures, report and findings under ``root/reports``.

    Stages that have not run are simply absent from ``metrics``; findings no stage judged are
    ``not tested``; conflicting judgements are kept (see the module docstring).
    """
    reports = paths.reports_dir(Path(root))
    results = StudyResults(reports_dir=reports, stages=_stage_names(reports))
    judged: dict[str, list[Judgement]] = {}
    for stage in results.stages:
        metrics_file = paths.metrics_file(stage, root)
        if metrics_file.is_file():
            metrics = _read_json(metrics_file)
            if not isinstance(metrics, dict):
                raise ValueError(f"{metrics_file} must hold a JSON object")
            results.metrics[stage] = metrics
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
    own_seed = (
        load_params(Path(root)).get("seed") if (Path(root) / "params.yaml").is_file() else None
    )
    other = {seed: d for seed, d in other.items() if seed != own_seed}
    # each draw's code fingerprint, recomputed from its commit where it can be
    results.draws = {
        seed: {**d["draw"], "code": draws.draw_code(root, d["draw"])} for seed, d in other.items()
    }
    code = draws.code_fingerprint(root) if (Path(root) / "params.yaml").is_file() else None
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
    """A number from a stage's metrics, ``not run`` or ``not reported``."""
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


def _git(root: Path, *args: str) -> str | None:
    try:
        done = subprocess.run(
            ["git", *args], cwd=root, capture_output=True, text=True, timeout=30, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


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


def run_facts(root: Path, generated_at: str | None = None) -> dict[str, Any]:
    """Facts about this run for the page: profile, seeds, git commit, wall times, when.

    ``generated_at`` defaults to now (UTC, ISO 8601); pass one to make the page reproducible.
    Without git (or outside a repository) the commit is ``unknown`` and ``git_dirty`` None.
    """
    root = Path(root)
    params = load_params(root)
    commit = _git(root, "rev-parse", "HEAD")
    status = _git(root, "status", "--porcelain", "--untracked-files=no") if commit else None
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
        "git_dirty": None if status is None else bool(status),
        "code": draws.code_fingerprint(root),
        "wall_s": wall_s,
        "total_wall_s": float(sum(wall_s.values())),
        "generated_at": generated_at,
    }


# ---------------------------------------------------------------------------------------------
# HTML

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 0 auto;
  max-width: 1100px; padding: 1.5em; color: #222; line-height: 1.45; }
h1 { margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; margin-top: 2em; }
.source { background: #fff8e1; border-left: 4px solid #f0b400; padding: 0.6em 1em; }
table { border-collapse: collapse; margin: 0.5em 0 1em; font-size: 0.92em; }
th, td { border: 1px solid #ddd; padding: 0.25em 0.7em; text-align: right; }
th:first-child, td:first-child, table.facts td { text-align: left; }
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
.gallery { display: flex; flex-wrap: wrap; gap: 1em; }
figure { margin: 0; width: 250px; }
figure img { width: 250px; height: auto; border: 1px solid #ddd; }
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
    counts = {v: 0 for v in (*VERDICTS, CONFLICTING, DRAW_DEPENDENT)}
    for result in results.findings.values():
        counts[result.verdict] += 1
    summary = ", ".join(f"{n} {v}" for v, n in counts.items() if n)
    return f'<p>{_e(summary)}.</p><ul class="findings">{"".join(items)}</ul>'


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


def _facts_html(results: StudyResults, facts: Mapping[str, Any], out_dir: Path) -> str:
    dirty = facts.get("git_dirty")
    commit = str(facts.get("git_commit", "unknown"))
    if dirty is True:
        commit += " (with uncommitted changes)"
    elif dirty is False:
        commit += " (clean)"
    seeds = facts.get("seeds") or {}
    seed_text = ", ".join(f"{k} = {json.dumps(v)}" for k, v in seeds.items()) or str(
        facts.get("seed", "unknown")
    )
    total = facts.get("total_wall_s")
    rows = [
        ("profile", facts.get("profile", "unknown")),
        ("seeds", seed_text),
        ("git commit", commit),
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
        wall = _seconds(float(wall_s[stage])) if stage in wall_s else "-"
        budget = STAGE_BUDGET_MIN.get(stage)
        share = f"{float(wall_s[stage]) / 60 / budget:.0%}" if budget and stage in wall_s else "-"
        n_figures = len(results.figures.get(stage, []))
        stage_rows.append(
            f'<tr><th scope="row">{name}</th><td>{_e(status)}</td><td>{_e(wall)}</td>'
            f"<td>{_e(share)}</td><td>{n_figures}</td></tr>"
        )
    return (
        f'<table class="facts"><thead><tr><th>fact</th><th>value</th></tr></thead>'
        f"<tbody>{facts_rows}</tbody></table>"
        '<table class="stages"><thead><tr><th>stage report</th><th>status</th>'
        "<th>wall time</th><th>of its budget (default profile, 2 cores)</th><th>figures</th>"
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
        cells = []
        for figure in figures:
            image = _href(out_dir, results.reports_dir / figure)
            # Link to the stage's report; without one, to the full-size image itself
            link = _href(out_dir, results.reports_dir / report) if report else image
            name = Path(figure).stem
            cells.append(
                f'<figure><a href="{link}"><img src="{image}" alt="{_e(f"{stage}: {name}")}" '
                f'loading="eager"></a><figcaption>{_e(figure)}</figcaption></figure>'
            )
        parts.append(
            f'<h3 id="figures-{_e(stage)}">{_e(heading)}</h3>'
            f'<div class="gallery">{"".join(cells)}</div>'
        )
    return "".join(parts) or "<p>No figures yet.</p>"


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
<p>A reproduction of the master's thesis <em>Adaptive Payload Estimation: A Universal Payload
Estimation System for Wheel Loaders Using Recurrent Neural Networks and Transfer Learning</em>.</p>
<p class="source"><strong>Data source.</strong> {_e(DATA_SOURCE)} {_e(PHYSICS_BASIS)}</p>
</header>
<main>
<section id="run">
<h2>Run</h2>
{_facts_html(results, run_facts, out_dir)}
</section>
<section id="findings">
<h2>Thesis findings</h2>
{_findings_html(results)}
</section>
<section id="tables">
<h2>Thesis tables</h2>
{"".join(tables)}
</section>
<section id="figures">
<h2>Figures</h2>
<p>Each thumbnail opens its stage's report.</p>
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
    """The local links of the page (``href``/``src``) that do not resolve to an existing file."""
    base = Path(html_path).parent
    return [
        link
        for link in local_links(html_path)
        if not (base / unquote(urlsplit(link.strip()).path)).exists()
    ]
