"""dvc.yaml and the notebooks follow the stage convention; notebooks are committed clean."""

from __future__ import annotations

import ast
import json
import os
from pathlib import Path

import pytest
import yaml

from lib import headlines
from lib import stage as st

ROOT = Path(__file__).resolve().parents[1]
STAGES: dict = (yaml.safe_load((ROOT / "dvc.yaml").read_text()) or {}).get("stages", {})
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def _out_paths(entries: list) -> dict[str, dict]:
    result = {}
    for entry in entries or []:
        if isinstance(entry, str):
            result[entry] = {}
        else:
            result.update({k: (v or {}) for k, v in entry.items()})
    return result


def test_there_are_stages() -> None:
    assert STAGES, "dvc.yaml declares no stage"


@pytest.mark.parametrize("name", sorted(STAGES))
def test_stage_follows_the_convention(name: str) -> None:
    spec = STAGES[name]
    notebook = st.notebook_path(name, ROOT)
    assert spec["cmd"] == f"tools/stage {name}", "the launcher runs the checkout's own .venv"
    assert str(notebook.relative_to(ROOT)) in spec["deps"]
    outs = _out_paths(spec.get("outs"))
    for report in (st.executed_path(name, ROOT), st.html_path(name, ROOT)):
        rel = str(report.relative_to(ROOT))
        assert outs.get(rel, {}).get("cache") is False, f"{rel} must be a cache: false out"
    results = str(st.results_path(name, ROOT).relative_to(ROOT))
    assert results == f"reports/results/{name}.json"
    assert outs.get(results, {}).get("cache") is False, f"{results} must be a cache: false out"
    metrics = _out_paths(spec.get("metrics"))
    assert metrics.get(f"reports/metrics/{name}.json", {}).get("cache") is False
    assert st.declared_param_keys(spec), "a stage must declare the params it reads"


def test_reports_are_never_dependencies() -> None:
    """Executed notebooks and HTML are never deps; only the study report reads other stages'
    results and figures (it is their summary), and no model stage reads any report output.
    The report reads the full results, never the headline metrics."""
    for name, spec in STAGES.items():
        for dep in spec.get("deps", []):
            report_inputs = ("reports/results/", "reports/figures/", "reports/draws")
            if name == "report" and dep.startswith(report_inputs):
                assert not dep.startswith("reports/results/report"), "the report reads itself"
                continue
            assert not dep.startswith("reports/"), f"{name} depends on report output {dep}"
    report_deps = set(STAGES["report"]["deps"])
    for name in STAGES:
        if name != "report":
            assert f"reports/results/{name}.json" in report_deps, f"report misses {name}"


def test_the_launcher_named_by_every_cmd_exists_and_runs() -> None:
    launcher = ROOT / "tools" / "stage"
    assert launcher.is_file() and os.access(launcher, os.X_OK), "tools/stage must be executable"


# --------------------------------------------------------------------------- headlines


def test_every_stage_has_a_headline() -> None:
    assert set(headlines.HEADLINES) == set(STAGES)


def test_headlines_are_small() -> None:
    for stage, keys in headlines.HEADLINES.items():
        assert len(keys) <= 25, f"{stage}: a headline is a few numbers, not {len(keys)} keys"


def _committed_results(stage: str) -> Path:
    """The stage's committed full results: ``reports/results/<stage>.json``, or before the
    split was regenerated, ``reports/metrics/<stage>.json`` (which held them)."""
    results = st.results_path(stage, ROOT)
    return results if results.is_file() else st.metrics_path(stage, ROOT)


@pytest.mark.parametrize("stage", sorted(STAGES))
def test_headline_of_the_committed_results_is_numbers_only(stage: str) -> None:
    path = _committed_results(stage)
    if not path.is_file():
        pytest.skip(f"{path.relative_to(ROOT)} is not committed")
    top = headlines.headline(stage, json.loads(path.read_text()))
    leaves = list(_leaves(top))
    assert leaves, f"{stage}: empty headline"
    # 40: simulate's headline holds four per-machine physics checks (travel, raise time, hold
    # hysteresis, suspension cycles) of the eight machines
    assert len(leaves) <= 40, f"{stage}: {len(leaves)} numbers are no headline"
    assert all(isinstance(v, int | float) and not isinstance(v, bool) for v in leaves)


@pytest.mark.parametrize("stage", sorted(STAGES))
def test_committed_metrics_are_the_headline_of_the_committed_results(stage: str) -> None:
    """Once the stages ran with the split, the metrics file is exactly the results' headline."""
    results = st.results_path(stage, ROOT)
    if not results.is_file():
        pytest.skip("results not regenerated yet: reports/metrics still holds the full results")
    metrics = json.loads(st.metrics_path(stage, ROOT).read_text())
    assert metrics == headlines.headline(stage, json.loads(results.read_text()))


