"""Tests of the lift-cylinder friction (lib.sim.friction) alone and inside the truth simulator:
the elastic stick regime has no drift, sliding reaches the Stribeck curve, a held boom stays in
its breakaway band without oscillating, and the band remembers how the boom arrived."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lib.sim import checks, dynamics, friction
from lib.sim.fleet import get_machine

DT_S = 1e-3
COULOMB_N = 8.0e3
SIGMA0 = friction.bristle_stiffness_n_m(COULOMB_N)


def _run_bristle(velocity_m_s: np.ndarray, coulomb_n: float = COULOMB_N) -> np.ndarray:
    """Bristle deflection after each step of a velocity history."""
    z = np.zeros(1)
    out = []
    for v in velocity_m_s:
        z, _ = friction.bristle_step(z, np.array([v]), np.array([coulomb_n]), SIGMA0, DT_S)
        out.append(float(z[0]))
    return np.asarray(out)


@settings(max_examples=30, deadline=None)
@given(
    amplitude=st.floats(0.05, 0.65),  # of the elastic limit's travel
    cycles=st.integers(1, 20),
)
def test_small_oscillation_inside_the_elastic_band_does_not_drift(amplitude, cycles) -> None:
    """Below the elastic limit the model is a spring: after whole cycles z is back where it was
    (plain LuGre would creep here)."""
    z_elastic = friction.BREAKAWAY_ELASTIC_FRACTION * COULOMB_N / SIGMA0
    n_per_cycle = 200
    t = np.arange(cycles * n_per_cycle) * DT_S
    omega = 2 * np.pi / (n_per_cycle * DT_S)
    # displacement x = a sin(wt) -> velocity a w cos(wt)
    velocity = amplitude * z_elastic * omega * np.cos(omega * t)
    z = _run_bristle(velocity)
    assert np.max(np.abs(z)) <= z_elastic * (amplitude + 0.02)
    assert abs(z[-1]) < 0.02 * z_elastic


@settings(max_examples=30, deadline=None)
@given(speed=st.floats(1e-3, 0.3), sign=st.sampled_from([1.0, -1.0]))
def test_steady_sliding_gives_the_stribeck_curve(speed, sign) -> None:
    """Sliding long enough at constant speed: the force is F_ss(v) + viscous, opposing v."""
    v = sign * speed
    z = _run_bristle(np.full(3000, v))
    z_arr = np.array([z[-1]])
    force = friction.friction_force_n(z_arr, np.zeros(1), np.array([v]), SIGMA0, 0.0, 2)
    expected = sign * friction.steady_force_n(COULOMB_N, np.array([v]))[0]
    expected += 2 * friction.SEAL_VISCOUS_N_S_M * v
    assert force[0] == pytest.approx(expected, rel=2e-3)
    assert np.sign(force[0]) == sign


def test_breakaway_is_above_coulomb_and_stribeck_falls_to_it() -> None:
    v = np.array([0.0, friction.STRIBECK_VELOCITY_M_S, 10 * friction.STRIBECK_VELOCITY_M_S])
    f = friction.steady_force_n(COULOMB_N, v)
    assert f[0] == pytest.approx(friction.BREAKAWAY_RATIO * COULOMB_N)
    assert f[0] > f[1] > f[2] == pytest.approx(COULOMB_N, rel=1e-6)
    assert 1.2 <= friction.BREAKAWAY_RATIO <= 1.5  # physics.md


def test_update_is_stable_at_any_speed() -> None:
    """The exact exponential update never overshoots z_ss, even at 10 m/s and a big step."""
    z, _ = friction.bristle_step(np.zeros(1), np.array([10.0]), np.array([COULOMB_N]), SIGMA0, 0.1)
    z_ss = friction.steady_force_n(COULOMB_N, np.array([10.0]))[0] / SIGMA0
    assert 0 < z[0] <= z_ss * (1 + 1e-9)


def test_coulomb_level_follows_physics_md() -> None:
    """F_c = n F0 + c (p_h A_h + p_r A_r) + pin share of the gravity moment over the arm."""
    f = friction.coulomb_force_n(2, 4.0e5, 1.0e5, 2.0e5, 0.5)
    expected = 2 * friction.SEAL_F0_N + friction.SEAL_PRESSURE_COEFF * 5.0e5
    expected += friction.PIN_FRICTION_FRACTION * 2.0e5 / 0.5
    assert f == pytest.approx(expected)
    assert 0.005 <= friction.SEAL_PRESSURE_COEFF <= 0.015  # physics.md: 0.5-1.5 %


@pytest.fixture(scope="module")
def l120h():
    return get_machine("L120H")


def test_a_held_boom_stays_inside_its_band_without_oscillating(l120h) -> None:
    """Standing, valve closed, loaded, from rest: the boom neither moves nor chatters, and the
    friction force never leaves the breakaway band."""
    inputs = checks.constant_inputs(l120h, 6.0, payload_kg=l120h.rated_payload_kg)
    r = dynamics.simulate_truth(l120h, [inputs])[0]
    settled = r["t_s"] > 1.0
    beta = r["boom_angle_rad"][settled]
    assert np.ptp(beta) < np.radians(0.01)  # below an inclinometer's resolution
    static = dynamics.static_cylinder_force_n(l120h, l120h.rated_payload_kg, np.array([0.0]))[0]
    band = friction.BREAKAWAY_RATIO * 0.03 * static  # F_c is ~2 % of the load: a loose bound
    assert np.max(np.abs(r["cylinder_friction_n"][settled])) < band
    assert np.std(r["head_pressure_pa"][settled]) < 0.002 * np.mean(r["head_pressure_pa"])


def test_the_band_remembers_how_the_boom_arrived(l120h) -> None:
    """A hold reached raising reads above the static force, one reached lowering below it;
    slowly approached, their difference is physics.md's 2-5 %."""
    (h,) = checks.hold_hysteresis([l120h], checks.HYSTERESIS_SLOW)
    residual = {}
    for name, frame in (("raising", h.raising), ("lowering", h.lowering)):
        window = frame[(frame.t_s >= h.read_s[0]) & (frame.t_s <= h.read_s[1])]
        residual[name] = float((window.net_force_kn - window.static_force_kn).mean())
    assert residual["raising"] > 0 > residual["lowering"]
    assert 2.0 <= h.pct <= 5.0
    (no_friction,) = checks.hold_hysteresis([l120h], checks.HYSTERESIS_SLOW, friction_on=False)
    assert abs(no_friction.pct) < 0.3  # the hysteresis is friction's, not the protocol's
