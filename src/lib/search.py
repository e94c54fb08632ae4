"""Architecture search over ``lib.models.RegressorConfig`` with optuna: random search + hyperband.

The thesis (3.2) searched LSTM, GRU and Conv+RNN architectures with batch normalization and
dropout by random search with hyperband early stopping. Here: ``suggest_config`` draws one
architecture and learning rate per trial, ``make_objective`` trains it with
``lib.training.train_regressor`` and reports the validation MAE (kg) after every epoch to the
pruner, and ``make_study`` pairs a random sampler with optuna's ``HyperbandPruner`` whose
resource is the epoch (``min_epochs``..``max_epochs``; give the objective ``epochs=max_epochs``).

Storage and workers: the study lives in an optuna storage URL, e.g. ``storage_url(path)`` for a
sqlite file, or a PostgreSQL/MySQL URL to spread workers over machines. Several worker processes
may share one study (each calls ``make_study`` with the same name and storage, then
``run_search``): optuna's RDB storage supports concurrent processes; sqlite is fine for a few
workers on one machine and local disk (not a network file system), a server database for more.
``run_search`` counts finished (complete or pruned) trials in the storage, so re-running resumes
a study instead of duplicating it; a trial left RUNNING by a killed worker does not count.

A stored study of another search is refused, not resumed. A persistent storage (a PostgreSQL
server, a kept sqlite file) outlives the run that filled it, and a study name alone does not say
what was searched: a width-1.0 run once loaded the finished width-0.1 study of the same name and
returned its best config. So the study records what it searched, as study user attrs, and every
later load compares:

- ``make_study`` records ``"lib.search.study"``: seed, ``min_epochs``, ``max_epochs``,
  ``reduction_factor`` (sampler and pruner settings);
- ``make_objective`` returns a ``SearchObjective`` whose ``fingerprint`` holds the search-space
  constants (``search_space()``), the base config (``width`` included), ``n_features``,
  ``length``, ``epochs``, ``batch_size``, ``patience``, seed, ``max_train_windows`` and a sha256
  of the training and of the validation windows (``data_fingerprint``); ``run_search`` records
  it as ``"lib.search.objective"`` before its first trial, or checks it, even when the study
  already holds ``n_trials`` (the case that returned a stale best config).

A difference, or a study with trials but no record (made by older code or other tools), raises
``StudyMismatchError`` naming the differing fields; use another study name or storage, or delete
the old study (``optuna delete-study``). Callers of ``make_study`` + ``make_objective`` +
``run_search`` get this without passing anything new; a hand-written objective gets only the
``make_study`` part. ``n_trials``, ``timeout_s``, the device and progress callbacks are not
recorded: extending a study or moving it to another machine is resuming. Workers on several
machines must see bit-identical windows (share the data, e.g. ``dvc pull``, rather than
recomputing them on different CPUs): a worker whose windows differ is refused.

Why refuse rather than name the study from a hash of the space: optuna's ``HyperbandPruner``
assigns trial k to a bracket by ``crc32(f"{study_name}_{k}")``, so the name decides which trials
are pruned when; a hashed name would change every search's results, the default pipeline run's
too. The sampler ignores the name (below), and the records are study user attrs that neither
sampler nor pruner reads, so a fresh study searches exactly as before. Not caught: two workers
with different searches that start the same *new* study at the same instant (each re-reads its
record after writing it, which catches all but a few milliseconds of overlap).

Determinism: the sampler (``TrialSeededRandomSampler``, a ``RandomSampler``) draws trial k's
parameters from a generator seeded by (seed, k, parameter name) alone, not the study name, so
the same seed gives the same configurations trial by trial, and a study resumed in a new process
continues the sequence instead of repeating its first draws (a plain seeded ``RandomSampler``
restarts its stream in every process). Each trial's weights and shuffles are seeded with
``seed + trial.number``. With parallel workers which worker runs which trial, and so the
hyperband comparisons (a trial is judged against those finished before it), depend on timing:
the deterministic default is one worker.
"""

from __future__ import annotations

import hashlib
import json
import math
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import optuna
import pandas as pd
from optuna.trial import FrozenTrial, TrialState

