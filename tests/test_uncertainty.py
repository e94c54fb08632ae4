"""lib.uncertainty: ensemble stacking, conformal calibration, coverage, the interval gate."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from lib import uncertainty as unc


def test_ensemble_stacks_member_outputs() -> None:
    members = [torch.nn.Sequential(torch.nn.Flatten(), torch.nn.Linear(6, 1)) for _ in range(3)]
    x = torch.randn(5, 2, 3)
    out = unc.Ensemble([torch.nn.Sequential(m, torch.nn.Flatten(0)) for m in members])(x)
    assert out.shape == (5, 3)
    for k, m in enumerate(members):
        assert torch.allclose(out[:, k], m(x).squeeze(-1))
    with pytest.raises(ValueError, match="at least one member"):
        unc.Ensemble([])


def test_member_stats_mean_and_population_sd() -> None:
    mean, spread = unc.member_stats_kg(np.array([[1.0, 3.0], [2.0, 2.0]]))
    assert mean.tolist() == [2.0, 2.0] and spread.tolist() == [1.0, 0.0]
    with pytest.raises(ValueError, match=r"\(n, M\)"):
        unc.member_stats_kg(np.ones(3))


def _gaussian(n: int, seed: int, sigma_kg: float = 50.0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    truth = rng.uniform(0, 6000, n)
    spread = rng.uniform(5.0, 40.0, n)  # informative: the error sd grows with the spread
    mean = truth + rng.normal(0, 1, n) * (sigma_kg + 2 * spread)
    return truth, mean, spread


def test_conformal_intervals_cover_fresh_exchangeable_data() -> None:
    truth, mean, spread = _gaussian(4000, 0)
    cal = unc.fit_intervals(truth, mean, spread, 12500.0)
    t2, m2, s2 = _gaussian(20000, 1)
    for level in (0.5, 0.9, 0.95):
        cov = unc.coverage_pct(t2, m2, cal.half_width_kg(s2, 12500.0, level))
        assert abs(cov - 100 * level) < 2.0, (level, cov)


def test_calibration_round_trips_and_refuses_unknown_level() -> None:
    truth, mean, spread = _gaussian(500, 2)
    cal = unc.fit_intervals(truth, mean, spread, 12500.0, levels=(0.9,))
    again = unc.IntervalCalibration.from_dict(cal.to_dict())
    assert again == cal
    with pytest.raises(ValueError, match="not calibrated"):
        cal.half_width_kg(spread, 12500.0, 0.5)


def test_fit_refuses_bad_inputs() -> None:
    with pytest.raises(ValueError, match="one length"):
        unc.fit_intervals(np.ones(3), np.ones(2), np.ones(3), 1.0)
    with pytest.raises(ValueError, match="finite"):
        unc.fit_intervals(np.array([np.nan]), np.ones(1), np.ones(1), 1.0)
    with pytest.raises(ValueError, match=r"\(0, 1\)"):
        unc.fit_intervals(np.ones(3), np.ones(3), np.ones(3), 1.0, levels=(1.0,))


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(-500, 500), min_size=5, max_size=60),
    st.floats(0.05, 0.95),
)
def test_conformal_quantile_covers_its_own_calibration_set(errors, level) -> None:
    """On the calibration windows themselves the interval covers at least the nominal share
    (the finite-sample conformal quantile), whatever the errors."""
    e = np.asarray(errors)
    truth = np.zeros(e.size)
    spread = np.full(e.size, 3.0)
    cal = unc.fit_intervals(truth, e, spread, 1000.0, levels=(level,))
    cov = unc.coverage_pct(truth, e, cal.half_width_kg(spread, 1000.0, level))
    assert cov >= 100 * level * e.size / (e.size + 1) - 1e-9


def test_wider_nominal_level_never_narrower() -> None:
    truth, mean, spread = _gaussian(800, 3)
    cal = unc.fit_intervals(truth, mean, spread, 12500.0)
    widths = [cal.half_width_kg(spread[:1], 12500.0, lv)[0] for lv in sorted(cal.quantiles)]
    assert all(a <= b for a, b in zip(widths, widths[1:], strict=False))
    curve = unc.reliability_curve(truth, mean, spread, 12500.0, cal)
    assert list(curve.columns) == ["nominal_pct", "empirical_pct", "mean_half_width_fs_pct"]
    assert curve.empirical_pct.is_monotonic_increasing


def test_interval_gate_keeps_narrow_intervals_only() -> None:
    keep = unc.interval_gate(np.array([100.0, 125.0, 126.0]), 12500.0)
    assert keep.tolist() == [True, True, False]
    with pytest.raises(ValueError, match="> 0"):
        unc.interval_gate(np.ones(2), 1.0, 0.0)
