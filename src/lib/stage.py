"""The stage convention every pipeline stage follows.

A stage is ``notebooks/NN_<stage>.ipynb`` run by papermill with the parameters that
``dvc.yaml`` declares for it (taken from ``params.yaml``), so DVC tracks exactly what the
notebook receives. It leaves the executed notebook in ``reports/executed/``, a reader's HTML
rendering (code hidden) in ``reports/NN_<stage>.html``, its figures in
``reports/figures/<stage>/``, everything it found in ``reports/results/<stage>.json`` and its
headline numbers (``lib.headlines``) in ``reports/metrics/<stage>.json``, the DVC metrics.

Run one stage with ``tools/stage <stage>`` (what ``dvc.yaml`` calls; it runs
``python -m lib.stage <stage>`` with the checkout's own ``.venv``). The cells' printed output
streams to the console as it comes, each line prefixed ``[<stage>]``.

The HTML report is the executed notebook rearranged for a reader (the executed ``.ipynb`` stays
as it ran): its ``<title>`` is the notebook's first H1; a cell's printed output longer than
``FOLD_LINES`` lines is folded into a ``<details>`` block ("log (N lines)"); and cells tagged
``summary`` (the headline result and what it means) move to directly after the notebook's first
cell (its H1 and introduction), so a reader meets the result first. Tag a ``## What it means``
heading together with the cell that displays it, so they move together, in their order.
"""

from __future__ import annotations

import contextlib
import copy
import html as html_lib
import json
import math
import os
import re
import signal
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from lib import paths

KERNEL_NAME = "python3"
_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_OFFLINE_MARKER = "<!-- rendered offline by lib.stage: no external scripts -->"
TITLE_SUFFIX = " — Adaptive payload estimation"  # every HTML report's <title> ends so
FOLD_LINES = 15  # a cell's printed output longer than this is folded in the HTML report
SUMMARY_TAG = "summary"  # cells tagged so come first in the HTML report (module docstring)


STAGE_BUDGET_MIN = {
    "simulate": 2.0,
    "decode": 1.0,
    "autocorrelation": 0.5,
    "feature_importance": 1.5,
    "mechanical": 2.0,
    "specific": 5.0,
    "transfer": 6.0,
    "classifiers": 3.0,
    "lifts": 3.0,
    "universal": 6.0,
    "report": 1.0,
}
"""Wall-clock budget per stage of the default profile on 2 cores, minutes (DEVELOPERS.md; it
gives autocorrelation + feature importance 2 together, the report none: 1 here)."""


class StageError(RuntimeError):
    """A stage could not be set up or its notebook failed."""


def project_root(start: Path | None = None) -> Path:
    """The directory holding ``dvc.yaml``, searched upward from ``start`` (default: cwd)."""
    here = (start or Path.cwd()).resolve()
    for candidate in (here, *here.parents):
        if (candidate / "dvc.yaml").is_file() and (candidate / "params.yaml").is_file():
            return candidate
    raise StageError(f"no dvc.yaml + params.yaml found in {here} or any parent directory")


def load_params(root: Path | None = None) -> dict[str, Any]:
    """``params.yaml`` as a dict."""
    path = (root or project_root()) / "params.yaml"
    with path.open() as handle:
        params = yaml.safe_load(handle) or {}
    if not isinstance(params, dict):
        raise StageError(f"{path} must hold a mapping at the top level")
    return params


def stage_spec(stage: str, root: Path | None = None) -> dict[str, Any]:
    """The ``dvc.yaml`` entry of ``stage``."""
    path = (root or project_root()) / "dvc.yaml"
    with path.open() as handle:
        stages = (yaml.safe_load(handle) or {}).get("stages", {})
    if stage not in stages:
        known = ", ".join(sorted(stages)) or "none"
        raise StageError(f"unknown stage {stage!r} in {path}; known stages: {known}")
    return stages[stage]


