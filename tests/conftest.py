"""Shared fixtures: the project root and a scratch stage project for runner tests."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def project_root() -> Path:
    """The repository under test."""
    return ROOT


def make_notebook(path: Path, parameters_src: str, body_cells: list[str]) -> None:
    """Write a minimal notebook with a tagged parameters cell (no outputs)."""
    import nbformat

    notebook = nbformat.v4.new_notebook()
    params = nbformat.v4.new_code_cell(parameters_src)
    params.metadata["tags"] = ["parameters"]
    notebook.cells = [params, *(nbformat.v4.new_code_cell(src) for src in body_cells)]
    notebook.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3"}
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(notebook, path)


@pytest.fixture()
def scratch_project(tmp_path: Path) -> Path:
    """A two-stage project following the stage convention, in a temporary directory."""
    (tmp_path / "dvc.yaml").write_text(
        "stages:\n"
        "  demo:\n    cmd: python -m lib.stage demo\n    params: [seed, demo]\n"
        "  broken:\n    cmd: python -m lib.stage broken\n    params: [seed]\n"
    )
    (tmp_path / "params.yaml").write_text(
        json.dumps({"seed": 7, "demo": {"n_items": 3, "label": "x"}})
    )
    make_notebook(
        tmp_path / "notebooks" / "00_demo.ipynb",
        "seed = 1\nn_items = 1\nlabel = 'a'\nstage = 'demo'",
        [
            "import sys\nimport lib.stage as st",
            "st.write_metrics(stage, {'n_items': n_items, 'seed': seed, "
            "'label': label, 'executable': sys.executable})",
        ],
    )
    make_notebook(
        tmp_path / "notebooks" / "01_broken.ipynb",
        "seed = 1\nstage = 'broken'",
        ["raise ValueError('the boom fell off')"],
    )
    return tmp_path


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:  # noqa: ANN001, ARG001
    """After the run: which bad-input kinds the decode corpus covered (tests/test_decode_corpus)."""
    import sys

    corpus = sys.modules.get("_corpus")
    if corpus is None or not corpus.COVERED:
        return
    terminalreporter.section("decode corpus: bad-input kinds covered")
    for line in corpus.coverage_table():
        terminalreporter.write_line(line)
