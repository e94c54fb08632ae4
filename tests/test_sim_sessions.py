"""Fleet generation: config checks, determinism to the byte, parallel = serial, outputs."""

from __future__ import annotations

import hashlib
from pathlib import Path

import can
import pandas as pd
import pytest

from lib.sim import sessions

TINY = {
    "machines": ["L60H"],
    "hours_per_machine": 0.001,
    "session_s": [30.0, 40.0],
    "n_payloads": 2,
    "include_fig34": False,
    "workers": 1,
    "batch_size": 4,
}


def _digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def generated(tmp_path_factory) -> tuple[Path, sessions.GenerationReport]:
    root = tmp_path_factory.mktemp("fleet")
    config = sessions.FleetConfig.from_params(TINY)
    report = sessions.generate(config, 5, root / "raw", root / "truth", progress=None)
    return root, report


def test_config_errors_name_the_parameter() -> None:
    with pytest.raises(ValueError, match="L99X"):
        sessions.FleetConfig.from_params({**TINY, "machines": ["L99X"]})
    with pytest.raises(ValueError, match="log_suffix"):
        sessions.FleetConfig.from_params({**TINY, "log_suffix": ".csv"})
    with pytest.raises(ValueError, match="hours_overrides"):
        sessions.FleetConfig.from_params({**TINY, "hours_overrides": {"L120H": 1.0}})
    with pytest.raises(ValueError, match="typo"):
        sessions.FleetConfig.from_params({**TINY, "typo": 1})
    with pytest.raises(ValueError, match="workers"):
        sessions.FleetConfig.from_params({**TINY, "workers": 0})


def test_outputs_are_complete_and_consistent(generated) -> None:
    root, report = generated
    manifest = pd.read_csv(root / "raw" / "manifest.csv")
    assert list(manifest.columns) == sessions.MANIFEST_COLUMNS
    assert manifest.calibration.sum() == 2  # empty + near rated, as thesis 3.1.2
    assert (root / "raw" / "fleet.dbc").is_file()
    assert pd.read_csv(root / "raw" / "machines.csv").machine.tolist() == ["L60H"]
    for row in manifest.itertuples():
        log = root / "raw" / row.file
        assert log.is_file() and (root / "truth" / f"{row.log_id}.parquet").is_file()
        frames = list(can.LogReader(str(log)))
        assert len(frames) == row.n_frames
        assert all(frames[i].timestamp <= frames[i + 1].timestamp for i in range(len(frames) - 1))
        assert frames[0].timestamp >= row.start_epoch_s
    assert not any("truth" in p.name for p in (root / "raw").rglob("*"))
    assert report.simulated_s == pytest.approx(manifest.duration_s.sum())
    assert report.realtime_factor > 0


def test_same_seed_same_bytes_and_parallel_equals_serial(generated, tmp_path) -> None:
    root, _ = generated
    config = sessions.FleetConfig.from_params({**TINY, "workers": 2, "batch_size": 1})
    sessions.generate(config, 5, tmp_path / "raw", tmp_path / "truth", progress=None)
    assert _digest(tmp_path / "raw") == _digest(root / "raw")
    assert _digest(tmp_path / "truth") == _digest(root / "truth")


def test_rerun_removes_stale_logs(generated, tmp_path) -> None:
    raw, truth = tmp_path / "raw", tmp_path / "truth"
    (raw / "logs").mkdir(parents=True)
    (raw / "logs" / "OLD_0001.log").write_text("stale\n")
    config = sessions.FleetConfig.from_params(TINY)
    sessions.generate(config, 6, raw, truth, progress=None)
    assert not (raw / "logs" / "OLD_0001.log").exists()


def test_start_epochs_increase_without_overlap() -> None:
    config = sessions.FleetConfig.from_params({**TINY, "machines": ["L60H", "L90H"]})
    plans = sessions.plan_sessions(config, 3)
    starts = sessions.start_epochs_s(plans)
    ordered = [starts[p.log_id] for p in plans]
    ends = [starts[p.log_id] + p.inputs.duration_s for p in plans]
    assert all(e <= s for e, s in zip(ends[:-1], ordered[1:], strict=True))


def test_batches_cover_every_session_once_within_the_size_limit() -> None:
    config = sessions.FleetConfig.from_params(
        {**TINY, "machines": ["L60H", "L120H"], "hours_per_machine": 0.05}
    )
    plans = sessions.plan_sessions(config, 3)
    for batch_size, workers in [(64, 2), (2, 2), (3, 1), (1, 4)]:
        groups = sessions.batches(plans, batch_size, workers)
        ids = sorted(p.log_id for g in groups for p in g)
        assert ids == sorted(p.log_id for p in plans)
        assert max(len(g) for g in groups) <= max(batch_size, -(-len(plans) // workers))
        assert len(groups) >= min(workers, len(plans))
