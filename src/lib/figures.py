"""Figures shared by the stage notebooks: consistent look, saved under reports/figures/<stage>/."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Protocol

import matplotlib.pyplot as plt
import matplotlib.ticker as mticker
import numpy as np
import pandas as pd

from lib.stage import figure_dir

plt.rcParams.update(
    {
        "figure.dpi": 110,
        "savefig.dpi": 110,
        "axes.grid": True,
        "grid.alpha": 0.3,
        "axes.spines.top": False,
        "axes.spines.right": False,
    }
)


def save(fig: plt.Figure, stage: str, name: str, root: Path | None = None) -> Path:
    """Save ``fig`` as ``reports/figures/<stage>/<name>.png`` and return the path."""
    path = figure_dir(stage, root) / f"{name}.png"
    fig.savefig(path, bbox_inches="tight")
    return path


# (column, label, scale) of a session's signals in the thesis's units
SESSION_PANELS: Sequence[tuple[str, str, float]] = (
    ("boom_angle_abs_rad", "boom angle [deg]", 180.0 / np.pi),
    ("bucket_angle_abs_rad", "tilt angle [deg]", 180.0 / np.pi),
    ("head_sensor_pressure_pa", "head pressure [MPa]", 1e-6),
    ("rod_sensor_pressure_pa", "rod pressure [MPa]", 1e-6),
    ("body_pitch_rad", "body pitch [deg]", 180.0 / np.pi),
    ("vehicle_speed_m_s", "speed [km/h]", 3.6),
    ("engine_speed_rpm", "engine [rpm]", 1.0),
)


def session_signals(
    tables: Mapping[str, pd.DataFrame],
    panels: Sequence[tuple[str, str, float]] = SESSION_PANELS,
    width_in: float = 13.0,
) -> plt.Figure:
    """Signals over time, one column per session (title = key), one row per signal."""
    n_cols = len(tables)
    fig, axes = plt.subplots(
        len(panels),
        n_cols,
        figsize=(width_in, 1.35 * len(panels) + 0.6),
        sharex="col",
        squeeze=False,
    )
    for col, (title, table) in enumerate(tables.items()):
        for row, (column, label, scale) in enumerate(panels):
            ax = axes[row, col]
            if column in table:
                ax.plot(table["t_s"], table[column] * scale, lw=0.8)
            if col == 0:
                ax.set_ylabel(label, fontsize=8)
            ax.tick_params(labelsize=7)
        axes[0, col].set_title(title, fontsize=9)
        axes[-1, col].set_xlabel("time [s]", fontsize=8)
    fig.align_ylabels(axes[:, 0])
    fig.tight_layout()
    return fig


def reference_comparison(
    table: pd.DataFrame, value: str, low: str, high: str, ylabel: str, title: str
) -> plt.Figure:
    """Per-machine measured values against a reference band (low..high columns)."""
    fig, ax = plt.subplots(figsize=(7.5, 3.2))
    x = np.arange(len(table))
    ax.fill_between(x, table[low], table[high], color="tab:green", alpha=0.2, label="physics.md")
    ax.plot(x, table[value], "o-", color="tab:blue", label="simulated")
    ax.set_xticks(x, table.index, fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


_DEG = 180.0 / np.pi
# decoded features in the thesis's units: (column, label, scale from SI)
DECODED_PANELS: Sequence[tuple[str, str, float]] = (
    ("roll_angle_rad", "roll [deg]", _DEG),
    ("pitch_angle_rad", "pitch [deg]", _DEG),
    ("pitch_velocity_rad_s", "pitch vel. [deg/s]", _DEG),
    ("pitch_acceleration_rad_s2", "pitch acc. [deg/s²]", _DEG),
    ("linear_acceleration_m_s2", "lin. acc. [m/s²]", 1.0),
    ("tilt_angle_rad", "tilt angle [deg]", _DEG),
    ("boom_angle_rad", "boom angle [deg]", _DEG),
    ("boom_velocity_rad_s", "boom vel. [deg/s]", _DEG),
    ("boom_acceleration_rad_s2", "boom acc. [deg/s²]", _DEG),
    ("positive_pressure_pa", "pos. pressure [bar]", 1e-5),
    ("negative_pressure_pa", "neg. pressure [bar]", 1e-5),
)


# --- estimator errors (stages 04-06) -----------------------------------------------------------

ONE_PCT = 0.01  # the thesis's accuracy target: 1 % of full scale


def _one_pct_lines(ax: plt.Axes, full_scale_kg: float, vertical: bool) -> None:
    line = ax.axvline if vertical else ax.axhline
    for sign in (-1, 1):
        line(sign * ONE_PCT * full_scale_kg, color="C3", ls="--", lw=1)


def error_histogram(
    ax: plt.Axes, errors_kg: np.ndarray, full_scale_kg: float, clip_percentile: float = 99.5
) -> None:
    """Histogram of estimate - weighbridge (kg), clipped at a percentile, with ±1 % FS lines."""
    errors_kg = np.asarray(errors_kg, dtype=float)
    lim = np.nanpercentile(np.abs(errors_kg), clip_percentile)
    ax.hist(np.clip(errors_kg, -lim, lim), bins=80, color="C0")
    _one_pct_lines(ax, full_scale_kg, vertical=True)
    ax.set_xlabel(f"estimate − weighbridge [kg] (clipped at the {clip_percentile:g}th percentile)")
    ax.set_ylabel("test windows")


def error_boxes(
    ax: plt.Axes,
    errors_kg: pd.Series,
    groups: pd.Series,
    order: Sequence[str],
    full_scale_kg: float,
) -> dict:
    """Error quartiles per group (e.g. scenario; whiskers 1.5 IQR, no fliers), ±1 % FS lines;
    returns matplotlib's boxplot artists."""
    boxes = ax.boxplot([errors_kg[groups == g] for g in order], showfliers=False)
    ax.set_xticks(range(1, len(order) + 1), list(order), rotation=20, fontsize=8)
    ax.axhline(0, color="k", lw=0.5)
    _one_pct_lines(ax, full_scale_kg, vertical=False)
    ax.set_ylabel("error [kg]")
    return boxes


