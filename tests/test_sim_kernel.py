"""The compiled step kernel (lib.sim.kernel) against the numpy reference (dynamics._integrate).

Every truth output must agree to rounding (a few ulp from libm against numpy's sin/cos/pow),
for each physics switch, on a mixed-machine batch that visits the hydraulics' branches:
end stops, relief, power-down against the stop, make-up, the BSS equalising and connected
phases, the operator's target gate, rear-tyre lift-off (the road bump of the varied sessions).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lib.sim import checks, dynamics
from lib.sim.dynamics import SimulationOptions, simulate_truth
from lib.sim.fleet import get_machine
from lib.sim.inputs import SessionInputs

FS = checks.FS_HZ
RTOL = 1e-9
ATOL_OF_SCALE = 1e-9  # absolute tolerance: this fraction of the signal's largest magnitude


def _varied(machine, duration_s: float, seed: int, payload_fraction: float = 0.4) -> SessionInputs:
    """Every exogenous input moving: lever, tilt, slope, braking, road bump; BSS engaged from
    0.5 s (seed 0: the equalising valve, then connected) or from the start on the lower stop
    (the accumulator then starts at the unloaded head pressure, its gas side bottomed)."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * FS))
    t = np.arange(n) / FS
    cmd = np.clip(0.9 * np.sin(2 * np.pi * t / duration_s + rng.uniform(0, 6)), -0.7, 1.0)
    road = np.where((t > 0.8) & (t < 1.1), 0.04 * np.sin(np.pi * (t - 0.8) / 0.3) ** 2, 0.0)
    speed = 2.0 - 0.4 * t
    return SessionInputs(
        fs_hz=FS,
        lift_command=cmd,
        bucket_tilt_rad=0.1 * np.sin(1.3 * t),
        engine_speed_rpm=np.full(n, 0.8 * machine.high_idle_rpm),
        vehicle_speed_m_s=speed,
        vehicle_accel_m_s2=np.gradient(speed, 1.0 / FS),
        terrain_pitch_rad=0.05 * np.sin(0.9 * t),
        terrain_roll_rad=np.full(n, 0.01),
        road_front_m=road,
        road_rear_m=np.roll(road, 60),
        bss_engaged=t >= (0.5 if seed == 0 else 0.0),
        payload_kg=payload_fraction * machine.full_scale_load_kg,
        payload_cog_shift_m=0.05,
        initial_boom_angle_rad=0.1 if seed == 0 else None,
        oil_temperature_c=35.0 + 10 * seed,
    )


def _to_the_top_and_down(machine) -> SessionInputs:
    """Full raise into the upper stop (relief), then full lowering (meter-out, make-up)."""
    n = int(3.0 * FS)
    t = np.arange(n) / FS
    cmd = np.where(t < 1.2, 1.0, np.where(t < 1.4, 0.0, -1.0))
    start = machine.boom_angle_max_rad - 0.15
    return checks.constant_inputs(
        machine, 3.0, lift_command=cmd, initial_boom_angle_rad=start, payload_kg=2000.0
    )


def _down_on_the_stop_then_aimed(machine) -> SessionInputs:
    """From the lower stop: lever held down (power-down limit), then a raise aimed at a target."""
    n = int(3.0 * FS)
    t = np.arange(n) / FS
    cmd = np.where(t < 1.0, -1.0, np.where(t < 1.2, 0.0, 1.0))
    target = np.where(t >= 1.2, machine.boom_angle_min_rad + 0.1, np.nan)
    return checks.constant_inputs(
        machine,
        3.0,
        lift_command=cmd,
        initial_boom_angle_rad=None,
        payload_kg=0.0,
        lever_target_rad=target,
    )


@pytest.fixture(scope="module")
def batch() -> tuple[list, list[SessionInputs]]:
    """Four short sessions of four machines (different lengths: padding is exercised)."""
    names = ("L60H", "L120H", "L350H", "L220H")
    machines = [get_machine(n) for n in names]
    inputs = [
        _varied(machines[0], 2.5, 0),
        _to_the_top_and_down(machines[1]),
        _down_on_the_stop_then_aimed(machines[2]),
        _varied(machines[3], 2.0, 1, payload_fraction=0.0),
    ]
    return machines, inputs


