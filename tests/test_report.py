"""The study page (lib.report): collected results, thesis tables, index.html, its links.

Unit tests run on a synthetic reports/ tree. ``test_index_in_headless_chromium`` opens the page
in a headless Chromium when one is on PATH and skips otherwise (``make test`` installs it with
tools/ensure_chromium.sh; this test installs nothing). Set ``REPORT_SKIP_BROWSER=1`` to skip it.
"""

from __future__ import annotations

import hashlib
import html
import json
import os
import re
import shutil
import subprocess
from pathlib import Path
from urllib.parse import urlsplit
from urllib.request import url2pathname

import matplotlib.pyplot as plt
import pytest

from lib import draws, report
from lib.thesis import THESIS_CITATION, THESIS_FINDINGS, THESIS_TABLE_3_1, THESIS_TABLE_4_1

ROOT = Path(__file__).resolve().parents[1]
FACTS = {
    "profile": "smoke",
    "seed": 7,
    "seeds": {"seed": 7, "feature_importance.train_seeds": [0, 1]},
    "git_commit": "0123456789abcdef0123456789abcdef01234567",
    "git_dirty": True,
    "git_changes": {"inputs": ["src/lib/models.py"], "outputs": ["reports/index.html"]},
    "dvc_lock": {
        "sha256": "ab" * 32,
        "stages_checked": ["mechanical", "specific"],
        "skipped": ["report"],
        "file_deps": 12,
        "dir_deps_not_checked": 2,
        "params": 5,
        "stale": {"specific": ["src/lib/models.py", "param specific.width"]},
    },
    "wall_s": {"feature_importance": 12.5, "mechanical": 3.25},
    "total_wall_s": 15.75,
    "generated_at": "2025-01-02T03:04:05+00:00",
}
MECHANICAL = {"mae_kg": 2000.0, "mape_pct": 50.0, "mape_max_pct": 15.0, "rer1_pct": 6.52}
SPECIFIC_FINDING = {"specific_misses_1pct_target": {"verdict": "reproduced", "evidence": "2 %"}}


def _scaling(maes: dict[float, list[float]], view: str = "random") -> list[dict]:
    """Scaling rows as the specific / transfer stages write them: fraction -> MAE per seed."""
    return [
        {"fraction": f, "hours": 2.0 * f, "logs": int(40 * f), "mae_kg": m, "seed": s, "view": view}
        for f, per_seed in maes.items()
        for s, m in enumerate(per_seed)
    ]


def _png(path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(1, 1), dpi=20)
    ax.plot([0, 1], [0, 1])
    fig.savefig(path)
    plt.close(fig)


def _write(path: Path, data: object) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data))


@pytest.fixture()
def study(tmp_path: Path) -> Path:
    """A project whose stages feature_importance, mechanical and classifiers have run."""
    (tmp_path / "dvc.yaml").write_text("stages: {}\n")
    (tmp_path / "params.yaml").write_text(
        "profile: smoke\nseed: 7\nwindows:\n  length: 20\n  stride: 4\n"
        "simulate:\n  hours_per_machine: 1.5\n  hours_overrides: {L120H: 3.0}\n"
        "feature_importance:\n  train_seeds: [0, 1]\n  epochs: 2\n"
    )
    reports = tmp_path / "reports"
    results = reports / "results"
    correlation = {key: value / 2 for key, value in THESIS_TABLE_3_1.items()}
    del correlation["boom_acceleration"]  # ran, but did not report this one
    _write(
        results / "feature_importance.json",
        {
            "correlation": correlation,
            "baseline_mae_kg": 1500.0,
            "findings": {
                "positive_pressure_most_correlated": {
                    "verdict": "reproduced",
                    "evidence": "r = 0.30 <highest> & first",
                }
            },
        },
    )
    _write(reports / "metrics" / "feature_importance.json", {"baseline_mae_kg": 1.0})  # headline
    _write(
        results / "mechanical.json",
        {
            **MECHANICAL,
            "findings": {
                "mechanical_alone_unreliable": {"verdict": "reproduced", "evidence": "1%RER 6.5 %"},
                "positive_pressure_most_correlated": {
                    "verdict": "reproduced",
                    "evidence": "calibration leans on head pressure",
                },
            },
        },
    )
    _write(
        results / "classifiers.json",
        {"cnn": {"fpr_pct": 50.0, "accuracy_pct": 75.0}, "ae": {"fpr_pct": 90.0}},
    )
    _write(
        results / "simulate.json",
        {"hours": 13.5, "logs": 415, "machines": {"L90H": 45, "L60H": 49, "L120H": 90}},
    )
    _write(reports / "timing" / "feature_importance.json", {"stage": "x", "wall_s": 12.5})
    _write(reports / "timing" / "mechanical.json", {"stage": "mechanical", "wall_s": 3.25})
    _png(reports / "figures" / "feature_importance" / "figure_3_6.png")
    _png(reports / "figures" / "mechanical" / "figure_4_1.png")
    _png(reports / "figures" / "mechanical" / "residuals.png")
    _png(reports / "figures" / "autocorrelation" / "figure_3_5.png")  # no stage report
    (reports / "03_feature_importance.html").write_text("<html><body>fi</body></html>")
    (reports / "04_mechanical.html").write_text("<html><body>mech</body></html>")
    return tmp_path