from lib.models import (
    PayloadRegressor,
    RegressorConfig,
    count_parameters,
    keras_equivalent_count,
)
from lib.training import seed_everything, train_regressor

if TYPE_CHECKING:
    import torch

    from lib.datasets import SequenceData

RNN_CHOICES = ("lstm", "gru")
BOOL_CHOICES = (False, True)
DROPOUT_CHOICES = (0.0, 0.1, 0.2, 0.3, 0.4)
WIDTH_MULTIPLIERS = (0.5, 1.0, 1.5)  # of the base config's dense_in, rnn_units, conv_filters
LR_RANGE = (3e-4, 3e-3)  # log-uniform
MULTIPLIED_FIELDS = ("dense_in", "rnn_units", "conv_filters")
FINISHED_STATES = (TrialState.COMPLETE, TrialState.PRUNED)
# Study user attrs recording what a study searched (see the module docstring); bump the version
# when the meaning of a recorded field changes, so older studies are refused, not misread.
FINGERPRINT_VERSION = 1
STUDY_ATTR = "lib.search.study"
OBJECTIVE_ATTR = "lib.search.objective"
TABLE_COLUMNS = (
    "number",
    "state",
    "value_kg",
    "epochs",
    "best_epoch",
    "last_val_kg",
    "n_parameters",
    "n_parameters_keras",
    "duration_s",
)


class StudyMismatchError(ValueError):
    """A stored study was made for another search: resuming it would mix two searches."""


def search_space() -> dict[str, Any]:
    """The search-space constants of ``suggest_config``, JSON-able, for a study's record."""
    return {
        "rnn": list(RNN_CHOICES),
        "bool": list(BOOL_CHOICES),
        "dropout": list(DROPOUT_CHOICES),
        "width_multipliers": list(WIDTH_MULTIPLIERS),
        "multiplied_fields": list(MULTIPLIED_FIELDS),
        "lr_log_range": list(LR_RANGE),
    }


def data_fingerprint(data: SequenceData) -> str:
    """sha256 (hex) of the windows a search trains or validates on, as training reads them.

    Covers the samples (``features``), the window starts and length, each window's label and
    full-scale load, and the feature names: equal for the same windows in any process or
    object, different when a single value, window or name differs.
    """
    digest = hashlib.sha256()

    def add(values: Any) -> None:
        array = np.ascontiguousarray(values)
        digest.update(f"{array.dtype.str}{array.shape};".encode())
        digest.update(array.reshape(-1).view(np.uint8))  # the bytes, without a copy

    add(data.features)
    add(data.starts)
    add(data.window_targets_kg())
    add(data.full_scale_kg())
    digest.update(json.dumps([int(data.length), list(data.feature_names)]).encode())
    return digest.hexdigest()


def _jsonable(value: Mapping[str, Any]) -> dict[str, Any]:
    """``value`` as it reads back from any optuna storage (RDB storages keep JSON)."""
    return json.loads(json.dumps(value))


def _differences(stored: Any, expected: Any, prefix: str = "") -> list[str]:
    """``key: stored X, now Y`` for each differing leaf of two JSON-able dicts (nested dots)."""
    if not (isinstance(stored, dict) and isinstance(expected, dict)):
        if stored == expected:
            return []
        return [f"{prefix or 'record'}: stored {stored!r}, now {expected!r}"]
    lines = []
    for key in sorted(set(stored) | set(expected)):
        name = f"{prefix}.{key}" if prefix else key
        if key not in stored:
            lines.append(f"{name}: not stored, now {expected[key]!r}")
        elif key not in expected:
            lines.append(f"{name}: stored {stored[key]!r}, not now")
        else:
            lines.extend(_differences(stored[key], expected[key], name))
    return lines


