"""Fleet generation: config checks, determinism to the byte, parallel = serial, outputs."""

from __future__ import annotations

import hashlib
from pathlib import Path

import can
import numpy as np
import pandas as pd
import pytest
import yaml

from lib import cluster
from lib.sim import fleet, planning, sessions

TINY = {
    "machines": ["L60H"],
    "hours_per_machine": 0.001,
    "session_s": [30.0, 40.0],
    "n_payloads": 2,
    "include_fig34": False,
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
    with pytest.raises(ValueError, match="batch_size"):
        sessions.FleetConfig.from_params({**TINY, "batch_size": 0})
    with pytest.raises(ValueError, match="unknown simulate parameters.*cluster.workers"):
        sessions.FleetConfig.from_params({**TINY, "workers": 2})  # the cluster section's now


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
    """A local two-worker Dask cluster, other batches: the same files as one process."""
    root, _ = generated
    config = sessions.FleetConfig.from_params({**TINY, "batch_size": 1})
    two = cluster.ClusterConfig(workers=2)
    sessions.generate(config, 5, tmp_path / "raw", tmp_path / "truth", None, two)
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


def test_parameter_names_are_the_simulate_section() -> None:
    """The stage notebook builds its config from its parameters of these names."""
    with (Path(__file__).resolve().parents[1] / "params.yaml").open() as handle:
        section = yaml.safe_load(handle)["simulate"]
    assert set(sessions.FleetConfig.parameter_names()) == set(section)
    assert sessions.FleetConfig.from_params(section).machines == tuple(section["machines"])


def test_sessions_per_machine_and_regular_payloads() -> None:
    manifest = pd.DataFrame(
        {
            "log_id": ["L60H_0000", "L60H_0001", "L60H_0002", "L60H_0003", "L90H_0000"],
            "machine": ["L60H", "L60H", "L60H", "L60H", "L90H"],
            "scenario": ["calibration", "driving", "driving", "incline", "calibration"],
            "calibration": [True, False, False, False, True],
            "weighbridge_payload_kg": [0.0, 1000.0, 1000.0, 1500.0, 0.0],
            "true_payload_kg": [0.0, 1005.0, 1005.0, 1490.0, 0.0],
            "duration_s": [36.0, 90.0, 90.0, 144.0, 36.0],
        }
    )
    table = sessions.sessions_per_machine(manifest, ["L90H", "L60H"])
    assert table.index.tolist() == ["L90H", "L60H"]
    assert table.loc["L60H", ["calibration", "driving", "incline"]].tolist() == [1, 2, 1]
    assert table.loc["L60H", "hours"] == pytest.approx(360.0 / 3600)
    assert table.loc["L60H", "distinct payloads"] == 2
    payloads = sessions.regular_payloads(manifest)
    assert payloads.log_id.tolist() == ["L60H_0001", "L60H_0002", "L60H_0003"]
    full_scale_kg = fleet.get_machine("L60H").full_scale_load_kg
    expected = 100 * 1490.0 / full_scale_kg
    assert payloads[sessions.PAYLOAD_PCT_COLUMN].iloc[-1] == pytest.approx(expected)


def test_stage_summaries_of_a_generation(generated) -> None:
    root, report = generated
    manifest = report.manifest
    shown = sessions.example_sessions(manifest, root / "truth", machine="L60H")
    assert [title.split("\n")[0] for title in shown] == sorted(manifest.scenario.unique())
    assert all({"t_s", "boom_angle_rad"} <= set(t.columns) for t in shown.values())
    assert not sessions.example_sessions(manifest, root / "truth", machine="L350H")
    assert f"{len(manifest)} logs" in report.summary()
    metrics = report.metrics(["L60H"])
    assert metrics["machines"] == {"L60H": len(manifest)} and metrics["logs"] == len(manifest)
    assert metrics["frames"] == int(manifest.n_frames.sum())
    assert metrics["hours"] == pytest.approx(report.simulated_s / 3600)


def test_lazy_plans_materialize_to_the_eager_plans() -> None:
    """A cluster task gets a recipe, not arrays: rebuilt, it is the planner's session exactly
    (inputs, tags, extras), and its length is known before it is built."""
    config = sessions.FleetConfig.from_params(
        {**TINY, "machines": ["L60H", "L120H"], "hours_per_machine": 0.1, "include_fig34": True}
    )
    eager = sessions.plan_sessions(config, 11)
    lazy = sessions.plan_sessions(config, 11, lazy=True)
    assert [p.log_id for p in lazy] == [p.log_id for p in eager]
    assert any(p.inputs is None for p in lazy)
    for e, plan in zip(eager, lazy, strict=True):
        assert plan.n_steps == e.inputs.n_steps and plan.duration_s == e.inputs.duration_s
        built = planning.materialize(plan)
        assert (built.tags, built.seed, built.weighbridge_payload_kg) == (
            e.tags,
            e.seed,
            e.weighbridge_payload_kg,
        )
        assert built.extra.keys() == e.extra.keys()
        for name, value in vars(e.inputs).items():
            np.testing.assert_array_equal(getattr(built.inputs, name), value, err_msg=name)


def test_the_schedule_is_written_beside_the_truth(generated) -> None:
    """Every session's lift plan, one row per operator segment, in session time."""
    root, report = generated
    schedule = pd.read_csv(root / "truth" / sessions.SCHEDULE_NAME)
    assert list(schedule.columns) == sessions.SCHEDULE_COLUMNS
    manifest = report.manifest.set_index("log_id")
    assert sorted(schedule.log_id.unique()) == sorted(manifest.index)
    for log_id, segs in schedule.groupby("log_id"):
        assert segs.segment.tolist() == list(range(len(segs)))
        assert segs.start_s.iloc[0] == 0.0 and segs.kind.iloc[0] == "rest"
        np.testing.assert_allclose(segs.start_s.iloc[1:], segs.end_s.iloc[:-1])
        assert segs.end_s.iloc[-1] == pytest.approx(manifest.loc[log_id, "duration_s"], abs=0.01)
        assert set(segs.kind) <= {"rest", "raise", "hold", "lower", "correction"}
    planned = sessions.planned_lifts(schedule)
    assert (planned.start_s < planned.end_s).all()
    calibration = manifest.index[manifest.calibration]
    # a calibration lift pauses on the stop: two weighing intervals of one plan lift
    assert (planned[planned.log_id.isin(calibration)].groupby("log_id").size() == 2).all()


def test_planned_lifts_end_where_the_boom_goes_back_to_its_base() -> None:
    def seg(kind, lift, start, end, f0, f1):
        return {
            "log_id": "X",
            "segment": 0,
            "kind": kind,
            "lift": lift,
            "start_s": start,
            "end_s": end,
            "level": 0.0,
            "engine_rpm": 800.0,
            "boom_fraction_start": f0,
            "boom_fraction_end": f1,
            "boom_angle_end_rad": 0.0,
            "closed_loop": True,
        }

    base = 0.15  # a carry height
    rows = [
        seg("rest", -1, 0.0, 3.0, base, base),
        seg("raise", 0, 3.0, 6.0, base, 0.6),
        seg("hold", 0, 6.0, 9.0, 0.6, 0.6),
        seg("lower", 0, 9.0, 10.0, 0.6, 0.4),  # a partial lowering: not the end
        seg("hold", 0, 10.0, 12.0, 0.4, 0.4),
        seg("lower", 0, 12.0, 14.0, 0.4, base),
        seg("rest", 0, 14.0, 16.0, base, base),
        seg("raise", 1, 16.0, 18.0, base, 0.5),
        seg("hold", 1, 18.0, 20.0, 0.5, 0.5),
        seg("lower", 1, 20.0, 21.0, 0.5, base),
        seg("hold", 1, 21.0, 23.0, base, base),  # back at the base mid-lift, then up again
        seg("raise", 1, 23.0, 25.0, base, 0.5),
        seg("hold", 1, 25.0, 27.0, 0.5, 0.5),
        seg("lower", 1, 27.0, 28.0, 0.5, base),
        seg("rest", 1, 28.0, 30.0, base, base),
    ]
    schedule = pd.DataFrame(rows).assign(segment=range(len(rows)))
    planned = sessions.planned_lifts(schedule)
    assert planned[["lift", "part"]].values.tolist() == [[0, 0], [1, 0], [1, 1]]
    assert planned[["start_s", "end_s"]].values.tolist() == [[3, 12], [16, 20], [23, 27]]
    with pytest.raises(ValueError, match="kind"):
        sessions.planned_lifts(schedule.drop(columns="kind"))


def test_decoded_lifts_agree_with_the_plan(generated) -> None:
    """The simulate stage's check: decode the logs, segment them, compare with the plan."""
    root, report = generated
    manifest = report.manifest
    ids = sessions.segmentation_sample(manifest, 3, machine="L60H")
    assert ids == manifest.log_id.tolist()  # every log of the example machine
    assert sessions.segmentation_sample(manifest, 3, machine="L90H", per_machine=1) in (
        [i] for i in manifest.log_id
    )
    detected = sessions.decoded_lifts(root / "raw", manifest, ids)
    assert (detected.offset_s.abs() < 0.05).all()  # the first frame, a few ms into the session
    planned = sessions.planned_lifts(pd.read_csv(root / "truth" / sessions.SCHEDULE_NAME))
    table = sessions.lift_agreement(detected, planned, manifest, ids)
    assert table.index[-1] == "all" and table.loc["all", "logs"] == len(ids)
    assert table.loc["all", "recall_pct"] >= 90 and table.loc["all", "precision_pct"] >= 90
    metrics = sessions.agreement_metrics(table)
    assert metrics["all"]["matched"] == table.loc["all", "matched"]
    assert set(metrics["by_scenario"]) == set(manifest.scenario)
