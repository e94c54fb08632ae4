"""Tests of the causal mechanical estimator: batch == streaming, the filter equals stage 04's
``KalmanPayload``, and no output depends on a later sample."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lib import mechanics
from lib.datasets import LOWERING_THRESHOLD_RAD_S
from lib.mechanics import PARAM_NAMES, REQUIRED_COLUMNS, Calibration, KalmanPayload
from lib.online_mechanics import (
    OUTPUT_COLUMNS,
    OnlineMechanics,
    OnlineMechanicsOutput,
    OnlineMechanicsSettings,
    causal_weighable,
    estimate_causal,
)

RATE_HZ = 40.0
FULL_SCALE_KG = 12500.0
PAYLOAD_KG = 6000.0
STOP_RAD = -0.63
SETTINGS = OnlineMechanicsSettings(
    process_fraction_per_sqrt_s=0.005, min_measurement_fraction=0.005, gate_sigma=3.0
)
# An L120H-like v1 calibration (rounded from a stage 04 fit), constructed directly.
CALIBRATION = Calibration(
    params={
        "effective_area_m2": 0.0067,
        "area_ratio": 0.35,
        "mount_angle_rad": -0.46,
        "mount_shape": 0.82,
        "boom_tip_mass_kg": 3300.0,
        "boom_length_m": 3.2,
    },
    std_errors=dict.fromkeys(PARAM_NAMES, 0.0),
    residual_rms_kg=150.0,
    n_samples=4000,
    lower_stop_rad=STOP_RAD,
    stop_margin_rad=math.radians(5.0),
)
DIP_S = (6.5, 6.9)  # a short (< 1 s) downward correction while holding
GAP_S = (7.5, 8.0)  # head pressure lost
SPIKES_S = (5.5, 8.5)  # head-pressure spikes the innovation gate must reject


def pressure_for_payload_pa(frame_rad, beta_rad, wdot_rad_s2, p_neg_pa, payload_kg):
    """Head pressure at which the calibrated balance returns ``payload_kg`` (its inverse)."""
    p = CALIBRATION.params
    gcos = mechanics.G_M_S2 * np.cos(beta_rad)
    lb = p["boom_length_m"]
    arm = mechanics._arm_shape(p["mount_shape"], p["mount_angle_rad"], frame_rad)
    torque = payload_kg * (gcos + lb * wdot_rad_s2) + p["boom_tip_mass_kg"] * (
        gcos + 2.0 / 3.0 * lb * wdot_rad_s2
    )
    return torque / (p["effective_area_m2"] * arm) + p["area_ratio"] * p_neg_pa


def smooth_step(t_s: np.ndarray, start_s: float, stop_s: float) -> np.ndarray:
    """0 before ``start_s``, 1 after ``stop_s``, a cosine ramp between."""
    u = np.clip((t_s - start_s) / (stop_s - start_s), 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(math.pi * u))


def decoded_cycle(seed: int = 0) -> pd.DataFrame:
    """A decoded 40 Hz cycle: rest on the stop, raise, hold with a short dip, a pressure gap
    and spikes, lower to the stop, rest; sensor noise on every channel."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 13.0, 1.0 / RATE_HZ)
    top_rad = 0.3
    dip_rad = 0.03
    frame = (
        STOP_RAD
        + (top_rad - STOP_RAD) * (smooth_step(t, 2.0, 5.0) - smooth_step(t, 9.0, 12.0))
        - dip_rad * (smooth_step(t, *DIP_S) - smooth_step(t, DIP_S[1], DIP_S[1] + 0.6))
    )
    pitch = 0.01 * np.sin(0.7 * t)
    beta = frame + pitch
    velocity = np.gradient(beta, 1.0 / RATE_HZ)
    wdot = np.gradient(velocity, 1.0 / RATE_HZ)
    p_neg = np.full_like(t, 4.0e5)
    on_stop = frame <= STOP_RAD + 1e-9
    p_pos = np.where(on_stop, 2.0e5, pressure_for_payload_pa(frame, beta, wdot, p_neg, PAYLOAD_KG))
    table = pd.DataFrame(
        {
            "t_s": t,
            "boom_angle_rad": beta + rng.normal(0.0, 1e-3, t.size),
            "pitch_angle_rad": pitch + rng.normal(0.0, 1e-3, t.size),
            "boom_velocity_rad_s": velocity + rng.normal(0.0, math.radians(0.3), t.size),
            "boom_acceleration_rad_s2": wdot + rng.normal(0.0, 0.02, t.size),
            "positive_pressure_pa": p_pos + rng.normal(0.0, 1.0e5, t.size),
            "negative_pressure_pa": p_neg + rng.normal(0.0, 2.0e4, t.size),
            "tilt_angle_rad": 0.1,  # a decoded column the model does not read
        }
    )
    gap = (t >= GAP_S[0]) & (t < GAP_S[1])
    table.loc[gap, "positive_pressure_pa"] = np.nan
    for spike_s in SPIKES_S:
        table.loc[int(round(spike_s * RATE_HZ)), "positive_pressure_pa"] += 4.0e6
    return table


