"""Compiled step kernel of the truth simulator: the records of ``dynamics._integrate``, in numba.

What: ``integrate`` takes exactly the arguments of ``lib.sim.dynamics._integrate`` and returns
the same records (B, n_out, n_rec); it packs the per-session constants into one (k, B) float64
array and the exogenous rows into a session-major (B, n_in, K) array, then runs ``_kernel``, a
scalar ``@njit`` loop ``for b: for i in range(n_steps)`` with the state in local scalars (no
allocation inside the loop). Why: the numpy step is ~250 small ufunc calls, so at fleet batch
sizes call overhead, not arithmetic, sets the simulator's speed; one compiled pass per session
removes it. ``_integrate`` stays the reference: the kernel repeats its equations in the same
order of operations, so the records agree to a few ulp at most (libm's sin/cos/pow/exp against
numpy's; bit-identical where numpy calls libm too); it only skips work whose result is unused
(the power of a closed orifice, the sine of an elastic bristle), which can change the sign of a
zero, nothing else. Any change of the physics must be made in both (tests/test_sim_kernel.py
checks their agreement option by option).

Options: friction, damping, chassis motion and energy bookkeeping are kernel flags; restrictor
is already folded into the rows (accumulator coefficient) and hose losses only touch the outputs,
so neither reaches the kernel. The scalar constants of ``dynamics`` and ``friction`` are passed
in as tuples at every call rather than read as numba globals: numba's on-disk cache freezes
globals and only watches this file, so an edited figure in dynamics.py would go unnoticed.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from lib.sim import dynamics as dyn
from lib.sim import friction as fr

# ---- module constants of dynamics and friction: passed in as tuples at every call, not read
# as numba globals (those are frozen into the on-disk cache, which only watches this file)


def _hydraulic_consts() -> tuple[float, ...]:
    """The scalar constants of the step (order: the unpacking at the top of ``_kernel``)."""
    return (
        dyn.P_ATM_PA,
        (dyn.AIR_FRACTION_AT_ATM / dyn.AIR_POLYTROPIC) * dyn.P_ATM_PA ** (1.0 / dyn.AIR_POLYTROPIC),
        -1.0 - 1.0 / dyn.AIR_POLYTROPIC,  # p^(-1/n) / p
        dyn.ORIFICE_TRANSITION_PA**2,
        dyn.MAKEUP_PRESSURE_PA,
        dyn.POWER_DOWN_PRESSURE_PA,
        1.0 / dyn.POWER_DOWN_BAND_PA,
        dyn.POWER_DOWN_BAND_PA,
        dyn.LEAKAGE_CONDUCTANCE_M3_S_PA,
        dyn.PISTON_LEAKAGE_M3_S_PA,
        -dyn.PISTON_LEAKAGE_M3_S_PA,
        dyn.ROD_RELIEF_PA,
        dyn.CAVITATION_GAUGE_PA,
        dyn.ACC_PORT_VOLUME_M3,
        1.0 / dyn.APPROACH_BAND_RAD,
    )


def _friction_consts() -> tuple[float, ...]:
    """lib.sim.friction's figures, in the order the friction functions below unpack them."""
    return (
        fr.SEAL_F0_N,
        fr.SEAL_PRESSURE_COEFF,
        fr.PIN_FRICTION_FRACTION,
        fr.BREAKAWAY_RATIO,
        fr.STRIBECK_VELOCITY_M_S,
        fr.SEAL_VISCOUS_N_S_M,
        fr.BREAKAWAY_ELASTIC_FRACTION,
    )