def check_study_record(study: optuna.Study, key: str, expected: Mapping[str, Any]) -> None:
    """Record ``expected`` under study user attr ``key``, or check the record already there.

    A new study (no record, no trial) gets the record; it is read back after writing so that
    of two workers writing different records at once, the one overwritten is refused. A record
    that differs, or trials without a record, raise ``StudyMismatchError``.
    """
    expected = _jsonable(expected)
    advice = (
        "resume it with the same settings and data, use another study name or storage, or "
        f"delete it (optuna delete-study --study-name {study.study_name!r} --storage <url>)"
    )
    stored = study.user_attrs.get(key)
    if stored is None:
        n_trials = len(study.get_trials(deepcopy=False))
        if n_trials:
            raise StudyMismatchError(
                f"study {study.study_name!r} holds {n_trials} trials but no {key!r} record (made "
                f"by older code or another tool): cannot tell what it searched; {advice}"
            )
        study.set_user_attr(key, expected)
        stored = study.user_attrs.get(key)
    if stored != expected:
        details = "; ".join(_differences(stored, expected)) or "records differ"
        raise StudyMismatchError(
            f"study {study.study_name!r} in this storage was made for another search "
            f"({details}); {advice}"
        )


class TrialSeededRandomSampler(optuna.samplers.RandomSampler):
    """RandomSampler whose draws for trial k depend only on (seed, k, parameter name)."""

    def __init__(self, seed: int) -> None:
        super().__init__(seed=seed)
        self.seed = int(seed)

    def _param_seed(self, trial_number: int, param_name: str) -> int:
        entropy = [self.seed % 2**32, trial_number, zlib.crc32(param_name.encode())]
        return int(np.random.SeedSequence(entropy).generate_state(1)[0])

    def sample_independent(
        self,
        study: optuna.Study,
        trial: FrozenTrial,
        param_name: str,
        param_distribution: optuna.distributions.BaseDistribution,
    ) -> Any:
        """One uniform draw, as RandomSampler, from a generator of this trial and parameter."""
        draw = optuna.samplers.RandomSampler(seed=self._param_seed(trial.number, param_name))
        return draw.sample_independent(study, trial, param_name, param_distribution)


def suggest_config(
    trial: optuna.Trial, base: RegressorConfig
) -> tuple[RegressorConfig, dict[str, float]]:
    """One architecture of the search space and its training kwargs ``{"lr": ...}``.

    Searched: rnn, conv_before_rnn, batch_norm, both dropouts, multipliers of base's dense_in,
    rnn_units and conv_filters (round half up, at least 1), and the learning rate. Everything
    else, ``width`` included, is the base's.
    """
    changes: dict[str, Any] = {
        "rnn": trial.suggest_categorical("rnn", RNN_CHOICES),
        "conv_before_rnn": trial.suggest_categorical("conv_before_rnn", BOOL_CHOICES),
        "batch_norm": trial.suggest_categorical("batch_norm", BOOL_CHOICES),
        "dropout_before_flatten": trial.suggest_categorical(
            "dropout_before_flatten", DROPOUT_CHOICES
        ),
        "dropout_after_flatten": trial.suggest_categorical(
            "dropout_after_flatten", DROPOUT_CHOICES
        ),
    }
    for name in MULTIPLIED_FIELDS:
        multiplier = trial.suggest_categorical(f"{name}_mult", WIDTH_MULTIPLIERS)
        changes[name] = max(1, math.floor(getattr(base, name) * multiplier + 0.5))
    lr = trial.suggest_float("lr", *LR_RANGE, log=True)
    return replace(base, **changes), {"lr": lr}


