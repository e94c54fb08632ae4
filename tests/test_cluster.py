"""lib.cluster: the config's checks, task order, errors, and decode on a local two-worker Dask
cluster giving the same bytes as the single-process path."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from _mapping import params_signal_mapping

from lib import cluster
from lib import decode as dec
from lib.sim import sessions


def _square(x: int) -> int:
    return x * x


def _fail_on_three(x: int) -> int:
    if x == 3:
        raise RuntimeError("task 3 failed")
    return x


def _digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def test_config_refuses_bad_values_and_unknown_keys() -> None:
    with pytest.raises(ValueError, match="workers"):
        cluster.ClusterConfig(workers=0)
    with pytest.raises(ValueError, match="workers"):
        cluster.ClusterConfig(workers=True)
    with pytest.raises(ValueError, match="scheduler"):
        cluster.ClusterConfig(scheduler="localhost")  # no protocol: not an address
    with pytest.raises(ValueError, match="unknown cluster parameter"):
        cluster.ClusterConfig.from_params({"workers": 2, "worker": 3})
    config = cluster.ClusterConfig.from_params({"workers": 2, "scheduler": "tcp://host:8786"})
    assert not config.in_process and "tcp://host:8786" in config.describe()
    assert cluster.ClusterConfig.from_params(None).in_process


def test_in_process_runs_in_order_and_reports_progress() -> None:
    seen: list[tuple[int, int]] = []
    out = cluster.run_tasks(
        _square, [3, 1, 2], cluster.ClusterConfig(), lambda d, t, _s: seen.append((d, t))
    )
    assert out == [9, 1, 4]
    assert seen == [(1, 3), (2, 3), (3, 3)]


def test_in_process_error_is_the_task_error() -> None:
    with pytest.raises(RuntimeError, match="task 3 failed"):
        cluster.run_tasks(_fail_on_three, [1, 2, 3], cluster.ClusterConfig())


@pytest.fixture(scope="module")
def two_workers():
    """One local two-worker cluster for the module's tests (starting one costs seconds)."""
    config = cluster.ClusterConfig(workers=2)
    with cluster.dask_client(config) as client:
        yield config, client


def test_cluster_results_in_task_order_and_errors_propagate(two_workers) -> None:
    config, client = two_workers
    tasks = list(range(20))
    assert cluster.run_tasks(_square, tasks, config, client=client) == [t * t for t in tasks]
    with pytest.raises(RuntimeError, match="task 3 failed"):
        cluster.run_tasks(_fail_on_three, [1, 2, 3, 4], config, client=client)


def test_decode_on_two_local_workers_equals_single_process(tmp_path: Path) -> None:
    """The issue's test: decode on a local two-worker cluster, outputs byte for byte equal."""
    raw = tmp_path / "raw"
    config = sessions.FleetConfig.from_params(
        {
            "machines": ["L60H", "L120H"],
            "hours_per_machine": 0.004,
            "session_s": [30.0, 40.0],
            "n_payloads": 2,
            "include_fig34": False,
        }
    )
    sessions.generate(config, 4, raw, tmp_path / "truth", progress=None)
    specs = dec.mapping_from_params(params_signal_mapping())
    one, two = tmp_path / "one", tmp_path / "two"
    index_1, bad_1 = dec.decode_dataset(raw, one, specs, progress=None)
    index_2, bad_2 = dec.decode_dataset(
        raw, two, specs, progress=None, cluster_config=cluster.ClusterConfig(workers=2)
    )
    assert len(index_1) >= 4
    assert _digest(one) == _digest(two)
    assert index_1.equals(index_2) and bad_1.equals(bad_2)


def test_scheduler_address_sends_tasks_to_that_cluster(two_workers) -> None:
    """``cluster.scheduler``: the tasks go to a running cluster (here the module's local one,
    reached by its address as a remote one would be)."""
    _, client = two_workers
    remote = cluster.ClusterConfig(scheduler=client.scheduler.address)
    assert cluster.run_tasks(_square, [4, 5], remote) == [16, 25]
