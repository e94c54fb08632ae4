"""Lift-cylinder friction with a stick state: seals and pins, elasto-plastic (pre-sliding) form.

Why a state: a Stribeck curve of velocity alone has no friction at rest, so a held boom reads its
pure gravity load. A real cylinder holds anywhere inside a breakaway band: after a raise the seal
lips and pins are still loaded in the raising direction and the head pressure stays above the
gravity value; after lowering it stays below (physics.md: raise/lower hysteresis 2-5 %, "the main
bias of a frictionless model"). Plain LuGre drifts and can oscillate spuriously under small
oscillating forces (physics.md); the elasto-plastic model of Dupont, Hayward, Armstrong and
Altpeter (2002, IEEE TAC 47(5), "Single state elastoplastic friction models") removes the drift
by making the pre-sliding regime purely elastic.

Model (per session, all lift cylinders and the boom pins lumped at the piston, x = stroke):

    steady sliding force  F_ss(v) = F_c + (F_s - F_c) exp(-(v / v_s)^2),   F_s = r_ba F_c
    Coulomb level         F_c = n (F0 + c (p_h A_h + p_r A_r)) + mu_pin |tau_g| / r(beta)
    bristle (friction) deflection z, stiffness sigma0:
        z' = v (1 - alpha(z, v) z / z_ss(v)),      z_ss = sgn(v) F_ss(v) / sigma0
        alpha = 0                      if sgn(z) != sgn(v)   (unloading: elastic)
              = 0                      if |z| <= z_ba        (stick: elastic)
              = 1                      if |z| >= |z_ss|      (sliding)
              = (1 + sin(pi (|z| - m) / (|z_ss| - z_ba))) / 2, m = (|z_ss| + z_ba) / 2, between
    friction force        F = sigma0 z + sigma1 z' + n b v        (opposes the piston's motion)

with z_ba = BREAKAWAY_ELASTIC_FRACTION x F_c / sigma0 (the force below which loading is purely
elastic). At rest the force is whatever holds the boom, up to F_s; in steady sliding it is
F_ss(v) + n b v, the Stribeck curve. sigma1 damps the boom's small motion on the stuck seals
(critical damping ratio BRISTLE_DAMPING_RATIO of the pre-sliding mode); in sliding z' -> 0 so it
adds nothing there. The bristle update is exact for a step of constant v (exponential approach
to z_ss at rate alpha |v| / |z_ss|), capped at z_ss: unconditionally stable at any velocity
and step (at 500 Hz a 0.1 m/s piston moves 0.2 mm per step, more than the pre-sliding travel).

Figures [L, physics.md "Friction and line losses" unless stated]: c = 0.8 % (physics.md 0.5-1.5 %),
F0 = 0.5 kN per cylinder, breakaway 1.3 x Coulomb (1.2-1.5), Stribeck velocity 10 mm/s (5-20),
viscous 5 kN s/m per cylinder (2-10); pins: 1 % of the gravity moment (physics.md: ~1 % per major
pin for mu 0.1-0.2; the pins are lumped as one). Together ~1.9-2.2 % of the load: a raise/lower
hysteresis in motion of ~4 %, and at most 2 x 1.3 x that at a hold (physics.md: net 2-5 %).
The pre-sliding displacement at breakaway (0.1 mm) is a textbook order for elastomer seals [L].
"""

from __future__ import annotations

import math

import numpy as np

SEAL_F0_N = 0.5e3  # pressure-independent Coulomb part per cylinder [L]
SEAL_PRESSURE_COEFF = 0.008  # c, physics.md: 0.5-1.5 %
BREAKAWAY_RATIO = 1.3  # F_s / F_c, physics.md: 1.2-1.5
STRIBECK_VELOCITY_M_S = 0.010  # physics.md: 5-20 mm/s
SEAL_VISCOUS_N_S_M = 5.0e3  # per cylinder, physics.md: 2-10 kN s/m
PIN_FRICTION_FRACTION = 0.01  # of the gravity moment: physics.md's ~1 % per major pin, one pin [L]
PRESLIDING_DISPLACEMENT_M = 1.0e-4  # piston travel at breakaway on stuck seals [L]
BREAKAWAY_ELASTIC_FRACTION = 0.7  # z_ba = 0.7 F_c / sigma0: purely elastic below 70 % of F_c [L]
BRISTLE_DAMPING_RATIO = 0.5  # of the boom's mode on the stuck seals [L, numerical]


def coulomb_force_n(
    n_cyl: np.ndarray | float,
    head_force_n: np.ndarray | float,
    rod_force_n: np.ndarray | float,
    gravity_moment_nm: np.ndarray | float,
    moment_arm_m: np.ndarray | float,
) -> np.ndarray:
    """F_c of all lift cylinders and the pins, as a force at the piston (N).

    ``head_force_n``/``rod_force_n``: p_h A_h and p_r A_r summed over the cylinders (so the
    pressure-dependent part is c times their sum); the pins add mu_pin |tau_g| / r(beta).
    """
    return (
        np.asarray(n_cyl) * SEAL_F0_N
        + SEAL_PRESSURE_COEFF * (np.abs(head_force_n) + np.abs(rod_force_n))
        + PIN_FRICTION_FRACTION * np.abs(gravity_moment_nm) / np.asarray(moment_arm_m)
    )


