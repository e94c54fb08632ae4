"""What a network learns: the payload itself, or its residual over the mechanical estimate.

``absolute`` is the thesis's target (the weighbridge payload). ``residual`` asks the network
only for the correction to the mechanical model's filtered estimate (stage 04, an input feature):
``payload - mechanical``, added back at prediction. The physics then carries the bulk of the
answer and the network the part the torque balance misses (inertia, friction, the end stop). A
window's error is the same under both targets, so a validation MAE can choose between them.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from lib.datasets import SequenceData
from lib.mechanics import FEATURE_NAME
from lib.models import RegressorConfig

TARGETS = ("absolute", "residual")


def check_target(target: str, data: SequenceData) -> None:
    """A clear error for an unknown target, or a residual without the mechanical feature."""
    if target not in TARGETS:
        raise ValueError(f"unknown target {target!r}; targets are {TARGETS}")
    if target == "residual" and FEATURE_NAME not in data.feature_names:
        raise ValueError(f"the residual target needs the {FEATURE_NAME!r} feature")


def model_config(config: RegressorConfig, target: str) -> RegressorConfig:
    """``config`` with the output the target needs: softplus for the payload (never negative),
    linear for the signed residual (a softplus there cannot correct an overestimate)."""
    if target not in TARGETS:
        raise ValueError(f"unknown target {target!r}; targets are {TARGETS}")
    return replace(config, output="softplus" if target == "absolute" else "linear")


def offset_kg(data: SequenceData, target: str) -> np.ndarray:
    """Per window, what the target leaves out: 0 for ``absolute``, the mechanical estimate at the
    window's last sample for ``residual`` (``data`` unscaled)."""
    check_target(target, data)
    if target == "absolute":
        return np.zeros(len(data))
    column = data.feature_names.index(FEATURE_NAME)
    return data.features[data.starts + data.length - 1, column].astype(np.float64)


def as_target(data: SequenceData, target: str) -> SequenceData:
    """``data`` (unscaled) with its per-sample labels turned into ``target``: unchanged for
    ``absolute``, ``payload - mechanical estimate`` of each sample for ``residual`` (a window's
    label is its last sample's, so it becomes the window's residual)."""
    check_target(target, data)
    if target == "absolute":
        return data
    column = data.feature_names.index(FEATURE_NAME)
    residual = data.targets_kg.astype(np.float64) - data.features[:, column]
    return replace(data, targets_kg=residual.astype(np.float32))
