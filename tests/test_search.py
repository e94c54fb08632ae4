"""lib.search: search space, resumable sqlite studies, pruning, tables and the best config."""

from __future__ import annotations

import multiprocessing
import os
import time
from pathlib import Path

import optuna
import pytest
import torch
from _fakes import FakeSequences
from optuna.trial import TrialState

from lib.models import PayloadRegressor, RegressorConfig, count_parameters, keras_equivalent_count
from lib.search import (
    DROPOUT_CHOICES,
    LR_RANGE,
    WIDTH_MULTIPLIERS,
    TrialSeededRandomSampler,
    best_config,
    make_objective,
    make_study,
    run_search,
    storage_url,
    suggest_config,
    trials_table,
)

torch.set_num_threads(1)
optuna.logging.set_verbosity(optuna.logging.WARNING)

LENGTH = 10
BASE = RegressorConfig(width=0.02)


@pytest.fixture(scope="module")
def data() -> tuple[FakeSequences, FakeSequences]:
    """Tiny train and validation sets (3 features, windows of 10)."""
    train = FakeSequences(n_logs=4, samples_per_log=30, length=LENGTH, seed=0)
    val = FakeSequences(n_logs=2, samples_per_log=20, length=LENGTH, seed=1)
    return train, val


def tiny_objective(data: tuple[FakeSequences, FakeSequences], epochs: int = 2):
    train, val = data
    return make_objective(
        train,
        val,
        n_features=3,
        length=LENGTH,
        base=BASE,
        epochs=epochs,
        batch_size=32,
        patience=2,
        seed=0,
        max_train_windows=64,
    )


def sample_only(trial: optuna.Trial) -> float:
    """Cheap objective: draws the configuration, returns a value depending on it."""
    config, kwargs = suggest_config(trial, BASE)
    return kwargs["lr"] * config.dense_in


def test_search_runs_resumes_and_extends_an_sqlite_study(tmp_path: Path, data) -> None:
    url = storage_url(tmp_path / "nested" / "search.db")
    assert url == f"sqlite:///{(tmp_path / 'nested' / 'search.db').as_posix()}"
    assert (tmp_path / "nested").is_dir()
    objective = tiny_objective(data)
    lines: list[str] = []
    study = make_study("tiny", url, seed=0, min_epochs=1, max_epochs=2)
    assert run_search(study, objective, n_trials=3, progress=lines.append) == 3
    assert len(study.trials) == 3
    assert sum(line.startswith("trial ") for line in lines) == 3
    assert lines[-1].startswith("study tiny: 3/3 finished")

    again = make_study("tiny", url, seed=0, min_epochs=1, max_epochs=2)  # a "new process"
    assert run_search(again, objective, n_trials=3, progress=None) == 3
    assert len(again.trials) == 3  # resumed: nothing to add
    assert run_search(again, objective, n_trials=4, progress=None) == 4
    assert [t.number for t in again.trials] == [0, 1, 2, 3]

    # Trial k's parameters depend on (seed, k) only: resuming in a new study object continues
    # the sequence of an uninterrupted run instead of repeating its first draws.
    straight = make_study("straight", None, seed=0, min_epochs=1, max_epochs=2)
    straight.optimize(sample_only, n_trials=4)
    assert [t.params for t in again.trials] == [t.params for t in straight.trials]

    for trial in again.trials:
        assert trial.state in (TrialState.COMPLETE, TrialState.PRUNED)
        config = RegressorConfig.from_dict(trial.user_attrs["config"])
        assert config.width == BASE.width and trial.user_attrs["lr"] == trial.params["lr"]
        assert set(trial.intermediate_values) <= {1, 2} and 1 in trial.intermediate_values
        rebuilt = PayloadRegressor(config, 3, LENGTH)
        assert trial.user_attrs["n_parameters"] == count_parameters(rebuilt)
        assert trial.user_attrs["n_parameters_keras"] == keras_equivalent_count(rebuilt)

    table = trials_table(again)
    assert len(table) == 4 and sorted(table["number"]) == [0, 1, 2, 3]
    values = table["value_kg"].dropna().tolist()
    assert values == sorted(values) and not table["value_kg"].iloc[: len(values)].isna().any()
    assert {"state", "epochs", "n_parameters", "rnn", "lr", "dense_in_mult"} <= set(table.columns)
    assert table["epochs"].between(1, 2).all()

    config, kwargs = best_config(again)
    best = again.best_trial
    assert config == RegressorConfig.from_dict(config.to_dict())
    assert config.to_dict() == best.user_attrs["config"]
    assert config.rnn == best.params["rnn"] and kwargs == {"lr": best.params["lr"]}
    assert table["number"].iloc[0] == best.number
    PayloadRegressor(config, 3, LENGTH)  # builds


def test_pruned_trials_are_recorded_and_count_as_finished(data) -> None:
    study = optuna.create_study(
        sampler=TrialSeededRandomSampler(seed=1),
        pruner=optuna.pruners.ThresholdPruner(upper=0.0),  # any MAE > 0 kg is pruned
    )
    objective = tiny_objective(data, epochs=3)
    lines: list[str] = []
    assert run_search(study, objective, n_trials=2, progress=lines.append) == 2
    assert [t.state for t in study.trials] == [TrialState.PRUNED] * 2
    assert all(list(t.intermediate_values) == [1] for t in study.trials)  # stopped at epoch 1
    assert "PRUNED" in lines[0] and "at epoch 1" in lines[0]
    table = trials_table(study)
    assert table["state"].tolist() == ["PRUNED", "PRUNED"]
    assert table["value_kg"].isna().all() and (table["epochs"] == 1).all()
    assert table["last_val_kg"].gt(0).all()
    assert run_search(study, objective, n_trials=2, progress=None) == 2
    assert len(study.trials) == 2
    with pytest.raises(ValueError, match="no complete trial"):
        best_config(study)


