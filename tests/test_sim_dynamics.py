"""Tests of the truth simulator: statics, energy, BSS mode, raise time, batching, step size,
absolute rates, validation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from lib.sim.checks import FS_HZ, constant_inputs
from lib.sim.dynamics import SimulationOptions, hose_loss_pa, simulate_truth
from lib.sim.fleet import get_machine
from lib.sim.inputs import ARRAY_FIELDS, SessionInputs

G_M_S2 = 9.81
FLEET = ("L60H", "L90H", "L120H", "L150H", "L180H", "L220H", "L260H", "L350H")


@pytest.fixture(scope="module")
def l120h():
    """The mid-size machine the thesis focuses on."""
    return get_machine("L120H")


def session(
    machine,
    duration_s: float,
    lift_command: float | np.ndarray = 0.0,
    payload_kg: float = 6250.0,
    initial_boom_angle_rad: float | None = 0.0,
    bss: bool = False,
    road_front_m: np.ndarray | None = None,
) -> SessionInputs:
    """A stationary session on level ground at high idle (``lib.sim.checks.constant_inputs``)."""
    n = int(round(duration_s * FS_HZ))
    cmd = np.full(n, lift_command) if np.isscalar(lift_command) else np.asarray(lift_command)
    extra = {} if road_front_m is None else {"road_front_m": road_front_m}
    return constant_inputs(
        machine,
        duration_s,
        lift_command=cmd,
        bss_engaged=np.full(n, bss),
        payload_kg=payload_kg,
        initial_boom_angle_rad=initial_boom_angle_rad,
        **extra,
    )


def energy_residual_j(r: dict[str, np.ndarray]) -> np.ndarray:
    """Change of (T + V + compliance - hydraulic work - external work + dissipation)."""
    e = (
        r["kinetic_energy_j"]
        + r["potential_energy_j"]
        + r["compliance_energy_j"]
        - r["hydraulic_work_j"]
        - r["external_work_j"]
        + r["dissipated_energy_j"]
    )
    return e - e[0]


def test_static_equilibrium_balances_gravity_moment(l120h) -> None:
    """Held boom: cylinder force x arm equals the virtual-work gravity moment (computed here)."""
    m = l120h
    opts = SimulationOptions(friction=False, chassis_motion=False)
    payload = 5000.0
    r = simulate_truth(
        m, [session(m, 1.0, payload_kg=payload, initial_boom_angle_rad=0.1)], options=opts
    )[0]
    beta = r["boom_angle_rad"][-1]
    a_boom = r["boom_angle_abs_rad"][-1]
    a_bucket = r["bucket_angle_abs_rad"][-1]
    # horizontal distances from the pivot (world), independent of simulation.py's functions
    ca, sa = math.cos(a_boom), math.sin(a_boom)
    x_boom = m.boom_cog_along_m * ca - m.boom_cog_normal_m * sa
    x_pin = m.boom_length_m * ca
    ck, sk = math.cos(a_bucket), math.sin(a_bucket)
    bx, bz = m.bucket_cog_m
    px, pz = m.payload_cog_m
    x_bucket = x_pin + bx * ck - bz * sk
    x_payload = x_pin + px * ck - pz * sk
    # virtual work at fixed tilt cylinder: the load rotates G rad per rad of boom
    moment = G_M_S2 * (
        m.boom_mass_kg * x_boom
        + m.bucket_mass_kg * (x_pin + m.tilt_levelling_gain * (x_bucket - x_pin))
        + payload * (x_pin + m.tilt_levelling_gain * (x_payload - x_pin))
    )

    def cyl_length(b: float) -> float:
        mx, mz = m.lift_frame_mount_m
        a, n = m.lift_boom_mount_m
        return math.hypot(
            a * math.cos(b) - n * math.sin(b) - mx, a * math.sin(b) + n * math.cos(b) - mz
        )

    arm = (cyl_length(beta + 1e-6) - cyl_length(beta - 1e-6)) / 2e-6
    force = r["cylinder_force_n"][-1]
    assert abs(r["boom_rate_rad_s"][-1]) < 1e-3
    assert force * arm == pytest.approx(moment, rel=5e-3)


def test_energy_balance_lossless_and_dissipation_nonnegative(l120h) -> None:
    """Losses off: energy conserved over a lift; losses on: dissipation grows monotonically."""
    m = l120h
    lift = session(m, 3.0, lift_command=0.7, initial_boom_angle_rad=-0.3)
    lossless = SimulationOptions(
        friction=False,
        damping=False,
        restrictor=False,
        hose_losses=False,
        energy_bookkeeping=True,
    )
    r = simulate_truth(m, [lift], options=lossless)[0]
    work = r["hydraulic_work_j"][-1]
    assert r["boom_angle_rad"][-1] > -0.1  # it did lift
    assert np.max(np.abs(energy_residual_j(r))) < 2e-3 * work
    assert r["dissipated_energy_j"][-1] < 1e-4 * work  # only the piston-seal leakage remains
    r = simulate_truth(m, [lift], options=SimulationOptions(energy_bookkeeping=True))[0]
    diss = r["dissipated_energy_j"]
    assert np.all(np.diff(diss) >= -1e-6 * work)
    assert diss[-1] > 0.01 * work
    assert np.max(np.abs(energy_residual_j(r))) < 5e-3 * work


def _zero_crossing_periods_s(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    x = x - x[-len(x) // 4 :].mean()
    up = t[1:][(x[:-1] < 0) & (x[1:] >= 0)]
    return np.diff(up)


def test_bss_period_and_load_dependence(l120h) -> None:
    """Bump with BSS on: boom mode ~1.25 s at rated load (coupled with pitch); lighter -> slower.

    Seal and pin friction are off here: with physics.md's Coulomb figures a single bump's ~1 deg
    response dies within 1-2 cycles, too few to time.
    """
    m = l120h
    t = np.arange(int(10 * FS_HZ)) / FS_HZ
    bump = np.where((t > 1.0) & (t < 1.3), 0.05 * np.sin(np.pi * (t - 1.0) / 0.3) ** 2, 0.0)
    ins = [session(m, 10.0, payload_kg=p, bss=True, road_front_m=bump) for p in (6250.0, 3000.0)]
    res = simulate_truth(m, ins, options=SimulationOptions(friction=False))
    periods = []
    for r in res:
        sel = r["t_s"] > 1.5
        p = _zero_crossing_periods_s(r["boom_angle_rad"][sel], r["t_s"][sel])
        assert len(p) >= 3
        periods.append(float(np.median(p[:4])))
    assert 1.0 <= periods[0] <= 1.5
    assert periods[1] > periods[0]
    # pressure ripple per degree of boom oscillation (physics.md: +-10-15 % per +-1 deg)
    r = res[0]
    sel = (r["t_s"] > 2.5) & (r["t_s"] < 6.0)
    amp_deg = np.degrees(np.ptp(r["boom_angle_rad"][sel])) / 2
    ripple = np.ptp(r["head_pressure_pa"][sel]) / 2 / r["head_pressure_pa"][0]
    assert 0.07 < ripple / amp_deg < 0.2


def _raise_times_s(machines, step_hz: float = 1000.0) -> list[float]:
    """Full raise from the lower stop, full lever, high idle, rated load (one mixed batch)."""
    ins = [
        session(m, 12.0, 1.0, payload_kg=m.rated_payload_kg, initial_boom_angle_rad=None)
        for m in machines
    ]
    res = simulate_truth(machines, ins, step_hz=step_hz)
    times = []
    for m, r in zip(machines, res, strict=True):
        top = np.argmax(r["cylinder_stroke_m"] >= m.lift_stroke_m - 1e-3)
        assert top > 0
        times.append(float(r["t_s"][top]))
    return times


def test_raise_time_matches_swept_volume() -> None:
    """Full raise at high idle, loaded: pressure-compensated flow -> swept volume / pump flow,
    and (with the fleet's travel and pump sizing) inside physics.md's 5-6.5 s."""
    machines = [get_machine(n) for n in FLEET]
    for m, t_raise in zip(machines, _raise_times_s(machines), strict=True):
        swept = m.n_lift_cylinders * m.lift_head_area_m2 * m.lift_stroke_m
        expected = swept / m.pump_flow_max_m3_s
        in_range = "inside" if 5.0 <= t_raise <= 6.5 else "OUTSIDE"
        print(
            f"{m.name}: raise time {t_raise:.2f} s, swept/flow {expected:.2f} s "
            f"({in_range} physics.md's 5-6.5 s)"
        )
        assert t_raise == pytest.approx(expected, rel=0.05), m.name
        assert 5.0 <= t_raise <= 6.5, m.name


def test_hose_loss_matches_physics_md() -> None:
    """3 m of 1-inch hose at 130 L/min: ~0.4 bar warm (plus 2 bar fittings), sign by flow."""
    q = 130e-3 / 60
    warm = hose_loss_pa(np.array([q, -q]), 50.0, 3.0, 0.0254)
    assert warm[0] - 2e5 == pytest.approx(0.4e5, rel=0.3)
    assert warm[1] == pytest.approx(-warm[0])
    cold = hose_loss_pa(np.array([q]), 12.0, 3.0, 0.0254)[0]  # VG46 at ~12 degC: ~220 cSt
    assert cold - 2e5 == pytest.approx(1.2e5, rel=0.3)
    # fittings sized with the hose: twice the bore at four times the flow, the same velocity
    fit = hose_loss_pa(np.array([q]), 50.0, 1e-9, 0.0254)[0]
    assert hose_loss_pa(np.array([4 * q]), 50.0, 1e-9, 0.0508)[0] == pytest.approx(fit, rel=1e-3)


def test_determinism_and_vectorisation(l120h) -> None:
    """Same inputs -> identical arrays; a batch of 3 equals each session alone."""
    m = l120h
    cmd = np.r_[np.zeros(50), np.full(100, 0.8), np.full(50, -0.5)]
    ins = [
        session(m, 2.0, cmd, payload_kg=4000.0),
        session(m, 1.5, 0.0, payload_kg=0.0, bss=True, initial_boom_angle_rad=0.2),
        session(m, 2.0, -cmd, payload_kg=6000.0, initial_boom_angle_rad=0.3),
    ]
    a = simulate_truth(m, ins)
    b = simulate_truth(m, ins)
    for ra, rb in zip(a, b, strict=True):
        for k in ra:
            np.testing.assert_array_equal(ra[k], rb[k])
    for s, rb in zip(ins, a, strict=True):
        alone = simulate_truth(m, [s])[0]
        assert alone["t_s"].shape == rb["t_s"].shape
        for k in alone:
            np.testing.assert_allclose(alone[k], rb[k], rtol=1e-9, atol=1e-9, err_msg=k)
    assert a[1]["t_s"].shape[0] == int(1.5 * 500)


def _varied_session(machine, duration_s: float, seed: int) -> SessionInputs:
    """A session exercising every input: lever, tilt, slope, acceleration, road, BSS."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * FS_HZ))
    t = np.arange(n) / FS_HZ
    cmd = np.clip(0.8 * np.sin(2 * np.pi * t / duration_s + rng.uniform(0, 6)), -0.6, 1.0)
    road = np.where((t > 1.0) & (t < 1.3), 0.04 * np.sin(np.pi * (t - 1.0) / 0.3) ** 2, 0.0)
    return SessionInputs(
        fs_hz=FS_HZ,
        lift_command=cmd,
        bucket_tilt_rad=0.1 * np.sin(0.7 * t),
        engine_speed_rpm=np.full(n, 0.8 * machine.high_idle_rpm),
        vehicle_speed_m_s=1.0 + 0.2 * t,
        vehicle_accel_m_s2=np.full(n, 0.2),
        terrain_pitch_rad=0.05 * np.sin(0.9 * t),
        terrain_roll_rad=np.full(n, 0.01),
        road_front_m=road,
        road_rear_m=np.roll(road, 80),
        bss_engaged=t > 0.5,
        payload_kg=0.4 * machine.full_scale_load_kg,
        payload_cog_shift_m=0.05,
        initial_boom_angle_rad=0.1,
        oil_temperature_c=40.0 + 5 * seed,
    )


def test_mixed_machine_batch_equals_each_alone() -> None:
    """One batch of three machines (different lengths): each session equals its run alone."""
    machines = [get_machine(n) for n in ("L60H", "L120H", "L350H")]
    durations = (3.0, 2.0, 2.5)
    ins = [_varied_session(m, durations[k], k) for k, m in enumerate(machines)]
    batch = simulate_truth(machines, ins)
    for m, s, rb in zip(machines, ins, batch, strict=True):
        alone = simulate_truth(m, [s])[0]
        assert alone.keys() == rb.keys()
        assert alone["t_s"].shape == rb["t_s"].shape == (int(s.duration_s * 500),)
        for k in alone:
            np.testing.assert_allclose(rb[k], alone[k], rtol=1e-9, atol=1e-9, err_msg=k)
    # the machines differ, so the batch did not silently use one machine for all
    assert batch[0]["head_pressure_pa"][0] != pytest.approx(
        batch[2]["head_pressure_pa"][0], rel=0.1
    )
    with pytest.raises(ValueError, match="machine"):
        simulate_truth(machines[:2], ins)


def test_step_500hz_matches_1000hz(l120h) -> None:
    """500 Hz and 1000 Hz steps: same statics, lift, BSS bump response within ~1 %.

    The BSS period is timed with friction off (as in the BSS test: enough visible cycles).
    """
    m = l120h
    t = np.arange(int(8 * FS_HZ)) / FS_HZ
    cmd = np.where((t > 0.5) & (t < 2.0), 1.0, 0.0)
    bump = np.where((t > 3.0) & (t < 3.3), 0.05 * np.sin(np.pi * (t - 3.0) / 0.3) ** 2, 0.0)
    s = session(m, 8.0, cmd, payload_kg=m.rated_payload_kg, bss=True, road_front_m=bump)
    r1, r5 = (simulate_truth(m, [s], step_hz=hz, out_hz=500.0)[0] for hz in (1000.0, 500.0))
    p_static = r1["head_pressure_pa"][0]
    assert r5["head_pressure_pa"][0] == pytest.approx(p_static, rel=1e-6)
    for k in ("head_pressure_pa", "accumulator_pressure_pa"):
        assert np.max(np.abs(r5[k] - r1[k])) < 0.01 * p_static, k
    assert np.max(np.abs(r5["boom_angle_rad"] - r1["boom_angle_rad"])) < math.radians(0.1)
    no_fric = SimulationOptions(friction=False)
    periods = []
    for hz in (1000.0, 500.0):
        r = simulate_truth(m, [s], step_hz=hz, out_hz=500.0, options=no_fric)[0]
        sel = r["t_s"] > 3.5
        periods.append(
            np.median(_zero_crossing_periods_s(r["boom_angle_rad"][sel], r["t_s"][sel])[:3])
        )
    assert 1.0 < periods[0] < 1.6
    assert periods[1] == pytest.approx(periods[0], rel=0.01)


def test_rates_are_derivatives_of_absolute_angles(l120h) -> None:
    """boom/body rates and accelerations are d/dt of the absolute (world) angles."""
    m = l120h
    s = _varied_session(m, 4.0, 3)
    r = simulate_truth(m, [s])[0]
    t = r["t_s"]
    stroke = r["cylinder_stroke_m"]
    # away from end-stop impacts (and the first/last samples)
    ok = (stroke > 0.01) & (stroke < m.lift_stroke_m - 0.01)
    ok[:5] = ok[-5:] = False
    for angle, rate, acc in (
        ("boom_angle_abs_rad", "boom_rate_rad_s", "boom_acc_rad_s2"),
        ("body_pitch_rad", "body_pitch_rate_rad_s", "body_pitch_acc_rad_s2"),
    ):
        d_angle = np.gradient(r[angle], t)
        scale = np.max(np.abs(r[rate][ok]))
        assert np.max(np.abs(r[rate] - d_angle)[ok]) < 0.02 * scale, rate
        # accelerations in RMS (the terrain's pitch acceleration is a few % of it)
        d_rate = np.gradient(r[rate], t)
        err = np.sqrt(np.mean((r[acc] - d_rate)[ok] ** 2) / np.mean(r[acc][ok] ** 2))
        assert err < 0.025, acc
    # the terrain's pitch motion is part of the absolute rate
    assert np.max(np.abs(r["boom_rate_rad_s"] - np.gradient(r["boom_angle_rad"], t))) > 0.02


@pytest.mark.parametrize(
    ("mutate", "name"),
    [
        (lambda s: [], "inputs"),
        (lambda s: [s, dataclasses.replace(s, fs_hz=50.0)], "fs_hz"),
        (lambda s: [dataclasses.replace(s, payload_kg=-1.0)], "payload_kg"),
        (lambda s: [dataclasses.replace(s, payload_kg=1e6)], "payload_kg"),
        (
            lambda s: [
                dataclasses.replace(s, **{f: np.asarray(getattr(s, f))[:0] for f in ARRAY_FIELDS})
            ],
            "duration",
        ),
    ],
)
def test_bad_inputs_raise(l120h, mutate, name) -> None:
    """Invalid inputs raise ValueError naming the parameter."""
    with pytest.raises(ValueError, match=name):
        simulate_truth(l120h, mutate(session(l120h, 0.5)))


def test_bad_rates_raise(l120h) -> None:
    """Too coarse a step, or an output rate that does not divide it."""
    s = session(l120h, 0.5)
    with pytest.raises(ValueError, match="step_hz"):
        simulate_truth(l120h, [s], step_hz=200.0)
    with pytest.raises(ValueError, match="out_hz"):
        simulate_truth(l120h, [s], out_hz=300.0)
