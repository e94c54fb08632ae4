"""Autocorrelation helpers: known periods are found, pooling weights by length."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lib import autocorrelation as ac


@settings(max_examples=25, deadline=None)
@given(period=st.integers(min_value=8, max_value=80), seed=st.integers(0, 10_000))
def test_dominant_peak_is_the_period_of_a_noisy_sine(period: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    t = np.arange(4000)
    x = np.sin(2 * np.pi * t / period) + 0.3 * rng.standard_normal(t.size)
    lag = ac.dominant_peak_lag(ac.log_acf(x, 3 * period))
    assert abs(lag - period) <= max(1, period // 20)


def test_white_noise_has_no_peak_outside_the_band() -> None:
    rng = np.random.default_rng(1)
    pooled = ac.pooled_acf([rng.standard_normal(5000) for _ in range(4)], 100)
    assert np.mean(np.abs(pooled.acf[1:]) < pooled.band[1:]) > 0.9
    assert pooled.n_logs == 4 and pooled.n_samples == 20_000


def test_pooling_weights_by_length_and_skips_short_or_flat_logs() -> None:
    a = np.sin(np.arange(3000) * 2 * np.pi / 40)
    b = np.sin(np.arange(1000) * 2 * np.pi / 40)
    pooled = ac.pooled_acf([a, b, np.ones(500), np.arange(10.0)], 60)
    expected = (3000 * ac.log_acf(a, 60) + 1000 * ac.log_acf(b, 60)) / 4000
    np.testing.assert_allclose(pooled.acf, expected)
    assert pooled.n_logs == 2


def test_nan_runs_use_the_longest_finite_stretch() -> None:
    x = np.sin(np.arange(2000) * 2 * np.pi / 25)
    x[100:110] = np.nan
    np.testing.assert_allclose(ac.log_acf(x, 50), ac.log_acf(x[110:], 50))


def test_no_usable_log_is_an_error() -> None:
    with pytest.raises(ValueError, match="max_lag"):
        ac.pooled_acf([np.zeros(10)], 50)


def write_logs(decoded: Path, logs: dict[str, tuple[str, bool, np.ndarray]]) -> pd.DataFrame:
    """Decoded parquet files of one signal and the index rows (log_id, machine, calibration)."""
    rows = []
    for log_id, (machine, calibration, values) in logs.items():
        pd.DataFrame({"x": values}).to_parquet(decoded / f"{log_id}.parquet")
        rows.append(
            {
                "log_id": log_id,
                "machine": machine,
                "calibration": calibration,
                "path": f"{log_id}.parquet",
            }
        )
    return pd.DataFrame(rows)


def sine(period: int, n: int = 3000) -> np.ndarray:
    return np.sin(2 * np.pi * np.arange(n) / period)


def test_pooled_by_machine_skips_calibration_and_orders_the_fleet(tmp_path: Path) -> None:
    index = write_logs(
        tmp_path,
        {
            "z1": ("ZZZ", False, sine(20)),
            "a1": ("L90H", False, sine(30)),
            "a2": ("L90H", True, np.random.default_rng(0).standard_normal(3000)),
            "b1": ("L60H", False, sine(40)),
            "b2": ("L60H", False, sine(40, 1000)),
        },
    )
    pooled = ac.pooled_by_machine(index, tmp_path, "x", 60)
    assert list(pooled) == ["L60H", "L90H", "ZZZ"]  # thesis fleet order, then the rest
    assert pooled["L60H"].n_logs == 2 and pooled["L60H"].n_samples == 4000
    assert pooled["L90H"].n_logs == 1  # the calibration log is left out
    np.testing.assert_allclose(pooled["L90H"].acf, ac.log_acf(sine(30), 60))
    custom = ac.pooled_by_machine(index, tmp_path, "x", 60, machine_order=["ZZZ"])
    assert list(custom) == ["ZZZ", "L90H", "L60H"]  # the rest in index order


def test_peak_table_and_metrics_mark_missing_peaks() -> None:
    rng = np.random.default_rng(3)
    pooled = {
        "ringing": ac.pooled_acf([sine(25) + 0.1 * rng.standard_normal(3000)], 80),
        "flat": ac.PooledAcf(np.r_[1.0, np.linspace(0.9, 0.1, 80)], np.full(81, 0.05), 100, 1),
    }
    peaks = ac.peak_table(pooled, rate_hz=40.0)
    assert list(peaks.index) == ["ringing", "flat"]
    assert peaks.loc["ringing", "peak_lag"] == 25
    assert peaks.loc["ringing", "period_s"] == 25 / 40.0
    assert peaks.loc["ringing", "outside_band"]
    assert peaks.loc["flat", "peak_lag"] == 0 and np.isnan(peaks.loc["flat", "period_s"])
    assert not peaks.loc["flat", "outside_band"]
    assert ac.peak_metrics(peaks) == {
        "peak_lag": {"ringing": 25, "flat": 0},
        "period_s": {"ringing": 0.625, "flat": 0.0},
        "significant": {"ringing": True, "flat": False},
    }


def test_a_peak_inside_the_band_is_not_significant() -> None:
    acf = np.r_[1.0, 0.5, -0.1, -0.05, 0.02, 0.04, 0.02, 0.0, -0.01]
    pooled = {"weak": ac.PooledAcf(acf, np.full(acf.size, 0.1), 50, 1)}
    peaks = ac.peak_table(pooled, rate_hz=40.0)
    assert peaks.loc["weak", "peak_lag"] == 5
    assert not peaks.loc["weak", "outside_band"]
