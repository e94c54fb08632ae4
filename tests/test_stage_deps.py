"""Stage deps by construction: the import closure, the dvc.yaml rewrite, and the boundaries."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest

from lib import stage_deps as sd

ROOT = Path(__file__).resolve().parents[1]
LIB = ROOT / "src" / "lib"
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def _notebook(path: Path, *cells: str) -> None:
    code = [{"cell_type": "code", "source": c.splitlines(keepends=True)} for c in cells]
    _write(path, json.dumps({"cells": [{"cell_type": "markdown", "source": ["x"]}, *code]}))


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    """A tiny project: lib.a imports lib.sub.b inside a function, lib.sub.b imports lib.c."""
    _write(tmp_path / "src/lib/__init__.py", "")
    _write(tmp_path / "src/lib/a.py", "def f():\n    from lib.sub import b\n")
    _write(tmp_path / "src/lib/sub/__init__.py", "")
    _write(tmp_path / "src/lib/sub/b.py", "from lib.c import VALUE\n")
    _write(tmp_path / "src/lib/c.py", "VALUE = 1\n")
    _write(tmp_path / "src/lib/unused.py", "")
    return tmp_path


def _rel(files: set[Path], root: Path) -> set[str]:
    return {p.relative_to(root).as_posix() for p in files}


def test_closure_is_transitive_and_includes_packages(tree: Path) -> None:
    got = _rel(sd.import_closure("from lib import a\nimport numpy\n", tree), tree)
    assert got == {
        "src/lib/__init__.py",
        "src/lib/a.py",
        "src/lib/sub/__init__.py",
        "src/lib/sub/b.py",
        "src/lib/c.py",
    }


def test_from_import_of_a_name_is_not_a_module(tree: Path) -> None:
    got = _rel(sd.import_closure("from lib.c import VALUE\n", tree), tree)
    assert got == {"src/lib/__init__.py", "src/lib/c.py"}


def test_notebook_source_reads_code_cells_and_blanks_magics(tmp_path: Path) -> None:
    _notebook(tmp_path / "n.ipynb", "%matplotlib inline\nfrom lib import a", "!ls\nx = 1")
    source = sd.notebook_source(tmp_path / "n.ipynb")
    ast.parse(source)
    assert "from lib import a" in source and "matplotlib" not in source and "ls" not in source


DVC_YAML = """stages:
  one: # a comment that must survive
    cmd: python -m lib.stage one
    deps:
      - notebooks/00_one.ipynb
      - src/lib/old.py
      - data/decoded
      - ${x.dir}
    params:
      - seed
  two:
    cmd: python -m lib.stage two
    deps:
      - data/raw
"""


def test_rewrite_replaces_code_deps_and_keeps_data_and_comments() -> None:
    text = sd.rewrite(DVC_YAML, {"one": ["notebooks/00_one.ipynb", "src/lib/new.py"]})
    assert "# a comment that must survive" in text
    assert "src/lib/old.py" not in text
    one = text.split("  two:")[0]
    assert one.index("src/lib/new.py") < one.index("data/decoded") < one.index("${x.dir}")
    assert text.split("  two:")[1] == DVC_YAML.split("  two:")[1]


def test_differences_name_missing_and_extra(tree: Path) -> None:
    _notebook(tree / "notebooks/00_one.ipynb", "from lib import a")
    _write(tree / "src/lib/stage.py", "")
    _write(tree / "params.yaml", "seed: 1\n")
    _write(tree / "dvc.yaml", DVC_YAML.split("  two:")[0])
    diff = sd.differences(tree)["one"]
    assert "src/lib/old.py" in diff["extra"]
    assert {"src/lib/a.py", "src/lib/c.py", "src/lib/stage.py"} <= set(diff["missing"])
    sd.write(tree)
    assert sd.differences(tree) == {}


def test_dvc_yaml_code_deps_are_complete() -> None:
    """A stage that imports a module missing from its deps would go stale silently."""
    diff = sd.differences(ROOT)
    assert not diff, f"stale dvc.yaml deps (run `python -m lib.stage_deps write`): {diff}"


# --------------------------------------------------------------------------- boundaries


def _direct_imports(path: Path) -> set[str]:
    source = sd.notebook_source(path) if path.suffix == ".ipynb" else path.read_text()
    return sd._imports_in(ast.parse(source))


def _outside_sim() -> list[Path]:
    modules = [p for p in LIB.rglob("*.py") if "sim" not in p.relative_to(LIB).parts]
    return [*modules, *(n for n in NOTEBOOKS if n.name != "00_simulate.ipynb")]


@pytest.mark.parametrize("path", _outside_sim(), ids=lambda p: p.name)
def test_nothing_outside_the_simulator_imports_it(path: Path) -> None:
    sim = sorted(n for n in _direct_imports(path) if n == "lib.sim" or n.startswith("lib.sim."))
    assert not sim, f"{path.name} imports the simulator ({sim}); only stage 00 may"


@pytest.mark.parametrize("name", ["bus.py", "manifest.py", "cluster.py"])
def test_bus_and_raw_tables_import_nothing_of_lib(name: str) -> None:
    assert _direct_imports(LIB / name) == set()


def test_decode_depends_on_the_bus_and_its_raw_tables_alone() -> None:
    """Decode reads logs (lib.bus) and the raw folder's tables (lib.manifest), and runs its
    tasks where lib.cluster says; nothing else."""
    closure = _rel(sd.import_closure("import lib.decode", ROOT), ROOT)
    assert closure == {
        "src/lib/__init__.py",
        "src/lib/decode.py",
        "src/lib/bus.py",
        "src/lib/cluster.py",
        "src/lib/manifest.py",
    }