def _index(study: Path, facts: dict | None = None) -> Path:
    results = report.collect(study)
    return report.render_index(results, facts or FACTS, study / "reports" / "index.html")


def test_collect_reads_every_stage_output(study: Path) -> None:
    results = report.collect(study)
    assert set(results.metrics) == {"simulate", "feature_importance", "mechanical", "classifiers"}
    # the full results, not the numeric headline beside them in reports/metrics
    assert results.metrics["feature_importance"]["baseline_mae_kg"] == 1500.0
    assert results.result_files["feature_importance"] == "results/feature_importance.json"
    assert results.stages[: len(report.STAGES)] == list(report.STAGES)
    assert results.timing == {"feature_importance": 12.5, "mechanical": 3.25}
    assert results.figures["mechanical"] == [
        "figures/mechanical/figure_4_1.png",
        "figures/mechanical/residuals.png",
    ]
    assert results.stage_reports == {
        "feature_importance": "03_feature_importance.html",
        "mechanical": "04_mechanical.html",
    }
    assert results.ran("mechanical") and not results.ran("specific")


def test_tables_have_thesis_rows_and_differences(study: Path) -> None:
    tables = report.thesis_tables(report.collect(study))
    assert list(tables) == ["Table 3.1", "Table 4.1", "Table 4.2", "Table 4.3", "Table 4.4"]
    for frame in tables.values():
        assert list(frame.columns) == ["thesis", "this study", "difference"]
    table_3_1 = tables["Table 3.1"]
    assert table_3_1.index[0] == "Payload mass" and table_3_1.index[1] == "Positive pressure"
    assert len(table_3_1) == len(THESIS_TABLE_3_1)
    assert table_3_1.loc["Positive pressure", "this study"] == pytest.approx(0.3)
    assert table_3_1.loc["Positive pressure", "difference"] == pytest.approx(-0.3)
    assert table_3_1.loc["Boom acceleration", "this study"] == report.NOT_REPORTED
    table_4_1 = tables["Table 4.1"]
    assert list(table_4_1.index) == ["MAE kg", "MAPE %", "MAPE_max %", "1%RER %"]
    assert table_4_1.loc["MAE kg", "thesis"] == THESIS_TABLE_4_1["mae_kg"]
    assert table_4_1.loc["MAE kg", "difference"] == pytest.approx(2000.0 - 2147.91)
    assert table_4_1.loc["1%RER %", "difference"] == pytest.approx(2.0)
    table_4_4 = tables["Table 4.4"]
    assert list(table_4_4.index) == [
        "CNN FPR %",
        "CNN accuracy %",
        "AE FPR %",
        "AE accuracy %",
        "TL-CNN FPR %",
        "TL-CNN accuracy %",
    ]
    assert table_4_4.loc["CNN FPR %", "difference"] == pytest.approx(50.0 - 58.68)
    assert table_4_4.loc["AE accuracy %", "this study"] == report.NOT_REPORTED


def test_a_stage_that_has_not_run_shows_not_run(study: Path) -> None:
    tables = report.thesis_tables(report.collect(study))
    for name in ("Table 4.2", "Table 4.3"):
        assert (tables[name]["this study"] == report.NOT_RUN).all()
        assert (tables[name]["difference"] == report.NOT_RUN).all()
        assert tables[name]["thesis"].map(lambda v: isinstance(v, float)).all()
    page = _index(study).read_text()
    assert page.count("not run") >= 8


def test_a_tree_from_before_the_results_split_is_read_from_its_metrics(tmp_path: Path) -> None:
    """Until the pipeline re-runs, reports/ holds only metrics files, with everything in them."""
    _write(tmp_path / "reports" / "metrics" / "mechanical.json", {**MECHANICAL, "findings": {}})
    _write(tmp_path / "reports" / "metrics" / "decode.json", {"hours": 1.0})
    _write(tmp_path / "reports" / "results" / "decode.json", {"hours": 2.0})
    results = report.collect(tmp_path)
    assert results.metrics["mechanical"]["mae_kg"] == 2000.0
    assert results.result_files == {
        "decode": "results/decode.json",
        "mechanical": "metrics/mechanical.json",
    }
    assert results.metrics["decode"]["hours"] == 2.0  # a results file wins over a metrics file
    assert report.thesis_tables(results)["Table 4.1"].loc["MAE kg", "this study"] == 2000.0
    assert report.stage_results_file("specific", tmp_path) is None
    assert report.results_file("specific", tmp_path) == tmp_path / "reports/results/specific.json"


def test_an_empty_reports_tree_still_renders(tmp_path: Path) -> None:
    results = report.collect(tmp_path)
    assert not results.metrics and not results.figures
    tables = report.thesis_tables(results)
    assert all((t["this study"] == report.NOT_RUN).all() for t in tables.values())
    page = report.render_index(results, {}, tmp_path / "index.html")
    assert report.check_links(page) == []
    assert "not tested" in page.read_text()


def test_findings_merge_across_stages(study: Path) -> None:
    findings = report.collect(study).findings
    assert list(findings) == [f.id for f in THESIS_FINDINGS]
    both = findings["positive_pressure_most_correlated"]
    assert both.verdict == "reproduced"
    assert [j.stage for j in both.judgements] == ["feature_importance", "mechanical"]
    assert findings["mechanical_alone_unreliable"].verdict == "reproduced"
    assert findings["tl_cnn_beats_cnn"].verdict == "not tested"
    assert findings["tl_cnn_beats_cnn"].judgements == ()


