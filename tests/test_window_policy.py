"""Window policy (lib.window_policy): per-sample weighable masks -> one class per window."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lib import datasets
from lib.datasets import SequenceData
from lib.window_policy import CLASSES, WindowClasses, classify_windows, sample_mask

W, R, B = "weighable", "resting", "before_first_weighing"


def make_data(log_lengths, local_starts, length, log_ids=None) -> SequenceData:
    """SequenceData of logs of the given lengths (feature = row) and per-log window starts."""
    n_logs = len(log_lengths)
    log_ids = log_ids or [f"L{k}" for k in range(n_logs)]
    pos, starts = [], []
    offset = 0
    for k, (n, local) in enumerate(zip(log_lengths, local_starts, strict=True)):
        pos.append(np.full(n, k, dtype=np.int32))
        starts.append(offset + np.asarray(local, dtype=np.int64))
        offset += n
    logs = pd.DataFrame(
        {
            "log_id": log_ids,
            "machine": "M1",
            "weighbridge_payload_kg": 1000.0,
            "calibration": False,
            "full_scale_load_kg": 10_000.0,
            "scenario": "stationary",
        }
    )
    return SequenceData(
        features=np.arange(offset, dtype=np.float32)[:, None],
        targets_kg=np.full(offset, 1000.0, dtype=np.float32),
        log_pos=np.concatenate(pos),
        starts=np.concatenate(starts).astype(np.int64),
        length=length,
        feature_names=["row"],
        logs=logs,
    )


def two_logs():
    """L0: 12 samples, weighable at rows 4 and 5, every start; L1: 8 samples, never weighable."""
    data = make_data([12, 8], [np.arange(10), [0, 1, 3, 5]], length=3)
    mask0 = np.zeros(12, dtype=bool)
    mask0[[4, 5]] = True
    per_log = {"L0": mask0, "L1": np.zeros(8, dtype=bool)}
    return data, per_log


def test_classify_two_logs_by_hand():
    data, per_log = two_logs()
    classes = classify_windows(data, per_log)
    # L0 windows cover s..s+2: s=0,1 end before row 4; s=2..5 cover row 4 or 5; s=6..9 after
    expected = [B, B, W, W, W, W, R, R, R, R] + [B, B, B, B]
    assert list(classes.labels) == expected


def test_log_that_never_weighs_is_all_before_first_weighing():
    data, per_log = two_logs()
    labels = classify_windows(data, per_log).labels
    in_l1 = data.window_log_pos() == 1
    assert in_l1.sum() == 4
    assert set(labels[in_l1]) == {B}


def test_weighable_at_a_window_end_and_start():
    # one log of 6 samples, window length 2, weighable only at row 3
    data = make_data([6], [np.arange(5)], length=2)
    mask = np.array([0, 0, 0, 1, 0, 0], dtype=bool)
    labels = classify_windows(data, {"L0": mask}).labels
    # windows [0,1] [1,2] [2,3] [3,4] [4,5]
    assert list(labels) == [B, B, W, W, R]


def test_counts_and_fractions():
    data, per_log = two_logs()
    classes = classify_windows(data, per_log)
    assert classes.counts() == {W: 4, R: 4, B: 6}
    assert list(classes.counts()) == list(CLASSES)
    fractions = classes.fractions()
    assert fractions == pytest.approx({W: 4 / 14, R: 4 / 14, B: 6 / 14})
    assert sum(fractions.values()) == pytest.approx(1.0)


def test_counts_list_empty_classes_and_no_windows():
    only = WindowClasses(np.array([W, W, B]))
    assert only.counts() == {W: 2, R: 0, B: 1}
    empty = WindowClasses(np.array([], dtype=str))
    assert empty.counts() == {W: 0, R: 0, B: 0}
    assert empty.fractions() == {W: 0.0, R: 0.0, B: 0.0}


def test_mask_per_class_and_unknown_class():
    classes = WindowClasses(np.array([W, R, B, W]))
    np.testing.assert_array_equal(classes.mask(W), [True, False, False, True])
    np.testing.assert_array_equal(classes.mask(R), [False, True, False, False])
    np.testing.assert_array_equal(classes.mask(B), [False, False, True, False])
    with pytest.raises(ValueError, match="unknown window class 'lowering'"):
        classes.mask("lowering")


# --------------------------------------------------------------------------- sample_mask


def test_sample_mask_lays_logs_end_to_end():
    data, per_log = two_logs()
    out = sample_mask(data, per_log)
    assert out.dtype == bool
    np.testing.assert_array_equal(out, np.concatenate([per_log["L0"], per_log["L1"]]))


def test_sample_mask_accepts_0_1_and_ignores_extra_logs():
    data, per_log = two_logs()
    as_ints = {k: v.astype(int) for k, v in per_log.items()}
    as_ints["unrelated"] = np.ones(3, dtype=int)
    np.testing.assert_array_equal(sample_mask(data, as_ints), sample_mask(data, per_log))


def test_sample_mask_on_subset_of_logs():
    data, per_log = two_logs()
    sub = data.subset_logs(["L1"])
    np.testing.assert_array_equal(sample_mask(sub, per_log), np.zeros(8, dtype=bool))
    assert set(classify_windows(sub, per_log).labels) == {B}


def test_sample_mask_missing_log():
    data, per_log = two_logs()
    del per_log["L1"]
    with pytest.raises(ValueError, match="no weighable mask for log L1"):
        sample_mask(data, per_log)


def test_sample_mask_wrong_length():
    data, per_log = two_logs()
    per_log["L0"] = per_log["L0"][:-1]
    with pytest.raises(ValueError, match="log L0: weighable mask has 11 samples, the data 12"):
        sample_mask(data, per_log)


def test_sample_mask_rejects_jittered_data():
    data, per_log = two_logs()
    jittered = datasets.jitter(data, noise_std=0.1, label_noise_kg=1.0, seed=0)
    with pytest.raises(ValueError, match="not contiguous"):
        sample_mask(jittered, per_log)
    with pytest.raises(ValueError, match="not contiguous"):
        classify_windows(jittered, per_log)


# --------------------------------------------------------------------------- property


@st.composite
def masked_data(draw):
    length = draw(st.integers(1, 5))
    n_logs = draw(st.integers(1, 4))
    lengths, local_starts, masks = [], [], {}
    for k in range(n_logs):
        n = draw(st.integers(0, 25))
        lengths.append(n)
        possible = list(range(max(n - length + 1, 0)))
        chosen = draw(st.lists(st.sampled_from(possible), unique=True) if possible else st.just([]))
        local_starts.append(sorted(chosen))
        masks[f"L{k}"] = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)), bool)
    return make_data(lengths, local_starts, length), masks


@settings(max_examples=150, deadline=None)
@given(masked_data())
def test_classes_partition_and_follow_their_definitions(case):
    data, masks = case
    classes = classify_windows(data, masks)
    labels = classes.labels
    assert labels.shape == (len(data),)
    assert set(labels) <= set(CLASSES)
    in_class = np.stack([classes.mask(c) for c in CLASSES])
    np.testing.assert_array_equal(in_class.sum(axis=0), 1)  # exactly one class each
    assert sum(classes.counts().values()) == len(data)
    # brute force, in each log's own rows
    first_row = np.array([0, *np.cumsum([m.size for m in masks.values()])])
    log_ids = list(data.logs["log_id"])
    for label, start, k in zip(labels, data.starts, data.window_log_pos(), strict=True):
        mask = masks[log_ids[k]]
        local = int(start - first_row[k])
        window = mask[local : local + data.length]
        weighable_rows = np.flatnonzero(mask)
        if label == W:
            assert window.any()
        elif label == B:
            assert not window.any()
            last = local + data.length - 1
            assert weighable_rows.size == 0 or last < weighable_rows[0]
        else:
            assert not window.any()
            assert weighable_rows.size > 0 and weighable_rows[0] < local
