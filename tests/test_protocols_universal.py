"""lib.protocols.universal: the leave-one-machine-out study on a small on-disk fleet of three
machines of different sizes (``_fleet``): the fleet, the general model never seeing its
target, the adaptations, per-lift scoring and the study's tables, metrics and summary."""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import torch
from _cycles import SENSORS
from _fleet import MACHINES, RATE_HZ, SETTINGS, write_fleet

from lib import datasets, evaluation, lifts, mechanics, models, protocols
from lib.protocols import lifts as lp
from lib.protocols import universal as uv
from lib.relative_inputs import PRESSURE_REFERENCE_COLUMN, RelativeScaler

torch.set_num_threads(1)
LENGTH, STRIDE, SEED = 10, 4, 3
POLICY = protocols.SplitPolicy(0.2, 0.15, 0.15)
DIRS = {"decoded": "decoded", "estimates": "estimates"}
FAST = protocols.TrainSettings(
    1, 64, 3e-3, 1, max_train_windows=128, progress=None, max_val_windows=64
)
MAX_TEST_WINDOWS = 300
STUDY = uv.StudySettings(
    config=models.RegressorConfig(width=0.02),
    general=FAST,
    finetune=FAST,
    scratch=FAST,
    jitter=protocols.Jitter(0.1, 0.005, SEED),
    payload_counts=(1,),
    seeds=(0, 1),
    max_test_windows=MAX_TEST_WINDOWS,
    trees_max_train_windows=400,
)
NETWORKS = (uv.TWO_LIFT, uv.k_budget(1), uv.ALL, uv.SCRATCH)
BY_SIZE = sorted(MACHINES, key=lambda m: MACHINES[m][0])  # smallest first: B, C, A


def load(root: Path, machines: list[str] | None = None) -> dict[str, uv.MachineInputs]:
    return uv.load_fleet(
        root,
        DIRS,
        SENSORS,
        SETTINGS,
        POLICY,
        length=LENGTH,
        stride=STRIDE,
        seed=SEED,
        rate_hz=RATE_HZ,
        machines=machines,
    )