def test_objective_errors_propagate_and_fail_the_trial() -> None:
    study = make_study("boom", None, seed=0, min_epochs=1, max_epochs=3)

    def broken(trial: optuna.Trial) -> float:
        suggest_config(trial, BASE)
        raise RuntimeError("diverged")

    with pytest.raises(RuntimeError, match="diverged"):
        run_search(study, broken, n_trials=2, progress=None)
    assert [t.state for t in study.trials] == [TrialState.FAIL]


def test_same_seed_same_configs_and_search_space_bounds() -> None:
    def sampled(seed: int) -> list[dict]:
        study = make_study(f"s{seed}", None, seed=seed, min_epochs=1, max_epochs=9)
        study.optimize(sample_only, n_trials=30)
        return [t.params for t in study.trials]

    first, second, other = sampled(3), sampled(3), sampled(4)
    assert first == second and first != other
    for params in first:
        assert params["rnn"] in ("lstm", "gru")
        assert params["conv_before_rnn"] in (False, True) and params["batch_norm"] in (False, True)
        assert params["dropout_before_flatten"] in DROPOUT_CHOICES
        assert params["dropout_after_flatten"] in DROPOUT_CHOICES
        for name in ("dense_in_mult", "rnn_units_mult", "conv_filters_mult"):
            assert params[name] in WIDTH_MULTIPLIERS
        assert LR_RANGE[0] <= params["lr"] <= LR_RANGE[1]
    assert {p["rnn"] for p in first} == {"lstm", "gru"}
    assert len({p["dense_in_mult"] for p in first}) == 3


def test_suggest_config_applies_multipliers_and_keeps_the_rest() -> None:
    base = RegressorConfig(width=0.1, dense_in=100, rnn_units=30, conv_filters=7)
    trial = optuna.trial.FixedTrial(
        {
            "rnn": "gru",
            "conv_before_rnn": True,
            "batch_norm": True,
            "dropout_before_flatten": 0.1,
            "dropout_after_flatten": 0.0,
            "dense_in_mult": 1.5,
            "rnn_units_mult": 0.5,
            "conv_filters_mult": 0.5,
            "lr": 1e-3,
        }
    )
    config, kwargs = suggest_config(trial, base)
    assert kwargs == {"lr": 1e-3}
    assert (config.dense_in, config.rnn_units, config.conv_filters) == (150, 15, 4)  # 3.5 -> 4
    assert (config.rnn, config.conv_before_rnn, config.batch_norm) == ("gru", True, True)
    assert (config.dropout_before_flatten, config.dropout_after_flatten) == (0.1, 0.0)
    assert config.width == 0.1 and config.head == base.head and config.conv_l2 == base.conv_l2


def test_make_study_settings_and_validation() -> None:
    study = make_study("cfg", None, seed=2, min_epochs=2, max_epochs=18, reduction_factor=3)
    assert study.direction == optuna.study.StudyDirection.MINIMIZE
    assert isinstance(study.sampler, optuna.samplers.RandomSampler)
    assert isinstance(study.pruner, optuna.pruners.HyperbandPruner)
    assert trials_table(study).empty
    assert run_search(study, sample_only, n_trials=0, progress=None) == 0
    assert len(study.trials) == 0
    with pytest.raises(ValueError, match="min_epochs"):
        make_study("bad", None, seed=0, min_epochs=5, max_epochs=2)
    with pytest.raises(ValueError, match="reduction_factor"):
        make_study("bad", None, seed=0, min_epochs=1, max_epochs=2, reduction_factor=1)


def _worker(url: str, n_trials: int, barrier_dir: str) -> None:
    """One search worker process with a cheap objective (no training); starts its trials only
    once both workers are up, so the test does not depend on process start-up times."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = make_study("shared", url, seed=5, min_epochs=1, max_epochs=3)
    Path(barrier_dir, f"up-{os.getpid()}").touch()
    deadline = time.monotonic() + 60
    while len(list(Path(barrier_dir).glob("up-*"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)

    def objective(trial: optuna.Trial) -> float:
        config, kwargs = suggest_config(trial, BASE)
        trial.set_user_attr("pid", os.getpid())
        time.sleep(0.1)  # let the two workers interleave
        return kwargs["lr"]

    run_search(study, objective, n_trials, progress=None)


def test_two_worker_processes_share_one_sqlite_study(tmp_path: Path) -> None:
    """Two processes on one storage URL fill one study together (thesis-scale searches)."""
    url = storage_url(tmp_path / "shared.db")
    make_study("shared", url, seed=5, min_epochs=1, max_epochs=3)  # create it once
    ctx = multiprocessing.get_context("spawn")
    workers = [ctx.Process(target=_worker, args=(url, 8, str(tmp_path))) for _ in range(2)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(timeout=120)
        assert w.exitcode == 0
    study = optuna.load_study(study_name="shared", storage=url)
    done = [t for t in study.trials if t.state == TrialState.COMPLETE]
    assert 8 <= len(done) <= 9  # each worker stops at the shared total (one may overshoot)
    assert len({t.user_attrs["pid"] for t in done}) == 2  # both workers contributed
