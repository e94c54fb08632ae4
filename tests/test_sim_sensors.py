"""Sensor suite: noise levels, per-session states, filter lag, timing and frame loss."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from lib.sim import sensors as sens

FS_HZ = 500.0


def held_truth(duration_s: float = 60.0, **overrides: float | np.ndarray) -> dict:
    """A machine standing still: constant angles and pressures (synthetic truth)."""
    t = np.arange(0.0, duration_s, 1.0 / FS_HZ)
    n = t.size
    truth = {
        "t_s": t,
        "boom_angle_abs_rad": np.full(n, 0.2),
        "boom_rate_rad_s": np.zeros(n),
        "boom_acc_rad_s2": np.zeros(n),
        "boom_imu_accel_tangential_m_s2": np.zeros(n),
        "bucket_angle_abs_rad": np.full(n, -0.1),
        "body_pitch_rad": np.full(n, 0.02),
        "body_roll_rad": np.full(n, 0.01),
        "body_pitch_rate_rad_s": np.zeros(n),
        "body_pitch_acc_rad_s2": np.zeros(n),
        "body_accel_x_m_s2": np.zeros(n),
        "body_accel_z_m_s2": np.zeros(n),
        "head_sensor_pressure_pa": np.full(n, 10e6),
        "rod_sensor_pressure_pa": np.full(n, 0.5e6),
        "engine_speed_rpm": np.full(n, 1000.0),
    }
    for k, v in overrides.items():
        truth[k] = np.broadcast_to(v, (n,)).astype(float) if np.ndim(v) == 0 else v
    return truth


def quiet_imu(**changes: object) -> sens.ImuConfig:
    """An IMU without noise, biases or drift (for deterministic kinematics checks)."""
    base = sens.ImuConfig(
        gyro_noise_deg_s_rthz=(0.0, 0.0),
        accel_noise_ug_rthz=(0.0, 0.0),
        mount_bias_deg=(0.0, 0.0),
        gyro_bias_deg_s_std=0.0,
        gyro_drift_deg_s_std=0.0,
        accel_bias_m_s2_std=0.0,
        accel_drift_m_s2_std=0.0,
    )
    return replace(base, **changes)


def suite(imu: sens.ImuConfig | None = None, loss: float = 0.0, **kw: object) -> sens.SensorSuite:
    """A suite with a given IMU model and frame-loss rate."""
    cfg = sens.SuiteConfig(
        imu=imu or sens.ImuConfig(gyro_drift_deg_s_std=0.0, accel_drift_m_s2_std=0.0),
        bus=sens.BusConfig(frame_loss_rate=loss),
        **kw,
    )
    return sens.SensorSuite(cfg)


@pytest.mark.parametrize("tau_s", [0.0, 0.02, 0.05])
def test_gyro_noise_std_follows_density_and_filter(tau_s: float) -> None:
    imu = sens.ImuConfig(filter_tau_s=tau_s, gyro_drift_deg_s_std=0.0, accel_drift_m_s2_std=0.0)
    out = suite(imu).simulate(held_truth(60.0), seed=3)
    dt = 1.0 / FS_HZ
    gain = sens.lowpass_noise_gain(dt, tau_s)
    for name in sens.IMUS:
        st = out.states[name]
        expected = np.rad2deg(st.gyro_noise_rad_s_rthz) * np.sqrt(FS_HZ / 2.0 * gain)
        got = np.std(out.stream(name, sens.ARI).signals["YawRate"])
        assert got == pytest.approx(expected, rel=0.1)
        assert 0.007 <= np.rad2deg(st.gyro_noise_rad_s_rthz) <= 0.01


def test_accel_noise_std_follows_density() -> None:
    imu = sens.ImuConfig(filter_tau_s=0.05, gyro_drift_deg_s_std=0.0, accel_drift_m_s2_std=0.0)
    out = suite(imu).simulate(held_truth(60.0), seed=4)
    gain = sens.lowpass_noise_gain(1.0 / FS_HZ, 0.05)
    st = out.states[sens.BODY_IMU]
    expected = st.accel_noise_m_s2_rthz * np.sqrt(FS_HZ / 2.0 * gain)
    got = np.std(out.stream(sens.BODY_IMU, sens.ACCS).signals["LateralAcc"])
    assert got == pytest.approx(expected, rel=0.1)
    assert 60.0 <= st.accel_noise_m_s2_rthz / sens.UG_TO_M_S2 <= 120.0


def test_pressure_noise_and_static_error() -> None:
    cfg = sens.PressureConfig()
    for seed in range(5):
        out = suite().simulate(held_truth(30.0), seed=seed)
        p = out.stream(sens.HEAD_PRESSURE, sens.HYDP).signals["Pressure"]  # kPa
        assert np.std(p) == pytest.approx(cfg.noise_pa * 1e-3, rel=0.1)
        # accuracy class + non-linearity + temperature drift + half the hysteresis
        assert abs(np.mean(p) - 10e3) < 0.012 * cfg.full_scale_pa * 1e-3


def test_states_reproducible_per_seed_and_differ_between_seeds() -> None:
    s = suite()
    a, b, c = s.draw_states(7), s.draw_states(7), s.draw_states(8)
    assert a == b
    for name in (*sens.IMUS, *sens.PRESSURES):
        assert a[name] != c[name]
    imu_biases = {a[n].pitch_mount_bias_rad for n in sens.IMUS}
    assert len(imu_biases) == 3  # each sensor its own state
    out1, out2 = s.simulate(held_truth(5.0), 7), s.simulate(held_truth(5.0), 7)
    for x, y in zip(out1.streams, out2.streams, strict=True):
        for k in x.signals:
            np.testing.assert_array_equal(x.signals[k], y.signals[k])
        np.testing.assert_array_equal(x.t_tx_s, y.t_tx_s)


def test_an_installation_seed_keeps_the_installed_sensor_across_sessions() -> None:
    """The same machine's sessions share their sensors' offsets, gains, non-linearity,
    hysteresis, drift coefficient and IMU mounting; turn-on biases and clocks stay per session."""
    s = suite()
    one, two = s.draw_states(1, installation_seed=42), s.draw_states(2, installation_seed=42)
    other = s.draw_states(2, installation_seed=43)
    for name in (*sens.IMUS, *sens.PRESSURES):
        fields = sens.INSTALLATION_FIELDS[type(one[name])]
        for f in fields:
            assert getattr(one[name], f) == getattr(two[name], f), (name, f)
            assert getattr(two[name], f) != getattr(other[name], f), (name, f)
        assert one[name].clock != two[name].clock
    assert one[sens.BODY_IMU].gyro_bias_rad_s != two[sens.BODY_IMU].gyro_bias_rad_s
    assert s.draw_states(2) != two  # without it every session has its own sensors
    held = held_truth(5.0)

    def static_kpa(seed: int, installation: int | None) -> float:
        out = s.simulate(held, seed, installation_seed=installation)
        return float(np.mean(out.stream(sens.HEAD_PRESSURE, sens.HYDP).signals["Pressure"]))

    shared = np.std([static_kpa(k, 42) for k in range(8)])
    own = np.std([static_kpa(k, None) for k in range(8)])
    # same transducer: sessions differ only by repeatability and temperature (kPa)
    assert shared < 0.5 * own, (shared, own)


def test_mount_bias_range_and_session_offset() -> None:
    s = suite(quiet_imu(mount_bias_deg=(0.05, 0.2)))
    for seed in range(20):
        st = s.draw_states(seed)[sens.BOOM_IMU]
        assert 0.05 <= abs(np.rad2deg(st.pitch_mount_bias_rad)) <= 0.2
    out = s.simulate(held_truth(5.0), seed=1)
    st = out.states[sens.BOOM_IMU]
    pitch = out.stream(sens.BOOM_IMU, sens.SSI2).signals["PitchAngle"]
    expected = np.rad2deg(0.2 + st.pitch_mount_bias_rad)
    assert np.max(np.abs(pitch - expected)) < 1e-6


@pytest.mark.parametrize("tau_s", [0.02, 0.05, 0.1])
def test_lowpass_lag_on_a_ramp(tau_s: float) -> None:
    t = np.arange(0.0, 10.0, 1.0 / FS_HZ)
    rate = 0.1  # rad/s
    truth = held_truth(10.0, boom_angle_abs_rad=-0.5 + rate * t)
    out = suite(quiet_imu(filter_tau_s=tau_s)).simulate(truth, seed=0)
    ssi2 = out.stream(sens.BOOM_IMU, sens.SSI2)
    late = ssi2.t_sample_s > 2.0
    true_deg = np.rad2deg(-0.5 + rate * ssi2.t_sample_s[late])
    lag_s = np.mean(true_deg - ssi2.signals["PitchAngle"][late]) / np.rad2deg(rate)
    assert lag_s == pytest.approx(tau_s, rel=0.1)
    ari = out.stream(sens.BOOM_IMU, sens.ARI).signals["PitchRate"]
    assert np.allclose(ari[ari.size // 2 :], np.rad2deg(rate), atol=1e-6)


def test_accelerometer_reads_specific_force_and_tilt_is_contaminated() -> None:
    a_x = 1.0
    truth = held_truth(30.0, body_pitch_rad=0.0, body_roll_rad=0.0, body_accel_x_m_s2=a_x)
    for fusion_tau_s in (0.0, 1.0):
        out = suite(quiet_imu(fusion_tau_s=fusion_tau_s)).simulate(truth, seed=0)
        acc = out.stream(sens.BODY_IMU, sens.ACCS).signals
        assert np.allclose(acc["LongitudinalAcc"], a_x, atol=1e-9)
        assert np.allclose(acc["VerticalAcc"], sens.G_M_S2, atol=1e-9)
        pitch = out.stream(sens.BODY_IMU, sens.SSI2)
        settled = pitch.signals["PitchAngle"][pitch.t_sample_s > 10.0]
        assert np.allclose(settled, np.rad2deg(np.arctan(a_x / sens.G_M_S2)), atol=1e-6)
    # gravity in the longitudinal reading: pitched nose-up, standing still
    out = suite(quiet_imu()).simulate(held_truth(5.0, body_pitch_rad=0.1), seed=0)
    lon = out.stream(sens.BODY_IMU, sens.ACCS).signals["LongitudinalAcc"]
    assert np.allclose(lon, sens.G_M_S2 * np.sin(0.1), atol=1e-9)


def test_fused_angle_rejects_short_bumps() -> None:
    t = np.arange(0.0, 20.0, 1.0 / FS_HZ)
    bump = np.where((t > 10.0) & (t < 10.1), 3.0, 0.0)  # 100 ms, 3 m/s^2
    truth = held_truth(20.0, body_pitch_rad=0.0, body_roll_rad=0.0, body_accel_x_m_s2=bump)
    fused = suite(quiet_imu(fusion_tau_s=1.0)).simulate(truth, 0).stream(sens.BODY_IMU, sens.SSI2)
    raw = suite(quiet_imu(fusion_tau_s=0.0)).simulate(truth, 0).stream(sens.BODY_IMU, sens.SSI2)
    peak_fused = np.max(np.abs(fused.signals["PitchAngle"]))
    peak_raw = np.max(np.abs(raw.signals["PitchAngle"]))
    assert peak_raw > 10.0 and peak_fused < 0.2 * peak_raw


def test_angular_acceleration_is_difference_of_filtered_gyro() -> None:
    t = np.arange(0.0, 10.0, 1.0 / FS_HZ)
    truth = held_truth(10.0, boom_angle_abs_rad=0.3 * np.sin(2 * np.pi * 0.8 * t))
    out = suite().simulate(truth, seed=2)
    q = out.stream(sens.BOOM_IMU, sens.ARI)
    acc = out.stream(sens.BOOM_IMU, sens.ANGACC)
    expected = np.diff(q.signals["PitchRate"]) / np.diff(q.t_sample_s)
    np.testing.assert_allclose(acc.signals["PitchAngAcc"][1:], expected, rtol=1e-9, atol=1e-9)
    # it tracks the true angular acceleration (amplitude 0.3 w^2 rad/s^2), lagged by the filter
    amp = np.rad2deg(0.3 * (2 * np.pi * 0.8) ** 2)
    assert 0.8 * amp < np.max(acc.signals["PitchAngAcc"][q.t_sample_s > 1.0]) < 1.2 * amp


def test_sample_clock_phase_jitter_and_rate() -> None:
    out = suite().simulate(held_truth(20.0), seed=5)
    bus = sens.BusConfig()
    phases = set()
    for name in (*sens.IMUS, *sens.PRESSURES):
        st = out.states[name]
        s = out.stream(name, sens.SSI2 if name in sens.IMUS else sens.HYDP)
        delay = s.t_tx_s - s.t_sample_s - st.clock.latency_s
        assert delay.min() >= bus.jitter_s[0] and delay.max() <= bus.jitter_s[1]
        period = np.median(np.diff(s.t_sample_s))
        assert period == pytest.approx(0.01 * (1 + st.clock.ppm * 1e-6), rel=1e-9)
        phases.add(round(s.t_sample_s[0], 6))
    assert len(phases) == 5


def test_lost_frame_rate_matches_configuration() -> None:
    rate = 0.02
    truth = held_truth(60.0)
    full = suite(loss=0.0).simulate(truth, seed=9)
    lossy = suite(loss=rate).simulate(truth, seed=9)
    n_full = sum(len(s) for s in full.streams)
    n_lossy = sum(len(s) for s in lossy.streams)
    frac = 1.0 - n_lossy / n_full
    sigma = np.sqrt(rate * (1 - rate) / n_full)
    assert abs(frac - rate) < 4 * sigma
    # kept frames are a subset of the loss-free ones (same timing)
    a, b = full.stream(sens.BODY_IMU, sens.SSI2), lossy.stream(sens.BODY_IMU, sens.SSI2)
    assert np.isin(b.t_sample_s, a.t_sample_s).all()


def test_engine_traffic_and_optional_keys() -> None:
    truth = held_truth(5.0)
    del truth["body_roll_rad"]  # optional keys default to zero
    out = suite().simulate(truth, seed=1)
    eec1 = out.stream(sens.ENGINE_ECU, sens.EEC1)
    assert np.mean(eec1.signals["EngSpeed"]) == pytest.approx(1000.0, abs=0.2)
    assert np.isnan(eec1.signals["ActualEngPercentTorque"]).all()
    no_engine = sens.SensorSuite(sens.SuiteConfig(include_engine=False)).simulate(truth, seed=1)
    assert all(s.source != sens.ENGINE_ECU for s in no_engine.streams)


def test_coarse_truth_is_rejected() -> None:
    t = np.arange(0.0, 2.0, 1.0 / 100.0)
    truth = {k: (v[: t.size] if k != "t_s" else t) for k, v in held_truth(2.0).items()}
    with pytest.raises(ValueError, match="too coarse"):
        suite().simulate(truth, seed=0)


def test_play_hysteresis_width() -> None:
    x = np.concatenate([np.linspace(0, 10, 101), np.linspace(10, 0, 101)])
    y = sens.play_hysteresis(x, 2.0)
    up, down = y[:101], y[101:][::-1]
    assert np.allclose((down - up)[20:-20], 2.0)
