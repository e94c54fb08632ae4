"""The stage runner: parameters from dvc.yaml/params.yaml, papermill, HTML, metrics."""

from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path
from typing import Any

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
    results = json.loads((scratch_project / "reports/results/demo.json").read_text())
    assert results["n_items"] == 3 and results["seed"] == 7 and results["label"] == "x"
    assert Path(results["executable"]).resolve() == Path(sys.executable).resolve()
    metrics = json.loads((scratch_project / "reports/metrics/demo.json").read_text())
    assert metrics == {}, "a stage without lib.headlines entry has an empty headline"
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
    assert path == st.results_path("x", tmp_path) == tmp_path / "reports/results/x.json"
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
    results = json.loads(st.results_path("demo", scratch_project).read_text())
    assert results == {"n_items": 3}


# --------------------------------------------------------------------------- results and headline


def _tmp_project(tmp_path: Path) -> Path:
    (tmp_path / "dvc.yaml").write_text("stages: {}\n")
    (tmp_path / "params.yaml").write_text("{}\n")
    return tmp_path


def test_write_metrics_puts_everything_in_results_and_the_headline_in_metrics(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from lib import headlines

    monkeypatch.setitem(headlines.HEADLINES, "x", ("views.*.mae_kg", "n"))
    found = {
        "n": 3,
        "views": {"a": {"mae_kg": 1.5, "text": "t"}, "b": {"mae_kg": 2}},
        "verdict": "reproduced",
    }
    path = st.write_metrics("x", found, _tmp_project(tmp_path))
    assert json.loads(path.read_text()) == found
    metrics = json.loads(st.metrics_path("x", tmp_path).read_text())
    assert metrics == {"n": 3, "views": {"a": {"mae_kg": 1.5}, "b": {"mae_kg": 2}}}


def test_a_missing_headline_key_fails_but_keeps_the_results(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from lib import headlines

    monkeypatch.setitem(headlines.HEADLINES, "x", ("views.a.rer1_pct",))
    with pytest.raises(st.StageError, match=r"views\.a\.rer1_pct"):
        st.write_metrics("x", {"views": {"a": {"mae_kg": 1.0}}}, _tmp_project(tmp_path))
    assert json.loads(st.results_path("x", tmp_path).read_text()) == {
        "views": {"a": {"mae_kg": 1.0}}
    }


@pytest.mark.parametrize(
    ("keys", "results", "named"),
    [
        (("a",), {"a": "text"}, "a"),
        (("a",), {"a": None}, "a"),
        (("a",), {"a": True}, "a"),
        (("a",), {"a": {"b": 1}}, "a"),
        (("a.b",), {"a": 1}, "a.b"),
        (("m.*.mae_kg",), {"m": {"L1": {"mae_kg": 1.0}, "L2": {}}}, "m.L2.mae_kg"),
        (("m.*",), {"m": {}}, "m"),
    ],
)
def test_headline_refuses_what_is_not_a_number(
    monkeypatch: pytest.MonkeyPatch, keys: tuple, results: dict, named: str
) -> None:
    from lib import headlines

    monkeypatch.setitem(headlines.HEADLINES, "x", keys)
    with pytest.raises(st.StageError, match=re.escape(named)):
        headlines.headline("x", results)


def test_optional_headline_keys_are_left_out_when_absent_or_none(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from lib import headlines

    keys = ("a.b?", "a.c?", "m.*.mae_kg?", "n")
    monkeypatch.setitem(headlines.HEADLINES, "x", keys)
    results = {"a": {"b": None}, "m": {"L1": {"mae_kg": 2.0}, "L2": {}}, "n": 3}
    assert headlines.headline("x", results) == {"m": {"L1": {"mae_kg": 2.0}}, "n": 3}
    results["a"]["b"] = "text"  # present but not a number: still refused
    with pytest.raises(st.StageError, match="a.b"):
        headlines.headline("x", results)


def test_run_stage_fails_when_the_notebook_wrote_no_results(scratch_project: Path) -> None:
    from conftest import make_notebook

    make_notebook(
        scratch_project / "notebooks" / "00_demo.ipynb",
        "seed = 1\nn_items = 1\nlabel = 'a'\nstage = 'demo'",
        [
            "import lib.stage as st\nst.metrics_path(stage).parent.mkdir(parents=True)\n"
            "st.metrics_path(stage).write_text('{}')"
        ],
    )
    with pytest.raises(st.StageError, match=r"did not write .*reports/results/demo\.json"):
        st.run_stage("demo", scratch_project)


# --------------------------------------------------------------------------- console output


def test_line_prefixer_emits_whole_lines_as_they_complete() -> None:
    import io

    target = io.StringIO()
    sink = st.LinePrefixer("[demo]", target)
    sink.write("epoch 1: 30")
    assert target.getvalue() == "", "a partial line waits for its end"
    sink.write("0 kg\nepoch 2\nbar 10%\rbar 100%\n")
    sink.write("last")
    sink.close()
    assert target.getvalue().splitlines() == [
        "[demo] epoch 1: 300 kg",
        "[demo] epoch 2",
        "[demo] bar 100%",
        "[demo] last",
    ]


def test_cell_output_streams_to_the_console_prefixed_and_the_kernel_is_quiet(
    scratch_project: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    """Printed lines reach the runner's console as they happen (each ``[stage]``-prefixed); the
    kernel's TCP warning and tqdm's IProgress warning (``import optuna``) are gone."""
    from conftest import make_notebook

    make_notebook(
        scratch_project / "notebooks" / "00_demo.ipynb",
        "seed = 1\nn_items = 1\nlabel = 'a'\nstage = 'demo'",
        [
            "import sys\nprint('trial 1 of 3')\nprint('trial 2 of 3')\n"
            "print('careful', file=sys.stderr)",
            "import tqdm.auto  # what optuna imports",
            "import lib.stage as st\nst.write_metrics(stage, {'n_items': n_items})",
        ],
    )
    st.run_stage("demo", scratch_project)
    out, err = capfd.readouterr()
    assert "[demo] trial 1 of 3\n[demo] trial 2 of 3\n" in out
    assert "[demo] careful" in err
    assert "without encryption" not in out + err
    executed = st.executed_path("demo", scratch_project).read_text()
    assert "IProgress" not in executed and "IProgress" not in out + err


# --------------------------------------------------------------------------- HTML for readers


def _synthetic_notebook(h1: str | None = "# 03 · Demo — a `small` *study*") -> Any:
    import nbformat

    v4 = nbformat.v4
    intro = v4.new_markdown_cell(f"{h1}\n\nWhat this is." if h1 else "No heading here.")
    log = v4.new_code_cell("train()")
    log.outputs = [
        v4.new_output("stream", name="stdout", text="".join(f"epoch {i}\n" for i in range(10))),
        v4.new_output("stream", name="stdout", text="".join(f"epoch {i}\n" for i in range(10, 20))),
    ]
    short = v4.new_code_cell("print('short')")
    short.outputs = [v4.new_output("stream", name="stdout", text="one line\n")]
    heading = v4.new_markdown_cell("## What it means")
    meaning = v4.new_code_cell("display(Markdown(...))")
    meaning.outputs = [v4.new_output("display_data", data={"text/markdown": "**The result.**"})]
    for cell in (heading, meaning):
        cell.metadata["tags"] = ["summary"]
    notebook = v4.new_notebook()
    notebook.cells = [intro, log, short, heading, meaning]
    return notebook


def test_reader_notebook_titles_folds_and_puts_the_summary_first() -> None:
    notebook = _synthetic_notebook()
    reader = st.reader_notebook(notebook, "03 demo")
    assert reader.metadata["title"] == "03 · Demo — a small study — Adaptive payload estimation"
    sources = [c.source for c in reader.cells]
    assert sources == [
        notebook.cells[0].source,
        "## What it means",
        "display(Markdown(...))",
        "train()",
        "print('short')",
    ]
    (folded,) = reader.cells[3].outputs
    assert folded.output_type == "display_data"
    html = folded.data["text/html"]
    assert html.startswith("<details") and "<summary>log (20 lines)</summary>" in html
    assert "epoch 0" in html and "epoch 19" in html
    assert reader.cells[4].outputs[0].output_type == "stream", "short output stays as it is"
    assert [c.source for c in notebook.cells][1] == "train()", "the executed notebook is kept"
    assert len(notebook.cells[1].outputs) == 2


def test_title_falls_back_to_the_stage_name() -> None:
    assert st.report_title(_synthetic_notebook(h1=None), "03 demo") == (
        "03 demo — Adaptive payload estimation"
    )


def test_render_html_sets_title_folds_logs_and_orders_summary_first(tmp_path: Path) -> None:
    import nbformat

    executed = tmp_path / "03_demo.ipynb"
    nbformat.write(_synthetic_notebook(), executed)
    html = st.render_html(executed, tmp_path / "03_demo.html").read_text()
    assert "<title>03 · Demo — a small study — Adaptive payload estimation</title>" in html
    assert "<summary>log (20 lines)</summary>" in html
    assert html.index("The result.") < html.index("log (20 lines)") < html.index("one line")


# --------------------------------------------------------------------------- the launcher

LAUNCHER = Path(__file__).resolve().parents[1] / "tools" / "stage"


def test_the_launcher_is_an_executable_posix_script() -> None:
    assert LAUNCHER.read_text().startswith("#!/bin/sh\n")
    assert os.access(LAUNCHER, os.X_OK), "tools/stage must be executable (chmod +x, git 100755)"


def test_the_launcher_without_a_venv_says_to_run_make_env(tmp_path: Path) -> None:
    import shutil
    import subprocess

    (tmp_path / "tools").mkdir()
    shutil.copy2(LAUNCHER, tmp_path / "tools" / "stage")
    empty = tmp_path / "no-python-here"
    empty.mkdir()
    done = subprocess.run(
        ["/bin/sh", str(tmp_path / "tools" / "stage"), "demo"],
        env={"PATH": str(empty)},
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 127
    assert "make env" in done.stderr and str(tmp_path / ".venv/bin/python") in done.stderr


def _fake_python(path: Path) -> None:
    """An executable standing in for a venv's python: it prints what it was asked to run."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('#!/bin/sh\necho "venv python $*"\necho "PYTHONPATH=$PYTHONPATH"\n')
    path.chmod(0o755)


@pytest.mark.parametrize("layout", ["checkout", "dvc_exp_temp_copy"])
def test_the_launcher_runs_the_checkouts_venv_whatever_path_holds(
    tmp_path: Path, layout: str
) -> None:
    """In a checkout its own ``.venv``; in the copy ``dvc exp run --temp`` makes under
    ``.dvc/tmp/exps/`` (no ``.venv`` there) the workspace's."""
    import shutil
    import subprocess

    workspace = tmp_path.resolve() / "workspace"
    root = workspace if layout == "checkout" else workspace / ".dvc/tmp/exps/standalone/tmp1"
    (root / "tools").mkdir(parents=True)
    shutil.copy2(LAUNCHER, root / "tools" / "stage")
    _fake_python(workspace / ".venv" / "bin" / "python")
    empty = tmp_path / "no-python-here"
    empty.mkdir()
    done = subprocess.run(
        [str(root / "tools" / "stage"), "demo"],
        env={"PATH": str(empty), "PYTHONPATH": "/elsewhere"},
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [
        "venv python -m lib.stage demo",
        f"PYTHONPATH={root}/src:/elsewhere",
    ]
