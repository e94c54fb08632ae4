"""lib.relative_inputs: kg inputs as fractions of each sample's machine full scale, head
pressure relative to the machine's calibration lifts, and the one robust scaler on top."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from lib.datasets import FULL_SCALE_COLUMN, SequenceData, WindowScaler, concat_sequences
from lib.relative_inputs import (
    PRESSURE_REFERENCE_COLUMN,
    MachineScale,
    RelativeScaler,
    pressure_reference_pa,
    relative,
)

KG = ["mechanical_payload_kg", "mechanical_innovation_kg"]
NAMES = ["boom_angle_rad", KG[0], PRESSURE_REFERENCE_COLUMN, KG[1]]
LENGTH = 3
SCALES = {
    "small": MachineScale(8000.0, 4.0e6),
    "big": MachineScale(20000.0, 1.5e7),
}


def one_machine(
    machine: str, features: np.ndarray, full_scale_kg: float, payload_kg: float = 1234.0
) -> SequenceData:
    """One log of ``machine`` holding ``features`` (columns ``NAMES``), a window at every start."""
    n = features.shape[0]
    logs = pd.DataFrame(
        {
            "log_id": [f"{machine}_0000"],
            "machine": [machine],
            "weighbridge_payload_kg": [payload_kg],
            "calibration": [False],
            FULL_SCALE_COLUMN: [full_scale_kg],
        }
    )
    return SequenceData(
        features=np.asarray(features, dtype=np.float32),
        targets_kg=np.full(n, payload_kg, dtype=np.float32),
        log_pos=np.zeros(n, dtype=np.int32),
        starts=np.arange(max(n - LENGTH + 1, 0), dtype=np.int64),
        length=LENGTH,
        feature_names=list(NAMES),
        logs=logs,
    )


def random_features(n: int, full_scale_kg: float, p_ref: float, seed: int) -> np.ndarray:
    """Plausible samples: an angle, kg columns around the payload range, a head pressure."""
    rng = np.random.default_rng(seed)
    return np.column_stack(
        [
            rng.uniform(-0.6, 0.4, n),
            rng.uniform(0.0, 0.8, n) * full_scale_kg,
            rng.uniform(0.3, 2.0, n) * p_ref,
            rng.normal(0.0, 0.02, n) * full_scale_kg,
        ]
    )


@pytest.fixture()
def fleet() -> SequenceData:
    """Two machines of different sizes, concatenated as the study pools them."""
    small = one_machine("small", random_features(30, 8000.0, 4.0e6, 0), 8000.0, 2000.0)
    big = one_machine("big", random_features(40, 20000.0, 1.5e7, 1), 20000.0, 9000.0)
    return concat_sequences(small, big)


# --------------------------------------------------------------------------- MachineScale


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
@pytest.mark.parametrize("field", ["full_scale_kg", "pressure_ref_pa"])
def test_machine_scale_refuses_non_positive_or_non_finite(field: str, bad: float) -> None:
    good = {"full_scale_kg": 12500.0, "pressure_ref_pa": 5.0e6}
    with pytest.raises(ValueError, match=field):
        MachineScale(**{**good, field: bad})


# --------------------------------------------------------------------------- pressure_reference_pa


def test_pressure_reference_is_the_median_over_both_lifts_finite_samples() -> None:
    empty = pd.DataFrame({PRESSURE_REFERENCE_COLUMN: [1.0e6, np.nan, 2.0e6, 3.0e6]})
    loaded = pd.DataFrame(
        {PRESSURE_REFERENCE_COLUMN: [9.0e6, 1.0e7, np.inf, 1.1e7, 1.2e7, 1.3e7, 1.4e7]}
    )
    got = pressure_reference_pa([(empty, 0.0), (loaded, 11000.0)])
    # pooled samples 1, 2, 3, 9, 10, 11, 12, 13, 14 (x 1e6): not the median of the medians
    assert got == pytest.approx(1.0e7)
    assert got != pytest.approx(np.median([2.0e6, 1.15e7]))
    assert pressure_reference_pa([(empty, 0.0)]) == pytest.approx(2.0e6)


def test_pressure_reference_reads_the_named_column() -> None:
    table = pd.DataFrame({PRESSURE_REFERENCE_COLUMN: [1.0, 2.0, 3.0], "other_pa": [5.0, 7.0, 9.0]})
    assert pressure_reference_pa([(table, 0.0), (table, 1.0)], column="other_pa") == 7.0


def test_pressure_reference_errors() -> None:
    with pytest.raises(ValueError, match="calibration lifts"):
        pressure_reference_pa([])
    table = pd.DataFrame({"negative_pressure_pa": [1.0e6, 2.0e6]})
    with pytest.raises(ValueError, match=PRESSURE_REFERENCE_COLUMN):
        pressure_reference_pa([(table, 0.0)])
    no_finite = pd.DataFrame({PRESSURE_REFERENCE_COLUMN: [np.nan, np.inf, -np.inf]})
    with pytest.raises(ValueError, match="no positive"):
        pressure_reference_pa([(no_finite, 0.0), (no_finite.iloc[:0], 9000.0)])
    negative = pd.DataFrame({PRESSURE_REFERENCE_COLUMN: [-1.0e5, -2.0e5, 0.0]})
    with pytest.raises(ValueError, match="no positive"):
        pressure_reference_pa([(negative, 0.0), (negative, 9000.0)])


# --------------------------------------------------------------------------- relative


def test_relative_divides_each_sample_by_its_machine_and_leaves_the_rest(
    fleet: SequenceData,
) -> None:
    before = fleet.features.copy()
    out = relative(fleet, SCALES, KG)
    assert np.array_equal(fleet.features, before)  # the input is not modified
    machines = fleet.logs.machine.to_numpy()[fleet.log_pos]
    fs = np.where(machines == "small", 8000.0, 20000.0)
    p_ref = np.where(machines == "small", 4.0e6, 1.5e7)
    x = before.astype(np.float64)
    for j, name in enumerate(NAMES):
        if name in KG:
            expected = x[:, j] / fs
        elif name == PRESSURE_REFERENCE_COLUMN:
            expected = x[:, j] / p_ref
        else:
            expected = x[:, j]
        np.testing.assert_allclose(out.features[:, j], expected, rtol=1e-6, err_msg=name)
    assert out.features.dtype == np.float32
    assert np.array_equal(out.features[:, 0], before[:, 0])  # an angle is an angle everywhere
    assert np.array_equal(out.targets_kg, fleet.targets_kg)  # labels stay in kg
    assert np.array_equal(out.starts, fleet.starts)
    assert np.array_equal(out.log_pos, fleet.log_pos)
    assert out.feature_names == fleet.feature_names
    # both machines in relative units: payload fractions and pressures of the same order
    assert out.features[:, 1].max() <= 0.8 + 1e-6
    assert out.features[:, 2].min() >= 0.3 - 1e-6 and out.features[:, 2].max() <= 2.0 + 1e-6


def test_relative_without_pressure_columns_keeps_the_pressure(fleet: SequenceData) -> None:
    out = relative(fleet, SCALES, [KG[0]], pressure_columns=())
    keep = [j for j, name in enumerate(NAMES) if name != KG[0]]
    assert np.array_equal(out.features[:, keep], fleet.features[:, keep])
    assert not np.allclose(out.features[:, 1], fleet.features[:, 1])


def test_relative_errors_name_what_is_missing(fleet: SequenceData) -> None:
    with pytest.raises(ValueError, match="big"):
        relative(fleet, {"small": SCALES["small"]}, KG)
    with pytest.raises(ValueError, match="no_such_kg"):
        relative(fleet, SCALES, [*KG, "no_such_kg"])
    with pytest.raises(ValueError, match="no_such_pa"):
        relative(fleet, SCALES, KG, pressure_columns=["no_such_pa"])
    wrong = {**SCALES, "big": MachineScale(21000.0, 1.5e7)}
    with pytest.raises(ValueError, match="full scale"):
        relative(fleet, wrong, KG)


# --------------------------------------------------------------------------- RelativeScaler


def test_relative_scaler_is_the_window_scaler_on_relative_data(fleet: SequenceData) -> None:
    scaler = RelativeScaler(SCALES, KG).fit(fleet)
    rel = relative(fleet, SCALES, KG)
    reference = WindowScaler().fit(rel)
    np.testing.assert_array_equal(scaler.inner.center_, reference.center_)
    np.testing.assert_array_equal(scaler.inner.scale_, reference.scale_)
    assert np.array_equal(scaler.relative(fleet).features, rel.features)
    assert np.array_equal(scaler.transform(fleet).features, reference.transform(rel).features)
    # not the plain robust scaler of the kg data: the machines' sizes no longer matter
    plain = WindowScaler().fit(fleet)
    assert not np.allclose(plain.transform(fleet).features, scaler.transform(fleet).features)


def test_relative_scaler_state_dict_round_trip(fleet: SequenceData) -> None:
    scaler = RelativeScaler(SCALES, KG).fit(fleet)
    state = json.loads(json.dumps(scaler.state_dict()))  # JSON-able
    back = RelativeScaler.from_state_dict(state)
    assert back.scales == scaler.scales
    assert back.kg_columns == KG and back.pressure_columns == [PRESSURE_REFERENCE_COLUMN]
    assert np.array_equal(back.transform(fleet).features, scaler.transform(fleet).features)


def test_with_scales_keeps_the_fitted_scaler_and_reads_more_machines(
    fleet: SequenceData,
) -> None:
    scaler = RelativeScaler({"small": SCALES["small"]}, KG)
    scaler.fit(fleet.subset_logs(["small_0000"]))
    with pytest.raises(ValueError, match="big"):
        scaler.transform(fleet)
    wider = scaler.with_scales({"big": SCALES["big"]})
    assert set(wider.scales) == {"small", "big"}
    assert set(scaler.scales) == {"small"}  # the original is not widened
    assert wider.kg_columns == scaler.kg_columns
    assert wider.pressure_columns == scaler.pressure_columns
    np.testing.assert_array_equal(wider.inner.center_, scaler.inner.center_)
    np.testing.assert_array_equal(wider.inner.scale_, scaler.inner.scale_)
    rel = relative(fleet, SCALES, KG)
    assert np.array_equal(wider.transform(fleet).features, scaler.inner.transform(rel).features)
    # a scale given again replaces the old one
    other = MachineScale(8000.0, 8.0e6)
    replaced = wider.with_scales({"small": other})
    assert replaced.scales["small"] == other and replaced.scales["big"] == SCALES["big"]
    # the copy's robust scaler is its own: refitting it leaves the original's as fitted
    before = scaler.inner.center_.copy()
    wider.fit(fleet)
    np.testing.assert_array_equal(scaler.inner.center_, before)


# --------------------------------------------------------------------------- size invariance

_values = hnp.arrays(
    np.float64,
    st.integers(LENGTH, 40),
    elements=st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False),
)


@settings(max_examples=60, deadline=None)
@given(
    unit=_values,
    full_scale_kg=st.floats(1000.0, 60000.0),
    p_ref=st.floats(1.0e5, 3.0e7),
    kg_factor=st.floats(0.01, 100.0),
    pa_factor=st.floats(0.01, 100.0),
)
def test_relative_inputs_do_not_see_the_machine_size(
    unit: np.ndarray,
    full_scale_kg: float,
    p_ref: float,
    kg_factor: float,
    pa_factor: float,
) -> None:
    """A machine ``kg_factor`` times as big, with pressures ``pa_factor`` times as high (its
    calibration lifts' too), gives the very same relative inputs."""
    n = unit.size
    angle = np.linspace(-0.5, 0.3, n)
    features = np.column_stack(
        [angle, unit * full_scale_kg, (1.5 + unit) * p_ref, 0.05 * unit[::-1] * full_scale_kg]
    )
    base = one_machine("m", features, full_scale_kg)
    bigger = features * np.array([1.0, kg_factor, pa_factor, kg_factor])
    scaled = one_machine("m", bigger, full_scale_kg * kg_factor)
    a = relative(base, {"m": MachineScale(full_scale_kg, p_ref)}, KG)
    b = relative(scaled, {"m": MachineScale(full_scale_kg * kg_factor, p_ref * pa_factor)}, KG)
    np.testing.assert_allclose(b.features, a.features, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(a.features[:, 1], unit, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(a.features[:, 2], 1.5 + unit, rtol=1e-5, atol=1e-6)
