"""Physics-based truth simulator of one wheel loader's lift system (the fleet's data source).

What: ``simulate_truth`` integrates any number of weighing sessions at once, of one machine or
of several (one ``Machine`` per session: every machine constant is a per-session array),
vectorised over sessions with numpy, and returns the true (noise-free) signals that the sensor
stage later turns into CAN-like measurements. Why: the thesis's machine logs are not available;
every estimator is trained and judged on what this physics gives, so the physics is derived
properly rather than tuned. Figures come from the ``Machine`` record or, where the record has
none, from ``docs/physics.md`` (noted next to each constant; [L] = physically
consistent estimate, textbook figure when physics.md has none).

Model (planar, x forward, z up, in the *terrain frame*: translates with the vehicle along the
incline, so gravity is rotated by the terrain pitch and the vehicle's longitudinal acceleration
a_x enters as the pseudo-force -m a_x; the terrain frame's own rotation rate is neglected).

Generalised coordinates q = (z, theta, beta): heave of the boom pivot, body pitch (nose up +,
relative to the terrain) and boom angle relative to the front frame. The pivot's x is fixed
in the terrain frame (tyres carry the longitudinal force; tyre longitudinal compliance and the
axle-height offset are neglected). Absolute angles in the terrain frame:

    a_b = theta + beta                      (boom)
    a_k = theta + G * beta + u(t)           (bucket: tilt cylinder locked => kinematic constraint,
                                             G = tilt_levelling_gain, u = operator tilt)

Bodies: chassis (mass m_c, CoG c_c, inertia J_c) on angle theta; boom (m_b, c_b, J_b) on a_b;
"load" = bucket + payload lumped into one rigid body (m_L, CoG c_L in the bucket frame, J_L
about c_L incl. parallel-axis terms) on a_k, hinged at the bucket pin l = (L, 0) of the boom.
Positions r = (0, z) + R(a) c (R = planar rotation). With W_c = m_c c_c, W_b = m_b c_b + m_L l,
W_k = m_L c_L, w_i = R(a_i) W_i, Delta = a_k - a_b and

    m23 = m_L L (c_Lx cos Delta - c_Lz sin Delta),   S = m_L L (c_Lx sin Delta + c_Lz cos Delta),
    I1 = J_c + m_c |c_c|^2, I2 = J_b + m_b |c_b|^2 + m_L L^2, I3 = J_L + m_L |c_L|^2,

Lagrange's equations give M(q) q'' = Q with (T maps q' to the angle rates, T^T M_phi T):

    M00 = m_tot,           M01 = w_cx + w_bx + w_kx,           M02 = w_bx + G w_kx,
    M11 = I1 + I2 + I3 + 2 m23,  M12 = I2 + G I3 + (1 + G) m23,  M22 = I2 + G^2 I3 + 2 G m23.

Generalised forces in the angle coordinates (g = effective gravity (g_x, g_z) incl. -a_x):

    Q_z  = m_tot g_z + sum_i a_i'^2 w_iz - w_kx u''              (gravity, centripetal, tilt drive)
    Q_th = -w_cz g_x + w_cx g_z
    Q_b  = -w_bz g_x + w_bx g_z + S a_k'^2 - m23 u''
    Q_k  = -w_kz g_x + w_kx g_z - S a_b'^2 - I3 u''

and in q: Q0 = Q_z + F_f + F_r, Q1 = Q_th + Q_b + Q_k + cos(theta)(x_f F_f + x_r F_r),
Q2 = Q_b + G Q_k + r(beta) (F_cyl - F_friction). The load on the lift cylinders therefore follows
from the virtual work at fixed tilt cylinder (the tilt linkage carries the G-part of the load
moment), with gravity, angular-acceleration (mass-matrix coupling of boom, pitch and heave) and
centripetal terms. F_f, F_r: tyre spring-dampers (no axle suspension), one-sided (lift-off).
r(beta) = dl/dbeta is the cylinder's moment arm; l(beta) the pin-to-pin length.

Hydraulics: lumped nodes for the head side (both cylinders + hoses), the rod side, and the BSS
accumulator. dp/dt = (Q_in - dV/dt) / C(p) with C = V/B_mix(p, T) + V_hose/B_wall, where B_mix
is oil with entrained air (stiffens with pressure). Load-sensing valve: raise = lift_command x
pump flow (scaled by engine speed, pressure compensated), rod side metered out to tank; lower =
head side metered out through an orifice (load-dependent speed) while the pump feeds the rod
side through the pressure-compensated meter-in (power down; the faster of the two sets the
speed, a check valve refills the rod side when the load overruns the pump); neutral = sealed
(small leakage). The lever is the operator's: where a pulse aims at a boom angle
(``SessionInputs.lever_target_rad``) the valve opening is scaled by a gate that closes linearly
over the last APPROACH_BAND_RAD before it (the operator easing off on the target). Relief on
both sides. BSS: nitrogen, p V^1.4 = const, bottoms below the precharge; restrictor
dp = k Q|Q| (regularised laminar near Q = 0); on engagement the accumulator is first charged
to head pressure through a controlled equalising valve (EQUALISE_TIME_S), then connected; rod
side vented to tank while engaged.

Friction (``lib.sim.friction``): seals (F_c = F0 + c (p_h A_h + p_r A_r) per cylinder) and pins
(a share of the gravity moment) lumped at the piston, with a stick state: the elasto-plastic
bristle of Dupont et al. (2002) holds the boom anywhere in the breakaway band at rest and gives
the Stribeck curve in sliding; its elastic energy is stored (compliance), not dissipated. The
force is evaluated at the old state and the bristle advanced with the new piston velocity. The
hose between chamber and sensor loses dp(Q, T) (laminar/Blasius pipe flow + fittings), sign by
flow.

Outputs: angles relative to gravity add the terrain pitch; the body IMU sits at the chassis CoG
and the boom IMU half way along pivot->pin; accelerations are kinematic (gravity excluded, the
sensor stage adds it). Body roll = terrain roll (no roll DOF). Energy terms (tests): kinetic,
potential (gravity incl. -a_x pseudo-force, tyre and end-stop springs), compliance (oil/gas),
and cumulative hydraulic work in through the valve/relief ports, external work (road, time-
varying effective gravity, tilt actuator) and dissipation (friction, dampers, restrictor, leaks).

Integration: fixed step, symplectic (semi-implicit) Euler for the mechanics (velocities from
the forces at the old state, then positions and pressures from the new velocities: stable for
the oil-column and tyre modes while omega dt < 2, no artificial energy drift), and linearly
implicit Euler (one Rosenbrock stage) for the pressures: orifice, relief and restrictor
conductances make the pressure equations stiff (time constants << 1 ms), and the head node and
accumulator are solved together as a 2x2 system. End stops are stiff spring-dampers sized per
session to a 200 rad/s contact mode (well inside the stability limit). The step works on
stacked (rows, sessions) arrays with few numpy calls (numpy call overhead, not arithmetic,
dominates at fleet batch sizes); outputs are recorded only at out_hz. That numpy loop
(``_integrate``) is the reference; by default (``SimulationOptions.kernel = "compiled"``) the
same step runs as a numba kernel one session at a time (``lib.sim.kernel``, equal to ~ulp).
500 Hz and 1000 Hz steps agree within 0.4 % on static head pressure, raise time and BSS
period/amplitude; the pressure ripple of a BSS-off (hydraulically stiff) boom driving on a
rough road is not step-converged: its RMS is 0.1-5 % higher at 500 Hz than at 1000 Hz (and
1-2 % higher at 1000 Hz than at 2000 Hz), peaks up to ~10 %.

Output rates: ``boom_rate_rad_s`` / ``boom_acc_rad_s2`` and ``body_pitch_rate_rad_s`` /
``body_pitch_acc_rad_s2`` are the absolute (world) rates, i.e. d/dt of ``boom_angle_abs_rad``
and ``body_pitch_rad``, terrain pitch rate and acceleration included.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lib.sim import friction as fr
from lib.sim.fleet import Machine
from lib.sim.inputs import ARRAY_FIELDS, SessionInputs

GRAVITY_M_S2 = 9.81
P_ATM_PA = 1.0e5
# --- oil and lines (physics.md has no oil data: textbook figures for ISO VG46 mineral oil) [L]
OIL_DENSITY_KG_M3 = 870.0
OIL_BULK_MODULUS_20C_PA = 1.8e9  # pure oil at 20 degC [L]
OIL_BULK_TEMP_COEFF_PER_K = 0.004  # bulk modulus drops ~0.4 %/K [L]
AIR_FRACTION_AT_ATM = 0.005  # entrained air, 0.5 % by volume at atmospheric pressure [L]
AIR_POLYTROPIC = 1.4
HOSE_WALL_BULK_MODULUS_PA = 1.0e9  # braided hose wall expansion; oil+hose ~0.6 GPa [L]
VG46_NU_40C_CST = 46.0  # ISO VG46 kinematic viscosity at 40 degC [L]
VG46_NU_100C_CST = 6.8  # ... and at 100 degC (Walther/ASTM D341 interpolation) [L]
CHAMBER_DEAD_VOLUME_M3 = 0.3e-3  # per cylinder chamber at the end of stroke [L]
FITTING_LOSS_PA = 2.0e5  # valves/fittings between chamber and sensor, 1-5 bar (physics.md)
FITTING_LOSS_REF_FLOW_M3_S = 130.0e-3 / 60.0  # ... at the hose reference flow (physics.md)
FITTING_LOSS_REF_DIAMETER_M = 0.0254  # ... in physics.md's 1-inch line; fittings are sized with
# their hose, so the loss follows the flow velocity (the same at the larger machines' rates)
# --- valve [L]: sized from physics.md's cycle figures, not tuned to any estimator
ORIFICE_CD = 0.7
ORIFICE_TRANSITION_PA = 1.0e5  # laminar regularisation of the sqrt law below ~1 bar
ROD_METER_OUT_DP_PA = 5.0e5  # rod back-pressure at full raise flow [L]
MAKEUP_PRESSURE_PA = 5.0e5  # rod-side make-up (anti-cavitation) check valve: boosted return [L]
# lowering (physics.md: 2.5-4 s): the head side meters out to tank through the spool's orifice
# (sized so that a full lowering by gravity with the rated load takes LOWERING_TIME_RATED_S),
# while the pump feeds the rod side through the pressure-compensated meter-in (power-down,
# sized so that an empty full lowering at high idle takes LOWERING_TIME_EMPTY_S): a light boom
# is driven down at the meter-in's rate, a heavy one overruns it (the rod side then refills
# through the make-up check valve) and falls at the meter-out's rate. Lowering time therefore
# never grows with load: max(meter-in rate, gravity rate) [L, standard LS valve practice]
LOWERING_TIME_RATED_S = 2.6
LOWERING_TIME_EMPTY_S = 3.0
# the meter-in's compensator limits the power-down pressure on the rod side: enough to drive an
# empty boom down at LOWERING_TIME_EMPTY_S (~6-7 MPa), not to press the boom into its stop with
# the full relief pressure when the operator holds the lever down on the stop [L]
POWER_DOWN_PRESSURE_PA = 8.0e6
POWER_DOWN_BAND_PA = 0.5e6  # the compensator closes over this last half MPa [L]
LEAKAGE_CONDUCTANCE_M3_S_PA = 1.7e-14  # ~10 cm3/min at 100 bar through the closed spool [L]
PISTON_LEAKAGE_M3_S_PA = 1.0e-14  # across the piston seal, head -> rod [L]
RELIEF_OVERRIDE_PA_FRACTION = 0.05  # relief passes full pump flow at +5 % [L]
ROD_RELIEF_PA = 34.0e6  # port relief up to ~34 MPa (physics.md)
CAVITATION_GAUGE_PA = -0.09e6
# --- BSS
GAS_POLYTROPIC = 1.4  # physics.md: p V^n = const, n = 1.4 for oscillation
EQUALISE_TIME_S = 1.0  # physics.md: engaging first equalises accumulator and head (~1 s)
EQUALISE_TAU_S = 0.2  # charging valve time constant within that second [L]
ACC_PORT_VOLUME_M3 = 0.3e-3  # oil in the accumulator port when the gas side bottoms [L]
# --- friction: lib.sim.friction (seals and pins with a stick state, physics.md figures)
# --- end stops and output
STOP_OMEGA_RAD_S = 200.0  # contact mode of the cylinder end stops [numerical]
STOP_DAMPING_RATIO = 0.5
BOOM_IMU_ALONG_FRACTION = 0.5  # boom IMU half way along pivot->pin [L]
MIN_STEP_HZ = 500.0
KERNELS = ("compiled", "numpy")  # SimulationOptions.kernel


@dataclass(frozen=True)
class SimulationOptions:
    """Physics switches, mainly for tests (energy balance, statics)."""

    friction: bool = True  # cylinder seal and pin friction
    damping: bool = True  # tyre damping and end-stop damping
    restrictor: bool = True  # BSS restrictor; off = (nearly) lossless connection
    hose_losses: bool = True  # sensor != chamber pressure with flow
    chassis_motion: bool = True  # off: body frozen at its initial static pose
    # accumulate work/dissipation terms (~30 % slower); off: the cumulative energy keys
    # (compliance, hydraulic, external, dissipated) are omitted from the outputs
    energy_bookkeeping: bool = True
    # the step loop: "compiled" (lib.sim.kernel, numba) or "numpy" (_integrate, the reference)
    kernel: str = "compiled"

    def __post_init__(self) -> None:
        """Reject an unknown kernel name (ValueError naming the choices)."""
        if self.kernel not in KERNELS:
            raise ValueError(f"kernel: must be one of {KERNELS} (got {self.kernel!r})")


# what ``simulate_truth(..., options=None)`` uses: all physics on, no energy bookkeeping
DEFAULT_OPTIONS = SimulationOptions(energy_bookkeeping=False)
SUPPORTS_MIXED_MACHINES = True  # simulate_truth takes one Machine per session (lib.sim.sessions)


def _rot(c: np.ndarray, s: np.ndarray, x: np.ndarray | float, z: np.ndarray | float):
    """Planar rotation R(a) (x, z) given cos/sin."""
    return c * x - s * z, s * x + c * z


def oil_viscosity_m2_s(temperature_c: float) -> float:
    """ISO VG46 kinematic viscosity by Walther's equation (ASTM D341)."""
    t1, t2 = math.log10(40.0 + 273.15), math.log10(100.0 + 273.15)
    y1 = math.log10(math.log10(VG46_NU_40C_CST + 0.7))
    y2 = math.log10(math.log10(VG46_NU_100C_CST + 0.7))
    b = (y1 - y2) / (t2 - t1)
    y = y1 - b * (math.log10(temperature_c + 273.15) - t1)
    return (10.0 ** (10.0**y) - 0.7) * 1e-6


