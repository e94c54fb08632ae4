"""The stage runner: parameters from dvc.yaml/params.yaml, papermill, HTML, metrics."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import yaml

from lib import stage as st


def test_parameters_are_the_declared_params_flattened(scratch_project: Path) -> None:
    params = st.notebook_parameters("demo", scratch_project)
    assert params == {"seed": 7, "n_items": 3, "label": "x", "stage": "demo"}


def test_undeclared_or_missing_param_is_an_error(scratch_project: Path) -> None:
    dvc_yaml = scratch_project / "dvc.yaml"
    dvc_yaml.write_text(dvc_yaml.read_text().replace("[seed, demo]", "[seed, nothing.here]"))
    with pytest.raises(st.StageError, match="nothing.here"):
        st.notebook_parameters("demo", scratch_project)


def test_colliding_parameter_names_are_an_error(scratch_project: Path) -> None:
    (scratch_project / "params.yaml").write_text(
        json.dumps({"seed": 1, "demo": {"seed": 2}, "other": 1})
    )
    with pytest.raises(st.StageError, match="seed"):
        st.notebook_parameters("demo", scratch_project)


def test_unknown_stage_lists_known_ones(scratch_project: Path) -> None:
    with pytest.raises(st.StageError, match="broken, demo"):
        st.stage_spec("nope", scratch_project)


def test_project_root_found_from_a_subdirectory(scratch_project: Path) -> None:
    assert st.project_root(scratch_project / "notebooks") == scratch_project.resolve()


def test_run_stage_writes_every_output(scratch_project: Path) -> None:
    result = st.run_stage("demo", scratch_project)
    metrics = json.loads((scratch_project / "reports/metrics/demo.json").read_text())
    assert metrics["n_items"] == 3 and metrics["seed"] == 7 and metrics["label"] == "x"
    assert Path(metrics["executable"]).resolve() == Path(sys.executable).resolve()
    assert (scratch_project / "reports/executed/00_demo.ipynb").is_file()
    html = (scratch_project / "reports/00_demo.html").read_text()
    assert "st.write_metrics" not in html, "code inputs must be hidden in the HTML report"
    assert "cdnjs" not in html and '<script src="http' not in html
    timing = json.loads((scratch_project / "reports/timing/demo.json").read_text())
    assert timing["wall_s"] > 0 and "budget_used_fraction" not in timing  # demo has no budget
    assert result["html"] == scratch_project / "reports/00_demo.html"


def test_a_stage_with_a_budget_records_the_share_it_used(
    scratch_project: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(st.STAGE_BUDGET_MIN, "demo", 2.0)
    st.run_stage("demo", scratch_project)
    timing = json.loads((scratch_project / "reports/timing/demo.json").read_text())
    assert timing["budget_used_fraction"] == pytest.approx(timing["wall_s"] / 120.0, abs=1e-3)


def test_every_pipeline_stage_has_a_budget() -> None:
    stages = yaml.safe_load((Path(__file__).parents[1] / "dvc.yaml").read_text())["stages"]
    assert set(stages) == set(st.STAGE_BUDGET_MIN)


def test_failing_cell_fails_the_stage_with_its_error(scratch_project: Path) -> None:
    with pytest.raises(st.StageError, match="ValueError: the boom fell off"):
        st.run_stage("broken", scratch_project)
    assert (scratch_project / "reports/01_broken.html").is_file()


def test_cli_exit_code_on_failure(scratch_project: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(scratch_project)
    assert st.main(["broken"]) == 1
    assert "the boom fell off" in capsys.readouterr().err


def test_write_metrics_refuses_nan_and_converts_numpy(tmp_path: Path) -> None:
    np = pytest.importorskip("numpy")
    (tmp_path / "dvc.yaml").write_text("stages: {}\n")
    (tmp_path / "params.yaml").write_text("{}\n")
    path = st.write_metrics("x", {"a": np.float64(1.5), "b": np.arange(2)}, tmp_path)
    assert json.loads(path.read_text()) == {"a": 1.5, "b": [0, 1]}
    with pytest.raises(st.StageError, match=r"x\.c"):
        st.write_metrics("x", {"c": float("nan")}, tmp_path)


def test_make_offline_strips_external_scripts() -> None:
    html = (
        "<html><head><script src='https://cdn.example/x.js'></script>"
        "<script type='module'>const m = await import(\"https://cdn.example/m.mjs\");</script>"
        "<script>var local = 1;</script></head><body></body></html>"
    )
    out = st.make_offline(html)
    assert "cdn.example" not in out and "var local = 1;" in out


def test_a_killed_runner_takes_its_kernel_with_it(scratch_project: Path) -> None:
    """SIGTERM to ``python -m lib.stage`` ends the notebook kernel too: nothing keeps writing."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from conftest import make_notebook

    beat = scratch_project / "beat.txt"
    make_notebook(
        scratch_project / "notebooks" / "00_demo.ipynb",
        "seed = 1\nn_items = 1\nlabel = 'a'\nstage = 'demo'",
        [
            "import time\nwhile True:\n"
            f"    open({str(beat)!r}, 'a').write('x')\n    time.sleep(0.05)"
        ],
    )
    env = {**os.environ, "PYTHONPATH": str(Path(st.__file__).resolve().parents[1])}
    runner = subprocess.Popen(
        [sys.executable, "-m", "lib.stage", "demo"], cwd=scratch_project, env=env
    )
    deadline = time.monotonic() + 120
    while not beat.exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert beat.exists(), "the kernel never started"
    runner.send_signal(signal.SIGTERM)
    assert runner.wait(timeout=30) == 128 + signal.SIGTERM
    time.sleep(0.3)
    size = beat.stat().st_size
    time.sleep(1.5)
    assert beat.stat().st_size == size, "the kernel kept writing after the runner was killed"


def test_wall_clock_figures_go_to_timing_not_metrics(scratch_project: Path) -> None:
    from conftest import make_notebook

    st.record_timing("demo", {"stale": 1.0}, scratch_project)  # a previous run's figure
    make_notebook(
        scratch_project / "notebooks" / "00_demo.ipynb",
        "seed = 1\nn_items = 1\nlabel = 'a'\nstage = 'demo'",
        [
            "import lib.stage as st",
            "st.write_metrics(stage, {'n_items': n_items})\n"
            "st.record_timing(stage, {'sequences_per_s': 1234.5})",
        ],
    )
    st.run_stage("demo", scratch_project)
    timing = json.loads(st.timing_path("demo", scratch_project).read_text())
    assert timing["sequences_per_s"] == 1234.5 and timing["wall_s"] > 0 and "stale" not in timing
    metrics = json.loads(st.metrics_path("demo", scratch_project).read_text())
    assert metrics == {"n_items": 3}