def steady_force_n(coulomb_n: np.ndarray, velocity_m_s: np.ndarray) -> np.ndarray:
    """Magnitude of the steady sliding friction F_ss(v) without the viscous part (N)."""
    v = np.asarray(velocity_m_s) / STRIBECK_VELOCITY_M_S
    return coulomb_n * (1.0 + (BREAKAWAY_RATIO - 1.0) * np.exp(-v * v))


def bristle_stiffness_n_m(reference_coulomb_n: np.ndarray | float) -> np.ndarray:
    """sigma0 from a reference Coulomb level: breakaway reached after the pre-sliding travel."""
    return BREAKAWAY_RATIO * np.asarray(reference_coulomb_n, float) / PRESLIDING_DISPLACEMENT_M


def bristle_damping_n_s_m(sigma0_n_m: np.ndarray, mass_kg: np.ndarray) -> np.ndarray:
    """sigma1 for the boom's mode on the stuck seals: 2 zeta sqrt(sigma0 m) (N s/m)."""
    return 2.0 * BRISTLE_DAMPING_RATIO * np.sqrt(np.asarray(sigma0_n_m) * np.asarray(mass_kg))


def _alpha(z: np.ndarray, v: np.ndarray, z_ss_abs: np.ndarray, z_ba: np.ndarray) -> np.ndarray:
    """Dupont's alpha(z, v): 0 elastic (unloading or |z| <= z_ba), 1 sliding, smooth between."""
    az = np.abs(z)
    width = np.maximum(z_ss_abs - z_ba, 1e-15)
    mid = 0.5 * (z_ss_abs + z_ba)
    s = np.clip((az - mid) / width, -0.5, 0.5)
    a = 0.5 * (1.0 + np.sin(math.pi * s))
    a = np.where(az >= z_ss_abs, 1.0, np.where(az <= z_ba, 0.0, a))
    return np.where(z * v > 0.0, a, 0.0)


def bristle_step(
    z_m: np.ndarray,
    velocity_m_s: np.ndarray,
    coulomb_n: np.ndarray,
    sigma0_n_m: np.ndarray,
    dt_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Advance the bristle deflection over dt at constant v; returns (z_new, z' over the step).

    z' = v - lambda z with lambda = alpha |v| / |z_ss| (frozen over the step) integrates exactly
    to z e^(-lambda dt) + v dt phi(lambda dt), phi(x) = (1 - e^-x) / x; on the motion's side the
    result is capped at z_ss (a step from the elastic region cannot overshoot sliding).
    """
    v = np.asarray(velocity_m_s, float)
    z_ss_abs = steady_force_n(coulomb_n, v) / sigma0_n_m
    z_ba = BREAKAWAY_ELASTIC_FRACTION * coulomb_n / sigma0_n_m
    lam = _alpha(z_m, v, z_ss_abs, z_ba) * np.abs(v) / z_ss_abs
    x = lam * dt_s
    decay = np.exp(-x)
    phi = np.where(x > 1e-9, -np.expm1(-x) / np.maximum(x, 1e-300), 1.0 - 0.5 * x)
    z_new = z_m * decay + v * dt_s * phi
    # alpha is frozen at the old z: a step that starts elastic (alpha = 0) but carries the
    # bristle past z_ss would overshoot the sliding force, so it ends at z_ss (motion's side)
    z_new = np.where(v > 0.0, np.minimum(z_new, z_ss_abs), np.maximum(z_new, -z_ss_abs))
    return z_new, (z_new - z_m) / dt_s


def friction_force_n(
    z_m: np.ndarray,
    z_rate_m_s: np.ndarray,
    velocity_m_s: np.ndarray,
    sigma0_n_m: np.ndarray,
    sigma1_n_s_m: np.ndarray,
    n_cyl: np.ndarray | float,
) -> np.ndarray:
    """F = sigma0 z + sigma1 z' + n b v: the force opposing the piston's motion (N)."""
    return (
        sigma0_n_m * z_m
        + sigma1_n_s_m * z_rate_m_s
        + np.asarray(n_cyl) * SEAL_VISCOUS_N_S_M * (np.asarray(velocity_m_s))
    )


def equivalent_damping_n_s_m(
    coulomb_n: float, amplitude_m: float, omega_rad_s: float, n_cyl: float
) -> float:
    """Viscous damping equivalent to Coulomb + viscous friction in a harmonic oscillation of the
    piston (describing function: 4 F_c / (pi omega X) + n b), used to size the BSS restrictor."""
    return 4.0 * coulomb_n / (math.pi * omega_rad_s * amplitude_m) + n_cyl * SEAL_VISCOUS_N_S_M