def _draw(study: Path, seed: int, verdict: str, code: str = "abc") -> None:
    folder = study / "reports" / "draws" / f"seed-{seed}"
    _write(folder / "draw.json", {"seed": seed, "commit": "f00", "dirty": False, "code": code})
    finding = {"mechanical_alone_unreliable": {"verdict": verdict, "evidence": "other draw"}}
    _write(folder / "mechanical.json", {"findings": finding})


def test_a_verdict_another_fleet_draw_contradicts_is_draw_dependent(study: Path) -> None:
    code = draws.code_fingerprint(study)
    _draw(study, 8, "not reproduced", code)
    _draw(study, 9, "reproduced", code)
    _draw(study, 10, "not reproduced", "other code")  # listed, never compared
    _draw(study, 7, "not reproduced")  # this run's own seed (params.yaml): not another draw
    results = report.collect(study)
    assert sorted(results.draws) == [8, 9, 10]
    dependent = results.findings["mechanical_alone_unreliable"]
    assert dependent.this_draw == "reproduced"
    assert dependent.other_draws == ((8, "not reproduced"), (9, "reproduced"))
    assert dependent.verdict == report.DRAW_DEPENDENT
    agreed = results.findings["positive_pressure_most_correlated"]
    assert agreed.other_draws == ((8, "not tested"), (9, "not tested"))
    assert agreed.verdict == report.DRAW_DEPENDENT  # judged here, not on the other draws
    untested = results.findings["tl_cnn_beats_cnn"]
    assert untested.verdict == "not tested"  # nowhere judged: the same on every draw
    html = report.render_index(results, {**FACTS, "code": code}, study / "reports" / "i.html")
    text = html.read_text()
    assert "draw-dependent" in text and "seed 8: not reproduced" in text
    assert "seed 8 (same code); seed 9 (same code); seed 10 (OTHER code" in text
    assert report.draws_text({10: results.draws[10]}, code) == (
        "seed 10 (OTHER code or profile, from f00: not compared)"
    )
    assert report.draws_text({}, "abc").startswith("none")


def test_conflicting_judgements_are_kept_with_their_stage(study: Path) -> None:
    _write(
        study / "reports" / "results" / "specific.json",
        {
            "findings": {
                "mechanical_alone_unreliable": {"verdict": "not reproduced", "evidence": "ok"}
            }
        },
    )
    results = report.collect(study)
    merged = results.findings["mechanical_alone_unreliable"]
    assert merged.verdict == report.CONFLICTING
    assert {(j.stage, j.verdict) for j in merged.judgements} == {
        ("mechanical", "reproduced"),
        ("specific", "not reproduced"),
    }
    assert results.conflicts == [merged]
    page = report.render_index(results, FACTS, study / "reports" / "index.html").read_text()
    assert "v-conflicting" in page and "v-not-reproduced" in page


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ({"no_such_finding": {"verdict": "reproduced", "evidence": ""}}, "unknown finding"),
        ({"tl_cnn_beats_cnn": {"verdict": "maybe", "evidence": ""}}, "verdict must be"),
    ],
)
def test_unknown_finding_or_verdict_is_an_error(study: Path, entry: dict, message: str) -> None:
    _write(study / "reports" / "results" / "transfer.json", {"findings": entry})
    with pytest.raises(ValueError, match=message):
        report.collect(study)


def test_index_has_each_table_and_no_external_urls(study: Path) -> None:
    page = _index(study).read_text()
    for name in ("Table 3.1", "Table 4.1", "Table 4.2", "Table 4.3", "Table 4.4"):
        assert re.search(rf"<h3[^>]*>{re.escape(name)}</h3>\s*<p[^>]*>.*?</p>\s*<table>", page)
    assert page.count("<table>") == 5  # the thesis tables; run facts use classed tables
    assert not re.search(r"https?:|//[a-z]", page, re.IGNORECASE)
    assert "<script" not in page and "<link" not in page and "@import" not in page
    assert "url(" not in page
    assert "physics.md" in page and "simulat" in page


def test_index_escapes_text(study: Path) -> None:
    page = _index(study).read_text()
    assert "r = 0.30 &lt;highest&gt; &amp; first" in page
    assert "<highest>" not in page


def test_index_thumbnails_open_the_figure_and_link_their_stage_report(study: Path) -> None:
    page = _index(study).read_text()
    image = "figures/mechanical/figure_4_1.png"
    assert f'<a href="{image}"><img src="{image}" alt="mechanical: figure_4_1"' in page
    caption = re.search(rf'<figcaption><a href="{image}">{image}</a> · (.*?)</figcaption>', page)
    assert caption and caption.group(1) == '<a href="04_mechanical.html">04_mechanical.html</a>'
    # a stage without a report: the figure link only
    assert "figure_3_5.png</a> · no stage report</figcaption>" in page
    assert page.count("<img ") == 4
    assert "minmax(min(100%, 480px), 1fr)" in page and "250px" not in page


