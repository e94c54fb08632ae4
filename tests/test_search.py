"""lib.search: search space, resumable sqlite and PostgreSQL studies, refusal of a stored study
of another search, pruning, tables and the best config."""

from __future__ import annotations

import itertools
import multiprocessing
import os
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import optuna
import pytest
import torch
from _fakes import FakeSequences
from _postgres import PostgresServer, PostgresUnavailableError
from optuna.trial import TrialState

from lib.models import PayloadRegressor, RegressorConfig, count_parameters, keras_equivalent_count
from lib.search import (
    DROPOUT_CHOICES,
    LR_RANGE,
    OBJECTIVE_ATTR,
    STUDY_ATTR,
    WIDTH_MULTIPLIERS,
    SearchObjective,
    StudyMismatchError,
    TrialSeededRandomSampler,
    best_config,
    data_fingerprint,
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


@pytest.fixture(scope="module")
def postgres_server() -> Iterator[PostgresServer]:
    """A private PostgreSQL cluster for this module (installed with apt if missing and root)."""
    try:
        server = PostgresServer.start()
    except PostgresUnavailableError as reason:
        pytest.skip(f"no PostgreSQL server can be installed here: {reason}")
    yield server
    server.stop()


_DATABASES = itertools.count()


@pytest.fixture()
def postgres_url(postgres_server: PostgresServer) -> str:
    """URL of a new, empty database of the private server (one per test)."""
    return postgres_server.create_database(f"search_{os.getpid()}_{next(_DATABASES)}")


def tiny_objective(
    data: tuple[FakeSequences, FakeSequences], epochs: int = 2, base: RegressorConfig = BASE
) -> SearchObjective:
    train, val = data
    return make_objective(
        train,
        val,
        n_features=3,
        length=LENGTH,
        base=base,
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


def test_same_seed_same_trials_whatever_the_study_name(tmp_path: Path) -> None:
    """The sampler ignores the study name, and make_study keeps the name as given: optuna's
    HyperbandPruner picks trial k's bracket from crc32(f"{name}_{k}"), so a rewritten name
    would change which trials are pruned, and with it the default pipeline's results."""

    def params(name: str, storage: str | None) -> list[dict]:
        study = make_study(name, storage, seed=11, min_epochs=1, max_epochs=9)
        assert study.study_name == name
        study.optimize(sample_only, n_trials=12)
        return [t.params for t in study.trials]

    first = params("specific", None)
    assert params("specific-0123abcd", None) == first
    assert params("other", storage_url(tmp_path / "kept.db")) == first


def test_recording_the_search_leaves_its_trials_unchanged(data) -> None:
    """run_search records a SearchObjective's fingerprint; with the same objective unwrapped
    (nothing recorded) a fresh study gets the same trials, pruning included."""
    objective = tiny_objective(data, epochs=3)
    recorded = make_study("specific", None, seed=3, min_epochs=1, max_epochs=3)
    plain = make_study("specific", None, seed=3, min_epochs=1, max_epochs=3)
    run_search(recorded, objective, n_trials=5, progress=None)
    run_search(plain, lambda trial: objective(trial), n_trials=5, progress=None)
    assert recorded.user_attrs[OBJECTIVE_ATTR] == objective.fingerprint
    assert OBJECTIVE_ATTR not in plain.user_attrs
    assert recorded.user_attrs[STUDY_ATTR] == plain.user_attrs[STUDY_ATTR]
    for ours, theirs in zip(recorded.trials, plain.trials, strict=True):
        assert (ours.params, ours.state, ours.value) == (theirs.params, theirs.state, theirs.value)
        assert ours.intermediate_values == theirs.intermediate_values


def test_data_fingerprint_follows_the_windows_not_the_object() -> None:
    one = FakeSequences(n_logs=2, samples_per_log=20, length=LENGTH, seed=1)
    digest = data_fingerprint(one)
    assert data_fingerprint(FakeSequences(n_logs=2, samples_per_log=20, length=LENGTH, seed=1)) == (
        digest
    )
    assert data_fingerprint(FakeSequences(n_logs=2, samples_per_log=20, length=LENGTH, seed=2)) != (
        digest
    )
    one.features[7, 1] += 1e-3  # one sample value
    assert data_fingerprint(one) != digest
    one.features[7, 1] -= 1e-3
    assert data_fingerprint(one) == digest
    one.starts = one.starts[1:]  # one window fewer
    assert data_fingerprint(one) != digest
    two = FakeSequences(n_logs=2, samples_per_log=20, length=LENGTH, seed=1)
    two.feature_names = ["f0_payload", "f1_sine", "other"]
    assert data_fingerprint(two) != digest


def test_a_kept_sqlite_study_of_another_search_is_refused(tmp_path: Path, data) -> None:
    """The incident: a width-1.0 run loaded a full width-0.1 study and returned its best."""
    url = storage_url(tmp_path / "kept.db")
    study = make_study("specific", url, seed=0, min_epochs=1, max_epochs=1)
    assert run_search(study, tiny_objective(data, epochs=1), n_trials=2, progress=None) == 2
    before = best_config(study)

    # a new process, new objects, same search: resumes (and extends)
    fresh = (
        FakeSequences(n_logs=4, samples_per_log=30, length=LENGTH, seed=0),
        FakeSequences(n_logs=2, samples_per_log=20, length=LENGTH, seed=1),
    )
    again = make_study("specific", url, seed=0, min_epochs=1, max_epochs=1)
    assert run_search(again, tiny_objective(fresh, epochs=1), n_trials=2, progress=None) == 2

    wider = tiny_objective(data, epochs=1, base=replace(BASE, width=0.05))
    with pytest.raises(StudyMismatchError, match=r"base\.width: stored 0\.02, now 0\.05"):
        run_search(again, wider, n_trials=2, progress=None)  # the study is full: still refused
    other_val = (data[0], FakeSequences(n_logs=2, samples_per_log=20, length=LENGTH, seed=9))
    with pytest.raises(StudyMismatchError, match=r"val: stored .[0-9a-f]{64}., now"):
        run_search(again, tiny_objective(other_val, epochs=1), n_trials=3, progress=None)
    with pytest.raises(StudyMismatchError, match="epochs: stored 1, now 2"):
        run_search(again, tiny_objective(data, epochs=2), n_trials=3, progress=None)
    with pytest.raises(StudyMismatchError, match="seed: stored 0, now 1"):
        make_study("specific", url, seed=1, min_epochs=1, max_epochs=1)
    with pytest.raises(StudyMismatchError, match="max_epochs: stored 1, now 3"):
        make_study("specific", url, seed=0, min_epochs=1, max_epochs=3)
    assert len(again.trials) == 2 and best_config(again) == before  # nothing added or changed

    # another name in the same storage is another study: the wider search starts afresh there
    wide_study = make_study("specific-wide", url, seed=0, min_epochs=1, max_epochs=1)
    assert run_search(wide_study, wider, n_trials=1, progress=None) == 1
    assert best_config(wide_study)[0].width == 0.05


def test_a_stored_study_without_a_record_is_refused_unless_empty(tmp_path: Path) -> None:
    """Studies made by older code or other tools cannot be checked, so only empty ones load."""
    url = storage_url(tmp_path / "legacy.db")
    optuna.create_study(study_name="old", storage=url).optimize(sample_only, n_trials=1)
    with pytest.raises(StudyMismatchError, match="holds 1 trials but no 'lib.search.study'"):
        make_study("old", url, seed=0, min_epochs=1, max_epochs=2)
    optuna.create_study(study_name="empty", storage=url)
    adopted = make_study("empty", url, seed=0, min_epochs=1, max_epochs=2)
    assert adopted.user_attrs[STUDY_ATTR]["max_epochs"] == 2

    # trials of a hand-written objective, then make_objective's: its record is missing
    hand = make_study("hand", url, seed=0, min_epochs=1, max_epochs=2)
    run_search(hand, sample_only, n_trials=1, progress=None)
    fake = SearchObjective(sample_only, {"version": 1})
    with pytest.raises(StudyMismatchError, match="no 'lib.search.objective' record"):
        run_search(hand, fake, n_trials=2, progress=None)


def test_a_postgresql_study_of_another_width_is_refused(postgres_url: str, data) -> None:
    """The incident on the storage it happened on: a PostgreSQL study outlives its run."""
    study = make_study("specific", postgres_url, seed=0, min_epochs=1, max_epochs=1)
    assert run_search(study, tiny_objective(data, epochs=1), n_trials=1, progress=None) == 1
    again = make_study("specific", postgres_url, seed=0, min_epochs=1, max_epochs=1)
    assert run_search(again, tiny_objective(data, epochs=1), n_trials=1, progress=None) == 1
    wide = tiny_objective(data, epochs=1, base=replace(BASE, width=1.0))
    with pytest.raises(StudyMismatchError, match=r"base\.width: stored 0\.02, now 1\.0"):
        run_search(again, wide, n_trials=1, progress=None)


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


def _two_workers_fill_one_study(url: str, tmp_path: Path) -> None:
    """Two spawned processes on one storage URL fill one study of 8 trials together."""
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


def test_two_worker_processes_share_one_sqlite_study(tmp_path: Path) -> None:
    """Two processes on one sqlite file fill one study together (a few workers, one machine)."""
    _two_workers_fill_one_study(storage_url(tmp_path / "shared.db"), tmp_path)


def test_two_worker_processes_share_one_postgresql_study(postgres_url: str, tmp_path: Path) -> None:
    """Two processes on one PostgreSQL URL, as the README offers for workers on several
    machines, fill one study together (a real server on localhost, plain postgresql:// URL)."""
    _two_workers_fill_one_study(postgres_url, tmp_path)
