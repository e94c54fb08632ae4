"""Figures shared by the stage notebooks: consistent look, saved under reports/figures/<stage>/."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib.pyplot as plt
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
