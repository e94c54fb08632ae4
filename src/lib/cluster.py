"""Where the per-log and per-session tasks run: in this process, or on a Dask cluster.

What: ``ClusterConfig`` (the ``cluster`` section of ``params.yaml``) and ``run_tasks``, which
maps one function over independent tasks (a batch of simulated sessions, one log to decode)
and returns the results in task order, whatever order the workers finish them in.

Why Dask distributed (and not a home-made process pool, nor Ray): the stages are
embarrassingly parallel file-to-file tasks over numpy/pandas code, which is what Dask's
futures API schedules with the least machinery; it is part of the PyData stack the project
already stands on (pandas, pyarrow), its ``LocalCluster`` gives a laptop the same code path as a
cluster, and a cluster is one address away (``dask scheduler`` / ``dask worker`` on each node,
or dask-jobqueue / dask-kubernetes). Ray would bring its own object store and a larger runtime
for no gain here: tasks exchange file paths and small manifest rows, not large objects.

Layout: ``workers: 1`` and no ``scheduler``: every task runs here, in order (the reference the
cluster path is tested against, byte for byte). ``workers: N``: a local cluster of N worker
processes, one thread each (the simulator and decoder are single-threaded numpy/numba code).
``scheduler: tcp://host:8786``: the tasks go to that running cluster instead; its workers
must have this project installed (same ``environment.lock``) and see the same paths
(a shared file system), because tasks read and write files where the stage says.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True)
class ClusterConfig:
    """The ``cluster`` section of ``params.yaml``: local worker count or a scheduler address."""

    workers: int = 1
    scheduler: str | None = None

    def __post_init__(self) -> None:
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise ValueError(f"cluster.workers must be an integer >= 1, got {self.workers!r}")
        if self.scheduler is not None and (
            not isinstance(self.scheduler, str) or "://" not in self.scheduler
        ):
            raise ValueError(
                "cluster.scheduler must be null or a Dask scheduler address such as "
                f"'tcp://10.0.0.5:8786', got {self.scheduler!r}"
            )

    @classmethod
    def from_params(cls, section: Mapping[str, Any] | None) -> ClusterConfig:
        """From the params section (unknown keys refused, so a typo is not silently ignored)."""
        section = dict(section or {})
        unknown = sorted(set(section) - {"workers", "scheduler"})
        if unknown:
            raise ValueError(f"unknown cluster parameter(s) {unknown}; known: workers, scheduler")
        return cls(**section)

    @property
    def in_process(self) -> bool:
        """True when no cluster is used: one local worker and no scheduler address."""
        return self.workers == 1 and self.scheduler is None

    def describe(self) -> str:
        """One line for a reader: where the tasks run."""
        if self.scheduler:
            return f"Dask cluster at {self.scheduler}"
        if self.in_process:
            return "this process (1 worker)"
        return f"local Dask cluster, {self.workers} worker processes"


@contextmanager
def dask_client(config: ClusterConfig) -> Iterator[Any]:
    """A ``distributed.Client`` for ``config`` (a local cluster started and stopped here, or the
    scheduler at ``config.scheduler``); ``None`` when the tasks run in this process."""
    if config.in_process:
        yield None
        return
    from distributed import Client

    if config.scheduler:
        client = Client(config.scheduler)
        try:
            yield client
        finally:
            client.close()
        return
    import dask

    # Dask's nanny sets MALLOC_TRIM_THRESHOLD_ for its workers, which turns off glibc's adaptive
    # mmap threshold: every large numpy temporary is then mmap'd and page-faulted afresh
    # (measured: 29x the page faults, 4.5x the system time, the two workers no faster than one).
    with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
        cluster = _local_cluster(config.workers)
    client = Client(cluster)
    try:
        yield client
    finally:
        client.retire_workers(close_workers=True)  # workers first: no heartbeat to a closed
        client.close()  # scheduler (a spurious error in the log)
        cluster.close()


def _local_cluster(workers: int):  # -> distributed.LocalCluster
    from distributed import LocalCluster

    return LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",  # a free port: no clash with another cluster
        silence_logs=logging.WARNING,
    )


def run_tasks(
    func: Callable[..., R],
    tasks: Sequence[T],
    config: ClusterConfig,
    progress: Callable[[int, int, float], None] | None = None,
    client: Any = None,
    common: Any = None,
) -> list[R]:
    """``[func(t) for t in tasks]`` (``func(t, common)`` when ``common`` is given), run where
    ``config`` says; results in task order.

    ``common``: what every task shares (settings, a lookup table); on a cluster it is sent to
    each worker once, not once per task. ``progress(done, total, elapsed_s)`` is called as
    tasks finish. A failing task raises its own exception here (the remote traceback
    included), after the others are cancelled. ``client``: an open ``distributed.Client`` to
    reuse (else one is opened for this call).
    """
    started = time.perf_counter()
    total = len(tasks)
    extra = () if common is None else (common,)
    if config.in_process and client is None:
        results = []
        for done, task in enumerate(tasks, start=1):
            results.append(func(task, *extra))
            if progress:
                progress(done, total, time.perf_counter() - started)
        return results
    if client is None:
        with dask_client(config) as opened:
            return run_tasks(func, tasks, config, progress, opened, common)
    from distributed import as_completed

    shared = () if common is None else (client.scatter(common, broadcast=True, hash=False),)
    futures = client.map(func, list(tasks), *[[s] * total for s in shared], pure=False)
    position = {future.key: k for k, future in enumerate(futures)}
    results: list[Any] = [None] * total
    try:
        for done, future in enumerate(as_completed(futures), start=1):
            results[position[future.key]] = future.result()
            if progress:
                progress(done, total, time.perf_counter() - started)
    except BaseException:
        client.cancel(futures)
        raise
    return results
