"""Inputs that one network can read on every machine size: kg and Pa made relative per machine.

A general model trained on seven machines and used on an eighth of another size must not see
the size in its inputs' units. The angles, rates and accelerations are the same quantities on
every loader, but the mechanical estimate and its innovation (kg) grow with the machine's full
scale, and the lift cylinders' head pressure (Pa) with its lifting force per cylinder area. So,
before the one robust scaler of the study (``lib.datasets.WindowScaler``, fitted on the pooled
training windows) sees them:

    kg column   ->  value / full-scale load of the sample's machine          (fraction of FS)
    Pa column   ->  value / p_ref of the sample's machine                    (dimensionless)

``p_ref`` is the median head pressure over the machine's two calibration lifts (empty and near
rated, thesis 3.1.2): what a user fitting a new machine has anyway, and what the mechanical
model's calibration already needs, so no other machine's data and no test log enters it. The
training targets are normalized by each machine's full scale in ``lib.training`` already.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pandas as pd

from lib.datasets import FULL_SCALE_COLUMN, SequenceData, WindowScaler

PRESSURE_REFERENCE_COLUMN = "positive_pressure_pa"  # head-side pressure of the lift cylinders


@dataclass(frozen=True)
class MachineScale:
    """A machine's two size references: its full-scale load and its reference head pressure."""

    full_scale_kg: float
    pressure_ref_pa: float

    def __post_init__(self) -> None:
        for name in ("full_scale_kg", "pressure_ref_pa"):
            value = float(getattr(self, name))
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"MachineScale.{name} must be finite and positive, got {value}")


def pressure_reference_pa(
    lifts: Sequence[tuple[pd.DataFrame, float]], column: str = PRESSURE_REFERENCE_COLUMN
) -> float:
    """Median of ``column`` over the finite samples of the calibration lifts ``(table, kg)``
    (``lib.mechanics.calibration_lifts``): the machine's pressure scale."""
    if len(lifts) < 1:
        raise ValueError("pressure_reference_pa needs the machine's calibration lifts")
    values = []
    for table, _payload in lifts:
        if column not in table.columns:
            raise ValueError(f"calibration lift table lacks column {column!r}")
        x = table[column].to_numpy(np.float64)
        values.append(x[np.isfinite(x)])
    pooled = np.concatenate(values)
    if pooled.size == 0 or not np.median(pooled) > 0:
        raise ValueError(f"the calibration lifts hold no positive {column!r}: cannot scale by it")
    return float(np.median(pooled))


def relative(
    data: SequenceData,
    scales: Mapping[str, MachineScale],
    kg_columns: Sequence[str],
    pressure_columns: Sequence[str] = (PRESSURE_REFERENCE_COLUMN,),
) -> SequenceData:
    """``data`` with each of ``kg_columns`` divided by its sample's machine full scale and each
    of ``pressure_columns`` by its machine's ``pressure_ref_pa``; labels untouched. A column
    named but absent, or a machine without a scale, is an error naming it."""
    names = list(data.feature_names)
    absent = [c for c in (*kg_columns, *pressure_columns) if c not in names]
    if absent:
        raise ValueError(f"relative: column(s) {absent} not in the data {names}")
    machines = data.logs["machine"].astype(str).to_numpy()
    unknown = sorted(set(machines) - set(scales))
    if unknown:
        raise ValueError(f"relative: no MachineScale for machine(s) {unknown}")
    fs_log = np.array([scales[m].full_scale_kg for m in machines], dtype=np.float64)
    fs_index = data.logs[FULL_SCALE_COLUMN].to_numpy(np.float64)
    if not np.allclose(fs_log, fs_index, rtol=1e-9):
        raise ValueError("relative: a MachineScale's full scale differs from the index's")
    p_log = np.array([scales[m].pressure_ref_pa for m in machines], dtype=np.float64)
    out = data.features.astype(np.float64, copy=True)
    for column in kg_columns:
        j = names.index(column)
        out[:, j] /= fs_log[data.log_pos]
    for column in pressure_columns:
        j = names.index(column)
        out[:, j] /= p_log[data.log_pos]
    return replace(data, features=out.astype(np.float32))


class RelativeScaler:
    """``relative`` then one ``WindowScaler``: the study's single scaler policy. Fitted once on
    the general model's pooled training windows and kept by every model adapted from it; a
    from-scratch model fits its own the same way on its own training windows."""

    def __init__(
        self,
        scales: Mapping[str, MachineScale],
        kg_columns: Sequence[str],
        pressure_columns: Sequence[str] = (PRESSURE_REFERENCE_COLUMN,),
    ) -> None:
        self.scales = dict(scales)
        self.kg_columns = list(kg_columns)
        self.pressure_columns = list(pressure_columns)
        self.inner = WindowScaler()

    def relative(self, data: SequenceData) -> SequenceData:
        """The data in relative units (before the robust scaling)."""
        return relative(data, self.scales, self.kg_columns, self.pressure_columns)

    def fit(self, data: SequenceData) -> RelativeScaler:
        """Fit the robust scaler on ``data``'s windows in relative units."""
        self.inner.fit(self.relative(data))
        return self

    def transform(self, data: SequenceData) -> SequenceData:
        """Relative units, then robust-scaled (the network's input)."""
        return self.inner.transform(self.relative(data))

    def with_scales(self, scales: Mapping[str, MachineScale]) -> RelativeScaler:
        """A copy of this fitted scaler reading more machines (e.g. the target's scale added)."""
        out = RelativeScaler({**self.scales, **scales}, self.kg_columns, self.pressure_columns)
        out.inner = copy.deepcopy(self.inner)  # fitting the copy never refits this one
        return out

    def state_dict(self) -> dict[str, Any]:
        """JSON-able state: the machines' scales, the columns and the robust scaler's state."""
        return {
            "scales": {
                m: {"full_scale_kg": s.full_scale_kg, "pressure_ref_pa": s.pressure_ref_pa}
                for m, s in self.scales.items()
            },
            "kg_columns": self.kg_columns,
            "pressure_columns": self.pressure_columns,
            "inner": self.inner.state_dict(),
        }

    @classmethod
    def from_state_dict(cls, state: Mapping[str, Any]) -> RelativeScaler:
        """A fitted scaler from ``state_dict()`` output."""
        scales = {m: MachineScale(**dict(s)) for m, s in dict(state["scales"]).items()}
        out = cls(scales, state["kg_columns"], state["pressure_columns"])
        out.inner = WindowScaler.from_state_dict(state["inner"])
        return out
