"""Signal primitives (lib.sim.signals): exact noise RMS, smooth steps, lags at rest, checks."""

from __future__ import annotations

import numpy as np
import pytest

from lib.sim import signals as sg


def test_smooth_noise_has_the_exact_rms_and_is_band_limited() -> None:
    fs_hz = 100.0
    x = sg.smooth_noise(4000, fs_hz, 0.5, 0.3, np.random.default_rng(0))
    assert x.shape == (4000,)
    assert abs(x.mean()) < 1e-12 and x.std() == pytest.approx(0.3)
    spectrum = np.abs(np.fft.rfft(x)) ** 2
    freqs = np.fft.rfftfreq(x.size, 1.0 / fs_hz)
    assert spectrum[freqs > 5.0].sum() < 1e-3 * spectrum.sum()  # nothing far above the cutoff


def test_smooth_noise_draws_the_same_numbers_whatever_the_rms() -> None:
    """A zero RMS still consumes the draws, so later signals of a session do not shift."""
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    assert not sg.smooth_noise(100, 100.0, 1.0, 0.0, a).any()
    sg.smooth_noise(100, 100.0, 1.0, 2.0, b)
    assert a.random() == b.random()
    assert sg.smooth_noise(0, 100.0, 1.0, 1.0, a).shape == (0,)


def test_ease_and_soft_limit_stay_in_their_ranges() -> None:
    x = np.linspace(-1.0, 2.0, 301)
    e = sg.ease(x)
    assert e.min() == 0.0 and e.max() == 1.0 and (np.diff(e) >= 0).all()
    assert sg.ease(np.array([0.5]))[0] == pytest.approx(0.5)
    limited = sg.soft_limit(np.linspace(-100.0, 100.0, 11), 0.2)
    assert np.abs(limited).max() <= 0.2
    assert sg.soft_limit(np.array([1e-4]), 0.2)[0] == pytest.approx(1e-4)


def test_first_order_lag_starts_at_rest_and_settles() -> None:
    fs_hz = 100.0
    x = np.r_[np.full(50, 800.0), np.full(950, 1800.0)]
    y = sg.first_order_lag(x, fs_hz, 0.35)
    assert np.allclose(y[:50], 800.0)  # at rest on x[0]: no start-up transient
    assert y[-1] == pytest.approx(1800.0, abs=0.5)
    assert (np.diff(y) >= -1e-9).all() and y.max() <= 1800.0 + 1e-9  # no overshoot


def test_time_axis_and_sample_count() -> None:
    assert sg.n_samples(20.004, 100.0) == 2000
    np.testing.assert_array_equal(sg.time_axis(3, 2.0), [0.0, 0.5, 1.0])
    assert sg.uniform(np.random.default_rng(0), (2.0, 2.0)) == 2.0


@pytest.mark.parametrize("fs_hz", [0.0, -1.0, float("nan"), float("inf")])
def test_check_fs_names_the_parameter(fs_hz: float) -> None:
    with pytest.raises(ValueError, match="fs_hz"):
        sg.check_fs(fs_hz)


def test_check_duration_names_the_parameter() -> None:
    sg.check_duration(sg.MIN_SESSION_S)
    with pytest.raises(ValueError, match="session_s"):
        sg.check_duration(sg.MIN_SESSION_S - 1.0, "session_s")
    with pytest.raises(ValueError, match="duration_s"):
        sg.check_duration(float("nan"))
