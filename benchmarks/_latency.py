"""Per-call latency of a function (e.g. one network inference or one estimator step), for the
benchmarks: wall time of every call with ``time.perf_counter_ns``, after a warm-up."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np


def latency_ms(
    fn: Callable[[Any], object],
    inputs: Sequence[Any],
    warmup: int = 20,
    repeats: int = 200,
) -> dict[str, float | int]:
    """Call ``fn(inputs[i % len(inputs)])`` ``warmup`` times untimed, then ``repeats`` times
    timed one by one; returns ``p50_ms``, ``p99_ms``, ``mean_ms`` and ``n`` (timed calls).

    ``inputs`` is a sequence of single arguments, cycled (pass ``[x]`` to time one input)."""
    if len(inputs) == 0:
        raise ValueError("inputs is empty: pass a sequence of arguments, e.g. [window]")
    if warmup < 0 or repeats < 1:
        raise ValueError(f"warmup must be >= 0 and repeats >= 1, got {warmup}, {repeats}")
    n_inputs = len(inputs)
    for i in range(warmup):
        fn(inputs[i % n_inputs])
    elapsed_ns = np.empty(repeats, dtype=np.int64)
    clock = time.perf_counter_ns
    for i in range(repeats):
        arg = inputs[(warmup + i) % n_inputs]
        start = clock()
        fn(arg)
        elapsed_ns[i] = clock() - start
    ms = elapsed_ns / 1e6
    return {
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "mean_ms": float(ms.mean()),
        "n": int(repeats),
    }