def hose_loss_pa(
    flow_m3_s: np.ndarray, temperature_c: float, length_m: float, diameter_m: float
) -> np.ndarray:
    """Signed pressure loss of one hose + fittings (laminar 64/Re or Blasius, the larger); the
    fittings' loss scales with the flow velocity (physics.md's 1-5 bar at 130 L/min in 1 inch)."""
    area = math.pi * diameter_m**2 / 4.0
    nu = oil_viscosity_m2_s(temperature_c)
    v = np.abs(flow_m3_s) / area
    re = np.maximum(v * diameter_m / nu, 1e-9)
    f = np.maximum(64.0 / re, 0.316 * re**-0.25)
    dp_hose = f * (length_m / diameter_m) * 0.5 * OIL_DENSITY_KG_M3 * v**2
    ref_flow = FITTING_LOSS_REF_FLOW_M3_S * (diameter_m / FITTING_LOSS_REF_DIAMETER_M) ** 2
    dp_fit = FITTING_LOSS_PA * (flow_m3_s / ref_flow) ** 2
    return np.sign(flow_m3_s) * (dp_hose + dp_fit)


def oil_bulk_modulus_pa(temperature_c: float) -> float:
    """Pure-oil bulk modulus at a temperature (linear decrease)."""
    return OIL_BULK_MODULUS_20C_PA * max(
        0.3, 1.0 - OIL_BULK_TEMP_COEFF_PER_K * (temperature_c - 20)
    )


MachineArg = Machine | Sequence[Machine]


def _machine_list(machine: MachineArg, n: int) -> list[Machine]:
    """One Machine per session: a single Machine is shared, a sequence must match inputs."""
    if isinstance(machine, Machine):
        return [machine] * n
    machines = list(machine)
    if len(machines) != n or not all(isinstance(m, Machine) for m in machines):
        raise ValueError(
            f"machine: need one Machine or a sequence of {n} Machines (one per session)"
        )
    return machines


def _col(machines: list[Machine], get) -> np.ndarray:
    """A machine figure as a per-session (B,) float array."""
    return np.array([float(get(m)) for m in machines])