TABLE = decoded_cycle()


@pytest.fixture(scope="module")
def batch() -> pd.DataFrame:
    return estimate_causal(TABLE, CALIBRATION, FULL_SCALE_KG, SETTINGS, RATE_HZ)


def stream(table: pd.DataFrame, online: OnlineMechanics | None = None) -> pd.DataFrame:
    """Every row of ``table`` through ``OnlineMechanics.step``, as a frame of its outputs."""
    online = online or OnlineMechanics(CALIBRATION, FULL_SCALE_KG, SETTINGS, RATE_HZ)
    out = [online.step(row) for row in table.to_dict("records")]
    return pd.DataFrame(out, columns=list(OUTPUT_COLUMNS))


def test_cycle_is_realistic(batch):
    """The synthetic cycle weighs while held, not on the stop, and settles on the payload."""
    w = batch.weighable.to_numpy()
    t = batch.t_s.to_numpy()
    assert not w[t < 2.0].any()  # on the stop
    assert w[(t > 5.2) & (t < 6.4)].mean() > 0.9  # held
    assert abs(batch.filtered_kg.iloc[int(9.0 * RATE_HZ)] - PAYLOAD_KG) < 0.02 * FULL_SCALE_KG
    raw = batch.raw_kg.to_numpy()
    assert np.nanmedian(np.abs(raw[w] - PAYLOAD_KG)) < 0.02 * FULL_SCALE_KG


def test_batch_equals_streaming(batch):
    online = stream(TABLE)
    assert list(batch.columns) == ["t_s", *OUTPUT_COLUMNS]
    for name in ("weighable", "accepted"):
        np.testing.assert_array_equal(online[name].to_numpy(), batch[name].to_numpy(), name)
    for name in ("raw_kg", "filtered_kg", "filtered_std_kg", "innovation_kg"):
        np.testing.assert_allclose(
            online[name].to_numpy(float), batch[name].to_numpy(float), rtol=1e-12, atol=1e-9
        )


def test_step_returns_typed_output_and_reset_restarts():
    online = OnlineMechanics(CALIBRATION, FULL_SCALE_KG, SETTINGS, RATE_HZ)
    first = stream(TABLE, online)
    assert online.filtered_kg == first.filtered_kg.iloc[-1]
    online.reset()
    assert online.filtered_kg == 0.0
    assert online.filtered_std_kg == FULL_SCALE_KG
    out = online.step(TABLE.iloc[0].to_dict())
    assert isinstance(out, OnlineMechanicsOutput)
    assert out._fields == OUTPUT_COLUMNS
    assert isinstance(out.weighable, bool) and isinstance(out.raw_kg, float)
    online.reset()
    pd.testing.assert_frame_equal(stream(TABLE, online), first)