def against_boom_angle(
    ax: plt.Axes, table: pd.DataFrame, truth_kg: float, full_scale_kg: float
) -> plt.Axes:
    """Weighbridge line and ±1 % FS band on ``ax`` (estimates drawn by the caller), and the log's
    boom angle on a twin axis; returns the twin axis."""
    ax.axhline(truth_kg, color="k", lw=1, label="weighbridge")
    band = ONE_PCT * full_scale_kg
    ax.fill_between(
        table.t_s, truth_kg - band, truth_kg + band, color="C2", alpha=0.2, label="±1 % FS"
    )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("payload [kg]")
    twin = ax.twinx()
    twin.plot(table.t_s, np.degrees(table.boom_angle_rad), color="C1", lw=0.8, alpha=0.7)
    twin.set_ylabel("boom angle [deg]", color="C1")
    ax.legend(fontsize=7, loc="upper left")
    return twin


# --- autocorrelation (stage 02) ----------------------------------------------------------------


class Trace(Protocol):
    """One log's estimates over time (``lib.protocols.LogTrace``)."""

    table: pd.DataFrame
    t_end_s: np.ndarray
    estimate_kg: np.ndarray
    truth_kg: float


class Acf(Protocol):
    """An ACF over lags 0..max_lag with its white-noise band (``lib.autocorrelation.PooledAcf``)."""

    acf: np.ndarray
    band: np.ndarray


def acf_with_peak(
    result: Acf,
    peak_lag: int,
    thesis_lag: int,
    window_length: int,
    rate_hz: float,
    title: str,
) -> plt.Figure:
    """Figure 3.5: one machine's pooled ACF as stems with the white-noise band, the thesis's
    peak, this study's (``peak_lag`` 0 = none, not drawn) and the window length."""
    lags = np.arange(result.acf.size)
    fig, ax = plt.subplots(figsize=(9, 3.4))
    ax.vlines(lags, 0, result.acf, lw=1.2)
    band_label = "95 % band (white noise)"
    ax.fill_between(lags, -result.band, result.band, color="tab:blue", alpha=0.15, label=band_label)
    ax.axvline(thesis_lag, color="tab:red", ls="--", lw=1, label=f"thesis: peak ≈ lag {thesis_lag}")
    if peak_lag:
        ax.axvline(peak_lag, color="tab:green", lw=1, label=f"this study: lag {peak_lag}")
    ax.axvline(window_length, color="grey", ls=":", lw=1, label=f"window length {window_length}")
    ax.set_xlabel(f"lag [samples at {rate_hz:g} Hz]")
    ax.set_ylabel("autocorrelation")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    return fig


