"""Tests of mechanical model v2 on sessions generated here with v2's own friction/hose physics."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lib import mechanics as v1
from lib import mechanics_v2 as m2
from lib.decode import FEATURES
from lib.mechanics_v2 import FRICTION_NAMES, V2_PARAM_NAMES, MotionOptions

FS_HZ = 40.0
FULL_SCALE_KG = 5000.0
P_NEG_PA = 2.0e5
STOP_RAD = -0.7
BASE = {  # identifiable balance of a plausible boom (lib.mechanics's PARAM_NAMES)
    "effective_area_m2": 0.007,
    "area_ratio": 0.5,
    "mount_angle_rad": -0.2,
    "mount_shape": 0.5,
    "boom_tip_mass_kg": 1500.0,
    "boom_length_m": 3.0,
}
FRICTION = {
    "seal_offset_pa": 4.0e4,
    "seal_coefficient": 0.012,
    "pin_friction_fraction": 0.0,
    "hose_laminar_pa_s_rad": 2.0e6,
    "hose_turbulent_pa_s2_rad2": 1.5e7,
    "hold_friction_ratio": 0.8,
    "hold_decay_s": 1.0e3,
}
# (target boom angle, move time, hold time): raise, hold, lower part way, hold, raise, hold, down
SEQUENCE = [(-0.7, 0.0, 2.0), (0.3, 6.0, 4.0), (0.0, 1.5, 4.0), (0.15, 2.0, 4.0), (-0.7, 2.5, 2.0)]


def boom_profile(sequence=SEQUENCE) -> np.ndarray:
    """Boom angle (rad) of a calibration-like session: smooth moves between holds."""
    parts = []
    angle = sequence[0][0]
    for target, move_s, hold_s in sequence:
        n_move = int(move_s * FS_HZ)
        s = 0.5 - 0.5 * np.cos(np.pi * np.arange(n_move) / max(n_move, 1))
        parts += [angle + (target - angle) * s, np.full(int(hold_s * FS_HZ), target)]
        angle = target
    return np.concatenate(parts)


def session(
    mass_kg: float,
    params: dict[str, float],
    beta: np.ndarray | None = None,
    noise_pa: float = 0.0,
    seed: int = 0,
) -> pd.DataFrame:
    """A decoded-like log whose head pressure is exactly what v2 with ``params`` needs."""
    beta = boom_profile() if beta is None else beta
    n = beta.size
    w = np.gradient(beta, 1 / FS_HZ)
    table = pd.DataFrame(
        {
            "t_s": np.arange(n) / FS_HZ,
            "boom_angle_rad": beta,
            "pitch_angle_rad": 0.01 * np.sin(0.7 * np.arange(n) / FS_HZ),
            "boom_velocity_rad_s": w,
            "boom_acceleration_rad_s2": np.gradient(w, 1 / FS_HZ),
            "negative_pressure_pa": np.full(n, P_NEG_PA),
        }
    )
    x = v1._columns(table.assign(positive_pressure_pa=0.0))
    x["w"] = w
    x |= m2.motion_state(w, FS_HZ)
    p = params
    h = v1._arm_shape(p["mount_shape"], p["mount_angle_rad"], x["beta_frame"])
    z = m2.friction_state(x, p["hold_friction_ratio"], p["hold_decay_s"])
    v = h * w
    dp = p["hose_laminar_pa_s_rad"] * v + p["hose_turbulent_pa_s2_rad2"] * v * np.abs(v)
    gmom = m2.G_M_S2 * np.cos(beta) * (1 + z * p["pin_friction_fraction"])
    lb, rho, c = p["boom_length_m"], p["area_ratio"], p["seal_coefficient"]
    rhs = mass_kg * (gmom + lb * x["wdot"]) + p["boom_tip_mass_kg"] * (
        gmom + 2 / 3 * lb * x["wdot"]
    )
    kh = p["effective_area_m2"] * h
    p_pos = (rhs / kh + rho * P_NEG_PA + dp + z * (p["seal_offset_pa"] + c * rho * P_NEG_PA)) / (
        1 - z * c
    )
    table["positive_pressure_pa"] = p_pos + np.random.default_rng(seed).normal(0, noise_pa, n)
    return table


def truth(**friction: float) -> dict[str, float]:
    """The true v2 parameters, friction overridden."""
    return BASE | FRICTION | friction


def fit(params: dict[str, float], fixed: dict[str, float], **kw) -> m2.CalibrationV2:
    """Fit v2 to an empty and a loaded session, starting from a perturbed balance."""
    sessions = [
        (t, np.ones(len(t), bool), m)
        for m, t in ((0.0, session(0.0, params, **kw)), (4500.0, session(4500.0, params, **kw)))
    ]
    start = {k: v * 1.05 if k != "mount_angle_rad" else v + 0.05 for k, v in BASE.items()}
    return m2.fit_calibration(sessions, FS_HZ, fixed=fixed, start=start, n_starts=2)


def test_motion_state_remembers_the_last_direction():
    w = np.concatenate([np.full(40, 0.1), np.zeros(80), np.full(40, -0.1), np.zeros(40)])
    m = m2.motion_state(w, FS_HZ, MotionOptions(rest_band_rad_s=0.02, smoothing_s=0.0))
    assert set(m["direction"][:40]) == {1.0} and set(m["direction"][40:120]) == {0.0}
    assert set(m["last_direction"][40:120]) == {1.0}  # the hold after the raise
    assert set(m["last_direction"][160:]) == {-1.0}  # ... and after the lowering
    np.testing.assert_allclose(m["rest_s"][40:120], np.arange(1, 81) / FS_HZ)
    assert m2.motion_state(np.zeros(5), FS_HZ)["last_direction"].tolist() == [0.0] * 5


def test_motion_state_is_causal():
    w = np.concatenate([np.zeros(100), np.full(40, 0.2)])
    m = m2.motion_state(w, FS_HZ)
    assert np.all(m["direction"][:100] == 0)  # the coming raise does not leak backwards


def test_friction_state_holds_or_decays_at_rest():
    motion = {
        "direction": np.array([1.0, 0, 0, 0]),
        "last_direction": np.array([1.0, 1, 1, 1]),
        "rest_s": np.array([0.0, 1, 2, 3]),
    }
    np.testing.assert_allclose(m2.friction_state(motion, 0.8, 1e9), [1, 0.8, 0.8, 0.8])
    np.testing.assert_allclose(
        m2.friction_state(motion, 1.0, 1.0), [1, *np.exp(-np.array([1.0, 2, 3]))]
    )


def test_hold_after_raise_reads_higher_pressure_yet_the_same_payload():
    params = truth()
    table = session(3000.0, params)
    motion = m2.motion_state(table.boom_velocity_rad_s.to_numpy(), FS_HZ)
    beta = table.boom_angle_rad.to_numpy()
    still = (table.boom_velocity_rad_s.abs().to_numpy() < 1e-9) & (motion["rest_s"] > 0.5)
    after_raise = still & (motion["last_direction"] > 0)  # the holds at 0.3 and 0.15 rad
    after_lower = still & (motion["last_direction"] < 0) & (beta > -0.5)  # the hold at 0.0 rad
    assert after_raise.sum() > 100 and after_lower.sum() > 100
    # Same payload: the excess over the frictionless pressure is up after a raise, down after
    # a lowering (the friction held inside the breakaway band).
    no_friction = m2.CalibrationV2(
        params=truth(
            seal_offset_pa=0.0,
            seal_coefficient=0.0,
            hose_laminar_pa_s_rad=0.0,
            hose_turbulent_pa_s2_rad2=0.0,
            hold_friction_ratio=0.0,
        ),
        std_errors={},
        residual_rms_kg=0.0,
        n_samples=0,
    )
    ideal = session(3000.0, no_friction.params)
    excess = table.positive_pressure_pa - ideal.positive_pressure_pa
    assert excess[after_raise].min() > 0 > excess[after_lower].max()  # raise/lower hysteresis
    hysteresis = (
        excess[after_raise].mean() - excess[after_lower].mean()
    ) / ideal.positive_pressure_pa[after_raise].mean()
    assert 0.01 < hysteresis < 0.06  # the 2-5 % of physics.md
    model = m2.CalibrationV2(params=params, std_errors={}, residual_rms_kg=0.0, n_samples=0)
    payload = model.predict_kg(table, FS_HZ)
    np.testing.assert_allclose(payload[after_raise | after_lower], 3000.0, atol=1e-6)
    frictionless = no_friction.predict_kg(table, FS_HZ)
    assert frictionless[after_raise].mean() - frictionless[after_lower].mean() > 50.0


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    c=st.floats(0.005, 0.015),
    f0_pa=st.floats(1e4, 1e5),
    a=st.floats(0.5e6, 3e6),
    b=st.floats(0.5e7, 3e7),
    eta=st.floats(0.3, 1.2),
)
def test_fit_recovers_known_friction_and_hose_parameters(c, f0_pa, a, b, eta):
    params = truth(
        seal_coefficient=c,
        seal_offset_pa=f0_pa,
        hose_laminar_pa_s_rad=a,
        hose_turbulent_pa_s2_rad2=b,
        hold_friction_ratio=eta,
    )
    fixed = {"area_ratio": 0.5, "pin_friction_fraction": 0.0, "hold_decay_s": 1.0e3}
    with warnings.catch_warnings():
        warnings.simplefilter("error", v1.UnidentifiedParameterWarning)
        cal = fit(params, fixed, noise_pa=2.0e3)
    assert cal.residual_rms_kg < 0.002 * FULL_SCALE_KG
    for name, tol in (
        ("seal_coefficient", 0.1),
        ("seal_offset_pa", 0.25),
        ("hose_laminar_pa_s_rad", 0.1),
        ("hose_turbulent_pa_s2_rad2", 0.15),
        ("hold_friction_ratio", 0.05),
        ("boom_tip_mass_kg", 0.02),
        ("effective_area_m2", 0.02),
    ):
        assert cal.params[name] == pytest.approx(params[name], rel=tol), name
    assert not cal.at_bound and not cal.unidentified
    assert all(math.isfinite(cal.std_errors[n]) for n in V2_PARAM_NAMES)
    # An unseen payload in an unseen sequence, holds included, comes out right.
    other = session(2000.0, params, beta=boom_profile([(-0.6, 0, 1), (0.1, 4, 3), (-0.3, 2, 3)]))
    est = cal.predict_kg(other, FS_HZ)
    assert abs(np.median(est) - 2000.0) < 0.005 * FULL_SCALE_KG


def test_v1_is_biased_where_v2_is_not():
    params = truth()
    lifts = [(session(0.0, params), 0.0), (session(4500.0, params), 4500.0)]
    cal1 = v1.fit_calibration(
        [(t[t.boom_velocity_rad_s > -0.01], m) for t, m in lifts],
        n_starts=2,
        fixed={"area_ratio": 0.5},
    )
    cal2 = fit(params, {"area_ratio": 0.5, "pin_friction_fraction": 0.0, "hold_decay_s": 1e3})
    test = session(2500.0, params, beta=boom_profile([(-0.6, 0, 1), (0.0, 4, 3), (-0.3, 2, 3)]))
    hold = m2.motion_state(test.boom_velocity_rad_s.to_numpy(), FS_HZ)["direction"] == 0
    err1 = np.median(cal1.predict_kg(test)[hold]) - 2500.0
    err2 = np.median(cal2.predict_kg(test, FS_HZ)[hold]) - 2500.0
    assert abs(err2) < 0.002 * FULL_SCALE_KG < abs(err1)


def test_no_held_friction_flags_its_decay_unidentified_and_at_bound():
    params = truth(hold_friction_ratio=0.0, hold_decay_s=5.0)
    with pytest.warns(v1.UnidentifiedParameterWarning, match="hold_decay_s"):
        cal = fit(params, {"area_ratio": 0.5, "pin_friction_fraction": 0.0})
    assert "hold_decay_s" in cal.unidentified and math.isinf(cal.std_errors["hold_decay_s"])
    assert "hold_friction_ratio" in cal.at_bound
    # The rest stays identified, with finite standard errors, and the fit exact.
    assert math.isfinite(cal.std_errors["seal_coefficient"])
    assert cal.residual_rms_kg < 1e-3 * FULL_SCALE_KG
    table = v1.parameter_table(cal)
    assert table.loc["hold_decay_s", "unidentified"] and table.loc["area_ratio", "fixed"]


def test_unknown_fixed_and_missing_start_are_errors():
    t = session(0.0, truth())
    sessions = [(t, np.ones(len(t), bool), 0.0), (t, np.ones(len(t), bool), 1000.0)]
    with pytest.raises(ValueError, match="unknown fixed"):
        m2.fit_calibration(sessions, FS_HZ, fixed={"bogus": 1.0}, start=BASE)
    with pytest.raises(ValueError, match="no start value"):
        m2.fit_calibration(sessions, FS_HZ)
    with pytest.raises(ValueError, match="empty and a near-full"):
        m2.fit_calibration(sessions[:1], FS_HZ, start=BASE)


def test_calibration_round_trips_through_json():
    cal = fit(truth(), {"area_ratio": 0.5, "pin_friction_fraction": 0.0, "hold_decay_s": 1e3})
    cal = m2.CalibrationV2(**{**cal.__dict__, "motion": MotionOptions(0.03, 0.5)})
    back = m2.CalibrationV2.from_dict(cal.to_dict())
    assert back == cal
    assert set(FRICTION_NAMES) <= set(back.params)


def test_lift_segments_start_at_the_stop():
    beta = np.concatenate([np.full(10, 0.0), np.full(10, STOP_RAD), np.full(20, 0.0)])
    table = pd.DataFrame({"boom_angle_rad": np.r_[beta, np.full(5, STOP_RAD), np.full(5, 0.1)]})
    table["pitch_angle_rad"] = 0.0
    segs = m2.lift_segments(table, STOP_RAD, math.radians(1))
    assert [(s.start, s.stop) for s in segs] == [(20, 40), (45, 50)]  # the first run: boom up


def test_per_lift_metrics_count_unweighed_lifts_as_misses():
    lifts = pd.DataFrame(
        {"v1_error_kg": [10.0, -200.0, np.nan, 40.0], "v2_error_kg": [10.0, 20.0, np.nan, -30.0]}
    )
    out = m2.per_lift_metrics(lifts, FULL_SCALE_KG)  # 1 % FS = 50 kg
    assert out["v1"] == {
        "lifts": 4,
        "lifts_weighed": 3,
        "median_error_kg": 10.0,
        "per_lift_within_1pct_fs_pct": 50.0,
    }
    assert out["v2"]["per_lift_within_1pct_fs_pct"] == 75.0
    empty = m2.per_lift_metrics(lifts.iloc[:0], FULL_SCALE_KG)["v2"]
    assert empty["per_lift_within_1pct_fs_pct"] == 0.0 and empty["median_error_kg"] is None


# --- The stage on a small synthetic fleet ----------------------------------------------------


def decoded(mass_kg: float, params: dict[str, float], sequence=SEQUENCE) -> pd.DataFrame:
    """``session`` framed by rests on the lower end stop, with every decoded column."""
    core = session(mass_kg, params, beta=boom_profile(sequence))
    rest = core.iloc[:1].copy()
    rest = pd.concat([rest] * 80, ignore_index=True).assign(
        boom_angle_rad=STOP_RAD, boom_velocity_rad_s=0.0, boom_acceleration_rad_s2=0.0
    )
    table = pd.concat([rest, core, rest], ignore_index=True)
    table["t_s"] = np.arange(len(table)) / FS_HZ
    for name in FEATURES:
        if name not in table:
            table[name] = 0.0
        table[f"gap_{name}"] = False
    return table


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """One machine: two calibration sessions and eight regular logs, v1 and v2 estimated."""
    from lib.datasets import load_index
    from lib.splits import SplitPolicy

    params = truth()
    root = tmp_path_factory.mktemp("fleet")
    dec, est = root / "decoded", root / "estimates"
    dec.mkdir()
    work = [(-0.7, 0, 1), (0.1, 4, 4), (-0.7, 2.5, 1), (0.2, 4, 3), (-0.7, 2.5, 1)]
    logs = [(0.0, True, SEQUENCE), (4500.0, True, SEQUENCE)]
    logs += [
        (m, False, work) for m in (500.0, 1200.0, 2000.0, 2600.0, 3100.0, 3700.0, 4100.0, 800.0)
    ]
    rows = []
    for k, (mass, calibration, seq) in enumerate(logs):
        log_id = f"M1_{k:02d}"
        decoded(mass, params, seq).to_parquet(dec / f"{log_id}.parquet")
        rows.append(
            {
                "log_id": log_id,
                "machine": "M1",
                "weighbridge_payload_kg": mass,
                "scenario": "calibration" if calibration else f"s{k % 2}",
                "tags": "",
                "calibration": calibration,
                "full_scale_load_kg": FULL_SCALE_KG,
                "path": f"{log_id}.parquet",
            }
        )
    pd.DataFrame(rows).to_csv(dec / "index.csv", index=False)
    index = load_index(dec)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", v1.UnidentifiedParameterWarning)
        cals, lifts = v1.calibrate_machines(
            index, dec, ["M1"], FS_HZ, 1.0, 2, 0, {"area_ratio": 0.5}
        )
        options = {"fixed": {"area_ratio": 0.5, "pin_friction_fraction": 0.0, "hold_decay_s": 1e3}}
        cals2 = m2.calibrate_machines(lifts, cals, FS_HZ, options, 2, 0)
    m2.estimate_logs(index, dec, est, cals, cals2, FS_HZ, 0.005, 0.005, 3.0)
    windows = v1.EstimateWindows(
        dec, est, ["boom_angle_rad", "positive_pressure_pa"], 20, 4, 0, SplitPolicy(0.2, 0.15, 0.0)
    )
    return index, dec, est, cals, cals2, windows


def test_v2_calibration_uses_raise_hold_and_lowering(fleet):
    index, dec, est, cals, cals2, windows = fleet
    lifts = v1.calibration_lifts(index, dec, "M1")
    table = lifts[0][0]
    rows = m2.calibration_samples(table, cals["M1"].lower_stop_rad, cals["M1"].stop_margin_rad)
    direction = m2.motion_state(table.boom_velocity_rad_s.to_numpy(), FS_HZ)["direction"][rows]
    assert {-1.0, 0.0, 1.0} <= set(direction)
    assert cals2["M1"].n_samples > cals["M1"].n_samples  # v1 leaves the lowering out
    assert cals2["M1"].residual_rms_kg < 0.002 * FULL_SCALE_KG < cals["M1"].residual_rms_kg


def test_pick_writes_the_validated_version_as_the_feature(fleet):
    index, dec, est, cals, cals2, windows = fleet
    picks = m2.pick_versions(index, ["M1"], windows)
    assert picks["M1"]["picked"] == "v2"  # the data follow v2's physics
    assert picks["M1"]["val_mae_kg"]["v2"] < picks["M1"]["val_mae_kg"]["v1"]
    for log_id in index.log_id:
        e = v1.read_estimates(est, log_id)
        np.testing.assert_array_equal(e[v1.FEATURE_NAME], e[m2.V2_COLUMN])
        assert {"mechanical_raw_kg", m2.V2_RAW_COLUMN, m2.V1_COLUMN} <= set(e.columns)
    feature = v1.load_feature(est, index.log_id.tolist())
    assert set(feature[index.log_id.iloc[0]]) == {v1.FEATURE_NAME}


def test_scores_and_results_on_the_same_windows(fleet):
    index, dec, est, cals, cals2, windows = fleet
    picks = m2.pick_versions(index, ["M1"], windows)
    logs = windows.test_logs(index, "M1")
    test = windows.of_logs(logs, (m2.V1_COLUMN, m2.V2_COLUMN))
    np.testing.assert_array_equal(test.estimate_kg, test[m2.V1_COLUMN])
    scores = m2.score_versions(test, logs, dec, est, cals2["M1"], FS_HZ)
    assert scores.per_lift["v2"]["lifts"] == 2 * len(logs)  # two lifts per working log
    assert scores.per_lift["v2"]["per_lift_within_1pct_fs_pct"] == 100.0
    assert scores.versions.loc["v2", "mae_kg"] < scores.versions.loc["v1", "mae_kg"]
    fleet_v1, fleet_v2, no_test = m2.fleet_metrics(index, ["M1"], windows)
    assert fleet_v1.loc["M1", "mae_kg"] == pytest.approx(scores.versions.loc["v1", "mae_kg"])
    res = m2.results(scores, fleet_v2, cals2, picks)
    from lib.headlines import HEADLINES, headline

    numbers = {"mae_kg": 1.0, "rer1_pct": 1.0, "mape_max_pct": 1.0, "median_error_kg": 1.0}
    full = numbers | {"weighable_pct_mean": 1.0, "n": 1, "fleet": {"M1": {"mae_kg": 1.0}}} | res
    got = headline("mechanical", full)
    assert got["v2"]["mae_kg"] == scores.versions.loc["v2", "mae_kg"]
    assert "per_lift_within_1pct_fs_pct" in got and len(HEADLINES["mechanical"]) == 13
    text = m2.summary_markdown(scores, picks, FULL_SCALE_KG)
    assert f"{scores.versions.loc['v2', 'mae_kg']:.0f} kg" in text