# ---- exogenous rows (dynamics._R_*), layout checked against dynamics at import
_R_RAISE, _R_HEAD, _R_ROD, _R_MAKEUP, _R_ACC = 0, 1, 2, 3, 4
_R_U, _R_UD, _R_UDD, _R_GX, _R_GZ = 5, 6, 7, 8, 9
_R_ROAD_F, _R_ROAD_R, _R_ROADD_F, _R_ROADD_R = 10, 11, 12, 13
_R_EQ, _R_GXD, _R_GZD, _R_MTGZ, _R_PD, _R_ROD_BSS, _R_T_UP, _R_T_DN = range(14, 22)
_DYNAMICS_ROWS = {
    "_R_RAISE": _R_RAISE,
    "_R_K4": slice(_R_HEAD, _R_ACC + 1),
    "_R_U": _R_U,
    "_R_UD": _R_UD,
    "_R_UDD": _R_UDD,
    "_R_GX": _R_GX,
    "_R_GZ": _R_GZ,
    "_R_ROAD": slice(_R_ROAD_F, _R_ROAD_R + 1),
    "_R_ROADD": slice(_R_ROADD_F, _R_ROADD_R + 1),
    "_R_EQ": _R_EQ,
    "_R_GXD": _R_GXD,
    "_R_GZD": _R_GZD,
    "_R_MTGZ": _R_MTGZ,
    "_R_PD": _R_PD,
    "_R_ROD_BSS": _R_ROD_BSS,
    "_R_T_UP": _R_T_UP,
    "_R_T_DN": _R_T_DN,
}
if any(getattr(dyn, name) != row for name, row in _DYNAMICS_ROWS.items()):
    raise ImportError("lib.sim.kernel: the row layout of lib.sim.dynamics (_R_*) has changed")

# ---- per-session constants: rows of the packed (N_CONST, B) array
_CONST_NAMES = (
    "G",
    "n_cyl",
    "n_ah",
    "n_ar",
    "stroke",
    "l_ret",
    "k0",
    "a",
    "b",
    "a2",
    "b2",
    "m_tot",
    "I3",
    "Wx0",
    "Wx1",
    "Wx2",
    "Wx3",
    "Wz0",
    "Wz1",
    "Wz2",
    "Wz3",
    "mb0",
    "mb1",
    "mb2",
    "x_f",
    "x_r",
    "k_f",
    "k_r",
    "s0_f",
    "s0_r",
    "c_f",
    "c_r",
    "sigma0",
    "sigma1",
    "vg_h",
    "vg_r",
    "vb_h",
    "vb_r",
    "c_wall",
    "inv_b_oil",
    "gas_coeff",
    "precharge",
    "p_relief",
    "g_relief",
    "k_stop",
    "c_stop",
)
(
    _C_G,
    _C_NCYL,
    _C_NAH,
    _C_NAR,
    _C_STROKE,
    _C_LRET,
    _C_K0,
    _C_A,
    _C_B,
    _C_A2,
    _C_B2,
    _C_MTOT,
    _C_I3,
    _C_WX0,
    _C_WX1,
    _C_WX2,
    _C_WX3,
    _C_WZ0,
    _C_WZ1,
    _C_WZ2,
    _C_WZ3,
    _C_MB0,
    _C_MB1,
    _C_MB2,
    _C_XF,
    _C_XR,
    _C_KF,
    _C_KR,
    _C_S0F,
    _C_S0R,
    _C_CF,
    _C_CR,
    _C_SIGMA0,
    _C_SIGMA1,
    _C_VGH,
    _C_VGR,
    _C_VBH,
    _C_VBR,
    _C_CWALL,
    _C_INVB,
    _C_GAS,
    _C_PRECHARGE,
    _C_PRELIEF,
    _C_GRELIEF,
    _C_KSTOP,
    _C_CSTOP,
) = range(len(_CONST_NAMES))
N_CONST = len(_CONST_NAMES)


# ---- friction (scalar forms of lib.sim.friction, same order of operations)
@njit(cache=True)
def _coulomb_force_n(
    fp: tuple, n_cyl: float, head_force: float, rod_force: float, gravity_moment: float, arm: float
) -> float:
    """Coulomb level of cylinders and pins at the piston; mirrors friction.coulomb_force_n."""
    f0, c_p, pin = fp[0], fp[1], fp[2]
    return n_cyl * f0 + c_p * (abs(head_force) + abs(rod_force)) + pin * abs(gravity_moment) / arm


