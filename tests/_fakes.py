"""Test doubles shared by the training and importance tests."""

from __future__ import annotations

import numpy as np
import pandas as pd

FULL_SCALE_KG = {"small": 4000.0, "large": 16000.0}


class FakeSequences:
    """SequenceData stand-in: logs of constant payload, stride-1 windows inside each log."""

    def __init__(self, n_logs: int, samples_per_log: int, length: int, seed: int) -> None:
        rng = np.random.default_rng(seed)
        feats, targets, scale, starts, rows = [], [], [], [], []
        offset = 0
        for log in range(n_logs):
            machine = "small" if log % 2 == 0 else "large"
            fs_kg = FULL_SCALE_KG[machine]
            payload_kg = float(rng.uniform(0.0, 0.9) * fs_kg)
            t = np.arange(samples_per_log)
            f0 = payload_kg / fs_kg + 0.02 * rng.standard_normal(samples_per_log)
            f1 = np.sin(0.3 * t + rng.uniform(0, 6.28))
            f2 = rng.standard_normal(samples_per_log)
            feats.append(np.stack([f0, f1, f2], axis=1))
            targets.append(np.full(samples_per_log, payload_kg))
            scale.append(np.full(samples_per_log, fs_kg))
            starts.append(offset + np.arange(samples_per_log - length + 1))
            rows.append({"log": log, "machine": machine, "payload_kg": payload_kg})
            offset += samples_per_log
        self.features = np.concatenate(feats).astype(np.float32)
        self.targets_kg = np.concatenate(targets)
        self._scale_kg = np.concatenate(scale)
        self.starts = np.concatenate(starts).astype(np.int64)
        self.length = length
        self.feature_names = ["f0_payload", "f1_sine", "f2_noise"]
        self.logs = pd.DataFrame(rows)
        self.requested: list[int] = []  # size of each windows() call

    def __len__(self) -> int:
        return len(self.starts)

    def windows(self, idx: np.ndarray) -> np.ndarray:
        idx = np.asarray(idx)
        self.requested.append(len(idx))
        return self.features[self.starts[idx][:, None] + np.arange(self.length)]

    def window_targets_kg(self, idx: np.ndarray | None = None) -> np.ndarray:
        starts = self.starts if idx is None else self.starts[np.asarray(idx)]
        return self.targets_kg[starts]

    def full_scale_kg(self, idx: np.ndarray | None = None) -> np.ndarray:
        starts = self.starts if idx is None else self.starts[np.asarray(idx)]
        return self._scale_kg[starts]