def test_index_shows_run_facts(study: Path) -> None:
    page = _index(study).read_text()
    for text in ("smoke", FACTS["git_commit"], "12.5 s", "15.8 s", "2025-01-02T03"):
        assert text in page
    assert "feature_importance.train_seeds = [0, 1]" in page
    assert "results/mechanical.json" in page  # where each stage's results were read


def test_provenance_says_what_produced_the_page_and_no_more() -> None:
    rows = dict(report.provenance_rows(FACTS))
    assert rows["commit the pipeline ran from"].startswith(FACTS["git_commit"] + " (HEAD")
    tree = rows["working tree against that commit"]
    assert tree.startswith("1 input file differs: src/lib/models.py; these changes are not in")
    assert "1 pipeline output differs" in tree and "reports/index.html" in tree
    lock = rows["dvc.lock"]
    assert lock.startswith("sha256 abababababababab… ")
    assert "For mechanical, the MD5 of every file dependency" in lock
    assert "for specific (src/lib/models.py, param specific.width)" in lock
    assert "not checked: 2 directory dependencies" in lock and "report stage's own entry" in lock
    assert rows["commit holding this page"].startswith("not known to the page")
    clean = dict(report.provenance_rows({**FACTS, "git_changes": {"inputs": [], "outputs": []}}))
    assert clean["working tree against that commit"].startswith("identical to that commit")
    unknown = dict(report.provenance_rows({}))
    assert unknown["commit the pipeline ran from"].startswith("unknown")
    assert unknown["dvc.lock"].startswith("absent")
    many = {"inputs": [f"f{i}.py" for i in range(8)], "outputs": []}
    assert (
        "f4.py and 3 more;"
        in dict(report.provenance_rows({"git_changes": many}))["working tree against that commit"]
    )


def test_index_cites_the_thesis_and_the_physics_document(study: Path) -> None:
    page = html.unescape(_index(study).read_text())
    assert THESIS_CITATION in page
    assert "docs/physics.md" in page and "shared/" not in page
    assert "with uncommitted changes" not in page


def test_index_is_a_pure_function_of_its_inputs(study: Path) -> None:
    first = _index(study).read_text()
    assert _index(study).read_text() == first
    other = _index(study, {**FACTS, "generated_at": "2030-01-01T00:00:00+00:00"}).read_text()
    assert other != first
    assert other.replace("2030-01-01T00:00:00", "2025-01-02T03:04:05") == first


def test_index_outside_reports_links_back_into_it(study: Path) -> None:
    results = report.collect(study)
    page = report.render_index(results, FACTS, study / "elsewhere" / "index.html")
    assert 'src="../reports/figures/mechanical/figure_4_1.png"' in page.read_text()
    assert report.check_links(page) == []


def test_check_links_finds_a_broken_link(study: Path) -> None:
    page = _index(study)
    assert report.check_links(page) == []
    (study / "reports" / "figures" / "mechanical" / "residuals.png").unlink()
    assert report.check_links(page) == ["figures/mechanical/residuals.png"]
    extra = study / "reports" / "links.html"
    extra.write_text(
        '<a href="https://example.org/x">x</a><a href="#top">t</a><img src="data:image/png;'
        'base64,AA=="><a href="04_mechanical.html#s">ok</a><a href="missing%20file.html?q=1">m</a>'
        '<a href="figures/mechanical/figure_4_1.png">ok</a><a href="missing%20file.html?q=1">2</a>'
    )
    assert report.check_links(extra) == ["missing%20file.html?q=1"]


def test_run_facts_without_git(study: Path) -> None:
    env_keys = ("GIT_DIR", "GIT_WORK_TREE")
    if any(k in os.environ for k in env_keys):
        pytest.skip("git environment variables point at a repository")
    facts = report.run_facts(study, generated_at="then")
    assert facts["profile"] == "smoke" and facts["seed"] == 7
    assert facts["seeds"] == {"seed": 7, "feature_importance.train_seeds": [0, 1]}
    assert facts["git_commit"] == "unknown" and facts["git_dirty"] is None
    assert facts["git_changes"] is None and facts["dvc_lock"] is None
    assert facts["wall_s"] == {"feature_importance": 12.5, "mechanical": 3.25}
    assert facts["total_wall_s"] == pytest.approx(15.75)
    assert facts["generated_at"] == "then"
    assert report.run_facts(study)["generated_at"].endswith("+00:00")


def test_run_facts_in_a_git_repository(study: Path) -> None:
    def git(*args: str) -> None:
        subprocess.run(
            ["git", "-c", "user.name=t", "-c", "user.email=t@t", *args],
            cwd=study,
            check=True,
            capture_output=True,
        )

    (study / "dvc.yaml").write_text(
        "stages:\n  mechanical:\n    cmd: x\n"
        "    outs: [reports/figures/mechanical, 'data/${profile}']\n"
        "    metrics: [{reports/metrics/mechanical.json: {cache: false}}]\n"
    )
    git("init", "-q")
    git("add", "-A")
    git("commit", "-q", "-m", "init")
    facts = report.run_facts(study)
    assert re.fullmatch(r"[0-9a-f]{40}", facts["git_commit"]) and facts["git_dirty"] is False
    assert facts["git_changes"] == {"inputs": [], "outputs": []}
    (study / "params.yaml").write_text("profile: smoke\nseed: 8\n")  # an input
    (study / "notes.txt").write_text("untracked")  # an input git does not ignore
    _png(study / "reports" / "figures" / "mechanical" / "new.png")  # a declared output
    _write(study / "data" / "smoke" / "x.json", {})  # another, named by a template
    _write(study / "reports" / "metrics" / "mechanical.json", {"mae_kg": 1.0})
    (study / "dvc.lock").write_text("schema: '2.0'\nstages: {}\n")  # written by dvc repro
    facts = report.run_facts(study)
    assert facts["git_dirty"] is True
    assert facts["git_changes"] == {
        "inputs": ["notes.txt", "params.yaml"],
        "outputs": [
            "data/smoke/x.json",
            "dvc.lock",
            "reports/figures/mechanical/new.png",
            "reports/metrics/mechanical.json",
        ],
    }
    assert facts["dvc_lock"]["stale"] == {"mechanical": ["not in dvc.lock"]}