@njit(cache=True)
def _steady_force_n(fp: tuple, coulomb: float, velocity: float) -> float:
    """Steady sliding force F_ss(v) without the viscous part; mirrors friction.steady_force_n."""
    v = velocity / fp[4]
    return coulomb * (1.0 + (fp[3] - 1.0) * math.exp(-v * v))


@njit(cache=True)
def _alpha(z: float, v: float, z_ss_abs: float, z_ba: float) -> float:
    """Dupont's alpha(z, v), 0 elastic .. 1 sliding; mirrors friction._alpha."""
    az = abs(z)
    width = max(z_ss_abs - z_ba, 1e-15)
    mid = 0.5 * (z_ss_abs + z_ba)
    if not z * v > 0.0 or (az <= z_ba and az < z_ss_abs):
        return 0.0  # unloading or elastic (the sine below is skipped: not used)
    if az >= z_ss_abs:
        return 1.0
    s = min(max((az - mid) / width, -0.5), 0.5)
    return 0.5 * (1.0 + math.sin(math.pi * s))


@njit(cache=True)
def _bristle_step(
    fp: tuple, z: float, v: float, coulomb: float, sigma0: float, dt: float
) -> tuple[float, float]:
    """Bristle deflection after dt at constant v and its rate; mirrors friction.bristle_step."""
    z_ss_abs = _steady_force_n(fp, coulomb, v) / sigma0
    z_ba = fp[6] * coulomb / sigma0
    lam = _alpha(z, v, z_ss_abs, z_ba) * abs(v) / z_ss_abs
    x = lam * dt
    decay = math.exp(-x) if x != 0.0 else 1.0  # exp(-0) = 1 exactly; skipped when stuck
    phi = -math.expm1(-x) / max(x, 1e-300) if x > 1e-9 else 1.0 - 0.5 * x
    z_new = z * decay + v * dt * phi
    z_new = min(z_new, z_ss_abs) if v > 0.0 else max(z_new, -z_ss_abs)
    return z_new, (z_new - z) / dt


@njit(cache=True)
def _friction_force_n(
    fp: tuple, z: float, z_rate: float, velocity: float, sigma0: float, sigma1: float, n_cyl: float
) -> float:
    """Friction force sigma0 z + sigma1 z' + n b v; mirrors friction.friction_force_n."""
    return sigma0 * z + sigma1 * z_rate + n_cyl * fp[5] * velocity


@njit(cache=True)
def _orifice(dp: float, pt2: float) -> tuple[float, float]:
    """Regularised sqrt law dp (dp^2 + pt^2)^(-1/4) and its derivative (dynamics' fo, d2)."""
    d2 = dp * dp
    hh = d2 + pt2
    qq = hh**-0.25
    return dp * qq, (d2 * -0.5 + hh) * qq / hh


@njit(cache=True)
def _orifice_flow(k: float, dp: float, pt2: float) -> tuple[float, float]:
    """k times ``_orifice(dp)``; a closed orifice (k = 0) skips the power (the flow is 0)."""
    if k == 0.0:
        return 0.0, 0.0
    fo, dg = _orifice(dp, pt2)
    return k * fo, k * dg


