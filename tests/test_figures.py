"""lib.figures: the shared estimator-error figures draw what they claim, and save() writes PNGs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lib import figures

FULL_SCALE_KG = 10_000.0


def _vertical_lines_x(ax) -> list[float]:
    return sorted(float(line.get_xdata()[0]) for line in ax.lines)


def test_error_histogram_clips_and_marks_one_percent() -> None:
    fig, ax = figures.plt.subplots()
    errors = np.r_[np.linspace(-50.0, 50.0, 199), 1e6]  # one huge outlier
    figures.error_histogram(ax, errors, FULL_SCALE_KG)
    assert _vertical_lines_x(ax) == [-100.0, 100.0]
    counts = sum(p.get_height() for p in ax.patches)
    assert counts == errors.size  # clipped, not dropped
    assert max(p.get_x() + p.get_width() for p in ax.patches) < 1e6
    figures.plt.close(fig)


def test_error_boxes_one_box_per_group_in_order() -> None:
    fig, ax = figures.plt.subplots()
    errors = pd.Series([1.0, 2.0, 3.0, 10.0, 20.0, 30.0])
    groups = pd.Series(["x", "x", "x", "y", "y", "y"])
    boxes = figures.error_boxes(ax, errors, groups, ["y", "x"], FULL_SCALE_KG)
    assert [t.get_text() for t in ax.get_xticklabels()] == ["y", "x"]
    assert [float(m.get_ydata()[0]) for m in boxes["medians"]] == [20.0, 2.0]
    assert sorted(float(line.get_ydata()[0]) for line in ax.lines[-3:]) == [-100.0, 0.0, 100.0]
    figures.plt.close(fig)


def test_against_boom_angle_draws_band_and_twin_axis(tmp_path: Path) -> None:
    table = pd.DataFrame({"t_s": np.arange(10.0), "boom_angle_rad": np.linspace(-0.5, 0.5, 10)})
    fig, ax = figures.plt.subplots()
    twin = figures.against_boom_angle(ax, table, 3000.0, FULL_SCALE_KG)
    np.testing.assert_allclose(twin.lines[0].get_ydata(), np.degrees(table.boom_angle_rad))
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    assert band.min() == 2900.0 and band.max() == 3100.0
    path = figures.save(fig, "unit", "boom", root=tmp_path)
    assert path.exists() and path.read_bytes()[:4] == b"\x89PNG"
    figures.plt.close(fig)


def test_acf_with_peak_marks_thesis_study_and_window() -> None:
    from lib.autocorrelation import PooledAcf

    acf = np.cos(np.arange(61) * 2 * np.pi / 30)
    result = PooledAcf(acf, np.full(61, 0.1), 1000, 2)
    fig = figures.acf_with_peak(result, 30, 50, 20, 40.0, title="L60H")
    ax = fig.axes[0]
    assert _vertical_lines_x(ax) == [20.0, 30.0, 50.0]
    assert ax.get_xlabel() == "lag [samples at 40 Hz]" and ax.get_title() == "L60H"
    no_peak = figures.acf_with_peak(result, 0, 50, 20, 40.0, title="x")
    assert _vertical_lines_x(no_peak.axes[0]) == [20.0, 50.0]
    figures.plt.close(fig)
    figures.plt.close(no_peak)


def test_acf_per_machine_one_panel_each_in_order() -> None:
    from lib.autocorrelation import PooledAcf

    pooled = {m: PooledAcf(np.linspace(1, -1, 41), np.full(41, 0.1), 100, 1) for m in "abc"}
    fig = figures.acf_per_machine(pooled, {"a": 10, "b": 0, "c": 12}, thesis_lag=50)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles == ["a: peak lag 10", "b: peak lag —", "c: peak lag 12", ""]  # 2 x 2 grid
    assert [len(ax.lines) for ax in fig.axes[:3]] == [3, 2, 3]  # ACF, thesis, peak if any
    figures.plt.close(fig)


def test_shuffle_bars_one_bar_per_feature_with_error_bars() -> None:
    summary = pd.DataFrame(
        {"increase_kg": [50.0, 5.0, -1.0], "std_kg": [4.0, 1.0, 2.0]}, index=["p", "q", "r"]
    )
    fig = figures.shuffle_bars(summary, ["P", "Q", "R"], title="t")
    ax = fig.axes[0]
    assert [p.get_height() for p in ax.patches] == [50.0, 5.0, -1.0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["P", "Q", "R"]
    figures.plt.close(fig)


def test_calibration_fit_one_panel_per_lift() -> None:
    t = np.arange(5.0)
    traces = [
        (pd.DataFrame({"t_s": t, "raw_kg": t * 10, "fitted": t > 1}), 0.0),
        (pd.DataFrame({"t_s": t, "raw_kg": 4000 + t, "fitted": t < 4}), 4000.0),
    ]
    fig = figures.calibration_fit(traces, title="cal")
    assert len(fig.axes) == 2
    fitted_line = fig.axes[0].lines[1]
    np.testing.assert_allclose(fitted_line.get_xdata(), [2.0, 3.0, 4.0])
    assert fig.axes[1].lines[2].get_ydata()[0] == 4000.0  # the known payload
    assert fig.axes[0].get_ylim() == pytest.approx((-800.0, 5600.0))
    figures.plt.close(fig)


def test_mechanical_over_time_hides_unweighable_raw_samples() -> None:
    table = pd.DataFrame({"t_s": np.arange(4.0), "boom_angle_rad": np.zeros(4)})
    estimates = pd.DataFrame(
        {
            "t_s": np.arange(4.0),
            "mechanical_raw_kg": [1.0, 2.0, 3.0, 4.0],
            "mechanical_weighable": [True, False, True, False],
            "filtered": [0.0, 1.0, 2.0, 3.0],
        }
    )
    fig = figures.mechanical_over_time(table, estimates, "filtered", 3000.0, FULL_SCALE_KG, "t")
    ax = fig.axes[0]
    raw, filtered = ax.lines[0].get_ydata(), ax.lines[1].get_ydata()
    np.testing.assert_array_equal(np.isnan(raw), [False, True, False, True])
    np.testing.assert_allclose(filtered, [0.0, 1.0, 2.0, 3.0])
    assert ax.get_ylim() == pytest.approx((-1000.0, 9000.0))
    figures.plt.close(fig)


def test_payload_boxes_one_box_per_machine() -> None:
    table = pd.DataFrame({"machine": ["a", "a", "b", "b"], "pct": [10.0, 20.0, 30.0, 50.0]})
    fig = figures.payload_boxes(table, "pct", title="payloads")
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["a", "b"]
    assert ax.get_title() == "payloads" and fig.texts[0].get_text() == ""
    figures.plt.close(fig)


def test_static_head_pressure_pairs_simulated_and_reference_bars() -> None:
    table = pd.DataFrame(
        {
            "empty MPa": [1.0, 2.0],
            "empty MPa (physics.md)": [1.1, 2.1],
            "full MPa": [3.0, 4.0],
            "full MPa (physics.md)": [3.1, 4.1],
        },
        index=["L60H", "L90H"],
    )
    fig = figures.static_head_pressure(table)
    empty, full = fig.axes
    assert [p.get_height() for p in full.patches] == [3.0, 4.0, 3.1, 4.1]
    assert [t.get_text() for t in empty.get_xticklabels()] == ["L60H", "L90H"]
    assert "empty" in empty.get_title() and "full" in full.get_title()
    figures.plt.close(fig)


# --- model stages 05-07 ------------------------------------------------------------------------


def test_search_trials_draws_pruned_trials_at_their_last_epoch() -> None:
    trials = pd.DataFrame(
        {
            "number": [0, 1, 2],
            "state": ["COMPLETE", "PRUNED", "COMPLETE"],
            "value_kg": [500.0, np.nan, 400.0],
            "last_val_kg": [510.0, 900.0, 410.0],
        }
    )
    fig = figures.search_trials(trials)
    complete, pruned = fig.axes[0].collections
    np.testing.assert_array_equal(complete.get_offsets(), [[0, 500.0], [2, 400.0]])
    np.testing.assert_array_equal(pruned.get_offsets(), [[1, 900.0]])
    figures.plt.close(fig)


def test_learning_curves_two_lines_per_seed() -> None:
    history = [{"epoch": e, "train_mae_kg": 10.0 / e, "val_mae_kg": 12.0 / e} for e in (1, 2, 3)]
    fig = figures.learning_curves({0: history, 7: history}, "curves")
    ax = fig.axes[0]
    assert [line.get_label() for line in ax.lines] == [
        "seed 0 train (jittered)",
        "seed 0 validation (jittered)",
        "seed 7 train (jittered)",
        "seed 7 validation (jittered)",
    ]
    np.testing.assert_allclose(ax.lines[1].get_ydata(), [12.0, 6.0, 4.0])
    assert ax.get_title() == "curves"
    figures.plt.close(fig)


def test_error_figures_wrap_the_axes_helpers() -> None:
    errors = pd.Series(np.linspace(-50.0, 50.0, 20))
    fig = figures.error_histogram_figure(errors.to_numpy(), FULL_SCALE_KG, "hist")
    assert _vertical_lines_x(fig.axes[0]) == [-100.0, 100.0] and fig.axes[0].get_title() == "hist"
    figures.plt.close(fig)
    groups = pd.Series(["a", "b"] * 10)
    fig = figures.error_boxes_figure(errors, groups, ["b", "a"], FULL_SCALE_KG, "boxes")
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["b", "a"]
    figures.plt.close(fig)
    table = pd.DataFrame({"t_s": np.arange(5.0), "boom_angle_rad": np.zeros(5)})
    fig = figures.estimates_over_time_figure(
        np.arange(5.0), np.full(5, 2950.0), table, 3000.0, FULL_SCALE_KG, "model", "trace"
    )
    ax = fig.axes[0]
    assert ax.lines[0].get_label() == "model" and ax.get_title() == "trace"
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), np.full(5, 2950.0))
    assert len(fig.axes) == 2  # the boom angle's twin axis
    figures.plt.close(fig)


def _curve_summary(variants: list[str], x_name: str, xs: list[float]) -> pd.DataFrame:
    index = pd.MultiIndex.from_product([variants, xs], names=["variant", x_name])
    n = len(index)
    return pd.DataFrame(
        {
            "mae_kg": np.arange(1.0, n + 1) * 100,
            "mae_sd": [np.nan] + [10.0] * (n - 1),
            "n_sequences": np.tile(np.array(xs) * 1000, len(variants)),
        },
        index=index,
    )


def test_payload_curves_one_line_per_variant_and_the_one_percent_line() -> None:
    summary = _curve_summary(["all", "four", "scratch"], "n_unique_payloads", [1.0, 2.0, 4.0])
    fig = figures.payload_curves(summary, ["all", "four"], "scratch", FULL_SCALE_KG, "L120H", 2)
    ax = fig.axes[0]
    labels = [line.get_label() for line in ax.lines]
    assert labels == [
        "fine-tune: all layers",
        "fine-tune: four layers",
        "from scratch (specific architecture)",
        "1 % of full scale",
    ]
    assert ax.lines[-1].get_ydata()[0] == 0.01 * FULL_SCALE_KG
    np.testing.assert_array_equal(ax.lines[2].get_ydata(), [700.0, 800.0, 900.0])
    assert len(ax.collections) == 3 and "2 seeds" in ax.get_title()
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    assert band.min() == 100.0  # no sd at the first point: no band there, not NaN
    figures.plt.close(fig)


def test_sequence_curves_on_a_log_axis_of_sequences() -> None:
    summary = _curve_summary(["four", "scratch"], "fraction", [0.1, 1.0])
    fig = figures.sequence_curves(summary, "four", "scratch", 8, "L120H")
    ax = fig.axes[0]
    assert ax.get_xscale() == "log"
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), [100.0, 1000.0])
    assert [line.get_label() for line in ax.lines] == ["fine-tune: four", "from scratch"]
    assert "at 8 known payloads" in ax.get_title()
    figures.plt.close(fig)


def test_label_histograms_clip_at_ten_and_mark_the_allowed_error() -> None:
    fig = figures.label_histograms({"L120H train": np.array([0.5, 2.0, 50.0, 1e6])})
    ax = fig.axes[0]
    (patch,) = ax.patches
    assert patch.get_path().vertices[:, 0].max() == pytest.approx(10.0)
    assert _vertical_lines_x(ax) == [1.0]
    figures.plt.close(fig)


def test_confusion_matrices_write_the_counts() -> None:
    cms = {"Figure 4.7: CNN": np.array([[5, 1], [2, 1234]]), "x": np.zeros((2, 2), int)}
    fig = figures.confusion_matrices(cms, "title")
    first, second = fig.axes
    assert [t.get_text() for t in first.texts] == ["5", "1", "2", "1,234"]
    assert first.get_title() == "Figure 4.7: CNN" and second.get_title() == "x"
    assert fig._suptitle.get_text() == "title"
    figures.plt.close(fig)


def test_score_against_error_panels() -> None:
    error = np.array([0.2, 0.5, 3.0, 40.0])
    panels = [("CNN", np.array([0.1, 0.4, 2.0, 9.0]), 1.5, False), ("AE", np.ones(4), 0.9, True)]
    fig = figures.score_against_error(error, error < 1, panels)
    cnn, ae = fig.axes
    np.testing.assert_array_equal(cnn.collections[0].get_offsets()[:, 0], [0.2, 0.5, 3.0, 10.0])
    assert float(cnn.lines[1].get_ydata()[0]) == 1.5  # the threshold
    assert cnn.get_yscale() == "linear" and ae.get_yscale() == "log"
    figures.plt.close(fig)


def test_gating_bars_draw_nothing_kept_as_zero() -> None:
    table = pd.DataFrame(
        {"coverage_pct": [100.0, 0.0], "rer1_pct_kept": [20.0, None]},
        index=["estimator alone", "gated by AE"],
    )
    fig = figures.gating_bars(table)
    heights = [p.get_height() for p in fig.axes[0].patches]
    assert heights == [100.0, 0.0, 20.0, 0.0]
    figures.plt.close(fig)


def test_scaling_figure_draws_seeds_their_mean_per_share_and_baselines() -> None:
    table = pd.DataFrame(
        {
            "fraction": [0.5, 0.5, 1.0, 1.0] * 2,
            "hours": [0.4, 0.5, 1.0, 1.0] * 2,
            "seed": [0, 1, 0, 1] * 2,
            "view": ["random"] * 4 + ["held_out_loadings"] * 4,
            "mae_kg": [300.0, 320.0, 250.0, 260.0, 400.0, 420.0, 350.0, 370.0],
            "rer1_pct": [40.0, 42.0, 50.0, 52.0, 30.0, 32.0, 35.0, 37.0],
        }
    )
    refs = {"trees": {"random": {"mae_kg": 280.0, "rer1_pct": 27.0}}}
    fig = figures.scaling_figure(table, refs, "t")
    mae_ax = fig.axes[0]
    mean_lines = [ln for ln in mae_ax.lines if ln.get_linestyle() == "-"]
    assert len(mean_lines) == 2  # one mean per view
    x, y = mean_lines[0].get_data()
    np.testing.assert_allclose(x, [0.45, 1.0])  # mean hours of the two seeds' subsets
    np.testing.assert_allclose(y, [310.0, 255.0])
    assert any(np.allclose(ln.get_ydata(), 280.0) for ln in mae_ax.lines)  # the baseline
    figures.plt.close(fig)


def test_error_against_size_one_line_per_budget_machines_named_on_top() -> None:
    """Each budget is one line per panel in size order, references dashed, every machine named
    on the top axis and every line (and both goal lines) in the one legend below the panels."""
    rows = [
        {
            "machine": name,
            "budget": budget,
            "full_scale_kg": fs,
            "mae_fs_pct": 1.5 + i,
            "mae_fs_pct_sd": 0.1,
            "per_lift_within_1pct_fs_pct": 80.0 - i,
            "per_lift_within_1pct_fs_pct_sd": np.nan,
        }
        for name, fs in (("big", 30_000.0), ("small", 7_600.0))
        for i, budget in enumerate(("two_lift", "mechanical"))
    ]
    fig = figures.error_against_size(
        pd.DataFrame(rows),
        ["two_lift", "mechanical", "absent"],
        {"two_lift": "2 lifts"},
        references=["mechanical"],
    )
    ax, bx = fig.axes[:2]
    lines = [bars.lines[0] for bars in ax.containers]  # each errorbar's data line
    assert [list(line.get_xdata()) for line in lines] == [[7_600.0, 30_000.0]] * 2
    assert [line.get_linestyle() for line in lines] == ["-", "--"]
    tops = [top for axis in (ax, bx) for top in axis.child_axes]  # the secondary x axes
    assert [[t.get_text() for t in a.get_xticklabels()] for a in tops] == [["small", "big"]] * 2
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == [
        "1 % of full scale",
        "2 lifts",
        "mechanical",
        "goal: 95 % of lifts",
    ]
    figures.plt.close(fig)