def test_the_project_reports_render_with_working_links(tmp_path: Path) -> None:
    """The real reports/ tree, whatever stages have run so far (page written outside it)."""
    results = report.collect(ROOT)
    report.thesis_tables(results)
    page = report.render_index(results, report.run_facts(ROOT), tmp_path / "index.html")
    assert report.check_links(page) == []


# ---------------------------------------------------------------------------------------------
# Headless Chromium: does the page actually render (tables filled, images decoded, links live)?

# Appended to a test-only copy of index.html: on load, writes what the browser saw into the DOM,
# which --dump-dom then prints (the CLI has no other way to return naturalWidth).
_PROBE = """
<script>
window.addEventListener("load", () => {
  const tables = [...document.querySelectorAll("table")];
  const images = [...document.images];
  const result = {
    tables: tables.length,
    tables_without_rows: tables
      .filter((t) => [...t.tBodies].every((b) => b.rows.length === 0))
      .map((t) => t.outerHTML.slice(0, 80)),
    images: images.length,
    images_not_loaded: images
      .filter((i) => !i.complete || i.naturalWidth === 0)
      .map((i) => i.getAttribute("src")),
    urls: [...document.querySelectorAll("a[href]")].map((a) => a.href)
      .concat(images.map((i) => i.src)),
  };
  const out = document.createElement("pre");
  out.id = "browser-check";
  out.textContent = JSON.stringify(result);
  document.body.appendChild(out);
});
</script>
"""


BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")  # as
# tools/ensure_chromium.sh looks for them


def find_chromium() -> str:
    """Path of a Chromium on PATH; skips (installing nothing) when there is none."""
    if os.environ.get("REPORT_SKIP_BROWSER") == "1":
        pytest.skip("REPORT_SKIP_BROWSER=1")
    for name in BROWSERS:
        if found := shutil.which(name):
            return found
    pytest.skip(
        "no Chromium on PATH: `make test` installs it (tools/ensure_chromium.sh); "
        "this test installs nothing"
    )


@pytest.fixture(scope="session")
def chromium() -> str:
    """Path of a Chromium binary (the test is skipped without one)."""
    return find_chromium()


def test_without_chromium_the_browser_test_skips_and_says_how_to_get_it(monkeypatch) -> None:
    monkeypatch.delenv("REPORT_SKIP_BROWSER", raising=False)
    monkeypatch.setenv("PATH", "")
    with pytest.raises(pytest.skip.Exception, match=r"`make test` installs it"):
        find_chromium()