def test_filter_equals_stage_04_kalman_on_the_same_mask(batch):
    mask = causal_weighable(TABLE, CALIBRATION)
    np.testing.assert_array_equal(mask, batch.weighable.to_numpy())
    raw = CALIBRATION.predict_kg(TABLE)
    kalman = KalmanPayload.from_calibration(
        CALIBRATION,
        FULL_SCALE_KG,
        SETTINGS.process_fraction_per_sqrt_s,
        SETTINGS.min_measurement_fraction,
        SETTINGS.gate_sigma,
    )
    expected = kalman.filter(
        np.where(mask, raw, np.nan), 1.0 / RATE_HZ, prior_kg=0.0, prior_std_kg=FULL_SCALE_KG
    )
    np.testing.assert_allclose(batch.filtered_kg.to_numpy(), expected, rtol=1e-9, atol=1e-9)
    # the cycle exercises the gate: spikes on weighable samples are rejected
    rejected = mask & ~batch.accepted.to_numpy()
    spikes = [int(round(s * RATE_HZ)) for s in SPIKES_S]
    assert rejected[spikes].all()
    assert batch.accepted.sum() > 0.9 * mask.sum()


def test_std_follows_the_variance_recursion(batch):
    """P_i = P_{i-1} + Q when not accepted, less when accepted; prior P_{-1} = FS^2."""
    q_kg2 = (SETTINGS.process_fraction_per_sqrt_s * FULL_SCALE_KG) ** 2 / RATE_HZ
    var = batch.filtered_std_kg.to_numpy() ** 2
    prior = np.concatenate([[FULL_SCALE_KG**2], var[:-1]]) + q_kg2
    accepted = batch.accepted.to_numpy()
    np.testing.assert_allclose(var[~accepted], prior[~accepted], rtol=1e-12)
    assert np.all(var[accepted] < prior[accepted])
    r_kg2 = max(CALIBRATION.residual_rms_kg, SETTINGS.min_measurement_fraction * FULL_SCALE_KG)
    assert np.all(var[accepted] < r_kg2**2)


def test_innovation_is_measurement_minus_prior_mean_and_zero_off_the_model(batch):
    w = batch.weighable.to_numpy()
    innovation = batch.innovation_kg.to_numpy()
    assert np.all(innovation[~w] == 0.0)
    prior_mean = np.concatenate([[0.0], batch.filtered_kg.to_numpy()[:-1]])
    np.testing.assert_allclose(innovation[w], (batch.raw_kg.to_numpy() - prior_mean)[w])
    assert not (batch.accepted.to_numpy() & ~w).any()


def test_causal_mask_definition_and_departures_from_stage_04():
    mask = causal_weighable(TABLE, CALIBRATION)
    frame = (TABLE.boom_angle_rad - TABLE.pitch_angle_rad).to_numpy()
    velocity = TABLE.boom_velocity_rad_s.to_numpy()
    finite = np.isfinite(TABLE[list(REQUIRED_COLUMNS)].to_numpy()).all(axis=1)
    clear = frame > STOP_RAD + CALIBRATION.stop_margin_rad
    np.testing.assert_array_equal(mask, finite & clear & (velocity >= -LOWERING_THRESHOLD_RAD_S))
    stage_04 = mechanics.weighable_mask(TABLE, STOP_RAD, CALIBRATION.stop_margin_rad, RATE_HZ)
    assert not (mask & ~stage_04).any()  # a subset of stage 04's
    t = TABLE.t_s.to_numpy()
    dip = (t >= DIP_S[0]) & (t <= DIP_S[1]) & (velocity < -LOWERING_THRESHOLD_RAD_S)
    assert dip.sum() >= 4
    assert stage_04[dip].all() and not mask[dip].any()  # the short dip: weighed by stage 04 only
    lowering = (t > 9.3) & (t < 11.7)
    assert not mask[lowering].any() and not stage_04[lowering].any()
    assert not mask[(t >= GAP_S[0]) & (t < GAP_S[1])].any()
    no_rate = TABLE.copy()
    no_rate.loc[int(6.0 * RATE_HZ), "boom_velocity_rad_s"] = np.nan
    assert mask[int(6.0 * RATE_HZ)]
    assert not causal_weighable(no_rate, CALIBRATION)[int(6.0 * RATE_HZ)]