class _Geometry:
    """Lift-cylinder geometry per session: l(beta)^2 = K0 - 2 (A cos b + B sin b)."""

    def __init__(self, machines: list[Machine]) -> None:
        mx = _col(machines, lambda m: m.lift_frame_mount_m[0])
        mz = _col(machines, lambda m: m.lift_frame_mount_m[1])
        a = _col(machines, lambda m: m.lift_boom_mount_m[0])
        n = _col(machines, lambda m: m.lift_boom_mount_m[1])
        self.k0 = a * a + n * n + mx * mx + mz * mz
        self.a = mx * a + mz * n
        self.b = mz * a - mx * n
        self.l_ret = _col(machines, lambda m: m.lift_retracted_length_m)
        self.stroke = _col(machines, lambda m: m.lift_stroke_m)

    def length_arm(self, cb: np.ndarray, sb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pin-to-pin length and moment arm dl/dbeta (arm = (A sin b - B cos b) / l)."""
        length = np.sqrt(self.k0 - 2.0 * (self.a * cb + self.b * sb))
        return length, (self.a * sb - self.b * cb) / length

    def beta_at_stroke(self, stroke_m: np.ndarray) -> np.ndarray:
        """Boom angle at which the cylinder has the given stroke (dl/dbeta > 0 assumed)."""
        target = self.l_ret + stroke_m
        lo, hi = np.full_like(target, -1.6), np.full_like(target, 1.6)
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            length, _arm = self.length_arm(np.cos(mid), np.sin(mid))
            short = length < target
            lo, hi = np.where(short, mid, lo), np.where(short, hi, mid)
        return 0.5 * (lo + hi)


class _Consts:
    """Per-session constants, all (B,) arrays (or (k, B) stacks)."""

    def __init__(self, machines: list[Machine], inputs: Sequence[SessionInputs]) -> None:
        ms = machines
        self.n_cyl = _col(ms, lambda m: m.n_lift_cylinders)
        self.a_h = _col(ms, lambda m: m.lift_head_area_m2)
        self.a_r = _col(ms, lambda m: m.lift_rod_area_m2)
        self.G = _col(ms, lambda m: m.tilt_levelling_gain)
        self.L = _col(ms, lambda m: m.boom_length_m)
        self.m_b = _col(ms, lambda m: m.boom_mass_kg)
        mk = _col(ms, lambda m: m.bucket_mass_kg)
        self.m_c = _col(ms, lambda m: m.operating_mass_kg) - self.m_b - mk
        if np.any(self.m_c <= 0):
            raise ValueError("machine.operating_mass_kg must exceed boom + bucket mass")
        self.c_c = (_col(ms, lambda m: m.machine_cog_x_m), _col(ms, lambda m: m.machine_cog_z_m))
        cbx = _col(ms, lambda m: m.boom_cog_along_m)
        cbz = _col(ms, lambda m: m.boom_cog_normal_m)
        mp = np.array([s.payload_kg for s in inputs], dtype=float)
        px = _col(ms, lambda m: m.payload_cog_m[0]) + np.array(
            [s.payload_cog_shift_m for s in inputs]
        )
        pz = _col(ms, lambda m: m.payload_cog_m[1]) + np.array(
            [s.payload_cog_height_shift_m for s in inputs]
        )
        bx = _col(ms, lambda m: m.bucket_cog_m[0])
        bz = _col(ms, lambda m: m.bucket_cog_m[1])
        self.m_p = mp
        self.m_L = mk + mp
        self.cLx = (mk * bx + mp * px) / self.m_L
        self.cLz = (mk * bz + mp * pz) / self.m_L
        # payload as a uniform cube of the bucket's capacity: J = m a^2 / 6 [L]
        j_p = mp * _col(ms, lambda m: m.bucket_capacity_m3) ** (2.0 / 3.0) / 6.0
        self.J_L = (
            _col(ms, lambda m: m.bucket_inertia_cog_kgm2)
            + j_p
            + mk * ((bx - self.cLx) ** 2 + (bz - self.cLz) ** 2)
            + mp * ((px - self.cLx) ** 2 + (pz - self.cLz) ** 2)
        )
        self.m_tot = self.m_c + self.m_b + self.m_L
        # stacked W vectors (3, B): chassis, boom (+ load at the pin), load
        self.Wx = np.stack(
            [self.m_c * self.c_c[0], self.m_b * cbx + self.m_L * self.L, self.m_L * self.cLx]
        )
        self.Wz = np.stack([self.m_c * self.c_c[1], self.m_b * cbz, self.m_L * self.cLz])
        self.I1 = _col(ms, lambda m: m.machine_pitch_inertia_kgm2) + self.m_c * (
            self.c_c[0] ** 2 + self.c_c[1] ** 2
        )
        self.I2 = (
            _col(ms, lambda m: m.boom_inertia_cog_kgm2)
            + self.m_b * (cbx**2 + cbz**2)
            + self.m_L * self.L**2
        )
        self.I3 = self.J_L + self.m_L * (self.cLx**2 + self.cLz**2)
        self.mLL = self.m_L * self.L
        # tyres (2, B): axles at pivot height, x from the pivot
        xf = _col(ms, lambda m: m.front_axle_x_m)
        xr = xf - _col(ms, lambda m: m.wheelbase_m)
        self.x_ax = np.stack([xf, xr])
        self.k_ax = np.stack(
            [
                _col(ms, lambda m: m.front_tyre_stiffness_n_m),
                _col(ms, lambda m: m.rear_tyre_stiffness_n_m),
            ]
        )
        # free lengths: the empty machine, boom level (beta = 0), level ground sits at q = 0
        w_empty = (self.m_c + self.m_b + mk) * GRAVITY_M_S2
        mom_empty = GRAVITY_M_S2 * (self.m_c * self.c_c[0] + self.m_b * cbx + mk * (self.L + bx))
        f_front = (mom_empty - w_empty * xr) / (xf - xr)
        f_axle = np.stack([f_front, w_empty - f_front])
        if np.any(f_axle <= 0):
            raise ValueError("machine geometry puts an axle in lift-off when empty")
        self.s0_ax = f_axle / self.k_ax
        zeta = _col(ms, lambda m: m.tyre_damping_ratio)
        self.c_ax = 2.0 * zeta * np.sqrt(self.k_ax * f_axle / GRAVITY_M_S2)


def _angles(
    c: _Consts, th: np.ndarray, be: np.ndarray, u: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """cos/sin of (theta, a_b, a_k, Delta, beta) stacked on axis 0."""
    ang = np.stack([th, th + be, th + c.G * be + u, (c.G - 1.0) * be + u, be])
    return np.cos(ang), np.sin(ang)


def _mechanics(c: _Consts, cs: np.ndarray, sn: np.ndarray, rates: np.ndarray, gx, gz, udd):
    """Mass-matrix entries and generalised gravity/centripetal/tilt-drive forces (no tyres).

    Reference form for the setup and outputs (the time step inlines the same equations).
    cs, sn: cos/sin of (theta, a_b, a_k, Delta, ...) on axis 0, trailing axes (..., B);
    rates: (theta', a_b', a_k'). Returns M = (M00, M01, M02, M11, M12, M22), Q = (Q0, Q1, Q2)
    without tyre and cylinder terms, the w vectors (3, ..., B), the gravity-only Q2 (for pin
    friction), m23, and Q_k (for the tilt actuator's work).
    """
    shape = (3,) + (1,) * (cs.ndim - 2) + (-1,)
    Wx, Wz = c.Wx.reshape(shape), c.Wz.reshape(shape)
    wx = cs[:3] * Wx - sn[:3] * Wz
    wz = sn[:3] * Wx + cs[:3] * Wz
    m23 = c.mLL * (c.cLx * cs[3] - c.cLz * sn[3])
    S = c.mLL * (c.cLx * sn[3] + c.cLz * cs[3])
    G = c.G
    qg = wx * gz - wz * gx  # gravity on (theta, a_b, a_k)
    r2 = rates * rates
    Qz = c.m_tot * gz + (r2[0] * wz[0] + r2[1] * wz[1] + r2[2] * wz[2]) - wx[2] * udd
    Qb = qg[1] + S * r2[2] - m23 * udd
    Qk = qg[2] - S * r2[1] - c.I3 * udd
    M = (
        c.m_tot,
        wx[0] + wx[1] + wx[2],
        wx[1] + G * wx[2],
        c.I1 + c.I2 + c.I3 + 2.0 * m23,
        c.I2 + G * c.I3 + (1.0 + G) * m23,
        c.I2 + G * G * c.I3 + 2.0 * G * m23,
    )
    Q = (Qz, qg[0] + Qb + Qk, Qb + G * Qk)
    return M, Q, wx, wz, qg[1] + G * qg[2], m23, Qk


def _static_pose(
    c: _Consts, be: np.ndarray, u: np.ndarray, gx: np.ndarray, gz: np.ndarray, road: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Heave and pitch at rest on the tyres for a fixed boom angle (fixed-point on cos theta)."""
    kf, kr_ = c.k_ax[0], c.k_ax[1]
    xf, xr = c.x_ax[0], c.x_ax[1]
    sf, sr = c.s0_ax[0] + road[0], c.s0_ax[1] + road[1]
    a = kf + kr_
    b = kf * xf + kr_ * xr
    cc = kf * xf * xf + kr_ * xr * xr
    th = np.zeros_like(be)
    z = np.zeros_like(be)
    zero3 = np.zeros((3,) + be.shape)
    for _ in range(8):
        cs, sn = _angles(c, th, be, u)
        _, Q, *_ = _mechanics(c, cs, sn, zero3, gx, gz, 0.0)
        f_star = kf * sf + kr_ * sr + Q[0]  # = a z + b S
        m_star = kf * xf * sf + kr_ * xr * sr + Q[1] / np.cos(th)  # = b z + cc S
        det = a * cc - b * b
        z = (f_star * cc - b * m_star) / det
        th = np.arcsin(np.clip((a * m_star - b * f_star) / det, -0.5, 0.5))
    return z, th


def _rated_head_pressure(machines: list[Machine], geom: _Geometry) -> np.ndarray:
    """Head pressure holding the boom level with rated load (level ground, rod at tank)."""
    dummy = _dummy_inputs([m.rated_payload_kg for m in machines])
    c = _Consts(machines, dummy)
    n = len(machines)
    be = np.zeros(n)
    cs, sn = _angles(c, np.zeros(n), be, np.zeros(n))
    _, Q, *_ = _mechanics(c, cs, sn, np.zeros((3, n)), 0.0, -GRAVITY_M_S2, 0.0)
    _, arm = geom.length_arm(np.cos(be), np.sin(be))
    return -Q[2] / (c.n_cyl * c.a_h * arm)


def _dummy_inputs(payloads_kg: Sequence[float]) -> list[SessionInputs]:
    """Two-sample standing sessions on level ground carrying the given payloads."""
    z2 = np.zeros(2)
    return [
        SessionInputs(
            fs_hz=1.0,
            lift_command=z2,
            bucket_tilt_rad=z2,
            engine_speed_rpm=z2,
            vehicle_speed_m_s=z2,
            vehicle_accel_m_s2=z2,
            terrain_pitch_rad=z2,
            terrain_roll_rad=z2,
            road_front_m=z2,
            road_rear_m=z2,
            bss_engaged=np.zeros(2, bool),
            payload_kg=float(p),
        )
        for p in payloads_kg
    ]


def static_cylinder_force_n(
    machine: Machine, payload_kg: float, boom_angle_rad: np.ndarray
) -> np.ndarray:
    """Net lift-cylinder force n (p_h A_h - p_r A_r) holding the boom at rest, frictionless, at
    frame-relative boom angles; standing on level ground, bucket at the levelling reference,
    the body in its static pose on the tyres. The reference a test engineer's hold is read
    against (hysteresis) and the load the planner's lowering rate follows."""
    beta = np.atleast_1d(np.asarray(boom_angle_rad, float))
    machines = [machine] * beta.size
    c = _Consts(machines, _dummy_inputs([payload_kg] * beta.size))
    geom = _Geometry(machines)
    zero = np.zeros(beta.size)
    gz = np.full(beta.size, -GRAVITY_M_S2)
    z, th = _static_pose(c, beta, zero, zero, gz, np.zeros((2, beta.size)))
    cs, sn = _angles(c, th, beta, zero)
    _, Q, *_ = _mechanics(c, cs, sn, np.zeros((3, beta.size)), zero, gz, 0.0)
    _, arm = geom.length_arm(cs[4], sn[4])
    return -Q[2] / arm


@dataclass(frozen=True)
class LiftRates:
    """What one machine's lift hydraulics deliver at full lever, by boom fraction (the planner's
    model of its machine, as an operator knows it): raise = pump flow / head area; lower =
    max(power-down meter-in, gravity through the meter-out orifice at the static load).

    Rates are d(boom fraction)/dt; raise and meter-in scale with engine speed (pump flow), all
    three with the lever (spool opening), so a move's lever-time area is ``move_area_s``.
    """

    fractions: np.ndarray  # grid over the boom range, 0 (lower stop) .. 1 (upper stop)
    raise_per_s: np.ndarray  # at high idle
    lower_pump_per_s: np.ndarray  # power-down meter-in at high idle
    lower_gravity_per_s: np.ndarray  # meter-out, boom falling under its static load

    def rate_per_s(self, fraction: float, up: bool, rpm_fraction: float) -> float:
        """Full-lever rate at a boom fraction (``rpm_fraction`` = engine / high idle speed)."""
        f = float(np.clip(fraction, 0.0, 1.0))
        if up:
            return rpm_fraction * float(np.interp(f, self.fractions, self.raise_per_s))
        pump = rpm_fraction * float(np.interp(f, self.fractions, self.lower_pump_per_s))
        return max(pump, float(np.interp(f, self.fractions, self.lower_gravity_per_s)))

    def move_area_s(self, start: float, end: float, rpm_fraction: float) -> float:
        """Lever-time area (lever x s) that moves the boom from ``start`` to ``end``."""
        lo, hi = sorted((float(np.clip(start, 0, 1)), float(np.clip(end, 0, 1))))
        if hi - lo < 1e-12:
            return 0.0
        grid = np.linspace(lo, hi, 64)
        up = end > start
        rates = np.array([self.rate_per_s(f, up, rpm_fraction) for f in grid])
        return float(np.trapezoid(1.0 / rates, grid))


def lift_rates(machine: Machine, payload_kg: float, n_grid: int = 41) -> LiftRates:
    """The machine's ``LiftRates`` with a payload, from the same sizing ``simulate_truth`` uses."""
    geom = _Geometry([machine])
    fractions = np.linspace(0.0, 1.0, n_grid)
    span = machine.boom_angle_max_rad - machine.boom_angle_min_rad
    beta = machine.boom_angle_min_rad + fractions * span
    _, arm = geom.length_arm(np.cos(beta), np.sin(beta))
    n_ah = machine.n_lift_cylinders * machine.lift_head_area_m2
    n_ar = machine.n_lift_cylinders * machine.lift_rod_area_m2
    k_low, q_power_down = _lowering_sizing([machine], geom)
    force = static_cylinder_force_n(machine, payload_kg, beta)
    head_pa = np.maximum((force + n_ar * MAKEUP_PRESSURE_PA) / n_ah, 0.0)
    per_rad = 1.0 / span
    return LiftRates(
        fractions=fractions,
        raise_per_s=machine.pump_flow_max_m3_s / (n_ah * arm) * per_rad,
        lower_pump_per_s=float(q_power_down[0]) / (n_ar * arm) * per_rad,
        lower_gravity_per_s=float(k_low[0]) * np.sqrt(head_pa) / (n_ah * arm) * per_rad,
    )


def _lowering_sizing(machines: list[Machine], geom: _Geometry) -> tuple[np.ndarray, np.ndarray]:
    """Meter-out orifice coefficient (m^3/s/sqrt(Pa)) and power-down flow at high idle (m^3/s),
    per session: LOWERING_TIME_RATED_S by gravity with rated load, LOWERING_TIME_EMPTY_S by
    the pump."""
    n_cyl = _col(machines, lambda m: m.n_lift_cylinders)
    a_h = _col(machines, lambda m: m.lift_head_area_m2)
    a_r = _col(machines, lambda m: m.lift_rod_area_m2)
    p_rated = _rated_head_pressure(machines, geom)
    k_low = n_cyl * a_h * geom.stroke / LOWERING_TIME_RATED_S / np.sqrt(p_rated)
    return k_low, n_cyl * a_r * geom.stroke / LOWERING_TIME_EMPTY_S


def _effective_gravity_arrays(p: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Gravity in the terrain frame plus the pseudo-force -a_x of the vehicle's acceleration."""
    gx = -GRAVITY_M_S2 * np.sin(p["terrain_pitch_rad"]) - p["vehicle_accel_m_s2"]
    gz = -GRAVITY_M_S2 * np.cos(p["terrain_pitch_rad"]) * np.cos(p["terrain_roll_rad"])
    return gx, gz


def _validate(
    machines: list[Machine], inputs: Sequence[SessionInputs], step_hz: float, out_hz: float
) -> None:
    """Raise ValueError naming the offending parameter."""
    if not step_hz >= MIN_STEP_HZ:
        raise ValueError(f"step_hz must be >= {MIN_STEP_HZ} (got {step_hz})")
    if not (out_hz > 0 and abs(step_hz / out_hz - round(step_hz / out_hz)) < 1e-9):
        raise ValueError(f"out_hz must divide step_hz (got out_hz={out_hz}, step_hz={step_hz})")
    fs0 = inputs[0].fs_hz
    for i, (s, m) in enumerate(zip(inputs, machines, strict=True)):
        if s.fs_hz != fs0 or not s.fs_hz > 0:
            raise ValueError(f"fs_hz: all sessions need the same positive fs_hz (session {i})")
        n = s.n_steps
        if n < 2:
            raise ValueError(f"duration: session {i} has {n} samples (zero duration)")
        for name in ARRAY_FIELDS:
            arr = np.asarray(getattr(s, name))
            if arr.shape != (n,):
                raise ValueError(f"{name}: session {i} has shape {arr.shape}, expected ({n},)")
            if name != "bss_engaged" and not np.all(np.isfinite(arr)):
                raise ValueError(f"{name}: session {i} has non-finite values")
        if s.lever_target_rad is not None and np.shape(s.lever_target_rad) != (n,):
            raise ValueError(
                f"lever_target_rad: session {i} has shape {np.shape(s.lever_target_rad)}, "
                f"expected ({n},)"
            )
        if not np.isfinite(s.payload_kg) or s.payload_kg < 0:
            raise ValueError(f"payload_kg: session {i} has {s.payload_kg} (must be >= 0)")
        if s.payload_kg > m.full_scale_load_kg:
            raise ValueError(
                f"payload_kg: session {i} has {s.payload_kg} kg above the static tipping load "
                f"{m.full_scale_load_kg} kg of {m.name}"
            )
        if np.any(np.abs(s.lift_command) > 1.0 + 1e-9):
            raise ValueError(f"lift_command: session {i} outside -1..1")
        if np.any(s.engine_speed_rpm < 0):
            raise ValueError(f"engine_speed_rpm: session {i} negative")
        if not -30.0 < s.oil_temperature_c < 120.0:
            raise ValueError(f"oil_temperature_c: session {i} has {s.oil_temperature_c}")


def _interp_rows(x: np.ndarray, pos: np.ndarray, rows: list[int] | None = None) -> np.ndarray:
    """Linear interpolation of x (N_in, K, B) at fractional sample positions -> (P, K', B)."""
    n_in = x.shape[0]
    i0 = np.clip(np.floor(pos).astype(np.int64), 0, n_in - 1)
    i1 = np.minimum(i0 + 1, n_in - 1)
    f = np.clip(pos - i0, 0.0, 1.0)[:, None, None]
    if rows is not None:
        x = x[:, rows]
    return x[i0] * (1.0 - f) + x[i1] * f


def _pad(arrs: list[np.ndarray], n: int) -> np.ndarray:
    """Stack 1-D arrays to (B, n), holding each session's last value."""
    out = np.empty((len(arrs), n))
    for b, a in enumerate(arrs):
        out[b, : a.shape[0]] = a
        out[b, a.shape[0] :] = a[-1]
    return out


def _time_since_engaged_s(bss: np.ndarray, fs_hz: float) -> np.ndarray:
    """Seconds since the last off->on edge of BSS (inf when engaged from the start)."""
    b, n = bss.shape
    idx = np.arange(n)[None, :].repeat(b, axis=0)
    rising = np.zeros_like(bss, dtype=bool)
    rising[:, 1:] = bss[:, 1:] & ~bss[:, :-1]
    last = np.where(rising, idx, -(10**9))
    last[:, 0] = np.where(bss[:, 0], -(10**9), last[:, 0])
    last = np.maximum.accumulate(last, axis=1)
    return (idx - last) / fs_hz


# rows of the exogenous array (n_in, K, B), interpolated per step
_R_RAISE, _R_K4, _R_U, _R_UD, _R_UDD, _R_GX, _R_GZ = 0, slice(1, 5), 5, 6, 7, 8, 9
_R_ROAD, _R_ROADD, _R_EQ, _R_GXD, _R_GZD, _R_MTGZ = slice(10, 12), slice(12, 14), 14, 15, 16, 17
_R_PD, _R_ROD_BSS, _R_T_UP, _R_T_DN = 18, 19, 20, 21
OPEN_LOOP_TARGET_RAD = 10.0  # beyond any boom angle: the lever gate stays fully open
# the operator eases the lever off linearly over the last few degrees before the target [L]
APPROACH_BAND_RAD = math.radians(3.0)
# cofactors of the symmetric 3x3 mass matrix stored as (M00, M01, M02, M11, M12, M22):
# C = M[a] M[b] - M[c] M[d] for (C00, C01, C02, C11, C12, C22)
_COF_IDX = np.array(
    [[[3, 2, 1, 0, 1, 0], [5, 4, 4, 5, 2, 3]], [[4, 1, 2, 2, 0, 1], [4, 5, 3, 2, 4, 1]]]
)
_SYM_IDX = np.array([[0, 1, 2], [1, 3, 4], [2, 4, 5]])


def simulate_truth(
    machine: MachineArg,
    inputs: Sequence[SessionInputs],
    step_hz: float = 1000.0,
    out_hz: float = 500.0,
    options: SimulationOptions | None = None,
) -> list[dict[str, np.ndarray]]:
    """Integrate all sessions at once; return per-session truth arrays at out_hz.

    ``machine``: one Machine for every session, or a sequence with one Machine per session
    (mixed-machine batch; each session's result equals simulating it alone with its machine).
    Sessions are padded to the longest (inputs held) and outputs trimmed to each one's length.
    ``options=None`` means ``DEFAULT_OPTIONS`` (no energy bookkeeping, hence no cumulative
    energy keys); pass ``SimulationOptions()`` for everything including the energy terms.
    """
    opt = DEFAULT_OPTIONS if options is None else options
    if not isinstance(inputs, list | tuple) or len(inputs) == 0:
        raise ValueError("inputs: need a non-empty list of SessionInputs")
    machines = _machine_list(machine, len(inputs))
    _validate(machines, inputs, step_hz, out_hz)
    geom = _Geometry(machines)
    c = _Consts(machines, inputs)
    B = len(inputs)
    fs = inputs[0].fs_hz
    dt = 1.0 / step_hz
    n_in = max(s.n_steps for s in inputs)
    n_steps = int(round(n_in / fs * step_hz))
    rec_every = int(round(step_hz / out_hz))
    n_out = (n_steps + rec_every - 1) // rec_every
    n_cyl, a_h, a_r = c.n_cyl, c.a_h, c.a_r
    stroke = geom.stroke
    beta_lo, beta_hi = geom.beta_at_stroke(np.zeros(B)), geom.beta_at_stroke(stroke)

    # ---- inputs at the input rate, padded (B, n_in)
    P = {
        name: _pad([np.asarray(getattr(s, name), float) for s in inputs], n_in)
        for name in ARRAY_FIELDS
    }
    gx_in, gz_in = _effective_gravity_arrays(P)
    bss_in = P["bss_engaged"] > 0.5
    since = _time_since_engaged_s(bss_in, fs)
    full_in = (bss_in & (since >= EQUALISE_TIME_S)).astype(float)
    eq_in = (bss_in & (since < EQUALISE_TIME_S)).astype(float)
    # time derivatives on each session's own samples, then held (batch-independent ends)
    lengths = [s.n_steps for s in inputs]

    def grad(x: np.ndarray) -> np.ndarray:
        return _pad([np.gradient(x[b, :n], 1.0 / fs) for b, n in enumerate(lengths)], n_in)

    u_in = P["bucket_tilt_rad"]
    ud_in = grad(u_in)
    udd_in = grad(ud_in)
    gxd_in, gzd_in = grad(gx_in), grad(gz_in)
    rf_in, rr_in = P["road_front_m"], P["road_rear_m"]
    rfd_in, rrd_in = grad(rf_in), grad(rr_in)
    cmd = P["lift_command"]
    target = _pad(
        [
            np.full(s.n_steps, np.nan)
            if s.lever_target_rad is None
            else np.asarray(s.lever_target_rad, float)
            for s in inputs
        ],
        n_in,
    )
    has_target = np.isfinite(target)
    target = np.where(has_target, target, 0.0)
    col = lambda get: _col(machines, get)[:, None]  # noqa: E731  (B, 1) for the input rows
    q_max = col(lambda m: m.pump_flow_max_m3_s)
    q_pump = q_max * np.clip(P["engine_speed_rpm"] / col(lambda m: m.high_idle_rpm), 0.0, 1.0)

    # ---- valve and line sizing (from each machine and physics.md's cycle figures), (B,)
    k_rod = q_max[:, 0] * a_r / a_h / math.sqrt(ROD_METER_OUT_DP_PA)
    p_rated = _rated_head_pressure(machines, geom)
    k_low, q_power_down = _lowering_sizing(machines, geom)
    power_down = q_power_down[:, None] / q_max  # meter-in flow as a fraction of pump flow
    p_relief = _col(machines, lambda m: m.relief_pressure_pa)
    g_relief = q_max[:, 0] / (RELIEF_OVERRIDE_PA_FRACTION * p_relief)
    # BSS: gas volume given at the loaded operating point (rated load, boom level)
    precharge = _col(machines, lambda m: m.bss_precharge_pa)
    p0_abs = precharge + P_ATM_PA
    v_gas0 = _col(machines, lambda m: m.bss_gas_volume_m3) * ((p_rated + P_ATM_PA) / p0_abs) ** (
        1.0 / GAS_POLYTROPIC
    )
    k_restr = _col(machines, lambda m: m.bss_restrictor_coeff_pa_s2_m6) * (
        1.0 if opt.restrictor else 1e-6
    )
    kr = 1.0 / np.sqrt(k_restr)  # Q = sqrt(dp / k) from dp = k Q |Q|
    f_eq = 1.0 - math.exp(-dt / EQUALISE_TAU_S)
    v_hose = (
        n_cyl
        * _col(machines, lambda m: m.hose_length_m)
        * math.pi
        * _col(machines, lambda m: m.hose_inner_diameter_m) ** 2
        / 4.0
    )
    temps = np.array([s.oil_temperature_c for s in inputs])
    inv_b_oil = 1.0 / np.array([oil_bulk_modulus_pa(t) for t in temps])

    # exogenous rows (n_in, K, B), products with session constants folded in (see _R_*)
    rows = np.stack(
        [
            r.T
            for r in (
                cmd.clip(0, None) * q_pump,  # raise flow
                k_low[:, None] * (-cmd).clip(0, None),  # K4: head meter-out coeff
                k_rod[:, None] * cmd.clip(0, None),  # rod -> tank coeff (raising)
                k_rod[:, None] * (-cmd).clip(0, None),  # rod make-up (check valve) coeff
                kr[:, None] * full_in,  # accumulator restrictor coeff
                u_in,
                ud_in,
                udd_in,
                gx_in,
                gz_in,
                rf_in,
                rr_in,
                rfd_in,
                rrd_in,
                f_eq * eq_in,
                gxd_in,
                gzd_in,
                c.m_tot[:, None] * gz_in,
                (-cmd).clip(0, None) * q_pump * power_down,  # rod meter-in (power down) flow
                k_rod[:, None] * bss_in,  # rod -> tank while the BSS is engaged
                np.where(has_target & (cmd >= 0), target, OPEN_LOOP_TARGET_RAD),
                np.where(has_target & (cmd < 0), target, -OPEN_LOOP_TARGET_RAD),
            )
        ],
        axis=1,
    )

    # ---- initial state
    t0 = _interp_rows(rows, np.array([0.0]))[0]
    u0, gx0, gz0 = t0[_R_U], t0[_R_GX], t0[_R_GZ]
    init = np.array(
        [np.nan if s.initial_boom_angle_rad is None else s.initial_boom_angle_rad for s in inputs]
    )
    on_stop = np.isnan(init)
    if np.any(
        (init[~on_stop] < beta_lo[~on_stop] - 1e-9) | (init[~on_stop] > beta_hi[~on_stop] + 1e-9)
    ):
        raise ValueError(
            f"initial_boom_angle_rad outside the cylinder's range [{beta_lo.max():.3f}, "
            f"{beta_hi.min():.3f}]"
        )
    be = np.where(on_stop, beta_lo, init)
    z, th = _static_pose(c, be, u0, gx0, gz0, t0[_R_ROAD])
    cs, sn = _angles(c, th, be, u0)
    M, Q, *_ = _mechanics(c, cs, sn, np.zeros((3, B)), gx0, gz0, np.zeros(B))
    length, arm = geom.length_arm(cs[4], sn[4])
    m_eq = M[5] / arm**2
    k_stop = STOP_OMEGA_RAD_S**2 * m_eq
    c_stop = 2.0 * STOP_DAMPING_RATIO * np.sqrt(k_stop * m_eq) * (1.0 if opt.damping else 0.0)
    p_hold = -Q[2] / (n_cyl * a_h * arm)
    p_h = np.where(on_stop, 0.0, p_hold)
    # resting on the lower stop: the stop carries the gravity moment
    be = np.where(on_stop, beta_lo + Q[2] / (arm**2 * k_stop), be)
    p_a = np.where(bss_in[:, 0], p_h, np.maximum(p_h, precharge))
    # state (9, B): z, theta, beta, their rates, p_head, p_rod, p_acc
    X = np.stack([z, th, be, np.zeros(B), np.zeros(B), np.zeros(B), p_h, np.zeros(B), p_a])
    # friction: bristle stiffness from the Coulomb level at rated load, level boom; its damping
    # from the boom's mass referred to the piston
    _, arm0 = geom.length_arm(np.ones(B), np.zeros(B))
    head_force_n = n_cyl * a_h * p_rated
    f_ref = fr.coulomb_force_n(n_cyl, head_force_n, 0.0, head_force_n * arm0, arm0)
    sigma0 = fr.bristle_stiffness_n_m(f_ref)
    hyd = dict(
        sigma0=sigma0,
        sigma1=fr.bristle_damping_n_s_m(sigma0, m_eq),
        v_hose=v_hose,
        inv_b_oil=inv_b_oil,
        p_relief=p_relief,
        g_relief=g_relief,
        precharge=precharge,
        gas_coeff=v_gas0 * p0_abs ** (1.0 / GAS_POLYTROPIC) / GAS_POLYTROPIC,
    )
    if opt.kernel == "compiled":  # numba, same records (imported here: numba loads on first use)
        from lib.sim.kernel import integrate
    else:
        integrate = _integrate
    rec = integrate(
        c, geom, X, rows, fs, step_hz, n_steps, rec_every, n_out, k_stop, c_stop, hyd, opt
    )
    return _outputs(machines, geom, c, inputs, rec, rows, fs, step_hz, rec_every, k_stop, opt)


def _integrate(
    c: _Consts,
    geom: _Geometry,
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
    opt: SimulationOptions,
) -> np.ndarray:
    """Fixed-step loop (see the module docstring); returns the records (B, n_out, n_rec).

    Record rows: 0-8 the state X before the step, 9-11 accelerations (z, theta, beta),
    12 head valve flow, 13 accumulator flow, 14 cylinder friction, 15-18 the cumulative
    energies (hydraulic, compliance, dissipated, external; only with energy bookkeeping).
    Every intermediate lives in a preallocated buffer with fixed views (numpy call overhead
    dominates at fleet batch sizes); the pressure equations are solved divided by dt.
    """
    B = X.shape[1]
    dt = 1.0 / step_hz
    bk = opt.energy_bookkeeping
    chassis = opt.chassis_motion
    fric = opt.friction
    G = c.G
    n_cyl, n_ah, n_ar = c.n_cyl, c.n_cyl * c.a_h, c.n_cyl * c.a_r
    stroke, l_ret, k0 = geom.stroke, geom.l_ret, geom.k0
    m_tot, I3 = c.m_tot, c.I3
    x_ax, k_ax, s0_ax, c_ax = c.x_ax, c.k_ax, c.s0_ax, c.c_ax * (1.0 if opt.damping else 0.0)
    buf = lambda *shape: np.zeros(shape + (B,))  # noqa: E731
    # ---- per-session coefficient stacks for the fused step
    one, zero = np.ones(B), np.zeros(B)
    t_be = np.stack([zero, one, G, G - 1.0, one])  # angles = t_be * beta (+ theta, + u)
    wx4 = np.stack([c.Wx[0], c.Wx[1], c.Wx[2], c.mLL * c.cLx])  # row 3 -> m23 and S
    wz4 = np.stack([c.Wz[0], c.Wz[1], c.Wz[2], c.mLL * c.cLz])
    t_rate = np.stack([zero, one, G])  # angle rates = t_rate * beta' + theta' (+ u')
    sgn = np.array([[1.0], [-1.0]])
    g1 = np.stack([one, G])
    m_gain = np.stack([2.0 * one, 1.0 + G, 2.0 * G])  # (M11, M12, M22) = m_base + m_gain m23
    m_base = np.stack([c.I1 + c.I2 + I3, c.I2 + G * I3, c.I2 + G * G * I3])
    ab, ab2 = np.stack([geom.a, geom.b]), -2.0 * np.stack([geom.a, geom.b])
    na2 = np.stack([n_ah, n_ar])
    sigma0, sigma1 = hyd["sigma0"], hyd["sigma1"]
    z_br, zd_br = np.zeros(B), np.zeros(B)  # friction bristle deflection and its rate
    f_c = np.zeros(B)
    # capacitances divided by dt (the pressure system below is divided by dt)
    vol_gain = np.stack([n_ah, -n_ar]) / dt  # chamber + hose volume = gain * stroke + base
    dead = n_cyl * CHAMBER_DEAD_VOLUME_M3 + hyd["v_hose"]
    vol_base = np.stack([dead, n_ar * stroke + dead]) / dt
    c_wall = hyd["v_hose"] / HOSE_WALL_BULK_MODULUS_PA / dt
    inv_b_oil = hyd["inv_b_oil"]
    k_air = (AIR_FRACTION_AT_ATM / AIR_POLYTROPIC) * P_ATM_PA ** (1.0 / AIR_POLYTROPIC)
    if AIR_POLYTROPIC != GAS_POLYTROPIC:
        raise NotImplementedError("the step shares p^(-1/n) between entrained air and gas")
    gas_coeff, precharge = hyd["gas_coeff"] / dt, hyd["precharge"]
    port = ACC_PORT_VOLUME_M3 / dt
    p_rel = np.stack([hyd["p_relief"], np.full(B, ROD_RELIEF_PA)])
    g_rel = np.stack([hyd["g_relief"], hyd["g_relief"]])
    pt2 = ORIFICE_TRANSITION_PA**2
    lk = LEAKAGE_CONDUCTANCE_M3_S_PA
    int_sgn = np.array([[-PISTON_LEAKAGE_M3_S_PA], [PISTON_LEAKAGE_M3_S_PA]])
    disp_sgn = np.stack([-n_ah, n_ar])  # piston displacement into (head, rod) nodes
    # ---- state views
    zq, th, be = X[0], X[1], X[2]
    pos, vel = X[0:3], X[3:6]
    thd, bed = X[4], X[5]
    pres, p_hr = X[6:9], X[6:8]
    p_h, p_r, p_a = X[6], X[7], X[8]
    y2 = X[0:4:3][:, None]  # (z, z') as (2, 1, B)
    # ---- exogenous rows (n_in, K, B), linear between samples: rows[k] + f (rows[k+1] - rows[k])
    xb = np.empty(rows.shape[1:])
    slope = np.empty(rows.shape[1:])
    x_raise, k4, u, ud, udd = xb[_R_RAISE], xb[_R_K4], xb[_R_U], xb[_R_UD], xb[_R_UDD]
    gx, gz, road4, x_eq = xb[_R_GX], xb[_R_GZ], xb[10:14].reshape(2, 2, B), xb[_R_EQ]
    gxd, gzd, mtgz, roadd = xb[_R_GXD], xb[_R_GZD], xb[_R_MTGZ], xb[_R_ROADD]
    x_pd, rod_bss, t_up, t_dn = xb[_R_PD], xb[_R_ROD_BSS], xb[_R_T_UP], xb[_R_T_DN]
    gate = np.ones(B)
    pd_open = np.ones(B)
    inv_band = 1.0 / APPROACH_BAND_RAD
    # ---- work buffers and their views
    ang = buf(5)
    ang3, ang23 = ang[:3], ang[2:4]
    trig = buf(2, 5)
    cs, sn = trig[0], trig[1]
    trig4, trig_b, trig_b_rev, trig0 = trig[:, :4], trig[:, 4], trig[::-1, 4], trig[:, 0:1]
    px, pz = buf(2, 4), buf(2, 4)
    wxe = buf(5)
    wxe[4] = I3
    wx, wx3, wx2, m23, a3src = wxe[:4], wxe[:3], wxe[2], wxe[3], wxe[2:5]
    wz = buf(4)
    wz3, S, wz1, wz2, wz0 = wz[:3], wz[3], wz[1], wz[2], wz[0]
    qg = buf(3)
    qg0, qg1, qg2, qg12 = qg[0], qg[1], qg[2], qg[1:3]
    rr = buf(3)
    rr2, rr_rev = rr[2], rr[2:0:-1]
    a3 = buf(3)
    a30, a312 = a3[0], a3[1:3]
    t3 = buf(3)
    sr = buf(2)
    qbk = buf(2)
    qb, qk = qbk[0], qbk[1]
    qv = buf(3)
    q0, q1, q2, q01 = qv[0], qv[1], qv[2], qv[0:2]
    pa_, pb_ = buf(2), buf(2)
    length, arm_one = buf(), buf(2)
    arm_one[1] = 1.0
    arm = arm_one[0]
    sb, sbn = buf(2), buf(2)
    sd, sd_n = sb[0], sbn[0]
    s, sc, pen_s, on = buf(), buf(), buf(), np.zeros(B, bool)
    npr = buf(2)
    force, fcn, e, st, q2g = buf(), buf(), buf(), buf(), buf()
    mv = buf(6)
    mv[0] = m_tot
    m01, m12v, m35v, m22, mv3 = mv[1], mv[1:3], mv[3:6], mv[5], mv[:3]
    xa = buf(2, 2)
    xa_c, xa_rev = xa[0], xa[::-1]
    th2 = np.ones((2, 1, B))
    th2_1 = th2[1, 0]
    dd = buf(2, 2)
    dax, ddax = dd[0], dd[1]
    pen, f_sp, on_ty = buf(2), buf(2), np.zeros((2, B), bool)
    ft = buf(2, 2)
    f_ty, ft_a, ft_b = ft[0], ft[:, 0], ft[:, 1]
    q_ty = buf(2)
    acc = buf(3)
    a0, a1, a2 = acc[0], acc[1], acc[2]
    vel_n = buf(3)
    bed_new = vel_n[2]
    p_abs, rx, ib = buf(3), buf(3), buf(3)
    ib2, ib_hr, rx2 = ib[2], ib[:2], rx[2]
    ch = buf(2)
    c_h, c_r = ch[0], ch[1]
    c_gas, c_port, c_a, gas = buf(), buf(), buf(), np.zeros(B, bool)
    dpo, d2, hh, qq, fo = buf(4), buf(4), buf(4), buf(4), buf(4)
    dpo_hr, dpo_mk, dpo_ah = dpo[0:2], dpo[2], dpo[3]
    kf, kg = buf(4), buf(4)
    kf0, kf1, kf2, q_ha, kg0, kg1, kg2, g_ra = (
        kf[0],
        kf[1],
        kf[2],
        kf[3],
        kg[0],
        kg[1],
        kg[2],
        kg[3],
    )
    over, g_over, q_rel, out_hr, on_rel = buf(2), buf(2), buf(2), buf(2), np.zeros((2, B), bool)
    qhr, ghr = buf(2), buf(2)
    q_h, q_r, g_h, g_rn = qhr[0], qhr[1], ghr[0], ghr[1]
    dph, q_int_s, num = buf(), buf(2), buf(2)
    num0, num1 = num[0], num[1]
    a11, a22, det2, gg, t1, t2, den = buf(), buf(), buf(), buf(), buf(), buf(), buf()
    dp = buf(3)
    dp_h, dp_r, dp_a = dp[0], dp[1], dp[2]
    dp_eq = buf()
    n_rec = 19 if bk else 15
    rec = np.empty((B, n_out, n_rec))  # session-major: one session's records contiguous
    energy = buf(4)
    e_hyd, e_comp, e_diss, e_ext = energy
    f_fr = e if fric else np.zeros(B)
    n_last = rows.shape[0] - 1
    ratio = fs / step_hz
    k_prev = -1
    row_k = rows[0]

    for i in range(n_steps):
        pos_in = i * ratio
        k_in = min(int(pos_in), n_last)
        if k_in != k_prev:
            k_prev, row_k = k_in, rows[k_in]
            np.subtract(rows[min(k_in + 1, n_last)], row_k, out=slope)
        np.multiply(slope, min(pos_in - k_in, 1.0), out=xb)
        xb += row_k
        # the operator's closed loop: lever eased off within APPROACH_BAND_RAD of the target
        np.minimum(t_up - be, be - t_dn, out=gate)
        gate *= inv_band
        np.clip(gate, 0.0, 1.0, out=gate)
        xb[[_R_RAISE, 1, 2, 3, _R_PD]] *= gate
        xb[2] += rod_bss
        # ---- mechanics at the old state: angles, w vectors, generalised forces
        np.multiply(t_be, be, out=ang)
        ang3 += th
        ang23 += u
        np.cos(ang, out=cs)
        np.sin(ang, out=sn)
        np.multiply(trig4, wx4, out=px)
        np.multiply(trig4, wz4, out=pz)
        np.subtract(px[0], pz[1], out=wx)  # rows: w_c, w_b, w_k (x) and m23
        np.add(px[1], pz[0], out=wz)  # ... (z) and S
        np.multiply(wx3, gz, out=qg)
        qg -= np.multiply(wz3, gx, out=t3)  # gravity on (theta, a_b, a_k)
        np.multiply(t_rate, bed, out=rr)
        rr += thd
        rr2 += ud
        rr *= rr  # squared angle rates
        np.multiply(a3src, udd, out=a3)  # tilt drive: (w_kx, m23, I3) u''
        np.multiply(rr, wz3, out=t3)
        np.add(t3[0], t3[1], out=q0)
        q0 += t3[2]
        q0 += mtgz
        q0 -= a30
        np.multiply(rr_rev, S, out=sr)
        sr *= sgn
        np.add(qg12, sr, out=qbk)
        qbk -= a312  # (Q_b, Q_k)
        np.add(qg0, qb, out=q1)
        q1 += qk
        # ---- lift cylinder: length, arm, end stops, friction
        np.multiply(trig_b, ab2, out=pa_)
        np.add(pa_[0], pa_[1], out=length)
        length += k0
        np.sqrt(length, out=length)
        np.multiply(trig_b_rev, ab, out=pb_)
        np.subtract(pb_[0], pb_[1], out=arm)
        arm /= length
        np.multiply(arm_one, bed, out=sb)  # (piston velocity, boom rate)
        np.subtract(length, l_ret, out=s)
        np.maximum(s, 0.0, out=sc)
        np.minimum(sc, stroke, out=sc)
        np.subtract(s, sc, out=pen_s)  # < 0 below the lower stop, > 0 beyond full stroke
        np.not_equal(pen_s, 0.0, out=on)
        np.multiply(na2, p_hr, out=npr)
        np.subtract(npr[0], npr[1], out=force)
        if fric:
            # seals and pins with a stick state (lib.sim.friction): Coulomb level at the old
            # pressures and gravity moment, force from the bristle state
            np.multiply(G, qg2, out=q2g)
            q2g += qg1  # gravity moment on the boom coordinate
            f_c[:] = fr.coulomb_force_n(n_cyl, npr[0], npr[1], q2g, arm)
            e[:] = fr.friction_force_n(z_br, zd_br, sd, sigma0, sigma1, n_cyl)
            force -= e
        np.multiply(k_stop, pen_s, out=st)
        st += np.multiply(c_stop, sd, out=fcn)
        st *= on
        force -= st
        np.multiply(G, qk, out=q2)
        q2 += qb
        force *= arm
        q2 += force
        # ---- accelerations
        if chassis:
            np.multiply(g1, wx2, out=m12v)
            m01 += wx[0]
            m12v += wx[1]
            np.multiply(m_gain, m23, out=m35v)
            m35v += m_base
            # tyres: axle deflection and rate from the pivot's heave and the pitch
            np.multiply(trig0, x_ax, out=xa)  # (x cos theta, x sin theta) per axle
            np.copyto(th2_1, thd)
            np.multiply(xa_rev, th2, out=dd)
            dd += y2
            dd -= road4
            np.subtract(s0_ax, dax, out=pen)
            np.maximum(pen, 0.0, out=f_sp)
            f_sp *= k_ax
            np.multiply(c_ax, ddax, out=f_ty)
            np.subtract(f_sp, f_ty, out=f_ty)
            np.maximum(f_ty, 0.0, out=f_ty)
            f_ty *= np.greater(pen, 0.0, out=on_ty)
            np.multiply(xa_c, f_ty, out=ft[1])
            q01 += np.add(ft_a, ft_b, out=q_ty)
            tt6 = mv[_COF_IDX]
            pr = tt6[:, 0] * tt6[:, 1]
            cof = pr[0] - pr[1]  # (C00, C01, C02, C11, C12, C22)
            d3 = mv3 * cof[:3]
            det = d3[0] + d3[1]
            det += d3[2]
            cq = cof[_SYM_IDX]
            cq *= qv
            np.add(cq[:, 0], cq[:, 1], out=acc)
            acc += cq[:, 2]
            acc /= det
        else:
            np.multiply(m_gain[2], m23, out=m22)
            m22 += m_base[2]
            np.divide(q2, m22, out=a2)
        np.multiply(acc, dt, out=vel_n)
        vel_n += vel
        np.multiply(arm_one, bed_new, out=sbn)  # new piston velocity and boom rate
        if fric:
            z_new, zd_br = fr.bristle_step(z_br, sd_n, f_c, sigma0, dt)
        # ---- hydraulics, linearly implicit with the new piston velocity (divided by dt)
        np.add(pres, P_ATM_PA, out=p_abs)
        np.maximum(p_abs, 1.0e4, out=p_abs)
        np.power(p_abs, -1.0 - 1.0 / AIR_POLYTROPIC, out=rx)  # p^(-1/n) / p
        np.multiply(rx, k_air, out=ib)
        ib += inv_b_oil  # 1/B of oil with entrained air (head, rod, accumulator port)
        np.multiply(vol_gain, sc, out=ch)
        ch += vol_base
        ch *= ib_hr
        ch += c_wall
        np.multiply(gas_coeff, rx2, out=c_gas)
        np.multiply(port, ib2, out=c_port)
        np.greater_equal(p_a, precharge, out=gas)
        np.copyto(c_a, c_port)
        np.copyto(c_a, c_gas, where=gas)
        # orifices (regularised sqrt law): head->tank, rod->tank, make-up->rod, acc->head
        np.copyto(dpo_hr, p_hr)
        np.subtract(MAKEUP_PRESSURE_PA, p_r, out=dpo_mk)
        np.subtract(p_a, p_h, out=dpo_ah)
        np.multiply(dpo, dpo, out=d2)
        np.add(d2, pt2, out=hh)
        np.power(hh, -0.25, out=qq)
        np.multiply(dpo, qq, out=fo)
        d2 *= -0.5
        d2 += hh
        d2 *= qq
        d2 /= hh  # d(fo)/d(dp)
        np.multiply(k4, fo, out=kf)
        np.multiply(k4, d2, out=kg)
        kf2 *= dpo_mk > 0.0  # the make-up check valve only refills
        kg2 *= dpo_mk > 0.0
        np.subtract(p_hr, p_rel, out=over)
        np.greater(over, 0.0, out=on_rel)
        np.multiply(g_rel, on_rel, out=g_over)
        np.multiply(g_over, over, out=q_rel)
        np.subtract(x_raise, kf0, out=q_h)
        np.subtract(kf2, kf1, out=q_r)
        # power-down meter-in from the pump while lowering, cut back near its pressure limit
        np.subtract(POWER_DOWN_PRESSURE_PA, p_r, out=pd_open)
        pd_open *= 1.0 / POWER_DOWN_BAND_PA
        np.clip(pd_open, 0.0, 1.0, out=pd_open)
        q_r += x_pd * pd_open
        np.multiply(p_hr, lk, out=out_hr)
        out_hr += q_rel
        qhr -= out_hr  # net inflow (head, rod) from valve, leakage and relief
        np.copyto(g_h, kg0)
        np.add(kg1, kg2, out=g_rn)
        g_rn += x_pd * ((pd_open > 0.0) & (pd_open < 1.0)) / POWER_DOWN_BAND_PA
        ghr += g_over
        ghr += lk
        np.subtract(p_h, p_r, out=dph)
        np.multiply(int_sgn, dph, out=q_int_s)  # piston leakage out of head, into rod
        np.add(qhr, q_int_s, out=num)
        num += np.multiply(disp_sgn, sd_n, out=out_hr)
        num0 += q_ha
        np.add(c_h, g_h, out=a11)
        a11 += g_ra
        np.add(c_a, g_ra, out=a22)
        np.multiply(a11, a22, out=det2)
        det2 -= np.multiply(g_ra, g_ra, out=gg)
        np.multiply(g_ra, q_ha, out=gg)
        np.multiply(num0, a22, out=t1)
        t1 -= gg
        np.divide(t1, det2, out=dp_h)
        np.multiply(g_ra, num0, out=t2)
        t2 -= np.multiply(a11, q_ha, out=t1)
        np.divide(t2, det2, out=dp_a)
        np.add(c_r, g_rn, out=den)
        np.divide(num1, den, out=dp_r)
        np.subtract(dp_h, dp_a, out=dp_eq)
        dp_eq -= dpo_ah
        dp_eq *= x_eq
        if i % rec_every == 0:
            r = rec[:, i // rec_every].T  # (n_rec, B) view
            r[:9] = X
            r[9:12] = acc
            np.subtract(q_h, g_h * dp_h, out=r[12])
            np.subtract(dp_a, dp_h, out=r[13])
            r[13] *= g_ra
            r[13] += q_ha
            r[14] = f_fr
            if bk:
                r[15:19] = energy
        if bk:
            q_int = dph * PISTON_LEAKAGE_M3_S_PA
            ph_m = p_h + 0.5 * dp_h
            pr_m = p_r + 0.5 * dp_r
            pa_m = p_a + 0.5 * dp_a
            qha_n = q_ha + g_ra * (dp_a - dp_h)
            w_eq = (pa_m + 0.5 * dp_eq) * c_a * dp_eq * dt
            e_hyd += dt * (ph_m * (q_h - g_h * dp_h) + pr_m * (q_r - g_rn * dp_r)) + w_eq
            e_comp += dt * (ph_m * c_h * dp_h + pr_m * c_r * dp_r + pa_m * c_a * dp_a) + w_eq
            p_diss = (
                f_fr * sd_n
                + c_stop * sd * sd_n * on
                + (pa_m - ph_m) * qha_n
                + (ph_m - pr_m) * q_int
            )
            p_ext = -(gxd * (wx[0] + wx[1] + wx[2]) + gzd * (m_tot * zq + wz0 + wz1 + wz2))
            lam = wx2 * a0 + m23 * (a1 + a2) + I3 * (a1 + G * a2) - qk
            p_ext = p_ext + lam * ud
            if chassis:
                p_diss = p_diss - ((f_ty[0] - f_sp[0]) * ddax[0] + (f_ty[1] - f_sp[1]) * ddax[1])
                p_ext = p_ext + f_ty[0] * roadd[0] + f_ty[1] * roadd[1]
            e_diss += dt * p_diss
            e_ext += dt * p_ext
            if fric:  # elastic energy of the stuck seals: stored, not dissipated
                w_br = sigma0 * (z_br + 0.5 * (z_new - z_br)) * (z_new - z_br)
                e_comp += w_br
                e_diss -= w_br
        # ---- update: velocities, pressures, then positions with the new velocities
        np.copyto(vel, vel_n)
        if fric:
            z_br = z_new
        pres += dp
        p_a += dp_eq
        np.maximum(p_hr, CAVITATION_GAUGE_PA, out=p_hr)
        pos += np.multiply(vel, dt, out=t3)
    return rec


def _take(obj, b: int):
    """Copy of a per-session constants object restricted to session b (trailing axis kept)."""
    new = object.__new__(type(obj))
    for k, v in vars(obj).items():
        if isinstance(v, np.ndarray):
            v = v[..., b : b + 1]
        elif isinstance(v, tuple):
            v = tuple(x[..., b : b + 1] for x in v)
        setattr(new, k, v)
    return new


def _outputs(
    machines: list[Machine],
    geom: _Geometry,
    c: _Consts,
    inputs: Sequence[SessionInputs],
    rec: np.ndarray,
    rows: np.ndarray,
    fs: float,
    step_hz: float,
    rec_every: int,
    k_stop: np.ndarray,
    opt: SimulationOptions,
) -> list[dict[str, np.ndarray]]:
    """Truth signals per session, trimmed to its length (one session at a time: in cache)."""
    n_out = rec.shape[1]
    out = []
    for b, (s_in, m) in enumerate(zip(inputs, machines, strict=True)):
        n_b = max(1, min(int(round(s_in.duration_s * step_hz / rec_every)), n_out))
        rec_b = rec[b, :n_b, :, None]
        rows_b = rows[:, _OUT_ROWS, b : b + 1]
        args = (m, _take(geom, b), _take(c, b), s_in, rec_b, rows_b, fs, step_hz, rec_every)
        out.append(_session_outputs(*args, k_stop[b], opt))
    return out


_OUT_ROWS = [_R_U, _R_UD, _R_UDD, _R_GX, _R_GZ, 10, 11]  # u, u', u'', g_x, g_z, road f/r


def _session_outputs(
    m: Machine,
    geom: _Geometry,
    c: _Consts,
    s_in: SessionInputs,
    rec: np.ndarray,
    rows: np.ndarray,
    fs: float,
    step_hz: float,
    rec_every: int,
    k_stop: float,
    opt: SimulationOptions,
) -> dict[str, np.ndarray]:
    """Derive one session's truth signals from its records (n, n_rec, 1) and input rows."""
    n_b = rec.shape[0]
    t = np.arange(n_b) * (rec_every / step_hz)
    ex = _interp_rows(rows, t * fs)  # (n, 7, 1)
    u, ud, udd, gx, gz = (ex[:, k] for k in range(5))
    z, th, be, zd, thd, bed = (rec[:, k] for k in range(6))
    p_h, p_r, p_a = rec[:, 6], rec[:, 7], rec[:, 8]
    a0, a1, a2 = rec[:, 9], rec[:, 10], rec[:, 11]
    q_valve_h, q_acc, f_fr = rec[:, 12], rec[:, 13], rec[:, 14]
    cs, sn = _angles(c, th, be, u)
    rates = np.stack([thd, thd + bed, thd + c.G * bed + ud])
    M, Q, wx, wz, q2g, m23, Qk = _mechanics(c, cs, sn, rates, gx, gz, udd)
    # kinetic energy in the angle coordinates (includes the driven tilt rate)
    ak_d = rates[2]
    kin = (
        0.5 * (c.m_tot * zd**2 + c.I1 * thd**2 + c.I2 * rates[1] ** 2 + c.I3 * ak_d**2)
        + zd * (wx[0] * thd + wx[1] * rates[1] + wx[2] * ak_d)
        + m23 * rates[1] * ak_d
    )
    pot = -(gx * (wx[0] + wx[1] + wx[2]) + gz * (c.m_tot * z + wz[0] + wz[1] + wz[2]))
    if opt.chassis_motion:
        road = np.moveaxis(ex[:, 5:7], 1, 0)  # (2, n, 1)
        pen = c.s0_ax[:, None] - (z + c.x_ax[:, None] * sn[0] - road)
        pot = pot + 0.5 * (c.k_ax[:, None] * np.maximum(pen, 0.0) ** 2).sum(axis=0)
    length, arm = geom.length_arm(cs[4], sn[4])
    s = length - geom.l_ret
    pen_stop = np.maximum(-s, 0.0) + np.maximum(s - geom.stroke, 0.0)
    pot = pot + 0.5 * k_stop * pen_stop**2
    # terrain (pitch, roll, pitch rate, pitch acceleration) at the output times
    terr = _interp_rows(_terrain_rows([s_in]), t * fs)
    pitch_t, roll_t, pitch_t_rate, pitch_t_acc = terr[:, 0], terr[:, 1], terr[:, 2], terr[:, 3]
    # IMU kinematics (kinematic accelerations, gravity excluded)
    ax_veh = -gx - GRAVITY_M_S2 * np.sin(pitch_t)
    ecx, ecz = _rot(cs[0], sn[0], c.c_c[0], c.c_c[1])
    acc_x = ax_veh + a1 * (-ecz) - thd**2 * ecx
    acc_z = a0 + a1 * ecx - thd**2 * ecz
    body_ax = cs[0] * acc_x + sn[0] * acc_z
    body_az = -sn[0] * acc_x + cs[0] * acc_z
    boom_acc = a1 + a2
    boom_tan = -sn[1] * ax_veh + cs[1] * a0 + boom_acc * (BOOM_IMU_ALONG_FRACTION * c.L)
    d = {
        "t_s": t,
        "boom_angle_rad": be,
        "boom_angle_abs_rad": th + be + pitch_t,
        "boom_rate_rad_s": rates[1] + pitch_t_rate,  # absolute: d/dt boom_angle_abs_rad
        "boom_acc_rad_s2": boom_acc + pitch_t_acc,
        "bucket_angle_abs_rad": th + c.G * be + u + pitch_t,
        "bucket_angle_rel_frame_rad": c.G * be + u,
        "body_pitch_rad": th + pitch_t,
        "body_pitch_rel_terrain_rad": th,
        "body_roll_rad": roll_t,
        "body_pitch_rate_rad_s": thd + pitch_t_rate,  # absolute: d/dt body_pitch_rad
        "body_pitch_acc_rad_s2": a1 + pitch_t_acc,
        "body_heave_m": z,
        "body_accel_x_m_s2": body_ax,
        "body_accel_z_m_s2": body_az,
        "boom_imu_accel_tangential_m_s2": boom_tan,
        "head_pressure_pa": p_h,
        "rod_pressure_pa": p_r,
        "head_sensor_pressure_pa": p_h,
        "rod_sensor_pressure_pa": p_r,
        "accumulator_pressure_pa": p_a,
        "cylinder_force_n": c.n_cyl * (c.a_h * p_h - c.a_r * p_r),
        "cylinder_friction_n": f_fr,
        "cylinder_stroke_m": s,
        "cylinder_moment_arm_m": arm,
        "lift_flow_m3_s": q_valve_h,
        "accumulator_flow_m3_s": q_acc,
        "kinetic_energy_j": kin,
        "potential_energy_j": pot,
    }
    if opt.energy_bookkeeping:
        d["compliance_energy_j"] = rec[:, 16]
        d["hydraulic_work_j"] = rec[:, 15]
        d["external_work_j"] = rec[:, 18]
        d["dissipated_energy_j"] = rec[:, 17]
    d = {k: np.array(v.reshape(n_b)) for k, v in d.items()}  # own (copied) 1-D arrays
    if opt.hose_losses:
        # sensor = chamber pressure + hose loss; the rod side's valve flow is not recorded:
        # the piston displacement stands in for it (rod compressibility flow is small)
        hose = (s_in.oil_temperature_c, m.hose_length_m, m.hose_inner_diameter_m)
        q_head = (q_valve_h + q_acc).reshape(n_b) / m.n_lift_cylinders
        d["head_sensor_pressure_pa"] += hose_loss_pa(q_head, *hose)
        q_rod = -(arm * bed).reshape(n_b) * m.lift_rod_area_m2
        d["rod_sensor_pressure_pa"] += hose_loss_pa(q_rod, *hose)
    d["engine_speed_rpm"] = _hold(s_in.engine_speed_rpm, n_b, t, fs)
    d["vehicle_speed_m_s"] = _hold(s_in.vehicle_speed_m_s, n_b, t, fs)
    d["bss_engaged"] = _hold(s_in.bss_engaged.astype(float), n_b, t, fs) > 0.5
    d["payload_kg"] = np.full(n_b, float(s_in.payload_kg))
    return d


def _hold(x: np.ndarray, n: int, t: np.ndarray, fs: float) -> np.ndarray:
    """Input sampled (zero-order hold) at the output times."""
    idx = np.minimum((t[:n] * fs + 1e-9).astype(np.int64), x.shape[0] - 1)
    return np.asarray(x, float)[idx]


def _terrain_rows(inputs: Sequence[SessionInputs]) -> np.ndarray:
    """Terrain pitch, roll, pitch rate and pitch acceleration at the input rate, (n_in, 4, B)."""
    n_in = max(s.n_steps for s in inputs)
    fs = inputs[0].fs_hz
    pitch = _pad([np.asarray(s.terrain_pitch_rad, float) for s in inputs], n_in)
    roll = _pad([np.asarray(s.terrain_roll_rad, float) for s in inputs], n_in)
    rate = np.gradient(pitch, 1.0 / fs, axis=1)
    acc = np.gradient(rate, 1.0 / fs, axis=1)
    return np.stack([pitch.T, roll.T, rate.T, acc.T], axis=1)