def storage_url(path: Path) -> str:
    """sqlite URL of a study file (relative paths stay relative to the cwd); makes its folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{path.as_posix()}"


def make_study(
    study_name: str,
    storage: str | None,
    seed: int,
    min_epochs: int,
    max_epochs: int,
    reduction_factor: int = 3,
) -> optuna.Study:
    """Create or load (same name and storage) a minimizing study: random sampler + hyperband.

    The name is used as given (it seeds Hyperband's brackets). A new study records seed,
    ``min_epochs``, ``max_epochs`` and ``reduction_factor``; loading a stored one made with
    other values, or without a record, raises ``StudyMismatchError`` (module docstring).
    """
    if not 1 <= min_epochs <= max_epochs:
        raise ValueError(f"need 1 <= min_epochs <= max_epochs, got {min_epochs}, {max_epochs}")
    if reduction_factor < 2:
        raise ValueError(f"reduction_factor must be >= 2, got {reduction_factor}")
    study = optuna.create_study(
        study_name=study_name,
        storage=storage,
        direction="minimize",
        sampler=TrialSeededRandomSampler(seed=seed),
        pruner=optuna.pruners.HyperbandPruner(
            min_resource=min_epochs, max_resource=max_epochs, reduction_factor=reduction_factor
        ),
        load_if_exists=True,
    )
    record = {
        "version": FINGERPRINT_VERSION,
        "seed": int(seed),
        "min_epochs": int(min_epochs),
        "max_epochs": int(max_epochs),
        "reduction_factor": int(reduction_factor),
    }
    check_study_record(study, STUDY_ATTR, record)
    return study


def _count(study: optuna.Study, states: tuple[TrialState, ...]) -> int:
    return len(study.get_trials(deepcopy=False, states=states))


def format_trial(trial: FrozenTrial) -> str:
    """One log line: number, state, best val MAE (kg) or, if not complete, the last reported."""
    if trial.state == TrialState.COMPLETE and trial.value is not None:
        value = f"val MAE {trial.value:9.1f} kg"
    elif trial.intermediate_values:
        epoch = max(trial.intermediate_values)
        value = f"last {trial.intermediate_values[epoch]:9.1f} kg at epoch {epoch}"
    else:
        value = "no value"
    return f"trial {trial.number:4d} {trial.state.name:8s} {value}  {trial.params}"


def run_search(
    study: optuna.Study,
    objective: Callable[[optuna.Trial], float],
    n_trials: int,
    timeout_s: float | None = None,
    progress: Callable[[str], None] | None = print,
) -> int:
    """Run trials until the study holds ``n_trials`` finished ones; return how many it holds.

    A ``SearchObjective`` (``make_objective``'s) first has its fingerprint recorded in the study
    or checked against the record there (``StudyMismatchError`` if it differs), even when the
    study is already full, so a stored study of another search is never silently resumed.

    Finished = COMPLETE or PRUNED, counted in the storage, so a re-run resumes. Exceptions from
    the objective propagate (optuna records the trial as FAIL first); a FAIL without exception
    (e.g. a NaN value) is logged and does not count. Stops early at ``timeout_s`` seconds.
    With several workers on one study each stops once the total is reached, so trials still
    running elsewhere may end it with up to (workers - 1) extra trials.
    """
    if n_trials < 0:
        raise ValueError(f"n_trials must be >= 0, got {n_trials}")
    if isinstance(objective, SearchObjective):
        check_study_record(study, OBJECTIVE_ATTR, objective.fingerprint)
    missing = n_trials - _count(study, FINISHED_STATES)
    log = progress if progress is not None else (lambda _line: None)
    if missing > 0:
        optuna_callbacks = [
            lambda _study, trial: log(format_trial(trial)),
            # with several workers, stop once all of them together reached n_trials
            optuna.study.MaxTrialsCallback(n_trials, states=FINISHED_STATES),
        ]
        study.optimize(
            objective, n_trials=missing, timeout=timeout_s, callbacks=optuna_callbacks, catch=()
        )
    finished = _count(study, FINISHED_STATES)
    complete = _count(study, (TrialState.COMPLETE,))
    failed = _count(study, (TrialState.FAIL,))
    best = ""
    if complete:
        best = f"; best trial {study.best_trial.number}: {study.best_value:.1f} kg"
    log(
        f"study {study.study_name}: {finished}/{n_trials} finished ({complete} complete, "
        f"{finished - complete} pruned, {failed} failed){best}"
    )
    return finished


@dataclass(frozen=True)
class SearchObjective:
    """``make_objective``'s objective: a callable trial -> val MAE (kg) plus what it searches.

    ``fingerprint`` (JSON-able) is what ``run_search`` records in, or checks against, a study.
    """

    function: Callable[[optuna.Trial], float]
    fingerprint: dict[str, Any] = field(default_factory=dict)

    def __call__(self, trial: optuna.Trial) -> float:
        """Run one trial."""
        return self.function(trial)


def make_objective(
    train: SequenceData,
    val: SequenceData,
    n_features: int,
    length: int,
    base: RegressorConfig,
    epochs: int,
    batch_size: int,
    patience: int,
    seed: int,
    max_train_windows: int | None,
    *,
    device: torch.device | str | None = None,
    progress: Callable[[str], None] | None = None,
) -> SearchObjective:
    """Objective: train the trial's architecture, report val MAE (kg) per epoch, return the best.

    User attrs per trial: config (dict), lr, n_parameters (PyTorch), n_parameters_keras, and on
    completion best_epoch and stopped_early. ``progress`` gets train_regressor's epoch lines.
    Its ``fingerprint``: every argument but ``device`` and ``progress`` (which do not change
    what is searched), the data as ``data_fingerprint``s, and ``search_space()``.
    """
    fingerprint = {
        "version": FINGERPRINT_VERSION,
        "space": search_space(),
        "base": base.to_dict(),
        "n_features": int(n_features),
        "length": int(length),
        "epochs": int(epochs),
        "batch_size": int(batch_size),
        "patience": int(patience),
        "seed": int(seed),
        "max_train_windows": None if max_train_windows is None else int(max_train_windows),
        "train": data_fingerprint(train),
        "val": data_fingerprint(val),
    }

    def objective(trial: optuna.Trial) -> float:
        config, train_kwargs = suggest_config(trial, base)
        seed_everything(seed + trial.number)
        model = PayloadRegressor(config, n_features, length)
        trial.set_user_attr("config", config.to_dict())
        trial.set_user_attr("lr", train_kwargs["lr"])
        trial.set_user_attr("n_parameters", count_parameters(model))
        trial.set_user_attr("n_parameters_keras", keras_equivalent_count(model))

        def report(epoch: int, val_mae_kg: float) -> None:
            trial.report(val_mae_kg, epoch)
            if trial.should_prune():
                raise optuna.TrialPruned(f"epoch {epoch}: val MAE {val_mae_kg:.1f} kg")

        result = train_regressor(
            model,
            train,
            val,
            epochs=epochs,
            batch_size=batch_size,
            lr=train_kwargs["lr"],
            patience=patience,
            seed=seed + trial.number,
            device=device,
            progress=progress,
            max_train_windows=max_train_windows,
            epoch_callback=report,
        )
        trial.set_user_attr("best_epoch", result.best_epoch)
        trial.set_user_attr("stopped_early", result.stopped_early)
        return result.best_val_mae_kg

    return SearchObjective(objective, _jsonable(fingerprint))


def trials_table(study: optuna.Study) -> pd.DataFrame:
    """One row per trial (number, state, value_kg, epochs run, ..., params), best value first.

    ``value_kg`` is the best validation MAE of complete trials only (NaN otherwise, sorted last);
    ``last_val_kg`` is the last reported epoch's MAE, where a pruned trial stopped.
    """
    rows = []
    for trial in study.get_trials(deepcopy=False):
        steps = trial.intermediate_values
        duration = trial.duration
        rows.append(
            {
                "number": trial.number,
                "state": trial.state.name,
                # optuna gives a pruned trial its last reported value: not comparable, left out
                "value_kg": trial.value if trial.state == TrialState.COMPLETE else math.nan,
                "epochs": len(steps),
                "best_epoch": trial.user_attrs.get("best_epoch"),
                "last_val_kg": steps[max(steps)] if steps else math.nan,
                "n_parameters": trial.user_attrs.get("n_parameters"),
                "n_parameters_keras": trial.user_attrs.get("n_parameters_keras"),
                "duration_s": math.nan if duration is None else duration.total_seconds(),
                **{name: trial.params[name] for name in sorted(trial.params)},
            }
        )
    if not rows:
        return pd.DataFrame(columns=list(TABLE_COLUMNS))
    table = pd.DataFrame(rows)
    return table.sort_values(["value_kg", "number"], na_position="last", kind="stable").reset_index(
        drop=True
    )


def best_config(study: optuna.Study) -> tuple[RegressorConfig, dict[str, float]]:
    """The best complete trial's architecture and training kwargs ``{"lr": ...}``."""
    if _count(study, (TrialState.COMPLETE,)) == 0:
        raise ValueError(f"study {study.study_name!r} has no complete trial")
    trial = study.best_trial
    if "config" not in trial.user_attrs:
        raise ValueError(f"trial {trial.number} has no 'config' user attr (not make_objective's)")
    return RegressorConfig.from_dict(trial.user_attrs["config"]), {"lr": trial.user_attrs["lr"]}