N_SAMPLES = len(TABLE)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    cut=st.integers(0, N_SAMPLES - 2),
    columns=st.sets(st.sampled_from(REQUIRED_COLUMNS), min_size=1),
    value=st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)),
    seed=st.integers(0, 2**32 - 1),
)
def test_no_output_depends_on_a_later_sample(batch, cut, columns, value, seed):
    """Altering every sample after ``cut`` (shuffled, scaled, a constant, NaN or inf) leaves the
    mask and every output up to ``cut`` unchanged."""
    rng = np.random.default_rng(seed)
    altered = TABLE.copy()
    n_later = N_SAMPLES - cut - 1
    for name in sorted(columns):
        if value is None:
            later = altered[name].to_numpy()[cut + 1 :]
            new = rng.permutation(later) * rng.uniform(-3.0, 3.0)
        else:
            new = np.full(n_later, value)
        altered.loc[cut + 1 :, name] = new
    with np.errstate(all="ignore"):
        mask = causal_weighable(altered, CALIBRATION)
        out = estimate_causal(altered, CALIBRATION, FULL_SCALE_KG, SETTINGS, RATE_HZ)
    keep = slice(0, cut + 1)
    np.testing.assert_array_equal(mask[keep], batch.weighable.to_numpy()[keep])
    for name in ("weighable", "accepted"):
        np.testing.assert_array_equal(out[name].to_numpy()[keep], batch[name].to_numpy()[keep])
    for name in ("t_s", "raw_kg", "filtered_kg", "filtered_std_kg", "innovation_kg"):
        np.testing.assert_allclose(
            out[name].to_numpy()[keep], batch[name].to_numpy()[keep], rtol=1e-12, atol=1e-9
        )


def test_missing_columns_are_named():
    table = TABLE.drop(columns=["boom_velocity_rad_s", "negative_pressure_pa"])
    with pytest.raises(ValueError, match="lacks columns.*boom_velocity_rad_s"):
        estimate_causal(table, CALIBRATION, FULL_SCALE_KG, SETTINGS, RATE_HZ)
    with pytest.raises(ValueError, match="lacks columns.*negative_pressure_pa"):
        causal_weighable(table, CALIBRATION)
    online = OnlineMechanics(CALIBRATION, FULL_SCALE_KG, SETTINGS, RATE_HZ)
    with pytest.raises(ValueError, match=r"sample lacks \['boom_velocity_rad_s'\]"):
        online.step(TABLE.drop(columns="boom_velocity_rad_s").iloc[0].to_dict())


def test_calibration_without_lower_stop_is_an_error():
    no_stop = replace(CALIBRATION, lower_stop_rad=None)
    with pytest.raises(ValueError, match="lower end stop"):
        estimate_causal(TABLE, no_stop, FULL_SCALE_KG, SETTINGS, RATE_HZ)
    with pytest.raises(ValueError, match="lower end stop"):
        causal_weighable(TABLE, no_stop)
    with pytest.raises(ValueError, match="lower end stop"):
        OnlineMechanics(no_stop, FULL_SCALE_KG, SETTINGS, RATE_HZ)


def test_settings_come_from_params_yaml_and_are_validated():
    params = yaml.safe_load((Path(__file__).resolve().parents[1] / "params.yaml").read_text())
    section = params["mechanical"]
    s = OnlineMechanicsSettings.from_params(section)
    assert s.process_fraction_per_sqrt_s == section["process_fraction_per_sqrt_s"]
    assert s.min_measurement_fraction == section["min_measurement_fraction"]
    assert s.gate_sigma == section["gate_sigma"]
    with pytest.raises(ValueError, match="gate_sigma"):
        OnlineMechanicsSettings.from_params({"process_fraction_per_sqrt_s": 0.005})
    with pytest.raises(ValueError, match="gate_sigma"):
        OnlineMechanicsSettings(0.005, 0.005, 0.0)
    with pytest.raises(ValueError, match="process_fraction"):
        OnlineMechanicsSettings(0.0, 0.005, 3.0)
    with pytest.raises(ValueError, match="full_scale_kg"):
        OnlineMechanics(CALIBRATION, 0.0, SETTINGS, RATE_HZ)


def test_no_gate_accepts_every_weighable_sample():
    no_gate = replace(SETTINGS, gate_sigma=None)
    out = estimate_causal(TABLE, CALIBRATION, FULL_SCALE_KG, no_gate, RATE_HZ)
    np.testing.assert_array_equal(out.accepted.to_numpy(), out.weighable.to_numpy())