@njit(cache=True)
def _kernel(
    cst: np.ndarray,
    x0: np.ndarray,
    rows: np.ndarray,
    ratio: float,
    dt: float,
    n_steps: int,
    rec_every: int,
    fric: bool,
    damping: bool,
    chassis: bool,
    bk: bool,
    hp: tuple,
    fp: tuple,
    rec: np.ndarray,
) -> None:
    """The fixed step of ``dynamics._integrate`` per session in scalars; fills rec in place.

    cst (N_CONST, B) per-session constants, x0 (9, B) initial state, rows (B, n_in, K)
    exogenous rows, ratio = fs / step_hz, hp/fp the constants of ``_hydraulic_consts`` and
    ``_friction_consts``, rec (B, n_out, 19 or 15).
    """
    (p_atm, k_air, rx_exp, pt2, makeup, power_down, inv_pd_band, pd_band) = hp[:8]
    (leak, piston_leak, neg_piston_leak, rod_relief, cavitation, acc_port, inv_band) = hp[8:]
    n_sess = x0.shape[1]
    n_last = rows.shape[1] - 1
    n_k = rows.shape[2]
    row0 = np.empty(n_k)
    slope = np.empty(n_k)
    xb = np.empty(n_k)
    damp = 1.0 if damping else 0.0
    port = acc_port / dt
    for b in range(n_sess):
        G = cst[_C_G, b]
        gm1, mg1, mg2 = G - 1.0, 1.0 + G, 2.0 * G
        n_cyl, n_ah, n_ar = cst[_C_NCYL, b], cst[_C_NAH, b], cst[_C_NAR, b]
        neg_n_ah = -n_ah
        stroke, l_ret, k0 = cst[_C_STROKE, b], cst[_C_LRET, b], cst[_C_K0, b]
        ga, gb, ga2, gb2 = cst[_C_A, b], cst[_C_B, b], cst[_C_A2, b], cst[_C_B2, b]
        m_tot, I3 = cst[_C_MTOT, b], cst[_C_I3, b]
        Wx0, Wx1, Wx2, Wx3 = cst[_C_WX0, b], cst[_C_WX1, b], cst[_C_WX2, b], cst[_C_WX3, b]
        Wz0, Wz1, Wz2, Wz3 = cst[_C_WZ0, b], cst[_C_WZ1, b], cst[_C_WZ2, b], cst[_C_WZ3, b]
        mb0, mb1, mb2 = cst[_C_MB0, b], cst[_C_MB1, b], cst[_C_MB2, b]
        x_f, x_r, k_f, k_r = cst[_C_XF, b], cst[_C_XR, b], cst[_C_KF, b], cst[_C_KR, b]
        s0_f, s0_r = cst[_C_S0F, b], cst[_C_S0R, b]
        c_f, c_r = cst[_C_CF, b] * damp, cst[_C_CR, b] * damp
        sigma0, sigma1 = cst[_C_SIGMA0, b], cst[_C_SIGMA1, b]
        vg_h, vg_r, vb_h, vb_r = cst[_C_VGH, b], cst[_C_VGR, b], cst[_C_VBH, b], cst[_C_VBR, b]
        c_wall, inv_b_oil = cst[_C_CWALL, b], cst[_C_INVB, b]
        gas_coeff, precharge = cst[_C_GAS, b], cst[_C_PRECHARGE, b]
        p_relief, g_relief = cst[_C_PRELIEF, b], cst[_C_GRELIEF, b]
        k_stop, c_stop = cst[_C_KSTOP, b], cst[_C_CSTOP, b]
        # state
        z, th, be = x0[0, b], x0[1, b], x0[2, b]
        zd, thd, bed = x0[3, b], x0[4, b], x0[5, b]
        p_h, p_r, p_a = x0[6, b], x0[7, b], x0[8, b]
        z_br = 0.0
        zd_br = 0.0
        z_new = 0.0
        f_c = 0.0
        e_hyd = 0.0
        e_comp = 0.0
        e_diss = 0.0
        e_ext = 0.0
        k_prev = -1
        for i in range(n_steps):
            # ---- exogenous rows, linear between samples
            pos_in = i * ratio
            k_in = min(int(pos_in), n_last)
            if k_in != k_prev:
                k_prev = k_in
                k_next = min(k_in + 1, n_last)
                for k in range(n_k):
                    row0[k] = rows[b, k_in, k]
                    slope[k] = rows[b, k_next, k] - row0[k]
            frac = min(pos_in - k_in, 1.0)
            for k in range(n_k):
                xb[k] = slope[k] * frac + row0[k]
            u, ud, udd = xb[_R_U], xb[_R_UD], xb[_R_UDD]
            gx, gz, mtgz = xb[_R_GX], xb[_R_GZ], xb[_R_MTGZ]
            road_f, road_r = xb[_R_ROAD_F], xb[_R_ROAD_R]
            roadd_f, roadd_r = xb[_R_ROADD_F], xb[_R_ROADD_R]
            x_eq, k_acc = xb[_R_EQ], xb[_R_ACC]
            # the operator's closed loop: lever eased off within the band before the target
            gate = min(xb[_R_T_UP] - be, be - xb[_R_T_DN])
            gate *= inv_band
            gate = min(max(gate, 0.0), 1.0)
            x_raise = xb[_R_RAISE] * gate
            k_head = xb[_R_HEAD] * gate
            k_rod = xb[_R_ROD] * gate
            k_mk = xb[_R_MAKEUP] * gate
            x_pd = xb[_R_PD] * gate
            k_rod += xb[_R_ROD_BSS]
            # ---- mechanics at the old state
            c0, s0 = math.cos(th), math.sin(th)
            a_b = be + th
            c1, s1 = math.cos(a_b), math.sin(a_b)
            a_k = G * be + th + u
            c2, s2 = math.cos(a_k), math.sin(a_k)
            delta = gm1 * be + u
            c3, s3 = math.cos(delta), math.sin(delta)
            c4, s4 = math.cos(be), math.sin(be)
            wx0 = c0 * Wx0 - s0 * Wz0
            wx1 = c1 * Wx1 - s1 * Wz1
            wx2 = c2 * Wx2 - s2 * Wz2
            m23 = c3 * Wx3 - s3 * Wz3
            wz0 = s0 * Wx0 + c0 * Wz0
            wz1 = s1 * Wx1 + c1 * Wz1
            wz2 = s2 * Wx2 + c2 * Wz2
            S = s3 * Wx3 + c3 * Wz3
            qg0 = wx0 * gz - wz0 * gx
            qg1 = wx1 * gz - wz1 * gx
            qg2 = wx2 * gz - wz2 * gx
            rr0 = thd
            rr1 = bed + thd
            rr2 = G * bed + thd + ud
            rr0 *= rr0
            rr1 *= rr1
            rr2 *= rr2
            q0 = rr0 * wz0 + rr1 * wz1 + rr2 * wz2 + mtgz - wx2 * udd
            qb = qg1 + rr2 * S - m23 * udd
            qk = qg2 - rr1 * S - I3 * udd
            q1 = qg0 + qb + qk
            # ---- lift cylinder: length, arm, end stops, friction
            length = math.sqrt(c4 * ga2 + s4 * gb2 + k0)
            arm = (s4 * ga - c4 * gb) / length
            sd = arm * bed
            s = length - l_ret
            sc = min(max(s, 0.0), stroke)
            pen_s = s - sc
            on = 1.0 if pen_s != 0.0 else 0.0
            npr0 = n_ah * p_h
            npr1 = n_ar * p_r
            force = npr0 - npr1
            f_fr = 0.0
            if fric:
                q2g = G * qg2 + qg1
                f_c = _coulomb_force_n(fp, n_cyl, npr0, npr1, q2g, arm)
                f_fr = _friction_force_n(fp, z_br, zd_br, sd, sigma0, sigma1, n_cyl)
                force -= f_fr
            st = k_stop * pen_s + c_stop * sd
            st *= on
            force -= st
            q2 = G * qk + qb
            force *= arm
            q2 += force
            # ---- accelerations
            if chassis:
                mv0 = m_tot
                mv1 = wx2 + wx0 + wx1
                mv2 = G * wx2 + wx1
                mv3 = 2.0 * m23 + mb0
                mv4 = mg1 * m23 + mb1
                mv5 = mg2 * m23 + mb2
                # tyres: axle deflection and rate from the pivot's heave and the pitch
                xc_f, xc_r = c0 * x_f, c0 * x_r
                dax_f = s0 * x_f + z - road_f
                dax_r = s0 * x_r + z - road_r
                ddax_f = xc_f * thd + zd - roadd_f
                ddax_r = xc_r * thd + zd - roadd_r
                pen_f = s0_f - dax_f
                pen_r = s0_r - dax_r
                fsp_f = max(pen_f, 0.0) * k_f
                fsp_r = max(pen_r, 0.0) * k_r
                fty_f = max(fsp_f - c_f * ddax_f, 0.0) * (1.0 if pen_f > 0.0 else 0.0)
                fty_r = max(fsp_r - c_r * ddax_r, 0.0) * (1.0 if pen_r > 0.0 else 0.0)
                q0 += fty_f + fty_r
                q1 += xc_f * fty_f + xc_r * fty_r
                C00 = mv3 * mv5 - mv4 * mv4
                C01 = mv2 * mv4 - mv1 * mv5
                C02 = mv1 * mv4 - mv2 * mv3
                C11 = mv0 * mv5 - mv2 * mv2
                C12 = mv1 * mv2 - mv0 * mv4
                C22 = mv0 * mv3 - mv1 * mv1
                det = mv0 * C00 + mv1 * C01 + mv2 * C02
                a0 = (C00 * q0 + C01 * q1 + C02 * q2) / det
                a1 = (C01 * q0 + C11 * q1 + C12 * q2) / det
                a2 = (C02 * q0 + C12 * q1 + C22 * q2) / det
            else:
                fty_f = fty_r = fsp_f = fsp_r = ddax_f = ddax_r = 0.0
                a0 = 0.0
                a1 = 0.0
                a2 = q2 / (mg2 * m23 + mb2)
            zd_n = a0 * dt + zd
            thd_n = a1 * dt + thd
            bed_n = a2 * dt + bed
            sd_n = arm * bed_n  # new piston velocity
            if fric:
                z_new, zd_br = _bristle_step(fp, z_br, sd_n, f_c, sigma0, dt)
            # ---- hydraulics, linearly implicit with the new piston velocity (divided by dt)
            rx_h = max(p_h + p_atm, 1.0e4) ** rx_exp
            rx_r = max(p_r + p_atm, 1.0e4) ** rx_exp
            rx_a = max(p_a + p_atm, 1.0e4) ** rx_exp
            ib_h = rx_h * k_air + inv_b_oil  # 1/B of oil with entrained air
            ib_r = rx_r * k_air + inv_b_oil
            ib_a = rx_a * k_air + inv_b_oil
            c_h = (vg_h * sc + vb_h) * ib_h + c_wall
            c_rn = (vg_r * sc + vb_r) * ib_r + c_wall
            c_a = gas_coeff * rx_a if p_a >= precharge else port * ib_a
            # orifices: head->tank, rod->tank, make-up->rod, acc->head
            dpo_mk = makeup - p_r
            dpo_ah = p_a - p_h
            kf0, kg0 = _orifice_flow(k_head, p_h, pt2)
            kf1, kg1 = _orifice_flow(k_rod, p_r, pt2)
            kf2, kg2 = _orifice_flow(k_mk, dpo_mk, pt2)
            q_ha, g_ra = _orifice_flow(k_acc, dpo_ah, pt2)
            mk = 1.0 if dpo_mk > 0.0 else 0.0  # the make-up check valve only refills
            kf2 *= mk
            kg2 *= mk
            over_h = p_h - p_relief
            over_r = p_r - rod_relief
            g_over_h = g_relief * (1.0 if over_h > 0.0 else 0.0)
            g_over_r = g_relief * (1.0 if over_r > 0.0 else 0.0)
            q_h = x_raise - kf0
            q_r = kf2 - kf1
            pd_open = (power_down - p_r) * inv_pd_band
            pd_open = min(max(pd_open, 0.0), 1.0)
            q_r += x_pd * pd_open
            q_h -= p_h * leak + g_over_h * over_h
            q_r -= p_r * leak + g_over_r * over_r
            g_h = kg0
            g_rn = kg1 + kg2
            g_rn += x_pd * (1.0 if 0.0 < pd_open < 1.0 else 0.0) / pd_band
            g_h += g_over_h
            g_rn += g_over_r
            g_h += leak
            g_rn += leak
            dph = p_h - p_r
            num0 = q_h + neg_piston_leak * dph + neg_n_ah * sd_n + q_ha
            num1 = q_r + piston_leak * dph + n_ar * sd_n
            a11 = c_h + g_h + g_ra
            a22 = c_a + g_ra
            det2 = a11 * a22 - g_ra * g_ra
            dp_h = (num0 * a22 - g_ra * q_ha) / det2
            dp_a = (g_ra * num0 - a11 * q_ha) / det2
            dp_r = num1 / (c_rn + g_rn)
            dp_eq = (dp_h - dp_a - dpo_ah) * x_eq
            if i % rec_every == 0:
                j = i // rec_every
                rec[b, j, 0] = z
                rec[b, j, 1] = th
                rec[b, j, 2] = be
                rec[b, j, 3] = zd
                rec[b, j, 4] = thd
                rec[b, j, 5] = bed
                rec[b, j, 6] = p_h
                rec[b, j, 7] = p_r
                rec[b, j, 8] = p_a
                rec[b, j, 9] = a0
                rec[b, j, 10] = a1
                rec[b, j, 11] = a2
                rec[b, j, 12] = q_h - g_h * dp_h
                rec[b, j, 13] = (dp_a - dp_h) * g_ra + q_ha
                rec[b, j, 14] = f_fr
                if bk:
                    rec[b, j, 15] = e_hyd
                    rec[b, j, 16] = e_comp
                    rec[b, j, 17] = e_diss
                    rec[b, j, 18] = e_ext
            if bk:
                q_int = dph * piston_leak
                ph_m = p_h + 0.5 * dp_h
                pr_m = p_r + 0.5 * dp_r
                pa_m = p_a + 0.5 * dp_a
                qha_n = q_ha + g_ra * (dp_a - dp_h)
                w_eq = (pa_m + 0.5 * dp_eq) * c_a * dp_eq * dt
                e_hyd += dt * (ph_m * (q_h - g_h * dp_h) + pr_m * (q_r - g_rn * dp_r)) + w_eq
                e_comp += dt * (ph_m * c_h * dp_h + pr_m * c_rn * dp_r + pa_m * c_a * dp_a) + w_eq
                p_diss = (
                    f_fr * sd_n
                    + c_stop * sd * sd_n * on
                    + (pa_m - ph_m) * qha_n
                    + (ph_m - pr_m) * q_int
                )
                p_ext = -(
                    xb[_R_GXD] * (wx0 + wx1 + wx2) + xb[_R_GZD] * (m_tot * z + wz0 + wz1 + wz2)
                )
                lam = wx2 * a0 + m23 * (a1 + a2) + I3 * (a1 + G * a2) - qk
                p_ext = p_ext + lam * ud
                if chassis:
                    p_diss = p_diss - ((fty_f - fsp_f) * ddax_f + (fty_r - fsp_r) * ddax_r)
                    p_ext = p_ext + fty_f * roadd_f + fty_r * roadd_r
                e_diss += dt * p_diss
                e_ext += dt * p_ext
                if fric:  # elastic energy of the stuck seals: stored, not dissipated
                    w_br = sigma0 * (z_br + 0.5 * (z_new - z_br)) * (z_new - z_br)
                    e_comp += w_br
                    e_diss -= w_br
            # ---- update: velocities, pressures, then positions with the new velocities
            zd, thd, bed = zd_n, thd_n, bed_n
            if fric:
                z_br = z_new
            p_h += dp_h
            p_r += dp_r
            p_a += dp_a
            p_a += dp_eq
            p_h = max(p_h, cavitation)
            p_r = max(p_r, cavitation)
            z += zd * dt
            th += thd * dt
            be += bed * dt