def _leaves(node: object):
    if isinstance(node, dict):
        for value in node.values():
            yield from _leaves(value)
    else:
        yield node


def test_specific_and_transfer_headlines_keep_both_views_and_the_baselines() -> None:
    errors = ("mae_kg", "rer1_pct", "mape_max_pct")
    for stage in ("specific", "transfer"):
        keys = set(headlines.HEADLINES[stage])
        for prefix in ("test_views", "baselines.mechanical", "baselines.trees"):
            for view in ("random", "held_out_loadings"):
                assert {f"{prefix}.{view}.{e}" for e in errors} <= keys, (stage, prefix, view)


def test_ground_truth_is_read_by_no_downstream_stage() -> None:
    for name, spec in STAGES.items():
        if name == "simulate":
            continue
        for dep in spec.get("deps", []):
            assert not dep.startswith("data/truth"), f"stage {name} reads ground truth"
    offenders = []
    library = (ROOT / "src" / "lib").rglob("*.py")
    for path in [*library, *NOTEBOOKS]:
        rel = path.relative_to(ROOT).parts
        if "sim" in rel or path.name in {"00_simulate.ipynb", "paths.py"}:
            continue  # the simulator, its stage, and the module naming every location
        text = path.read_text()
        if "data/truth" in text or "truth_dir" in text or "paths.TRUTH" in text:
            offenders.append(path.name)
    assert not offenders, f"only the simulator may touch data/truth: {offenders}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_committed_notebook_has_no_outputs(path: Path) -> None:
    notebook = json.loads(path.read_text())
    dirty = [
        i
        for i, cell in enumerate(notebook["cells"])
        if cell["cell_type"] == "code" and (cell.get("outputs") or cell.get("execution_count"))
    ]
    assert not dirty, f"{path.name}: cells {dirty} carry outputs; clear them before committing"


def _parameters_cell_defaults(path: Path) -> dict:
    notebook = json.loads(path.read_text())
    tagged = [c for c in notebook["cells"] if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(tagged) == 1, f"{path.name} needs exactly one cell tagged 'parameters'"
    source = "".join(tagged[0]["source"])
    defaults = {}
    for node in ast.parse(source).body:
        assert isinstance(node, ast.Assign) and len(node.targets) == 1, source
        defaults[node.targets[0].id] = ast.literal_eval(node.value)
    return defaults


@pytest.mark.parametrize("name", sorted(STAGES))
def test_parameters_cell_defaults_are_the_default_profile(name: str) -> None:
    """So that the notebook runs top to bottom in JupyterLab as the default profile."""
    if st.load_params(ROOT).get("profile") != "default":
        pytest.skip("params.yaml holds another profile")
    defaults = _parameters_cell_defaults(st.notebook_path(name, ROOT))
    expected = st.notebook_parameters(name, ROOT)
    assert defaults == expected


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_notebook_is_a_stage(path: Path) -> None:
    assert path.stem.split("_", 1)[1] in STAGES, f"{path.name} is not run by any dvc.yaml stage"


MAX_NOTEBOOK_CODE_LINES = 100  # a stage notebook is a thin client of the library


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_is_thin_no_definitions_and_few_code_lines(path: Path) -> None:
    """Logic lives in src/lib (tested, linted); a notebook calls it and shows the results."""
    cells = [c for c in json.loads(path.read_text())["cells"] if c["cell_type"] == "code"]
    source = "\n".join("".join(c["source"]) for c in cells)
    tree = ast.parse(source)
    defined = [
        node.name if not isinstance(node, ast.Lambda) else "lambda"
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef | ast.Lambda)
    ]
    assert not defined, f"{path.name} defines {defined}: move them into src/lib"
    n_lines = sum(len("".join(c["source"]).splitlines()) for c in cells)  # parameters included
    assert n_lines <= MAX_NOTEBOOK_CODE_LINES, f"{path.name} has {n_lines} code lines"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_starts_with_its_h1(path: Path) -> None:
    """Its title (the HTML report's <title>): ``# NN · <title>`` in a first markdown cell."""
    first = json.loads(path.read_text())["cells"][0]
    assert first["cell_type"] == "markdown", f"{path.name} must open with a markdown cell"
    line = "".join(first["source"]).splitlines()[0] if first["source"] else ""
    number = path.name[:2]
    assert line.startswith(f"# {number} · "), f"{path.name} must start with '# {number} · <title>'"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_marks_its_summary(path: Path) -> None:
    """Some cell is tagged ``summary``: the HTML report shows it right after the H1."""
    cells = json.loads(path.read_text())["cells"]
    tagged = [c for c in cells if "summary" in c.get("metadata", {}).get("tags", [])]
    assert tagged, f"{path.name}: tag the cell(s) with the result and its meaning 'summary'"