def acf_per_machine(
    pooled: Mapping[str, Acf], peak_lags: Mapping[str, int], thesis_lag: int
) -> plt.Figure:
    """Every machine's pooled ACF in a two-row grid (in ``pooled``'s order) with its dominant
    peak (0 = none) and the thesis's."""
    fig, axes = plt.subplots(
        2, (len(pooled) + 1) // 2, figsize=(13, 4.6), sharex=True, sharey=True, squeeze=False
    )
    for ax, (machine, result) in zip(axes.flat, pooled.items(), strict=False):
        lags = np.arange(result.acf.size)
        lag = peak_lags[machine]
        ax.plot(lags, result.acf, lw=1)
        ax.fill_between(lags, -result.band, result.band, alpha=0.15)
        if lag:
            ax.axvline(lag, color="tab:green", lw=1)
        ax.axvline(thesis_lag, color="tab:red", ls="--", lw=0.8)
        ax.set_title(f"{machine}: peak lag {lag or '—'}", fontsize=9)
    fig.supxlabel("lag [samples]", fontsize=9)
    fig.tight_layout()
    return fig


# --- feature importance (stage 03) -------------------------------------------------------------


def shuffle_bars(summary: pd.DataFrame, labels: Sequence[str], title: str) -> plt.Figure:
    """Figure 3.6: mean MAE increase per shuffled feature (``summary.increase_kg``, error bars
    ``summary.std_kg``), one bar per row in the summary's order, labelled ``labels``."""
    fig, ax = plt.subplots(figsize=(8, 3.6))
    ax.bar(range(len(summary)), summary.increase_kg, yerr=summary.std_kg, capsize=3)
    ax.set_xticks(range(len(summary)), list(labels), rotation=35, ha="right", fontsize=8)
    ax.set_ylabel("MAE increase [kg]")
    ax.set_title(title, fontsize=10)
    return fig


# --- mechanical model (stage 04) ---------------------------------------------------------------


def calibration_fit(traces: Sequence[tuple[pd.DataFrame, float]], title: str) -> plt.Figure:
    """One panel per calibration lift (``lib.mechanics.calibration_traces``: ``t_s``, ``raw_kg``,
    ``fitted``): the calibrated torque balance over time, all samples and those the fit used,
    against the lift's known payload."""
    heaviest_kg = max(m for _, m in traces)
    fig, axes = plt.subplots(1, len(traces), figsize=(10, 3.2), sharey=True, squeeze=False)
    for ax, (trace, payload) in zip(axes[0], traces, strict=True):
        fitted = trace[trace.fitted]
        ax.plot(trace.t_s, trace.raw_kg, lw=0.6, color="0.6", label="torque balance, all samples")
        ax.plot(fitted.t_s, fitted.raw_kg, ".", ms=2, label="samples fitted")
        ax.axhline(payload, color="k", lw=1, label=f"known payload {payload:.0f} kg")
        ax.set_xlabel("time [s]")
        ax.set_ylim(-0.2 * heaviest_kg, 1.4 * heaviest_kg)
    axes[0, 0].set_ylabel("payload [kg]")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    return fig


def mechanical_over_time(
    table: pd.DataFrame,
    estimates: pd.DataFrame,
    estimate_column: str,
    truth_kg: float,
    full_scale_kg: float,
    title: str,
) -> plt.Figure:
    """One log: raw torque balance where weighable, the filtered estimate, the weighbridge with
    its ±1 % FS band and the boom angle (``against_boom_angle``)."""
    fig, ax = plt.subplots(figsize=(10, 3.4))
    raw = estimates.mechanical_raw_kg.where(estimates.mechanical_weighable)
    ax.plot(estimates.t_s, raw, lw=0.5, color="0.6", label="torque balance (weighable samples)")
    ax.plot(estimates.t_s, estimates[estimate_column], lw=1.2, label="Kalman-filtered estimate")
    against_boom_angle(ax, table, truth_kg, full_scale_kg)
    ax.set_ylim(-0.1 * full_scale_kg, 0.9 * full_scale_kg)
    ax.set_title(title, fontsize=10)
    return fig


# --- model stages 05-07: search, curves, classifiers ------------------------------------------

CLIP_NORMALIZED_ERROR = 10.0  # normalized errors (1 = 1 % of full scale) drawn up to this