def _pack_consts(c, geom, k_stop: np.ndarray, c_stop: np.ndarray, hyd, dt: float) -> np.ndarray:
    """Per-session constants as one (N_CONST, B) float64 array, derived as in ``_integrate``."""
    G, I3 = c.G, c.I3
    n_ah, n_ar = c.n_cyl * c.a_h, c.n_cyl * c.a_r
    dead = c.n_cyl * dyn.CHAMBER_DEAD_VOLUME_M3 + hyd["v_hose"]
    vals = {
        "G": G,
        "n_cyl": c.n_cyl,
        "n_ah": n_ah,
        "n_ar": n_ar,
        "stroke": geom.stroke,
        "l_ret": geom.l_ret,
        "k0": geom.k0,
        "a": geom.a,
        "b": geom.b,
        "a2": -2.0 * geom.a,
        "b2": -2.0 * geom.b,
        "m_tot": c.m_tot,
        "I3": I3,
        "Wx0": c.Wx[0],
        "Wx1": c.Wx[1],
        "Wx2": c.Wx[2],
        "Wx3": c.mLL * c.cLx,
        "Wz0": c.Wz[0],
        "Wz1": c.Wz[1],
        "Wz2": c.Wz[2],
        "Wz3": c.mLL * c.cLz,
        "mb0": c.I1 + c.I2 + I3,
        "mb1": c.I2 + G * I3,
        "mb2": c.I2 + G * G * I3,
        "x_f": c.x_ax[0],
        "x_r": c.x_ax[1],
        "k_f": c.k_ax[0],
        "k_r": c.k_ax[1],
        "s0_f": c.s0_ax[0],
        "s0_r": c.s0_ax[1],
        "c_f": c.c_ax[0],  # times the damping switch in the kernel
        "c_r": c.c_ax[1],
        "sigma0": hyd["sigma0"],
        "sigma1": hyd["sigma1"],
        "vg_h": n_ah / dt,
        "vg_r": -n_ar / dt,
        "vb_h": dead / dt,
        "vb_r": (n_ar * geom.stroke + dead) / dt,
        "c_wall": hyd["v_hose"] / dyn.HOSE_WALL_BULK_MODULUS_PA / dt,
        "inv_b_oil": hyd["inv_b_oil"],
        "gas_coeff": hyd["gas_coeff"] / dt,
        "precharge": hyd["precharge"],
        "p_relief": hyd["p_relief"],
        "g_relief": hyd["g_relief"],
        "k_stop": k_stop,
        "c_stop": c_stop,
    }
    cst = np.empty((N_CONST, c.G.shape[0]))
    for k, name in enumerate(_CONST_NAMES):
        cst[k] = vals[name]
    return cst


