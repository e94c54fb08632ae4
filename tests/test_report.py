"""The study page (lib.report): collected results, thesis tables, index.html, its links.

Unit tests run on a synthetic reports/ tree. ``test_index_in_headless_chromium`` opens the page
in Debian's Chromium (installed by tools/ensure_chromium.sh when missing; the test fails when it
cannot be installed). Set ``REPORT_SKIP_BROWSER=1`` to skip that one test instead.
"""

from __future__ import annotations

import html
import json
import os
import re
import subprocess
from pathlib import Path
from urllib.parse import urlsplit
from urllib.request import url2pathname

import matplotlib.pyplot as plt
import pytest

from lib import draws, report
from lib.thesis import THESIS_FINDINGS, THESIS_TABLE_3_1, THESIS_TABLE_4_1

ROOT = Path(__file__).resolve().parents[1]
FACTS = {
    "profile": "smoke",
    "seed": 7,
    "seeds": {"seed": 7, "feature_importance.train_seeds": [0, 1]},
    "git_commit": "0123456789abcdef0123456789abcdef01234567",
    "git_dirty": False,
    "wall_s": {"feature_importance": 12.5, "mechanical": 3.25},
    "total_wall_s": 15.75,
    "generated_at": "2025-01-02T03:04:05+00:00",
}
MECHANICAL = {"mae_kg": 2000.0, "mape_pct": 50.0, "mape_max_pct": 15.0, "rer1_pct": 6.52}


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
        "profile: smoke\nseed: 7\nfeature_importance:\n  train_seeds: [0, 1]\n  epochs: 2\n"
    )
    reports = tmp_path / "reports"
    correlation = {key: value / 2 for key, value in THESIS_TABLE_3_1.items()}
    del correlation["boom_acceleration"]  # ran, but did not report this one
    _write(
        reports / "metrics" / "feature_importance.json",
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
    _write(
        reports / "metrics" / "mechanical.json",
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
        reports / "metrics" / "classifiers.json",
        {"cnn": {"fpr_pct": 50.0, "accuracy_pct": 75.0}, "ae": {"fpr_pct": 90.0}},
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
    assert set(results.metrics) == {"feature_importance", "mechanical", "classifiers"}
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
        study / "reports" / "metrics" / "specific.json",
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
    _write(study / "reports" / "metrics" / "transfer.json", {"findings": entry})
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


def test_index_thumbnails_link_to_their_stage_report(study: Path) -> None:
    page = _index(study).read_text()
    assert (
        '<a href="04_mechanical.html"><img src="figures/mechanical/figure_4_1.png" '
        'alt="mechanical: figure_4_1"' in page
    )
    assert '<a href="03_feature_importance.html"><img src="figures/feature_importance/' in page
    # a stage without a report links to the full-size image instead
    assert '<a href="figures/autocorrelation/figure_3_5.png"><img' in page
    assert page.count("<img ") == 4


def test_index_shows_run_facts(study: Path) -> None:
    page = _index(study).read_text()
    for text in ("smoke", FACTS["git_commit"], "(clean)", "12.5 s", "15.8 s", "2025-01-02T03"):
        assert text in page
    assert "feature_importance.train_seeds = [0, 1]" in page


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
        '<a href="figures/mechanical/figure_4_1.png">ok</a>'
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

    git("init", "-q")
    git("add", "params.yaml", "dvc.yaml")
    git("commit", "-q", "-m", "init")
    facts = report.run_facts(study)
    assert re.fullmatch(r"[0-9a-f]{40}", facts["git_commit"]) and facts["git_dirty"] is False
    (study / "dvc.yaml").write_text("stages: {}\n# edited\n")
    assert report.run_facts(study)["git_dirty"] is True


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


@pytest.fixture(scope="session")
def chromium() -> str:
    """Path of a Chromium binary, installed by tools/ensure_chromium.sh if missing."""
    if os.environ.get("REPORT_SKIP_BROWSER") == "1":
        pytest.skip("REPORT_SKIP_BROWSER=1")
    script = ROOT / "tools" / "ensure_chromium.sh"
    done = subprocess.run(
        ["bash", str(script)], capture_output=True, text=True, timeout=900, check=False
    )
    if done.returncode != 0:
        pytest.fail(
            f"no Chromium for the browser test ({script} failed):\n{done.stderr.strip()}\n"
            "Set REPORT_SKIP_BROWSER=1 to skip this test.",
            pytrace=False,
        )
    return done.stdout.strip().splitlines()[-1]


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
    assert seen["tables"] == 7  # five thesis tables + run facts + stages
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