def search_trials(trials: pd.DataFrame) -> plt.Figure:
    """Validation MAE per optuna trial (``lib.search.trials_table``); a pruned trial at the
    epoch where Hyperband stopped it."""
    fig, ax = plt.subplots(figsize=(8, 3.2))
    for state, marker in (("COMPLETE", "o"), ("PRUNED", "x")):
        t = trials[trials.state == state]
        ax.scatter(t.number, t.value_kg.fillna(t.last_val_kg), marker=marker, label=state.lower())
    ax.set_xlabel("trial")
    ax.set_ylabel("validation MAE [kg]")
    ax.set_title(
        "Search: validation MAE per trial (pruned: where Hyperband stopped it)", fontsize=10
    )
    ax.legend(fontsize=8)
    return fig


def learning_curves(
    histories: Mapping[int, Sequence[Mapping[str, float]]], title: str
) -> plt.Figure:
    """Train (dashed) and validation MAE per epoch, one pair of lines per seed
    (``TrainResult.history`` by seed)."""
    fig, ax = plt.subplots(figsize=(7, 3))
    for seed, history in histories.items():
        h = pd.DataFrame(list(history))
        ax.plot(h.epoch, h.train_mae_kg, "--", label=f"seed {seed} train (jittered)")
        ax.plot(h.epoch, h.val_mae_kg, label=f"seed {seed} validation (jittered)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MAE [kg]")
    ax.legend(fontsize=7)
    ax.set_title(title, fontsize=10)
    return fig