def integrate(
    c,  # dynamics._Consts
    geom,  # dynamics._Geometry
    X: np.ndarray,
    rows: np.ndarray,
    fs: float,
    step_hz: float,
    n_steps: int,
    rec_every: int,
    n_out: int,
    k_stop: np.ndarray,
    c_stop: np.ndarray,
    hyd: dict[str, np.ndarray],
    opt,  # dynamics.SimulationOptions
) -> np.ndarray:
    """Drop-in for ``dynamics._integrate`` (same arguments, same records (B, n_out, n_rec))."""
    if dyn.AIR_POLYTROPIC != dyn.GAS_POLYTROPIC:
        raise NotImplementedError("the step shares p^(-1/n) between entrained air and gas")
    dt = 1.0 / step_hz
    n_sess = X.shape[1]
    bk = bool(opt.energy_bookkeeping)
    rec = np.empty((n_sess, n_out, 19 if bk else 15))
    _kernel(
        _pack_consts(c, geom, np.asarray(k_stop, float), np.asarray(c_stop, float), hyd, dt),
        np.ascontiguousarray(X, dtype=np.float64),
        np.ascontiguousarray(np.moveaxis(rows, 2, 0), dtype=np.float64),  # (B, n_in, K)
        fs / step_hz,
        dt,
        int(n_steps),
        int(rec_every),
        bool(opt.friction),
        bool(opt.damping),
        bool(opt.chassis_motion),
        bk,
        _hydraulic_consts(),
        _friction_consts(),
        rec,
    )
    return rec
