"""Autocorrelation helpers: known periods are found, pooling weights by length."""

from __future__ import annotations

import numpy as np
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
