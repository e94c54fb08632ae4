"""lib.figures: the shared estimator-error figures draw what they claim, and save() writes PNGs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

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