def _browser_check(chromium: str, page: Path, probe_name: str) -> dict:
    """Open ``page`` (plus the probe) headless and return what the probe saw."""
    probe = page.with_name(probe_name)
    probe.write_text(page.read_text().replace("</body>", f"{_PROBE}</body>", 1))
    profile = page.parent.parent / f".chromium-profile-{probe.stem}"
    done = subprocess.run(
        [
            chromium,
            "--headless=new",
            "--disable-gpu",
            "--no-sandbox",  # tests may run as root, e.g. in containers
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--no-default-browser-check",
            f"--user-data-dir={profile}",
            "--virtual-time-budget=5000",
            "--dump-dom",
            probe.resolve().as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    match = re.search(r'<pre id="browser-check">(.*?)</pre>', done.stdout, re.DOTALL)
    assert match, f"probe result missing (rc {done.returncode}):\n{done.stderr[-2000:]}"
    return json.loads(html.unescape(match.group(1)))


def _missing_targets(urls: list[str]) -> list[str]:
    missing = []
    for url in urls:
        parts = urlsplit(url)
        assert parts.scheme == "file", f"non-local URL on the page: {url}"
        if not Path(url2pathname(parts.path)).exists():
            missing.append(url)
    return missing


def test_index_in_headless_chromium(study: Path, chromium: str) -> None:
    page = _index(study)
    seen = _browser_check(chromium, page, "browser_check.html")
    assert seen["tables"] == 8  # five thesis tables + run facts + stages + scale
    assert seen["tables_without_rows"] == []
    assert seen["images"] == 4 and seen["images_not_loaded"] == []
    assert seen["urls"] and _missing_targets(seen["urls"]) == []

    # The probe notices a figure that does not load
    (study / "reports" / "figures" / "mechanical" / "residuals.png").write_bytes(b"not a png")
    seen = _browser_check(chromium, page, "browser_check_broken.html")
    assert seen["images_not_loaded"] == ["figures/mechanical/residuals.png"]


def test_scores_without_a_window_class_are_exact_means() -> None:
    everything = {"mae_kg": 200.0, "rer1_pct": 40.0, "mape_max_pct": 2.0, "mape_pct": 9.0, "n": 100}
    pre = {"mae_kg": 2000.0, "rer1_pct": 0.0, "mape_max_pct": 20.0, "n": 5}
    after = report.excluding({**everything, "before_first_weighing": pre}, "before_first_weighing")
    assert after["n"] == 95
    assert after["mae_kg"] == pytest.approx((100 * 200.0 - 5 * 2000.0) / 95)
    assert after["rer1_pct"] == pytest.approx(4000.0 / 95)
    assert "mape_pct" not in after  # skips zero payloads: not derivable
    assert report.excluding({**everything, "before_first_weighing": None}, "x")["n"] == 100
    assert report.excluding({**everything, "all": everything}, "all") is None
    columns = report.view_columns(
        {"test_views": {"random": {**everything, "before_first_weighing": pre, "weighable": pre}}}
    )
    assert list(columns) == ["view (i), after the first weighing", "view (i), weighable windows"]


# ---------------------------------------------------------------------------------------------
# What produced the page: dvc.lock against the workspace


def _md5(data: bytes) -> str:
    return hashlib.md5(data).hexdigest()


@pytest.fixture()
def locked(tmp_path: Path) -> Path:
    """A project whose two stages are locked and match the workspace."""
    (tmp_path / "params.yaml").write_text("seed: 1\nfit:\n  width: 0.1\n  dir: data/fit\n")
    (tmp_path / "dvc.yaml").write_text(
        "stages:\n"
        "  fit:\n    cmd: x\n    deps: [src/fit.py, '${fit.dir}']\n    params: [seed, fit.width]\n"
        "  report:\n    cmd: y\n    deps: [src/report.py]\n"
    )
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "fit.py").write_bytes(b"print(1)\n")
    (tmp_path / "src" / "notes.txt").write_bytes(b"a\r\nb\r\n")
    (tmp_path / "src" / "report.py").write_bytes(b"new\n")
    lock = {
        "schema": "2.0",
        "stages": {
            "fit": {
                "cmd": "x",
                "deps": [
                    {"path": "src/fit.py", "hash": "md5", "md5": _md5(b"print(1)\n")},
                    {"path": "src/notes.txt", "md5": _md5(b"a\nb\n")},  # DVC 2: CRLF as LF
                    {"path": "data/fit", "hash": "md5", "md5": "0123.dir"},
                ],
                "params": {"params.yaml": {"seed": 1, "fit.width": 0.1}},
            },
            "report": {"cmd": "y", "deps": [{"path": "src/report.py", "md5": _md5(b"old\n")}]},
        },
    }
    (tmp_path / "dvc.lock").write_text(json.dumps(lock))  # JSON is YAML
    return tmp_path


def test_dvc_lock_matching_the_workspace(locked: Path) -> None:
    state = report.dvc_lock_state(locked)
    assert state["sha256"] == hashlib.sha256((locked / "dvc.lock").read_bytes()).hexdigest()
    assert state["stages_checked"] == ["fit"] and state["skipped"] == ["report"]
    assert (state["file_deps"], state["dir_deps_not_checked"], state["params"]) == (2, 1, 2)
    assert state["stale"] == {}  # report.py differs, but the report stage is not checked
    assert "For fit, the MD5 of every file dependency" in report.dvc_lock_text(state)
    assert "does not match" not in report.dvc_lock_text(state)
    assert "Checked: 2 file dependencies, 2 parameters; not checked: 1 directory dependency (" in (
        report.dvc_lock_text(state)
    )


def test_dvc_lock_stale_files_params_and_stages(locked: Path) -> None:
    (locked / "src" / "fit.py").write_bytes(b"print(2)\n")
    (locked / "src" / "notes.txt").unlink()
    (locked / "params.yaml").write_text("seed: 1\nfit:\n  width: 0.2\n  dir: data/other\n")
    with (locked / "dvc.yaml").open("a") as spec:
        spec.write("  plot:\n    cmd: z\n")
    state = report.dvc_lock_state(locked)
    assert state["stale"] == {
        "plot": ["not in dvc.lock"],
        "fit": [
            "${fit.dir} (declared in dvc.yaml, not locked)",  # now resolves to data/other
            "src/fit.py",
            "src/notes.txt (missing)",
            "param fit.width",
        ],
    }
    text = report.dvc_lock_text(state)
    assert "It does not match the workspace for plot (not in dvc.lock); fit (" in text
    assert report.dvc_lock_state(locked.parent / "nowhere") is None


# ---------------------------------------------------------------------------------------------
# Scale of the run


def _scaled_study(study: Path, specific: list[dict], transfer: list[dict] | None = None) -> None:
    _write(
        study / "reports" / "results" / "specific.json",
        {
            "machine": "L120H",
            "chosen_config": {"width": 0.1},
            "parameters": {"chosen": 16434, "thesis_full_width": 3656241},
            "scaling": specific,
            "findings": SPECIFIC_FINDING,
        },
    )
    if transfer is not None:
        _write(
            study / "reports" / "results" / "transfer.json",
            {
                "general_variant": "wide",
                "general": {"wide": {"parameters": 24918}},
                "scaling": transfer,
            },
        )


def test_scaling_trends_tell_falling_from_flat_and_rising(study: Path) -> None:
    falling = _scaling({0.25: [400, 410], 0.5: [350, 340], 1.0: [300, 290]})
    flat = _scaling({0.25: [300, 340], 0.5: [330, 310], 1.0: [310, 330]}, "held_out_loadings")
    rising = _scaling({0.25: [300, 302], 0.5: [340, 338], 1.0: [380, 382]})
    _scaled_study(study, falling + flat, rising)
    trends = {(t.stage, t.view): t for t in report.scaling_trends(report.collect(study))}
    assert list(trends) == [
        ("specific", "random"),
        ("specific", "held_out_loadings"),
        ("transfer", "random"),
    ]
    down = trends["specific", "random"]
    assert down.trend == report.FALLING
    assert down.hours == (0.5, 1.0, 2.0) and down.mae_kg == (405.0, 345.0, 295.0)
    assert down.slope_kg_per_doubling == pytest.approx(-55.0)
    assert trends["specific", "held_out_loadings"].trend == report.FLAT
    assert trends["transfer", "random"].trend == report.RISING
    assert report.scaling_text(down) == (
        "specific, test view random: mean test MAE 405 -> 345 -> 295 kg at 0.50 -> 1.00 -> "
        f"2.00 h of training logs (slope -55 ± {2 * down.slope_se_kg:.0f} kg per doubling, "
        "±2 standard errors): still falling"
    )


def test_scale_facts_come_from_the_stage_results_and_params(study: Path) -> None:
    _scaled_study(study, _scaling({0.5: [300, 310], 1.0: [290, 300]}), [])
    scale = report.scale_facts(report.collect(study))
    assert (scale["width"], scale["parameters"], scale["thesis_parameters"]) == (
        0.1,
        16434,
        3656241,
    )
    assert scale["general_variant"] == "wide" and scale["general_parameters"] == 24918
    assert list(scale["logs_per_machine"]) == ["L60H", "L90H", "L120H"]  # the thesis's order
    assert (scale["training_hours"], scale["training_logs"]) == (2.0, 40)
    assert (scale["stride"], scale["thesis_stride"], scale["window_length"]) == (4, 1, 20)
    rows = dict(report.scale_rows(scale))
    assert rows["model of the specific stage"] == (
        "width 0.1 of the thesis's layer widths: 16,434 parameters, against 3,656,241 for the "
        "thesis's architecture at full width (0.45 % of it)"
    )
    assert rows["simulated logs (simulate results)"].startswith(
        "13.50 h in 415 logs over 3 machines (L60H 49, L90H 45, L120H 90 logs); requested: "
        "1.5 h per machine, L120H 3 h"
    )
    assert rows["windows"].startswith("20 samples at stride 4 (params.yaml windows; thesis: ")
    assert "about 1/4 of the thesis's windows" in rows["windows"]


def test_scale_of_a_run_without_the_model_stages_is_not_reported(tmp_path: Path) -> None:
    rows = dict(report.scale_rows(report.scale_facts(report.collect(tmp_path))))
    assert rows["model of the specific stage"] == "not reported"
    assert all(v.startswith("not reported") for v in rows.values())


def test_verdicts_that_may_be_scale_effects(study: Path) -> None:
    flat = _scaling({0.25: [300, 340], 0.5: [330, 310], 1.0: [310, 330]})
    _scaled_study(study, flat)
    effects = {stage: (why, ids) for stage, why, ids in report.scale_effects(report.collect(study))}
    assert list(effects) == ["feature_importance", "mechanical", "specific"]  # stages that judged
    why, ids = effects["specific"]
    assert ids == ["specific_misses_1pct_target"]
    assert why.startswith("its test MAE shows no trend in training hours beyond the seed noise")
    assert "at width 0.1 of the thesis's layers, so an effect of model size" in why
    assert effects["mechanical"][0].startswith("its results hold no data-scaling study")
    _scaled_study(study, _scaling({0.25: [400, 410], 0.5: [350, 340], 1.0: [300, 290]}))
    why, _ = dict((s, (w, i)) for s, w, i in report.scale_effects(report.collect(study)))[
        "specific"
    ]
    assert why == "its test MAE still falls with training hours: more data could change them"


def test_index_shows_the_scale_section(study: Path) -> None:
    _scaled_study(study, _scaling({0.25: [400, 410], 0.5: [350, 340], 1.0: [300, 290]}))
    page = html.unescape(_index(study).read_text())
    assert '<section id="scale">' in page
    assert "16,434 parameters, against 3,656,241" in page
    assert "still falling" in page
    assert '<a href="#finding-specific_misses_1pct_target">' in page


def test_headline_for_the_notebook_summary(study: Path) -> None:
    _scaled_study(study, _scaling({0.5: [300, 310], 1.0: [290, 300]}))
    text = report.headline(report.collect(study), FACTS)
    lines = text.split("  \n")
    assert lines[0] == f"**{len(THESIS_FINDINGS)} thesis findings**: 3 reproduced, 12 not tested."
    assert (
        lines[1]
        == "Commit `0123456789ab`, 1 input file changed against it; dvc.lock stale for specific."
    )
    assert lines[2] == (
        "Scale: 16,434 of the thesis's 3,656,241 parameters, 13.50 h of simulated logs, "
        "window stride 4 (thesis 1)."
    )


# ---------------------------------------------------------------------------------------------
# docs/physics.md, the simulator's figures and sources the page points to


def test_physics_document_is_in_the_repository_and_matches_the_fleet() -> None:
    from lib.sim import fleet

    text = (ROOT / report.PHYSICS_DOC).read_text()
    rows = re.findall(
        r"^\| (L\d+H) \| (TP|Z-bar) \| ([\d ]+) \| ([\d ]+) \| ([\d ]+) \|$", text, re.M
    )
    assert [r[0] for r in rows] == list(fleet.FLEET)
    for name, linkage, mass, full, rated in rows:
        machine = fleet.get_machine(name)
        assert linkage == machine.linkage
        assert [float(v.replace(" ", "")) for v in (mass, full, rated)] == [
            machine.operating_mass_kg,
            machine.full_scale_load_kg,
            machine.rated_payload_kg,
        ]


def test_no_reference_to_the_physics_file_outside_the_repository() -> None:
    stale = [
        str(p.relative_to(ROOT))
        for p in sorted((ROOT / "src" / "lib").rglob("*.py"))
        if "shared/reference/physics.md" in p.read_text()
    ]
    assert stale == []


def test_beyond_the_thesis_section_shows_the_lifts_stage(study: Path) -> None:
    """Without the lifts stage the section says so; with it, its numbers are on the page."""
    html = _index(study).read_text()
    assert (
        'id="beyond"' in html and "not run" in html.split('id="beyond"')[1].split("</section>")[0]
    )
    per_lift = {"within_1pct_fs_pct": 97.5, "within_0_5pct_fs_pct": 80.0, "mae_kg": 41.0}
    _write(
        study / "reports" / "results" / "lifts.json",
        {
            "per_lift": {"residual": {**per_lift, "worst_kg": 133.0, "n_lifts": 40}},
            "truck": {"residual": {"mae_kg": 77.0}},
            "residual": {"mae_kg": 88.0, "scenarios_worse_than_mechanical": ["driving"]},
            "uncertainty": {"coverage_90_pct": 89.5, "gate": {"coverage_pct": 61.0}},
            "streaming": {"p99_ms": 0.42},
        },
    )
    tables = report.beyond_tables(report.collect(study))
    lift_table, summary = tables.values()
    assert lift_table.loc["physics-residual ensemble (08)", "worst lift kg"] == 133.0
    assert lift_table.loc["mechanical (04)", "lifts"] == report.NOT_REPORTED
    assert summary.loc["nominal 90 % interval: coverage %", "this study"] == 89.5
    assert summary.loc["nominal 90 % interval: coverage %", "goal"] == "88-92"
    worse = "scenarios where the residual model's window MAE exceeds its base's"
    assert summary.loc[worse, "this study"] == "driving"
    section = _index(study).read_text().split('id="beyond"')[1].split("</section>")[0]
    assert "133" in section and "0.42" in section and "driving" in section


def test_universal_section_shows_the_eight_row_table_and_where_it_holds(study: Path) -> None:
    """Without the universal stage the page says so; with it, one row per machine, the sentence
    names where the two-lift model beats its mechanical model, and the stage's caveat is shown."""
    results = report.collect(study)
    assert report.universal_table(results) is None
    assert "not run" in report.universal_sentence(results)
    machines = {
        name: {
            "full_scale_kg": fs,
            "two_lift": {"mae_kg": mae, "per_lift_within_1pct_fs_pct": share},
            "mechanical": {"mae_kg": 150.0, "per_lift_within_1pct_fs_pct": 80.0},
            "all": {"mae_kg": mae - 5.0},
            "scratch": {"mae_kg": mae + 5.0},
        }
        for name, fs, mae, share in (("L350H", 30500.0, 640.0, 70.0), ("L60H", 7600.0, 120.0, 96.0))
    }
    per_machine = {
        "L350H": {"lifts_within_1pct_on_95pct": False, "window_mae_below_mechanical": False},
        "L60H": {"lifts_within_1pct_on_95pct": True, "window_mae_below_mechanical": True},
    }
    _write(
        study / "reports" / "results" / "universal.json",
        {
            "machines": machines,
            "goal": {"per_machine": per_machine, "met": False},
            "scale_caveat": "CAVEAT-TEXT",
        },
    )
    results = report.collect(study)
    table = report.universal_table(results)
    assert list(table.index) == ["L60H", "L350H"]  # smallest first, whatever the file's order
    assert table.loc["L350H", "two lifts: MAE kg"] == 640.0
    assert table.loc["L60H", "from scratch: MAE kg"] == 125.0
    assert table.loc["L60H", "all logs, fine-tuned: MAE kg"] == 115.0
    sentence = report.universal_sentence(results)
    assert "on 1 of 2 machines (L60H; not on L350H)" in sentence and "not met" in sentence
    assert "from 70 to 96 %" in sentence and "share on 1 of 2 (L350H)" in sentence
    section = _index(study).read_text().split('id="beyond"')[1].split("</section>")[0]
    assert "640" in section and "CAVEAT-TEXT" in section and "L350H" in section
