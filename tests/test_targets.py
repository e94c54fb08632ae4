"""Learning targets (lib.targets): absolute payload, or its residual over the mechanical model."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from lib.datasets import SequenceData
from lib.mechanics import FEATURE_NAME
from lib.targets import TARGETS, as_target, check_target, offset_kg

NAMES = ["boom_angle_rad", FEATURE_NAME]


def make_data(mechanical_per_log, payloads_kg, length, local_starts=None, names=NAMES):
    """SequenceData whose ``FEATURE_NAME`` column holds ``mechanical_per_log`` (if named) and
    whose other column is the row number."""
    feats, targets, pos, starts = [], [], [], []
    offset = 0
    for k, (mech, payload) in enumerate(zip(mechanical_per_log, payloads_kg, strict=True)):
        mech = np.asarray(mech, dtype=np.float32)
        n = mech.size
        other = np.arange(offset, offset + n, dtype=np.float32)
        cols = {"boom_angle_rad": other, FEATURE_NAME: mech, "tilt_angle_rad": -other}
        feats.append(np.stack([cols[f] for f in names], axis=1))
        targets.append(np.full(n, payload, dtype=np.float32))
        pos.append(np.full(n, k, dtype=np.int32))
        local = np.arange(max(n - length + 1, 0)) if local_starts is None else local_starts[k]
        starts.append(offset + np.asarray(local, dtype=np.int64))
        offset += n
    logs = pd.DataFrame(
        {
            "log_id": [f"L{k}" for k in range(len(payloads_kg))],
            "machine": "M1",
            "weighbridge_payload_kg": np.asarray(payloads_kg, dtype=np.float64),
            "calibration": False,
            "full_scale_load_kg": 10_000.0,
            "scenario": "stationary",
        }
    )
    return SequenceData(
        features=np.concatenate(feats),
        targets_kg=np.concatenate(targets),
        log_pos=np.concatenate(pos),
        starts=np.concatenate(starts).astype(np.int64),
        length=length,
        feature_names=list(names),
        logs=logs,
    )


def hand_data():
    """L0 (payload 2000): mechanical 1900, 1950, 2100, 2050; L1 (payload 500): 0, 400, 650."""
    return make_data([[1900, 1950, 2100, 2050], [0, 400, 650]], [2000.0, 500.0], length=2)


def test_targets_listed():
    assert TARGETS == ("absolute", "residual")


def test_residual_labels_per_sample():
    data = hand_data()
    before = data.targets_kg.copy()
    res = as_target(data, "residual")
    np.testing.assert_array_equal(res.targets_kg, [100, 50, -100, -50, 500, 100, -150])
    assert res.targets_kg.dtype == np.float32
    # windows (length 2) are labelled by their last sample's residual
    np.testing.assert_array_equal(res.window_targets_kg(), [50, -100, -50, 100, -150])
    # everything else is the data's own, and the input is left alone
    assert res.features is data.features
    assert res.starts is data.starts
    assert res.log_pos is data.log_pos
    assert res.feature_names == data.feature_names
    assert res.logs is data.logs
    np.testing.assert_array_equal(data.targets_kg, before)


def test_residual_finds_the_feature_in_any_column():
    data = make_data(
        [[10.0, 20.0, 30.0]], [100.0], length=1, names=["tilt_angle_rad", FEATURE_NAME]
    )
    flipped = make_data(
        [[10.0, 20.0, 30.0]], [100.0], length=1, names=[FEATURE_NAME, "tilt_angle_rad"]
    )
    for d in (data, flipped):
        np.testing.assert_array_equal(as_target(d, "residual").targets_kg, [90, 80, 70])
        np.testing.assert_array_equal(offset_kg(d, "residual"), [10, 20, 30])


def test_absolute_is_unchanged():
    data = hand_data()
    assert as_target(data, "absolute") is data
    no_mech = make_data([[1.0, 2.0]], [7.0], length=1, names=["boom_angle_rad"])
    assert as_target(no_mech, "absolute") is no_mech


def test_offset_absolute_is_zero():
    data = hand_data()
    offset = offset_kg(data, "absolute")
    assert offset.dtype == np.float64
    np.testing.assert_array_equal(offset, np.zeros(5))


def test_offset_residual_is_feature_at_last_sample():
    data = hand_data()
    offset = offset_kg(data, "residual")
    assert offset.dtype == np.float64
    np.testing.assert_array_equal(offset, [1950, 2100, 2050, 400, 650])


def test_offset_follows_window_starts_not_rows():
    data = make_data(
        [[1.0, 2.0, 3.0, 4.0, 5.0]], [9.0], length=3, local_starts=[[2, 0]]
    )  # windows [2..4], [0..2]
    np.testing.assert_array_equal(offset_kg(data, "residual"), [5.0, 3.0])
    np.testing.assert_array_equal(as_target(data, "residual").window_targets_kg(), [4.0, 6.0])


@pytest.mark.parametrize("fn", [as_target, offset_kg, check_target])
def test_unknown_target_raises(fn):
    with pytest.raises(ValueError, match=r"unknown target 'relative'; targets are \('absolute'"):
        fn("relative", hand_data()) if fn is check_target else fn(hand_data(), "relative")


@pytest.mark.parametrize("fn", [as_target, offset_kg])
def test_residual_without_mechanical_feature_raises(fn):
    data = make_data([[1.0, 2.0]], [7.0], length=1, names=["boom_angle_rad"])
    with pytest.raises(ValueError, match=f"residual target needs the '{FEATURE_NAME}' feature"):
        fn(data, "residual")


def test_check_target_accepts_valid():
    check_target("absolute", make_data([[1.0]], [1.0], length=1, names=["boom_angle_rad"]))
    check_target("residual", hand_data())


# --------------------------------------------------------------------------- property

_kg = st.floats(-2e4, 2e4, allow_nan=False, width=32)


@st.composite
def data_and_predictions(draw):
    length = draw(st.integers(1, 4))
    n_logs = draw(st.integers(1, 3))
    mech, payloads = [], []
    for _ in range(n_logs):
        n = draw(st.integers(length, 12))
        mech.append(draw(hnp.arrays(np.float32, n, elements=_kg)))
        payloads.append(draw(st.floats(0.0, 2e4, allow_nan=False, width=32)))
    data = make_data(mech, payloads, length)
    pred_residual = draw(hnp.arrays(np.float64, len(data), elements=_kg))
    return data, pred_residual


@settings(max_examples=150, deadline=None)
@given(data_and_predictions())
def test_a_windows_error_is_the_same_under_both_targets(case):
    data, pred_residual = case
    offset = offset_kg(data, "residual")
    label_residual = as_target(data, "residual").window_targets_kg().astype(np.float64)
    label_absolute = as_target(data, "absolute").window_targets_kg().astype(np.float64)
    pred_absolute = pred_residual + offset
    err_residual = (pred_residual + offset) - (label_residual + offset)
    err_absolute = pred_absolute - label_absolute
    # the residual label is stored as float32: half an ulp of |residual| <= 4e4 kg is 2e-3 kg
    np.testing.assert_allclose(err_residual, err_absolute, rtol=0, atol=5e-3)
    np.testing.assert_allclose(
        np.mean(np.abs(pred_residual - label_residual)),
        np.mean(np.abs(pred_absolute - label_absolute)),
        rtol=0,
        atol=5e-3,
    )
