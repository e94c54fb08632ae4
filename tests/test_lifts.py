"""lib.lifts: lift weights on shared samples, per-lift metrics, truck totals."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from lib import lifts

T = np.arange(0, 20, 0.025)  # 40 Hz, 20 s


def _lift_table() -> pd.DataFrame:
    return pd.DataFrame(
        {"lift": [0, 1, 2], "start_s": [1.0, 8.0, 15.0], "end_s": [5.0, 12.0, 15.1]}
    )


def test_weights_are_medians_over_usable_samples_inside_each_lift() -> None:
    est = np.where((T >= 1) & (T <= 5), 1000.0, 0.0)
    est[(T > 2) & (T < 2.2)] = 9000.0  # a transient: the median ignores it
    est[(T >= 8) & (T <= 12)] = 2000.0
    usable = np.ones(T.size, dtype=bool)
    usable[(T >= 9) & (T <= 12)] = False  # only 1 s of lift 1 is usable
    w = lifts.lift_weights(T, {"a": est, "b": est + 10}, usable, _lift_table())
    assert w.a.iloc[0] == 1000.0 and w.b.iloc[0] == 1010.0
    assert w.a.iloc[1] == 2000.0 and w.n_samples.iloc[1] == 40
    assert np.isnan(w.a.iloc[2])  # 0.1 s: under MIN_SAMPLES, not weighed
    assert list(w.columns) == ["lift", "start_s", "end_s", "n_samples", "a", "b"]


def test_weights_refuse_mismatched_shapes_and_missing_columns() -> None:
    with pytest.raises(ValueError, match="usable"):
        lifts.lift_weights(T, {"a": T}, np.ones(3, bool), _lift_table())
    with pytest.raises(ValueError, match="estimates 'a'"):
        lifts.lift_weights(T, {"a": T[:5]}, np.ones(T.size, bool), _lift_table())
    with pytest.raises(ValueError, match="lacks column"):
        lifts.lift_weights(T, {"a": T}, np.ones(T.size, bool), _lift_table().drop(columns="end_s"))


def test_no_lift_gives_an_empty_table_with_columns() -> None:
    empty = pd.DataFrame(columns=["lift", "start_s", "end_s"])
    w = lifts.lift_weights(T, {"a": T}, np.ones(T.size, bool), empty)
    assert w.empty and "a" in w.columns


def _weighed() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "log_id": ["x", "x", "y", "z", "z"],
            "scenario": ["s", "s", "d", "d", "d"],
            "weighbridge_payload_kg": [1000.0, 1000.0, 0.0, 500.0, 500.0],
            "est": [1100.0, 1000.0, np.nan, 520.0, 450.0],
        }
    )


def test_per_lift_metrics_count_an_unweighed_lift_as_a_miss() -> None:
    m = lifts.per_lift_metrics(_weighed(), "est", 10000.0)  # 1 % = 100 kg, 0.5 % = 50 kg
    assert m["n_lifts"] == 5 and m["n_weighed"] == 4
    assert m["within_1pct_fs_pct"] == pytest.approx(80.0)  # 100, 0, 20, 50 kg are within
    assert m["within_0_5pct_fs_pct"] == pytest.approx(60.0)  # 0, 20, 50
    assert m["mae_kg"] == pytest.approx((100 + 0 + 20 + 50) / 4)
    assert m["worst_kg"] == 100.0
    by = lifts.metrics_table(_weighed(), ["est"], 10000.0, by="scenario")
    assert by.loc[("s", "est"), "mae_kg"] == pytest.approx(50.0)


def test_truck_totals_need_two_weighed_lifts() -> None:
    trucks = lifts.truck_totals(_weighed(), ["est"])
    assert trucks.log_id.tolist() == ["x", "z"]
    assert trucks.truth_total_kg.tolist() == [2000.0, 1000.0]
    assert trucks.est.tolist() == [2100.0, 970.0]
    m = lifts.truck_metrics(trucks, ["est"])["est"]
    assert m["mae_kg"] == pytest.approx(65.0) and m["n_trucks"] == 2
    assert m["mape_pct"] == pytest.approx(100 * (100 / 2000 + 30 / 1000) / 2)