def _assert_same(ref: list[dict], got: list[dict]) -> None:
    """Every output array of every session equal to rounding (scaled absolute tolerance)."""
    assert len(ref) == len(got)
    for b, (r, g) in enumerate(zip(ref, got, strict=True)):
        assert r.keys() == g.keys()
        for k in r:
            x, y = np.asarray(r[k]), np.asarray(g[k])
            assert x.shape == y.shape and x.dtype == y.dtype, (b, k)
            if x.dtype == bool:
                np.testing.assert_array_equal(y, x, err_msg=f"session {b}: {k}")
                continue
            atol = ATOL_OF_SCALE * float(np.max(np.abs(x)))
            np.testing.assert_allclose(y, x, rtol=RTOL, atol=atol, err_msg=f"session {b}: {k}")


OPTIONS = {
    "defaults": dynamics.DEFAULT_OPTIONS,
    "energy_bookkeeping": SimulationOptions(),
    "friction_off": SimulationOptions(friction=False),
    "chassis_off": SimulationOptions(chassis_motion=False),
    "losses_off": SimulationOptions(
        damping=False, restrictor=False, hose_losses=False, energy_bookkeeping=True
    ),
}


@pytest.mark.parametrize("name", list(OPTIONS))
def test_compiled_kernel_equals_numpy_reference(batch, name) -> None:
    machines, inputs = batch
    opt = OPTIONS[name]
    assert opt.kernel == "compiled"
    ref = simulate_truth(machines, inputs, options=dataclasses.replace(opt, kernel="numpy"))
    got = simulate_truth(machines, inputs, options=opt)
    _assert_same(ref, got)
    if name == "energy_bookkeeping":  # the batch visits the branches the docstring names
        top, low = ref[1], ref[2]
        m_top, m_low = machines[1], machines[2]
        assert top["head_pressure_pa"].max() > m_top.relief_pressure_pa  # relief open
        assert top["cylinder_stroke_m"].max() > m_top.lift_stroke_m  # upper stop
        assert low["cylinder_stroke_m"].min() < 0.0  # lower stop
        assert low["rod_pressure_pa"].max() > dynamics.POWER_DOWN_PRESSURE_PA - 0.5e6
        assert low["boom_angle_rad"].max() < m_low.boom_angle_min_rad + 0.11  # gated on target
        assert np.abs(ref[0]["accumulator_flow_m3_s"]).max() > 0.0  # BSS connected
        assert np.abs(ref[0]["cylinder_friction_n"]).max() > 0.0


def test_production_rates_and_default_options(batch) -> None:
    """The fleet's step (500 Hz, outputs at 250 Hz) with options=None (the compiled default)."""
    machines, inputs = batch
    assert dynamics.DEFAULT_OPTIONS.kernel == "compiled"
    numpy_opt = dataclasses.replace(dynamics.DEFAULT_OPTIONS, kernel="numpy")
    ref = simulate_truth(machines, inputs, step_hz=500.0, out_hz=250.0, options=numpy_opt)
    got = simulate_truth(machines, inputs, step_hz=500.0, out_hz=250.0)
    _assert_same(ref, got)


def test_compiled_kernel_does_not_call_the_numpy_loop(batch, monkeypatch) -> None:
    machines, inputs = batch

    def fail(*args, **kwargs):  # noqa: ANN002, ANN003
        raise AssertionError("the numpy loop ran")

    monkeypatch.setattr(dynamics, "_integrate", fail)
    simulate_truth(machines[:1], inputs[:1])
    with pytest.raises(AssertionError, match="numpy loop"):
        simulate_truth(machines[:1], inputs[:1], options=SimulationOptions(kernel="numpy"))


@pytest.mark.parametrize("kernel", ["numba", "", "Compiled", None])
def test_unknown_kernel_name_raises(kernel) -> None:
    with pytest.raises(ValueError, match="kernel"):
        SimulationOptions(kernel=kernel)