def scaling_figure(
    table: pd.DataFrame, references: Mapping[str, Mapping[str, float]], title: str
) -> plt.Figure:
    """Test MAE (left) and 1%RER (right) against training hours, one colour per test view:
    seeds as dots, their mean as a line; ``references[estimator][view]`` (MAE, e.g. the
    mechanical and trees baselines trained on all hours) as dotted horizontal lines."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.4))
    palette = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    colors = {v: palette[k % len(palette)] for k, v in enumerate(table.view.unique())}
    panels = (("mae_kg", "MAE [kg]"), ("rer1_pct", "1%RER [%]"))
    for ax, (key, label) in zip(axes, panels, strict=True):
        for view, rows in table.groupby("view", sort=False):
            mean = rows.groupby("fraction")[["hours", key]].mean()  # seeds draw other logs
            ax.plot(rows.hours, rows[key], "o", color=colors[view], alpha=0.5, ms=4)
            ax.plot(mean.hours, mean[key], "-", color=colors[view], label=f"deep, {view}")
            for k, (name, by_view) in enumerate(references.items()):
                if view in by_view and key in by_view[view]:
                    ax.axhline(
                        by_view[view][key],
                        color=colors[view],
                        ls=(":", "-.", "--")[k % 3],
                        lw=1,
                        label=f"{name}, {view}",
                    )
        ax.set_xlabel("training data [h]")
        ax.set_ylabel(label)
    axes[1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.suptitle(title, fontsize=10)
    return fig


def estimates_over_time(
    ax: plt.Axes,
    t_s: np.ndarray,
    estimate_kg: np.ndarray,
    table: pd.DataFrame,
    truth_kg: float,
    full_scale_kg: float,
    label: str,
) -> plt.Axes:
    """One log's estimates (dots at each window's end) against weighbridge, ±1 % FS band and
    boom angle (``against_boom_angle``); returns the boom-angle axis."""
    ax.plot(t_s, estimate_kg, ".", ms=1.5, label=label)
    return against_boom_angle(ax, table, truth_kg, full_scale_kg)


def _band(ax: plt.Axes, x: pd.Series, mean: pd.Series, sd: pd.Series, color: str) -> None:
    """A ±1 sd band around ``mean`` (no band where sd is undefined, e.g. one seed)."""
    ax.fill_between(x, mean - sd.fillna(0), mean + sd.fillna(0), color=color, alpha=0.15)


def payload_curves(
    summary: pd.DataFrame,
    variants: Sequence[str],
    scratch: str,
    full_scale_kg: float,
    machine: str,
    n_seeds: int,
) -> plt.Figure:
    """Figure 4.5a: mean test MAE (± seed sd) against known payloads, per fine-tuning variant
    and from scratch; ``summary`` indexed by (variant, payload count) with mae_kg, mae_sd."""
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    for k, variant in enumerate([*variants, scratch]):
        s = summary.loc[variant]
        is_scratch = variant == scratch
        label = (
            "from scratch (specific architecture)" if is_scratch else f"fine-tune: {variant} layers"
        )
        ax.plot(s.index, s.mae_kg, "s--" if is_scratch else "o-", color=f"C{k}", label=label)
        _band(ax, s.index, s.mae_kg, s.mae_sd, f"C{k}")
    ax.axhline(ONE_PCT * full_scale_kg, color="k", ls=":", lw=1, label="1 % of full scale")
    ax.set_xlabel("distinct known payloads in the fine-tuning data")
    ax.set_ylabel(f"{machine} test MAE [kg]")
    ax.set_title(
        f"Figure 4.5a: MAE against known payloads ({n_seeds} seeds, band ± 1 sd)", fontsize=10
    )
    ax.legend(fontsize=7)
    return fig


def sequence_curves(
    summary: pd.DataFrame, variant: str, scratch: str, n_payloads: int, machine: str
) -> plt.Figure:
    """Figure 4.5b: mean test MAE (± seed sd) against training sequences, fine-tuned and from
    scratch; ``summary`` indexed by (variant, fraction) with n_sequences, mae_kg, mae_sd."""
    fig, ax = plt.subplots(figsize=(7.5, 3.4))
    for k, v in enumerate((variant, scratch)):
        s = summary.loc[v]
        label = "from scratch" if v == scratch else f"fine-tune: {v}"
        ax.plot(s.n_sequences, s.mae_kg, "o-", color=f"C{k}", label=label)
        _band(ax, s.n_sequences, s.mae_kg, s.mae_sd, f"C{k}")
    ax.set_xscale("log")
    ax.set_xlabel("training sequences (jittered copies included)")
    ax.set_ylabel(f"{machine} test MAE [kg]")
    ax.set_title(f"Figure 4.5b: MAE against sequences at {n_payloads} known payloads", fontsize=10)
    ax.legend(fontsize=8)
    return fig


def label_histograms(errors: Mapping[str, np.ndarray]) -> plt.Figure:
    """Density of the normalized estimator error per labelled part (clipped), the allowed
    error marked."""
    fig, ax = plt.subplots(figsize=(7, 3))
    for name, error in errors.items():
        clipped = np.clip(error, 0, CLIP_NORMALIZED_ERROR)
        ax.hist(clipped, bins=50, histtype="step", density=True, label=name)
    ax.axvline(1, color="C3", ls="--", lw=1, label="allowed error")
    ax.set_xlabel(
        f"normalized estimator error (1 = 1 % of full scale; clipped at {CLIP_NORMALIZED_ERROR:g})"
    )
    ax.set_ylabel("density")
    ax.set_title("Labels: the estimator's error on windows it did not see", fontsize=10)
    ax.legend(fontsize=7)
    return fig


def confusion_matrices(matrices: Mapping[str, np.ndarray], title: str) -> plt.Figure:
    """One panel per classifier (panel title -> 2x2 counts [[TN, FP], [FN, TP]], positive =
    reliable, as ``lib.metrics.confusion_matrix``), counts written in the cells."""
    fig, axes = plt.subplots(1, len(matrices), figsize=(11, 3.2), squeeze=False)
    ticks = ["unreliable", "reliable"]
    for ax, (name, cm) in zip(axes[0], matrices.items(), strict=True):
        ax.imshow(cm, cmap="Blues")
        for (i, j), v in np.ndenumerate(cm):
            color = "k" if v < cm.max() / 2 else "w"
            ax.text(j, i, f"{v:,}", ha="center", va="center", fontsize=9, color=color)
        ax.set_xticks([0, 1], ticks)
        ax.set_yticks([0, 1], ticks)
        ax.set_xlabel("predicted")
        ax.set_ylabel("true")
        ax.set_title(name, fontsize=10)
    fig.suptitle(title, fontsize=10)
    return fig


def score_against_error(
    true_error: np.ndarray,
    reliable_true: np.ndarray,
    panels: Sequence[tuple[str, np.ndarray, float, bool]],
) -> plt.Figure:
    """Per classifier (y label, score per window, threshold, log scale): score against the
    true normalized error (clipped), reliable windows green, others red."""
    fig, axes = plt.subplots(1, len(panels), figsize=(11, 3.2), sharey=False, squeeze=False)
    colors = np.where(reliable_true, "C2", "C3")
    clipped = np.clip(true_error, 0, CLIP_NORMALIZED_ERROR)
    for ax, (ylabel, score, threshold, log_scale) in zip(axes[0], panels, strict=True):
        ax.scatter(clipped, score, s=2, alpha=0.3, c=colors)
        ax.axvline(1, color="k", ls="--", lw=1)
        ax.axhline(threshold, color="C0", lw=1)
        ax.set_xlabel(f"true normalized error (clipped at {CLIP_NORMALIZED_ERROR:g})")
        ax.set_ylabel(ylabel, fontsize=8)
        if log_scale:
            ax.set_yscale("log")
    fig.suptitle(
        "Error against class: score vs true error (green reliable, red not; blue line: threshold)",
        fontsize=10,
    )
    return fig


def gating_bars(gate_table: pd.DataFrame) -> plt.Figure:
    """Coverage and 1%RER of the kept windows per gate (``lib.reliability.gate_summary`` rows;
    nothing kept drawn as 0)."""
    fig, ax = plt.subplots(figsize=(7, 3))
    x = np.arange(len(gate_table))
    rer_kept = pd.to_numeric(gate_table.rer1_pct_kept, errors="coerce").fillna(0)
    ax.bar(x - 0.2, gate_table.coverage_pct, 0.4, label="coverage (windows kept) %")
    ax.bar(x + 0.2, rer_kept, 0.4, label="1%RER of kept windows %")
    ax.set_xticks(x, gate_table.index, fontsize=8)
    ax.legend(fontsize=8)
    ax.set_title(
        "Gating: what each classifier keeps and how good the kept estimates are", fontsize=10
    )
    return fig


def error_histogram_figure(errors_kg: np.ndarray, full_scale_kg: float, title: str) -> plt.Figure:
    """``error_histogram`` as a figure of its own."""
    fig, ax = plt.subplots(figsize=(7, 3.4))
    error_histogram(ax, errors_kg, full_scale_kg)
    ax.set_title(title, fontsize=10)
    return fig


def error_boxes_figure(
    errors_kg: pd.Series, groups: pd.Series, order: Sequence[str], full_scale_kg: float, title: str
) -> plt.Figure:
    """``error_boxes`` as a figure of its own."""
    fig, ax = plt.subplots(figsize=(7, 3))
    error_boxes(ax, errors_kg, groups, order, full_scale_kg)
    ax.set_title(title, fontsize=10)
    return fig


def estimates_over_time_figure(
    t_s: np.ndarray,
    estimate_kg: np.ndarray,
    table: pd.DataFrame,
    truth_kg: float,
    full_scale_kg: float,
    label: str,
    title: str,
) -> plt.Figure:
    """``estimates_over_time`` as a wide figure of its own."""
    fig, ax = plt.subplots(figsize=(10, 3.4))
    estimates_over_time(ax, t_s, estimate_kg, table, truth_kg, full_scale_kg, label)
    ax.set_title(title, fontsize=10)
    return fig


# --- simulator (stage 00) ------------------------------------------------------------------------


def payload_boxes(
    table: pd.DataFrame, column: str, by: str = "machine", title: str = ""
) -> plt.Figure:
    """Box plot of ``column`` per ``by`` group (e.g. the payloads of each machine's sessions)."""
    ax = table.boxplot(column=column, by=by, figsize=(8, 3), grid=False)
    ax.set_title(title)
    ax.figure.suptitle("")  # pandas titles the figure "Boxplot grouped by ..."
    return ax.figure


def static_head_pressure(table: pd.DataFrame) -> plt.Figure:
    """Simulated against physics.md static head pressure per machine (rows), empty and at rated
    payload: columns ``"<load> MPa"`` and ``"<load> MPa (physics.md)"`` for load empty, full."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.2))
    x = np.arange(len(table))
    for ax, load in zip(axes, ["empty", "full"], strict=True):
        ax.bar(x - 0.2, table[f"{load} MPa"], 0.4, label="simulated")
        ax.bar(x + 0.2, table[f"{load} MPa (physics.md)"], 0.4, label="physics.md")
        ax.set_xticks(x, table.index, fontsize=8)
        ax.set_ylabel("MPa")
        ax.set_title(f"static head pressure, boom level, {load}", fontsize=10)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def hold_hysteresis(
    traces: Mapping[str, pd.DataFrame],
    windows: Mapping[str, tuple[float, float]],
    table: pd.DataFrame,
    band_pct: tuple[float, float],
    machine: str,
) -> plt.Figure:
    """Left: one machine's net cylinder force over its static value while it approaches and
    holds a level boom, arriving raising or lowering, slowly and briskly (``traces``: "<approach>,
    arrived <direction>" -> t_s, residual_pct; the read windows shaded); right: every machine's
    hold hysteresis for both approaches (``table`` columns "hold hysteresis %" and "... brisk %")
    against the reference band."""
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12, 3.4), gridspec_kw={"width_ratios": [3, 2]})
    styles = {"raising": "-", "lowering": "--"}
    colors = {"slow": "C0", "brisk": "C3"}
    for key, trace in traces.items():
        approach, direction = key.split(", arrived ")
        ax0.plot(
            trace.t_s,
            trace.residual_pct,
            styles[direction],
            color=colors[approach],
            lw=0.9,
            label=key,
        )
    for approach, (t0, t1) in windows.items():
        ax0.axvspan(t0, t1, color=colors[approach], alpha=0.08)
    ax0.axhline(0.0, color="k", lw=0.5)
    ax0.set_ylim(-6, 6)
    ax0.set_xlabel("s")
    ax0.set_ylabel("net force - static, % of static")
    ax0.set_title(
        f"{machine}: holds reached raising and lowering (read in the shaded window)", fontsize=10
    )
    ax0.legend(fontsize=7, ncol=2)
    x = np.arange(len(table))
    ax1.bar(x - 0.2, table["hold hysteresis %"], 0.4, label="slow approach", color="C0")
    ax1.bar(x + 0.2, table["hold hysteresis brisk %"], 0.4, label="brisk approach", color="C3")
    ax1.axhspan(*band_pct, color="0.85", zorder=0, label="reference band")
    ax1.set_xticks(x, table.index, fontsize=8)
    ax1.set_ylabel("hold hysteresis, %")
    ax1.set_title("hold hysteresis per machine, rated payload", fontsize=10)
    ax1.legend(fontsize=7)
    fig.tight_layout()
    return fig


def errors_and_trace_figure(
    errors_kg: np.ndarray,
    trace: Trace,
    full_scale_kg: float,
    label: str,
    title: str,
) -> plt.Figure:
    """Left: the test errors' histogram; right: one log's estimates over time (Figure 4.4)."""
    fig, (ax0, ax) = plt.subplots(1, 2, figsize=(12, 3.4), gridspec_kw={"width_ratios": [1, 2]})
    error_histogram(ax0, errors_kg, full_scale_kg)
    estimates_over_time(
        ax, trace.t_end_s, trace.estimate_kg, trace.table, trace.truth_kg, full_scale_kg, label
    )
    fig.suptitle(title, fontsize=10)
    return fig


# --- stage 08: per-lift weighing, intervals, streaming -----------------------------------------


def lift_errors(lifts: pd.DataFrame, estimators: Sequence[str], full_scale_kg: float) -> plt.Figure:
    """Per-lift error against the weighbridge payload, one panel per estimator, with the
    +/- 1 % and 0.5 % of full-scale bands a commercial scale is specified to."""
    n = len(estimators)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 3.4), sharey=True, squeeze=False)
    payload = lifts["weighbridge_payload_kg"].to_numpy(float)
    for ax, name in zip(axes[0], estimators, strict=True):
        err = lifts[name].to_numpy(float) - payload
        for frac, alpha in ((0.01, 0.12), (0.005, 0.2)):
            ax.axhspan(-frac * full_scale_kg, frac * full_scale_kg, color="tab:green", alpha=alpha)
        ax.scatter(payload, err, s=10, color="tab:blue")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("weighbridge payload [kg]")
    axes[0][0].set_ylabel("lift weight - weighbridge [kg]")
    fig.suptitle("Per-lift error (bands: ±1 % and ±0.5 % of full scale)", fontsize=10)
    fig.tight_layout()
    return fig


def reliability_diagram(curve: pd.DataFrame) -> plt.Figure:
    """Nominal against empirical coverage of the predictive intervals (diagonal: calibrated)."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(8.2, 3.6))
    ax.plot([0, 100], [0, 100], color="k", lw=0.7, ls="--", label="calibrated")
    ax.plot(curve.nominal_pct, curve.empirical_pct, marker="o", label="test windows")
    ax.set_xlabel("nominal coverage [%]")
    ax.set_ylabel("empirical coverage [%]")
    ax.legend(fontsize=8)
    ax.set_title("Reliability diagram", fontsize=10)
    bx.plot(curve.nominal_pct, curve.mean_half_width_fs_pct, marker="o")
    bx.axhline(1.0, color="tab:red", lw=0.8, ls=":", label="gate: ±1 % FS")
    bx.set_xlabel("nominal coverage [%]")
    bx.set_ylabel("mean half-width [% of full scale]")
    bx.legend(fontsize=8)
    bx.set_title("Interval width", fontsize=10)
    fig.tight_layout()
    return fig


def streamed_log(
    outputs: pd.DataFrame,
    events: pd.DataFrame,
    truth_kg: float,
    boom_angle_rad: np.ndarray,
    title: str,
) -> plt.Figure:
    """A log as the streaming estimator saw it: payload with its interval band, the mechanical
    estimate it corrects, the weighbridge payload and the lifts it found, over the boom angle."""
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(9, 5.2), sharex=True, height_ratios=[2, 1])
    t = outputs.t_s.to_numpy(float)
    ax.fill_between(
        t,
        outputs.lower_kg,
        outputs.upper_kg,
        color="tab:blue",
        alpha=0.25,
        label="90 % interval",
        linewidth=0,
    )
    ax.plot(t, outputs.payload_kg, color="tab:blue", lw=1.0, label="streamed estimate")
    ax.plot(t, outputs.mechanical_kg, color="tab:gray", lw=0.8, label="mechanical (causal)")
    ax.axhline(truth_kg, color="k", lw=0.8, ls="--", label="weighbridge")
    for lift in events.itertuples():
        for a in (ax, bx):
            a.axvspan(lift.start_s, lift.end_s, color="tab:green", alpha=0.12)
    ax.set_ylabel("payload [kg]")
    ax.legend(fontsize=8, ncol=4, loc="lower right")
    lo, hi = (
        np.nanpercentile(outputs.payload_kg, [1, 99])
        if np.isfinite(outputs.payload_kg).any()
        else (0, 1)
    )
    pad = max(0.15 * (hi - lo), 0.05 * max(abs(truth_kg), 1.0))
    ax.set_ylim(min(lo, truth_kg) - pad, max(hi, truth_kg) + pad)
    bx.plot(t, np.degrees(np.asarray(boom_angle_rad, float)), color="tab:orange", lw=0.9)
    bx.set_ylabel("boom angle [deg]")
    bx.set_xlabel("t [s] (green: lifts found, weighing interval)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def error_against_size(
    table: pd.DataFrame,
    budgets: Sequence[str],
    labels: Mapping[str, str],
    references: Sequence[str],
) -> plt.Figure:
    """Leave-one-machine-out: window MAE (% of full scale) and the share of lifts within ±1 %
    FS against each target's full-scale load, one line per adaptation budget (mean, seed sd as
    bars), ``references`` dashed. ``table``: one row per (machine, budget) with full_scale_kg,
    mae_fs_pct(_sd), per_lift_within_1pct_fs_pct(_sd)."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11.0, 4.8))
    for budget in budgets:
        part = table[table.budget == budget].sort_values("full_scale_kg")
        if part.empty:
            continue
        style = {"ls": "--", "marker": "s"} if budget in references else {"marker": "o"}
        for axis, key in ((ax, "mae_fs_pct"), (bx, "per_lift_within_1pct_fs_pct")):
            sd = part[f"{key}_sd"].fillna(0.0) if f"{key}_sd" in part else None
            axis.errorbar(
                part.full_scale_kg,
                part[key],
                yerr=sd,
                capsize=2,
                lw=1.2,
                ms=4,
                label=labels.get(budget, budget),
                **style,
            )
    sizes = table.drop_duplicates("machine").sort_values("full_scale_kg")
    for axis in (ax, bx):
        axis.set_xscale("log")
        axis.set_xlabel("target machine's full-scale load [kg] (log)")
        names = axis.secondary_xaxis("top")  # which machine each point is
        names.xaxis.set_minor_locator(mticker.NullLocator())
        names.set_xticks(sizes.full_scale_kg, sizes.machine, fontsize=7, rotation=45, ha="left")
    ax.axhline(100.0 * ONE_PCT, color="tab:red", lw=0.8, ls="-.", label="1 % of full scale")
    ax.set_ylabel("window MAE [% of full scale]")
    ax.set_title("Per window (test logs)", fontsize=10)
    bx.axhline(95.0, color="tab:red", lw=0.8, ls=":", label="goal: 95 % of lifts")
    bx.set_ylabel("lifts within ±1 % FS [%]")
    bx.set_title("Per lift (test logs)", fontsize=10)
    legend = dict(zip(*reversed(ax.get_legend_handles_labels()), strict=True))
    legend.update(zip(*reversed(bx.get_legend_handles_labels()), strict=True))
    texts, handles = list(legend), list(legend.values())
    fig.legend(handles, texts, fontsize=8, loc="lower center", ncol=4, frameon=False)
    fig.suptitle("Leave one machine out: error against machine size", fontsize=10)
    fig.tight_layout(rect=(0.0, 0.12, 1.0, 1.0))  # room for the legend below the panels
    return fig
