"""Which windows carry payload information: the window policy every model is scored under.

The reference policy is the thesis's (3.6.1): windows never cover a boom-lowering run of at
least 1 s (``lib.datasets.build_sequences``). Its discussion (5.5) suggests also leaving out the
boom-angle extremities: with the boom resting on its lower end stop the stop, not the cylinder,
carries the bucket, the head pressure is near zero and a window holds no payload signal, only
what the estimator remembers. Here each window falls in exactly one class:

- ``before_first_weighing``: it ends before its log's first weighable sample (the mechanical
  feature is still at its prior; nothing in the log has weighed the load yet);
- ``resting``: after a weighing, but none of its samples is weighable (end stop, short lowering);
- ``weighable``: at least one of its samples is weighable.

"Weighable" is the mechanical stage's per-sample mask (``lib.mechanics.weighable_mask``: boom
clear of the calibrated lower end stop by the stop margin, not lowering, inputs finite), so the
policy uses the same end stop as the torque balance. Metrics are reported on all windows (the
thesis's reference) and on the weighable ones; the pre-weighing windows apart.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from lib.datasets import SequenceData

CLASSES = ("weighable", "resting", "before_first_weighing")


def sample_mask(data: SequenceData, per_log: Mapping[str, np.ndarray]) -> np.ndarray:
    """``per_log`` (log_id -> one bool per decoded sample) laid out on ``data``'s sample rows.

    Each log's samples must be one contiguous block in log order, as ``build_sequences`` and
    ``subset_logs`` store them (not a jittered copy); a length mismatch is an error.
    """
    out = np.zeros(data.features.shape[0], dtype=bool)
    pos = data.log_pos
    for k, log_id in enumerate(data.logs["log_id"].astype(str)):
        rows = np.flatnonzero(pos == k)
        if rows.size == 0:
            continue
        if rows[-1] - rows[0] + 1 != rows.size:
            raise ValueError(f"log {log_id}: samples not contiguous (jittered data?)")
        if log_id not in per_log:
            raise ValueError(f"no weighable mask for log {log_id}")
        mask = np.asarray(per_log[log_id], dtype=bool)
        if mask.shape != (rows.size,):
            raise ValueError(
                f"log {log_id}: weighable mask has {mask.size} samples, the data {rows.size} "
                "(jittered data hold each sample twice: classify the unjittered windows)"
            )
        out[rows] = mask
    return out


@dataclass(frozen=True)
class WindowClasses:
    """The class (``CLASSES``) of every window of one data set."""

    labels: np.ndarray  # (n_windows,) str, one of CLASSES

    def mask(self, name: str) -> np.ndarray:
        """Bool per window: in class ``name``."""
        if name not in CLASSES:
            raise ValueError(f"unknown window class {name!r}; classes are {CLASSES}")
        return self.labels == name

    def counts(self) -> dict[str, int]:
        """Windows per class (every class listed, zeros included)."""
        return {c: int(np.sum(self.labels == c)) for c in CLASSES}

    def fractions(self) -> dict[str, float]:
        """Share of the windows per class (NaN-free: 0 when there is no window)."""
        n = max(len(self.labels), 1)
        return {c: v / n for c, v in self.counts().items()}


def classify_windows(data: SequenceData, per_log: Mapping[str, np.ndarray]) -> WindowClasses:
    """The class of each window of ``data`` from the per-sample weighable masks ``per_log``."""
    weighable = sample_mask(data, per_log)
    n = weighable.size
    before = np.concatenate([[0], np.cumsum(weighable)])
    starts = data.starts
    ends = starts + data.length
    has_weighable = before[ends] > before[starts]
    # first weighable row of each window's log (n when the log never weighs)
    first = np.full(len(data.logs), n, dtype=np.int64)
    rows = np.flatnonzero(weighable)
    np.minimum.at(first, data.log_pos[rows], rows)
    first_of_window = first[data.log_pos[ends - 1]]
    labels = np.where(
        has_weighable,
        CLASSES[0],
        np.where(ends - 1 < first_of_window, CLASSES[2], CLASSES[1]),
    )
    return WindowClasses(labels.astype(object).astype(str))