def weights(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def same_weights(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_fleet(tmp_path_factory.mktemp("universal"))


@pytest.fixture(scope="module")
def fleet(root: Path) -> dict[str, uv.MachineInputs]:
    return load(root)


@pytest.fixture(scope="module")
def study(fleet: dict[str, uv.MachineInputs]) -> dict[str, Any]:
    """``run_study`` over the fleet, recording what each general model is trained on and
    whether any adaptation touched the general model it started from."""
    general_calls: list[dict[str, Any]] = []
    adapt_calls: list[dict[str, Any]] = []
    real_general, real_adapt = uv.train_general, uv.adapt

    def train_general(others, scaler, settings, seed):
        model, result = real_general(others, scaler, settings, seed)
        general_calls.append({"others": others, "scaler": scaler, "seed": seed, "model": model})
        return model, result

    def adapt(general, target, train_ids, scaler, settings, seed):
        before = weights(general)
        model, result = real_adapt(general, target, train_ids, scaler, settings, seed)
        adapt_calls.append(
            {
                "target": target.name,
                "ids": list(train_ids),
                "seed": seed,
                "general_unchanged": same_weights(before, weights(general)),
                "copy": model is not general,
                "from_last_general": general is general_calls[-1]["model"],
                "general_scaler": scaler is general_calls[-1]["scaler"],
            }
        )
        return model, result

    lines: list[str] = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(uv, "train_general", train_general)
        mp.setattr(uv, "adapt", adapt)
        result = uv.run_study(fleet, STUDY, SENSORS, SEED, progress=lines.append)
    n = len(STUDY.seeds)  # run_study goes through the fleet in order, one general model a seed
    by_target = {name: general_calls[k * n : (k + 1) * n] for k, name in enumerate(fleet)}
    assert len(general_calls) == n * len(fleet)
    return {"result": result, "general": by_target, "adapt": adapt_calls, "lines": lines}


@pytest.fixture(scope="module")
def result(study: dict[str, Any]) -> uv.StudyResult:
    return study["result"]


@pytest.fixture(scope="module")
def targets(result: uv.StudyResult) -> dict[str, uv.TargetResult]:
    return {t.machine: t for t in result.targets}


# --------------------------------------------------------------------------- the fleet


def test_load_fleet_reads_every_machine_with_its_calibration_lifts_scale(
    root: Path, fleet: dict[str, uv.MachineInputs]
) -> None:
    assert list(fleet) == list(MACHINES)  # index order
    index = pd.read_csv(root / "decoded" / "index.csv")
    for name, m in fleet.items():
        assert m.name == name
        assert m.full_scale_kg == m.scale.full_scale_kg == MACHINES[name][0]
        mine = index[index.machine == name]
        cal = mine[mine.calibration]
        pressures = np.concatenate(
            [pd.read_parquet(root / "decoded" / p)[PRESSURE_REFERENCE_COLUMN] for p in cal.path]
        )
        assert m.scale.pressure_ref_pa == pytest.approx(
            np.median(pressures[np.isfinite(pressures)])
        )
        regular = sorted(mine[~mine.calibration].log_id)
        assert sorted(m.windows.data.logs.log_id) == regular
        assert sorted(m.inputs.extra) == regular == sorted(m.stage04[mechanics.FEATURE_NAME])
        assert m.windows.data.feature_names == [*SENSORS, *lp.CAUSAL_COLUMNS]
        assert sorted(m.windows.split["calibration"]) == sorted(cal.log_id)
        for part in ("train", "val", "test", "held_out"):
            assert m.windows.split[part], part
        assert m.test_ids() == sorted(m.windows.split["test"] + m.windows.split["held_out"])
        train = mine[mine.log_id.isin(m.windows.split["train"])]
        assert m.n_train_payloads() == train.weighbridge_payload_kg.nunique() > 1
    # the pressure references differ with the machines' pressure factors
    refs = [fleet[m].scale.pressure_ref_pa for m in MACHINES]
    assert len(set(np.round(refs, -3))) == 3


def test_load_fleet_errors(root: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="2 machines"):
        load(root, machines=["C"])
    with pytest.raises(ValueError, match="named twice"):
        load(root, machines=["C", "C"])
    index = datasets.load_index(root / "decoded")
    (tmp_path / "one" / "decoded").mkdir(parents=True)
    index[index.machine == "C"].to_csv(tmp_path / "one" / "decoded" / "index.csv", index=False)
    with pytest.raises(ValueError, match="2 machines"):
        load(tmp_path / "one")
    # a machine without a stage-04 calibration
    no_cal = tmp_path / "no_cal"
    (no_cal / "estimates").mkdir(parents=True)
    (no_cal / "decoded").symlink_to(root / "decoded")
    calibrations = json.loads((root / "estimates" / mechanics.CALIBRATION_FILE).read_text())
    del calibrations["B"]
    (no_cal / "estimates" / mechanics.CALIBRATION_FILE).write_text(json.dumps(calibrations))
    with pytest.raises(ValueError, match="B: no stage-04 calibration"):
        load(no_cal, machines=["B", "C"])
    # a machine without its calibration lifts (no pressure reference)
    no_lifts = tmp_path / "no_lifts"
    (no_lifts / "decoded").mkdir(parents=True)
    (no_lifts / "estimates").symlink_to(root / "estimates")
    for path in (root / "decoded").glob("*.parquet"):
        (no_lifts / "decoded" / path.name).symlink_to(path)
    kept = index[~(index.calibration & (index.machine == "B"))]
    kept.to_csv(no_lifts / "decoded" / "index.csv", index=False)
    with pytest.raises(ValueError, match="B: calibration lift missing"):
        load(no_lifts, machines=["B", "C"])


def test_pooled_concatenates_logs_splits_and_windows(fleet: dict[str, uv.MachineInputs]) -> None:
    parts = [fleet["C"], fleet["B"]]
    both = uv.pooled(parts)
    assert len(both.data) == sum(len(m.windows.data) for m in parts)
    assert len(both.logs) == sum(len(m.windows.logs) for m in parts)
    assert both.data.feature_names == parts[0].windows.data.feature_names
    for split in ("train", "val", "test", "held_out", "calibration"):
        assert both.split[split] == parts[0].windows.split[split] + parts[1].windows.split[split]
    for m in parts:
        own = m.windows.data
        back = both.data.subset_logs(own.logs.log_id)
        assert np.array_equal(back.features, own.features)
        assert np.array_equal(back.starts, own.starts)
        assert np.array_equal(back.window_targets_kg(), own.window_targets_kg())
        assert np.array_equal(back.full_scale_kg(), own.full_scale_kg())
    train = both.raw("train")
    assert set(train.logs.machine) == {"C", "B"}
    assert sorted(train.logs.log_id) == sorted(both.split["train"])
    with pytest.raises(ValueError, match="no machine"):
        uv.pooled([])


def test_fleet_scaler_reads_every_machine_from_its_own_lifts(
    fleet: dict[str, uv.MachineInputs],
) -> None:
    scaler = uv.fleet_scaler(fleet)
    assert scaler.scales == {n: m.scale for n, m in fleet.items()}
    assert scaler.kg_columns == list(lp.CAUSAL_COLUMNS)
    assert scaler.pressure_columns == [PRESSURE_REFERENCE_COLUMN]
    assert scaler.inner.center_ is None  # not fitted


# --------------------------------------------------------------------------- training


def test_general_model_never_sees_its_target(
    fleet: dict[str, uv.MachineInputs], study: dict[str, Any]
) -> None:
    everyone = uv.pooled(list(fleet.values())).raw("train")
    with_target = uv.fleet_scaler(fleet).fit(everyone)
    for target, calls in study["general"].items():
        assert [c["seed"] for c in calls] == list(STUDY.seeds)
        own = set(fleet[target].windows.logs.log_id)
        for call in calls:
            others = call["others"]
            assert set(others.logs.machine) == set(fleet) - {target}
            assert set(others.data.logs.machine) == set(fleet) - {target}
            for ids in others.split.values():
                assert not own & set(ids)
            # its scaler was fitted on the other machines' training windows only
            expected = uv.fleet_scaler(fleet).fit(others.raw("train"))
            np.testing.assert_array_equal(call["scaler"].inner.center_, expected.inner.center_)
            np.testing.assert_array_equal(call["scaler"].inner.scale_, expected.inner.scale_)
            assert not np.allclose(call["scaler"].inner.center_, with_target.inner.center_)


def test_two_lift_budget_is_the_general_model_unchanged(
    fleet: dict[str, uv.MachineInputs],
    targets: dict[str, uv.TargetResult],
    study: dict[str, Any],
) -> None:
    for name, res in targets.items():
        target = fleet[name]
        tests = uv.test_windows(target, MAX_TEST_WINDOWS)
        truth = tests.window_targets_kg().astype(np.float64)
        ls = uv.lift_set(target, SENSORS)
        rows = {(r["budget"], r["seed"]): r for r in res.rows}
        for call in study["general"][name]:
            estimate = evaluation.deep_estimator(call["model"], call["scaler"], "residual")
            scores = uv.window_scores(truth, estimate(tests), target.full_scale_kg)
            row = rows[(uv.TWO_LIFT, call["seed"])]
            assert row["mae_kg"] == pytest.approx(scores["mae_kg"])
            weighed = ls.weigh({"general": estimate(ls.data)})
            mine = res.weighed[res.weighed.seed == call["seed"]]
            np.testing.assert_allclose(mine[uv.TWO_LIFT], weighed["general"])


def test_run_target_never_modifies_the_general_model(
    fleet: dict[str, uv.MachineInputs], study: dict[str, Any]
) -> None:
    calls = study["adapt"]
    assert len(calls) == len(fleet) * len(STUDY.seeds) * 2  # k1 and all, per target and seed
    assert all(c["general_unchanged"] for c in calls)
    assert all(c["copy"] and c["from_last_general"] and c["general_scaler"] for c in calls)
    for c in calls:
        train = fleet[c["target"]].windows.split["train"]
        assert set(c["ids"]) <= set(train)


def test_adapt_copies_the_general_model_and_is_deterministic(
    fleet: dict[str, uv.MachineInputs],
) -> None:
    target = fleet["C"]
    others = uv.pooled([fleet["A"], fleet["B"]])
    scaler = uv.fleet_scaler(fleet).fit(others.raw("train"))
    general, result = uv.train_general(others, scaler, STUDY, 0)
    assert math.isfinite(result.best_val_mae_kg)
    before = weights(general)
    ids = uv.payload_logs(target, 2, SEED)
    first, _ = uv.adapt(general, target, ids, scaler, STUDY, 0)
    again, _ = uv.adapt(general, target, ids, scaler, STUDY, 0)
    other_seed, _ = uv.adapt(general, target, ids, scaler, STUDY, 1)
    assert same_weights(weights(general), before)
    assert first is not general
    assert same_weights(weights(first), weights(again))
    assert not same_weights(weights(first), before)  # it was fine-tuned
    assert not same_weights(weights(first), weights(other_seed))
    assert all(p.requires_grad for p in first.parameters())


def test_from_scratch_fits_its_own_scaler_on_the_target(fleet: dict[str, uv.MachineInputs]) -> None:
    target = fleet["B"]
    others = uv.pooled([fleet["A"], fleet["C"]])
    general_scaler = uv.fleet_scaler(fleet).fit(others.raw("train"))
    model, own, result = uv.from_scratch(target, general_scaler, STUDY, 0)
    assert own is not general_scaler and own.scales == general_scaler.scales
    expected = RelativeScaler(own.scales, lp.CAUSAL_COLUMNS).fit(target.windows.raw("train"))
    np.testing.assert_array_equal(own.inner.center_, expected.inner.center_)
    assert not np.allclose(own.inner.center_, general_scaler.inner.center_)
    assert isinstance(model, models.PayloadRegressor) and math.isfinite(result.best_val_mae_kg)


def test_payload_logs_are_training_logs_of_k_payloads(fleet: dict[str, uv.MachineInputs]) -> None:
    target = fleet["A"]
    logs = target.windows.logs.set_index("log_id")
    for k in (1, 2, 3):
        ids = uv.payload_logs(target, k, SEED)
        assert set(ids) <= set(target.windows.split["train"])
        assert logs.loc[ids, datasets.LABEL_COLUMN].nunique() == k
        assert ids == uv.payload_logs(target, k, SEED)


# --------------------------------------------------------------------------- scoring


def test_lift_set_keeps_only_in_lift_usable_samples(fleet: dict[str, uv.MachineInputs]) -> None:
    target = fleet["A"]
    ls = uv.lift_set(target, SENSORS)
    assert list(ls.data.logs.log_id) == [
        i for i in target.windows.logs.log_id if i in set(target.test_ids())
    ]
    assert ls.data.feature_names == target.windows.data.feature_names
    assert len(ls.stage04_kg) == len(ls.data) > 0
    ends = ls.data.starts + LENGTH - 1
    pos = ls.data.window_log_pos()
    for k, log_id in enumerate(ls.data.logs.log_id):
        t = ls.tables_t_s[log_id]
        found = ls.found[log_id]
        assert len(found) == 2  # every cycle holds two lifts
        in_lift = np.zeros(t.size, dtype=bool)
        for lift in found.itertuples():
            in_lift |= (t >= lift.start_s) & (t <= lift.end_s)
        # the cycles have no gap: every sample from LENGTH - 1 on ends a full finite window
        expected = in_lift & target.inputs.weighable[log_id] & (np.arange(t.size) >= LENGTH - 1)
        first = int(np.flatnonzero(ls.data.log_pos == k)[0])
        rows = ends[pos == k] - first
        assert np.array_equal(rows, np.flatnonzero(expected))
        stage04 = target.stage04[mechanics.FEATURE_NAME][log_id]
        assert np.array_equal(ls.stage04_kg[pos == k], stage04[rows])
    strided = uv.lift_set(target, SENSORS, stride=3)
    assert 0 < len(strided.data) < len(ls.data)
    assert set((strided.data.starts).tolist()) <= set(ls.data.starts.tolist())


def test_lift_set_weighs_every_estimator_on_the_same_samples(
    fleet: dict[str, uv.MachineInputs],
) -> None:
    target = fleet["B"]
    ls = uv.lift_set(target, SENSORS)
    truth = ls.data.window_targets_kg().astype(np.float64)
    weighed = ls.weigh({"truth": truth, "mech": ls.stage04_kg, "shifted": ls.stage04_kg + 25.0})
    assert len(weighed) == 2 * len(ls.data.logs)
    assert set(weighed.log_id) == set(target.test_ids())
    np.testing.assert_allclose(weighed.truth, weighed.weighbridge_payload_kg)
    np.testing.assert_allclose(weighed.shifted, weighed.mech + 25.0)
    for lift in weighed.itertuples():
        t = ls.tables_t_s[lift.log_id]
        stage04 = target.stage04[mechanics.FEATURE_NAME][lift.log_id]
        inside = (
            (t >= lift.start_s)
            & (t <= lift.end_s)
            & target.inputs.weighable[lift.log_id]
            & (np.arange(t.size) >= LENGTH - 1)
        )
        assert lift.n_samples == inside.sum() >= lifts.MIN_SAMPLES
        assert lift.mech == pytest.approx(np.median(stage04[inside]))
    # the cycles' torque balance weighs every lift within 1 % of full scale
    fs = target.full_scale_kg
    assert uv.lift_scores(weighed, "mech", fs)["per_lift_within_1pct_fs_pct"] == 100.0


def test_window_and_lift_scores() -> None:
    truth = np.array([1000.0, 1000.0, 5000.0, 5000.0])
    s = uv.window_scores(truth, truth + np.array([0.0, 40.0, -400.0, 0.0]), 10000.0)
    assert s == {"mae_kg": pytest.approx(110.0), "rer1_pct": pytest.approx(75.0)}
    weighed = pd.DataFrame(
        {
            "weighbridge_payload_kg": [1000.0, 1000.0, 2000.0, 2000.0],
            "est": [1050, 1200, np.nan, 2000],
        }
    )
    scores = uv.lift_scores(weighed, "est", 10000.0)
    assert scores["per_lift_within_1pct_fs_pct"] == 50.0  # the unweighed lift is a miss
    assert scores["per_lift_mae_kg"] == pytest.approx(250.0 / 3.0)


def test_test_windows_are_the_test_logs_evenly_spaced(fleet: dict[str, uv.MachineInputs]) -> None:
    target = fleet["C"]
    every = uv.test_windows(target, None)
    assert sorted(set(every.window_logs().log_id)) == target.test_ids()
    some = uv.test_windows(target, 50)
    assert len(some) == 50 < len(every)
    assert set(some.window_logs().log_id) == set(every.window_logs().log_id)


def test_run_target_rows_cover_every_budget_and_seed(
    fleet: dict[str, uv.MachineInputs],
    targets: dict[str, uv.TargetResult],
    study: dict[str, Any],
) -> None:
    assert list(targets) == list(fleet)
    for name, res in targets.items():
        target = fleet[name]
        table = pd.DataFrame(res.rows)
        networks = table[table.seed.notna()]
        expected = {(b, s) for b in NETWORKS for s in STUDY.seeds}
        assert set(zip(networks.budget, networks.seed, strict=True)) == expected
        assert len(networks) == len(expected)
        refs = table[table.seed.isna()]
        assert sorted(refs.budget) == sorted([uv.MECHANICAL, uv.TREES])
        assert (table.machine == name).all() and (table.full_scale_kg == target.full_scale_kg).all()
        scores = ["mae_kg", "rer1_pct", "per_lift_within_1pct_fs_pct", "per_lift_mae_kg"]
        assert np.isfinite(table[scores].to_numpy(np.float64)).all()
        assert np.isfinite(networks[["val_mae_kg", "best_epoch"]].to_numpy(np.float64)).all()
        logs = networks.set_index(["budget", "seed"]).train_logs
        for seed in STUDY.seeds:
            assert logs[(uv.TWO_LIFT, seed)] == 0
            assert logs[(uv.ALL, seed)] == logs[(uv.SCRATCH, seed)]
            assert logs[(uv.ALL, seed)] == len(target.windows.split["train"])
            assert logs[("k1", seed)] == len(uv.payload_logs(target, 1, SEED + seed))
        assert res.n_test_windows == len(uv.test_windows(target, MAX_TEST_WINDOWS))
        assert res.n_test_windows == MAX_TEST_WINDOWS
        assert res.n_test_lifts == 2 * len(target.test_ids())
        assert len(res.weighed) == res.n_test_lifts * len(STUDY.seeds)
        assert set(res.weighed.seed) == set(STUDY.seeds)
        mech = refs.set_index("budget").loc[uv.MECHANICAL]
        assert mech.per_lift_within_1pct_fs_pct == 100.0  # the cycles are built to be weighed
    # one progress line per target and seed, one per target
    assert len(study["lines"]) == len(fleet) * (len(STUDY.seeds) + 1)


# --------------------------------------------------------------------------- the study


def test_summary_means_and_seed_sd(result: uv.StudyResult) -> None:
    s = result.summary()
    for key in ("mae_kg", "rer1_pct", "per_lift_within_1pct_fs_pct", "per_lift_mae_kg"):
        assert key in s.columns and f"{key}_sd" in s.columns
    assert set(s.index) == {(m, b) for m in MACHINES for b in result.budgets()}
    table = result.table
    for m in MACHINES:
        for b in NETWORKS:
            rows = table[(table.machine == m) & (table.budget == b)]
            assert s.loc[(m, b), "mae_kg"] == pytest.approx(rows.mae_kg.mean())
            assert s.loc[(m, b), "mae_kg_sd"] == pytest.approx(rows.mae_kg.std(ddof=1))
            assert np.isfinite(s.loc[(m, b), "mae_kg_sd"])
        for b in (uv.MECHANICAL, uv.TREES):
            assert math.isnan(s.loc[(m, b), "mae_kg_sd"])
            assert math.isnan(s.loc[(m, b), "per_lift_within_1pct_fs_pct_sd"])
        assert (s.loc[m, "full_scale_kg"] == MACHINES[m][0]).all()
    assert result.machines == BY_SIZE
    assert result.budgets() == [*NETWORKS, uv.MECHANICAL, uv.TREES]
    figure = result.figure_table()
    np.testing.assert_allclose(figure.mae_fs_pct, 100.0 * figure.mae_kg / figure.full_scale_kg)


def test_eight_rows_one_row_per_machine_by_size(result: uv.StudyResult) -> None:
    rows = result.eight_rows()
    s = result.summary()
    assert list(rows.index) == BY_SIZE
    assert list(rows["full scale [kg]"]) == sorted(fs for fs, _ in MACHINES.values())
    for m in BY_SIZE:
        assert rows.loc[m, "two-lift MAE [kg]"] == s.loc[(m, uv.TWO_LIFT), "mae_kg"]
        assert rows.loc[m, "mechanical MAE [kg]"] == s.loc[(m, uv.MECHANICAL), "mae_kg"]
        assert (
            rows.loc[m, "scratch lifts within 1 % FS [%]"]
            == (s.loc[(m, uv.SCRATCH), "per_lift_within_1pct_fs_pct"])
        )
    assert not rows.isna().any().any()


def test_goal_counts_agree_with_the_machines(result: uv.StudyResult) -> None:
    goal = result.goal()
    s = result.summary()
    assert list(goal["per_machine"]) == BY_SIZE and goal["machines"] == len(MACHINES)
    for m, v in goal["per_machine"].items():
        share = s.loc[(m, uv.TWO_LIFT), "per_lift_within_1pct_fs_pct"]
        assert v["lifts_within_1pct_on_95pct"] == (share >= uv.GOAL_WITHIN_1PCT_PCT)
        mae, mech = s.loc[(m, uv.TWO_LIFT), "mae_kg"], s.loc[(m, uv.MECHANICAL), "mae_kg"]
        assert v["window_mae_below_mechanical"] == (mae < mech)
    per = goal["per_machine"].values()
    assert goal["machines_meeting_per_lift_goal"] == sum(
        v["lifts_within_1pct_on_95pct"] for v in per
    )
    assert goal["machines_below_mechanical_mae"] == sum(
        v["window_mae_below_mechanical"] for v in per
    )
    assert goal["met"] == all(all(v.values()) for v in per)


def _leaves(value: Any, where: str = "") -> list[tuple[str, Any]]:
    if isinstance(value, dict):
        return [leaf for k, v in value.items() for leaf in _leaves(v, f"{where}.{k}")]
    if isinstance(value, list):
        return [leaf for i, v in enumerate(value) for leaf in _leaves(v, f"{where}[{i}]")]
    return [(where, value)]


def test_stage_metrics_entries(result: uv.StudyResult, targets: dict[str, uv.TargetResult]) -> None:
    out = uv.stage_metrics(result)
    assert list(out["machines"]) == BY_SIZE
    assert out["seeds"] == list(STUDY.seeds) and out["payload_counts"] == [1]
    assert out["goal"] == result.goal()
    assert out["scale_caveat"] == uv.scale_caveat(STUDY)
    s = result.summary()
    keys = ("mae_kg", "rer1_pct", "per_lift_within_1pct_fs_pct")
    for m, entry in out["machines"].items():
        res = targets[m]
        assert entry["full_scale_kg"] == MACHINES[m][0]
        assert entry["n_test_windows"] == res.n_test_windows
        assert entry["n_test_lifts"] == res.n_test_lifts
        assert list(entry[uv.K_PAYLOADS]) == ["1"]
        seeded = {b: entry[b] for b in (uv.TWO_LIFT, uv.ALL, uv.SCRATCH)}
        seeded["k1"] = entry[uv.K_PAYLOADS]["1"]
        for budget, got in seeded.items():
            assert set(got) == {*keys, *(f"{k}_sd" for k in keys)}
            for key in keys:
                assert got[key] == pytest.approx(s.loc[(m, budget), key])
                assert got[f"{key}_sd"] == pytest.approx(s.loc[(m, budget), f"{key}_sd"])
        for budget in (uv.MECHANICAL, uv.TREES):
            assert set(entry[budget]) == set(keys)
            assert entry[budget]["mae_kg"] == pytest.approx(s.loc[(m, budget), "mae_kg"])
    bad = [
        where
        for where, v in _leaves(out)
        if not (isinstance(v, bool | int | str) or (isinstance(v, float) and math.isfinite(v)))
    ]
    assert not bad, bad
    json.dumps(out, allow_nan=False)  # the stage refuses NaN in its metrics


def test_stage_metrics_of_a_one_seed_study_is_finite() -> None:
    one_seed = _fabricated({"A": (100.0, 50.0), "B": (96.0, 20.0), "C": (95.0, 90.0)}, (0,))
    assert math.isnan(one_seed.summary().loc[("A", uv.TWO_LIFT), "mae_kg_sd"])
    out = uv.stage_metrics(one_seed)
    json.dumps(out, allow_nan=False)
    assert out["machines"]["A"]["two_lift"]["mae_kg_sd"] is None
    assert out["machines"]["A"]["two_lift"]["mae_kg"] == pytest.approx(
        one_seed.summary().loc[("A", uv.TWO_LIFT), "mae_kg"]
    )


def test_summary_markdown_numbers_every_machine(result: uv.StudyResult) -> None:
    text = uv.summary_markdown(result)
    goal = result.goal()
    n = len(MACHINES)
    assert "nan" not in text.lower()
    assert f"other {n - 1} machines" in text
    counts = re.findall(rf"\b(\d+) of {n}\b", text)
    assert counts == [
        str(goal["machines_meeting_per_lift_goal"]),
        str(goal["machines_below_mechanical_mae"]),
    ]
    for m in MACHINES:
        assert m in text
    assert f"{BY_SIZE[0]} (smallest)" in text and f"{BY_SIZE[-1]} (largest)" in text
    for budget in result.budgets():
        assert uv.label(budget) in text
    assert ("not met" in text) == (not goal["met"])


def _fabricated(
    two_lift: dict[str, tuple[float, float]], seeds: tuple[int, ...] = (0, 1)
) -> uv.StudyResult:
    """A study of made-up rows: per machine every network's (share of lifts within 1 % FS,
    MAE) for each seed, references of MAE 100 kg and share 90 %."""
    targets = []
    for m, (share, mae) in two_lift.items():
        fs = MACHINES[m][0]
        rows = [
            {"budget": b, "seed": s, "mae_kg": mae + s, "rer1_pct": 50.0}
            | {"per_lift_within_1pct_fs_pct": share, "per_lift_mae_kg": mae}
            for b in NETWORKS
            for s in seeds
        ]
        rows += [
            {"budget": b, "seed": None, "mae_kg": 100.0, "rer1_pct": 40.0}
            | {"per_lift_within_1pct_fs_pct": 90.0, "per_lift_mae_kg": 90.0}
            for b in (uv.MECHANICAL, uv.TREES)
        ]
        rows = [r | {"machine": m, "full_scale_kg": fs} for r in rows]
        targets.append(uv.TargetResult(m, fs, rows, pd.DataFrame(), 10, 4, 1.0))
    return uv.StudyResult(targets, list(seeds), [1])


def test_goal_met_only_when_every_machine_meets_both() -> None:
    met = _fabricated({"A": (100.0, 50.0), "B": (96.0, 20.0), "C": (95.0, 90.0)})
    goal = met.goal()
    assert goal["met"] and goal["machines_meeting_per_lift_goal"] == 3
    assert goal["machines_below_mechanical_mae"] == 3
    text = uv.summary_markdown(met)
    assert "not met" not in text and "nan" not in text.lower()
    missed = _fabricated({"A": (100.0, 50.0), "B": (94.9, 20.0), "C": (100.0, 150.0)})
    goal = missed.goal()
    assert not goal["met"]
    assert goal["machines_meeting_per_lift_goal"] == 2
    assert goal["machines_below_mechanical_mae"] == 2
    assert goal["per_machine"]["B"] == {
        "lifts_within_1pct_on_95pct": False,
        "window_mae_below_mechanical": True,
    }
    assert goal["per_machine"]["C"] == {
        "lifts_within_1pct_on_95pct": True,
        "window_mae_below_mechanical": False,
    }
    assert "not met" in uv.summary_markdown(missed)


def test_scale_caveat_states_this_runs_settings() -> None:
    """The caveat's numbers are the run's own: width, window caps, epochs, seeds and stride."""
    text = uv.scale_caveat(STUDY)
    assert "0.02 of the thesis's layer widths" in text and "at most 128 windows" in text
    assert "mean of 2 seeds (a rough spread)" in text and "th usable sample" not in text
    full = replace(
        STUDY,
        config=models.RegressorConfig(width=1.0),
        general=replace(FAST, max_train_windows=None, epochs=40),
        seeds=tuple(range(5)),
        lift_stride=4,
    )
    text = uv.scale_caveat(full)
    assert "at the thesis's widths" in text and "every training window per epoch" in text
    assert "at most 40 epochs" in text and "mean of 5 seeds;" in text and "(a rough" not in text
    assert "every 4th usable sample" in text


def test_labels_and_budgets() -> None:
    assert uv.k_budget(3) == "k3"
    assert uv.label("k1") == "1 known payload" and uv.label("k12") == "12 known payloads"
    assert uv.label(uv.TWO_LIFT) == uv.LABELS[uv.TWO_LIFT]
    assert uv.label("unknown") == "unknown"
    assert STUDY.residual_config.output == "linear"