def notebook_path(stage: str, root: Path | None = None) -> Path:
    """``notebooks/NN_<stage>.ipynb``; exactly one must exist."""
    root = root or project_root()
    matches = sorted((root / "notebooks").glob(f"[0-9][0-9]_{stage}.ipynb"))
    if len(matches) != 1:
        raise StageError(
            f"stage {stage!r} needs exactly one notebooks/NN_{stage}.ipynb, found {len(matches)}"
        )
    return matches[0]


def _lookup(params: Mapping[str, Any], dotted: str) -> Any:
    node: Any = params
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise StageError(f"parameter {dotted!r} declared in dvc.yaml is not in params.yaml")
        node = node[part]
    return node


def declared_param_keys(spec: Mapping[str, Any]) -> list[str]:
    """The params.yaml keys a dvc.yaml stage declares (other params files are not allowed)."""
    keys: list[str] = []
    for entry in spec.get("params", []) or []:
        if isinstance(entry, str):
            keys.append(entry)
        elif isinstance(entry, Mapping):
            for file_name, file_keys in entry.items():
                if file_name != "params.yaml":
                    raise StageError(f"stage params must come from params.yaml, not {file_name}")
                keys.extend(file_keys or [])
        else:
            raise StageError(f"cannot read params entry {entry!r}")
    return keys


def notebook_parameters(stage: str, root: Path | None = None) -> dict[str, Any]:
    """The papermill parameters of ``stage``: its declared params, sections flattened.

    A declared section (a mapping, e.g. ``simulate``) contributes its keys as variables; a
    declared scalar or list (e.g. ``seed``) contributes one variable named after its last key.
    """
    root = root or project_root()
    params = load_params(root)
    result: dict[str, Any] = {}
    origin: dict[str, str] = {}
    for key in declared_param_keys(stage_spec(stage, root)):
        value = _lookup(params, key)
        items = value.items() if isinstance(value, Mapping) else [(key.split(".")[-1], value)]
        for name, item in items:
            if not str(name).isidentifier():
                raise StageError(f"parameter {key}.{name} is not a valid Python name")
            if name in result:
                raise StageError(f"parameter {name!r} comes from both {origin[name]} and {key}")
            result[name] = item
            origin[name] = key
    result["stage"] = stage
    return result


def executed_path(stage: str, root: Path | None = None) -> Path:
    """Where the executed notebook of ``stage`` goes."""
    root = root or project_root()
    return paths.executed_dir(root) / notebook_path(stage, root).name


def html_path(stage: str, root: Path | None = None) -> Path:
    """Where the HTML report of ``stage`` goes."""
    root = root or project_root()
    return paths.reports_dir(root) / notebook_path(stage, root).with_suffix(".html").name


def metrics_path(stage: str, root: Path | None = None) -> Path:
    """``reports/metrics/<stage>.json``: the stage's headline (``lib.headlines``), DVC metrics."""
    return paths.metrics_file(stage, root or project_root())


def results_path(stage: str, root: Path | None = None) -> Path:
    """``reports/results/<stage>.json``: everything the stage found (what the report reads)."""
    return paths.results_file(stage, root or project_root())


def timing_path(stage: str, root: Path | None = None) -> Path:
    """``reports/timing/<stage>.json``: wall time of the last run (not a metric: it varies)."""
    return paths.timing_file(stage, root or project_root())


def figure_dir(stage: str, root: Path | None = None) -> Path:
    """``reports/figures/<stage>/``, created on demand."""
    path = paths.figures_dir(stage, root or project_root())
    path.mkdir(parents=True, exist_ok=True)
    return path


def record_timing(stage: str, values: Mapping[str, Any], root: Path | None = None) -> Path:
    """Add wall-clock figures of this run (speeds, real-time factors) to its timing file.

    They vary from run to run on the same machine, so they are kept out of the DVC metrics
    (``dvc metrics diff`` would always show them); the runner adds ``wall_s`` at the end.
    """
    path = timing_path(stage, root)
    path.parent.mkdir(parents=True, exist_ok=True)
    current = json.loads(path.read_text()) if path.is_file() else {}
    path.write_text(json.dumps({**current, **_plain(dict(values), "timing")}, indent=2) + "\n")
    return path


def _plain(value: Any, where: str) -> Any:
    """JSON-ready copy of ``value``; numpy scalars become numbers, NaN is refused."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if hasattr(value, "tolist") and not isinstance(value, str):
        return _plain(value.tolist(), where)
    if isinstance(value, bool) or value is None or isinstance(value, str | int):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise StageError(f"metric {where} is {value}; metrics must be finite numbers")
        return value
    raise StageError(f"metric {where} has unsupported type {type(value).__name__}")


def _write_json(path: Path, value: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(value, indent=2, sort_keys=True) + "\n")


def write_metrics(stage: str, metrics: Mapping[str, Any], root: Path | None = None) -> Path:
    """Write all of ``metrics`` to the results file, then its headline (``lib.headlines``) to
    the DVC metrics file; returns the results file (called from the stage's notebook)."""
    from lib import headlines

    results = _plain(metrics, stage)
    path = results_path(stage, root)
    _write_json(path, results)
    _write_json(metrics_path(stage, root), headlines.headline(stage, results))
    return path


def report_title(notebook: Any, fallback: str) -> str:
    """The HTML ``<title>``: the notebook's first H1 (else ``fallback``) plus the study's name."""
    for cell in notebook.cells:
        if cell.cell_type != "markdown":
            continue
        for line in "".join(cell.source).splitlines():
            if line.startswith("# "):
                return line[2:].strip().replace("`", "").replace("*", "") + TITLE_SUFFIX
    return fallback + TITLE_SUFFIX


def _coalesced(outputs: list) -> list:
    """``outputs`` with consecutive stream outputs of one name joined (the kernel splits them)."""
    merged: list = []
    for output in outputs:
        previous = merged[-1] if merged else None
        if (
            output.output_type == "stream"
            and previous is not None
            and previous.output_type == "stream"
            and previous.name == output.name
        ):
            previous.text = "".join(previous.text) + "".join(output.text)
        else:
            merged.append(output)
    return merged


def fold_long_streams(notebook: Any, max_lines: int = FOLD_LINES) -> Any:
    """Fold every cell's printed output longer than ``max_lines`` into a ``<details>`` block
    ("log (N lines)"), so the long training logs do not bury the tables after them."""
    import nbformat

    for cell in notebook.cells:
        if cell.cell_type != "code":
            continue
        outputs = []
        for output in _coalesced(list(cell.get("outputs", []))):
            text = "".join(output.text) if output.output_type == "stream" else ""
            n_lines = len(text.splitlines())
            if output.output_type != "stream" or n_lines <= max_lines:
                outputs.append(output)
                continue
            body = html_lib.escape(_ANSI.sub("", text))
            where = "" if output.name == "stdout" else f" {output.name}"
            folded = (
                f'<details class="stage-log"><summary>log{where} ({n_lines} lines)</summary>'
                f"<pre>{body}</pre></details>"
            )
            outputs.append(nbformat.v4.new_output("display_data", data={"text/html": folded}))
        cell.outputs = outputs
    return notebook


def summary_first(notebook: Any) -> Any:
    """Move the cells tagged ``summary`` (in their order) to directly after the first cell."""
    cells = list(notebook.cells)
    if len(cells) < 2:
        return notebook
    tagged = [c for c in cells[1:] if SUMMARY_TAG in c.get("metadata", {}).get("tags", [])]
    rest = [c for c in cells[1:] if not any(c is t for t in tagged)]
    notebook.cells = [cells[0], *tagged, *rest]
    return notebook


def reader_notebook(notebook: Any, fallback_title: str) -> Any:
    """A copy of an executed notebook arranged for readers: titled, logs folded, summary first."""
    reader = copy.deepcopy(notebook)
    reader.metadata["title"] = report_title(reader, fallback_title)
    return summary_first(fold_long_streams(reader))


def render_html(executed: Path, out_html: Path) -> Path:
    """Render an executed notebook for readers (``reader_notebook``): inputs hidden, images
    inline, no CDN scripts."""
    import nbformat
    from nbconvert import HTMLExporter

    notebook = nbformat.read(executed, as_version=4)
    number, _, name = Path(executed).stem.partition("_")
    reader = reader_notebook(notebook, f"{number} {name}".strip())
    exporter = HTMLExporter(
        template_name="lab",
        exclude_input=True,
        exclude_input_prompt=True,
        exclude_output_prompt=True,
        embed_images=True,
    )
    body, _ = exporter.from_notebook_node(reader)
    out_html.parent.mkdir(parents=True, exist_ok=True)
    out_html.write_text(make_offline(body))
    return out_html


# <script src="http..."> tags, and inline scripts that import from a URL (nbconvert's mermaid).
_EXTERNAL_SCRIPT = re.compile(
    r"<script\b[^>]*\bsrc=[\"']https?://[^>]*>\s*</script>"
    r"|<script\b[^>]*>(?:(?!</script>).)*?import\(\s*[\"']https?://(?:(?!</script>).)*</script>",
    re.IGNORECASE | re.DOTALL,
)
_EXTERNAL_LINK = re.compile(r"<link[^>]*\bhref=[\"']https?://[^\"']*[\"'][^>]*/?>", re.IGNORECASE)


def make_offline(html: str) -> str:
    """Drop external scripts and stylesheets (MathJax, require.js) so the page reads offline."""
    html = _EXTERNAL_SCRIPT.sub("", html)
    html = _EXTERNAL_LINK.sub("", html)
    return html.replace("</head>", f"{_OFFLINE_MARKER}\n</head>", 1)


KERNEL_WARNING_FILTERS = ("ignore:IProgress not found:Warning",)
"""The kernel's ``PYTHONWARNINGS``, each matching one message (not a category): ``import optuna``
imports ``tqdm.auto``, which warns in a kernel without ipywidgets about a bar nobody shows."""


def _use_own_kernel() -> None:
    """Make kernel ``python3`` resolve to this interpreter, whatever user kernelspecs exist, and
    give it ``KERNEL_WARNING_FILTERS``."""
    own = Path(sys.prefix) / "share" / "jupyter"
    paths = [str(own), *[p for p in os.environ.get("JUPYTER_PATH", "").split(os.pathsep) if p]]
    os.environ["JUPYTER_PATH"] = os.pathsep.join(dict.fromkeys(paths))
    src = str(Path(__file__).resolve().parents[1])
    python_path = [src, *[p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]]
    os.environ["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(python_path))
    filters = [f for f in os.environ.get("PYTHONWARNINGS", "").split(",") if f]
    os.environ["PYTHONWARNINGS"] = ",".join(dict.fromkeys([*filters, *KERNEL_WARNING_FILTERS]))


def _kernel_config() -> Any:
    """The kernel manager's config: CurveZMQ-encrypted transport (keys from jupyter_client),
    so the kernel no longer warns "running over TCP without encryption" on every stage."""
    import zmq
    from traitlets.config import Config

    if not zmq.has("curve"):
        return Config()
    return Config({"KernelManager": {"transport_encryption": "auto"}})


class LinePrefixer:
    """A text sink for a cell's stream output: each complete line goes to ``target`` at once as
    ``<prefix> <line>`` (a progress line redrawn with ``\\r`` shows its last state)."""

    def __init__(self, prefix: str, target: Any) -> None:
        self.prefix, self.target, self._pending = prefix, target, ""

    def write(self, text: str) -> int:
        """Buffer ``text``; emit the lines it completes."""
        *lines, self._pending = (self._pending + text).split("\n")
        for line in lines:
            self._emit(line)
        return len(text)

    def _emit(self, line: str) -> None:
        shown = [part for part in line.split("\r") if part]
        self.target.write(f"{self.prefix} {shown[-1] if shown else ''}\n")
        self.target.flush()

    def flush(self) -> None:
        """Lines are written as they complete; a partial one waits for its end (``close``)."""
        self.target.flush()

    def close(self) -> None:
        """Emit a last line that did not end with a newline."""
        if self._pending:
            self._emit(self._pending)
            self._pending = ""


def run_stage(stage: str, root: Path | None = None) -> dict[str, Any]:
    """Execute the stage's notebook (its printed output streamed to the console), render its
    HTML, and check that it wrote its results and metrics."""
    import papermill
    from papermill.exceptions import PapermillExecutionError

    root = root or project_root()
    source = notebook_path(stage, root)
    parameters = notebook_parameters(stage, root)
    executed = executed_path(stage, root)
    executed.parent.mkdir(parents=True, exist_ok=True)
    written = [results_path(stage, root), metrics_path(stage, root)]
    for path in written:
        path.unlink(missing_ok=True)
    timing = timing_path(stage, root)
    timing.unlink(missing_ok=True)  # the notebook may add figures with ``record_timing``
    _use_own_kernel()
    started = time.perf_counter()
    print(f"[{stage}] running {source.relative_to(root)} with {len(parameters)} parameters")
    out, err = LinePrefixer(f"[{stage}]", sys.stdout), LinePrefixer(f"[{stage}]", sys.stderr)
    failure: PapermillExecutionError | None = None
    try:
        papermill.execute_notebook(
            str(source),
            str(executed),
            parameters=parameters,
            kernel_name=KERNEL_NAME,
            language="python",
            cwd=str(root),
            progress_bar=False,  # the cells' own output streams instead
            log_output=False,
            stdout_file=out,
            stderr_file=err,
            report_mode=False,
            config=_kernel_config(),
        )
    except PapermillExecutionError as error:
        failure = error
    finally:
        out.close()
        err.close()
    html = render_html(executed, html_path(stage, root))
    wall_s = time.perf_counter() - started
    if failure is not None:
        raise StageError(
            f"stage {stage!r} failed in cell {failure.exec_count}: {failure.ename}: "
            f"{failure.evalue}\n{_ANSI.sub('', ''.join(failure.traceback[-3:]))}\n"
            f"(executed notebook: {executed}; report: {html})"
        ) from None
    for path in written:
        if not path.is_file():
            raise StageError(
                f"stage {stage!r} finished but did not write {path} (lib.stage.write_metrics)"
            )
    record: dict[str, Any] = {"stage": stage, "wall_s": round(wall_s, 2)}
    if stage in STAGE_BUDGET_MIN:  # of the default profile's budget (2 cores)
        record["budget_used_fraction"] = round(wall_s / (60.0 * STAGE_BUDGET_MIN[stage]), 3)
    record_timing(stage, record, root)
    print(f"[{stage}] done in {wall_s:.1f} s -> {html.relative_to(root)}")
    return {"stage": stage, "wall_s": wall_s, "executed": executed, "html": html}


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (Linux ``/proc``), children before grandchildren."""
    found, queue = [], [pid]
    while queue:
        parent = queue.pop(0)
        for task in Path(f"/proc/{parent}/task").glob("*"):
            try:
                children = [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                continue
            found.extend(children)
            queue.extend(children)
    return found


def _end_with_the_runner(signum: int, _frame: object) -> None:
    """On SIGTERM/SIGHUP: stop the notebook kernel (and what it started) with the runner, so a
    killed stage leaves no process writing its outputs behind."""
    for pid in reversed(_descendants(os.getpid())):
        with contextlib.suppress(OSError):  # it may have ended by itself meanwhile
            os.kill(pid, signal.SIGKILL)
    print(f"error: stage stopped by signal {signum}; its kernel was ended", file=sys.stderr)
    os._exit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python -m lib.stage <stage>`` (``tools/stage <stage>`` runs it)."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m lib.stage <stage>   (or tools/stage <stage>)", file=sys.stderr)
        return 2
    for signum in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, _end_with_the_runner)
    try:
        run_stage(args[0])
    except StageError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
