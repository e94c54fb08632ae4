"""lib.artifacts: estimator bundles and the chosen architecture survive a round trip, safely."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from _fakes import FakeSequences

from lib import artifacts, models, training
from lib.datasets import WindowScaler

torch.set_num_threads(1)
CONFIG = models.RegressorConfig(width=0.02)
NAMES = ["f0_payload", "f1_sine", "f2_noise"]
LENGTH = 10


def _scaler() -> WindowScaler:
    return WindowScaler.from_state_dict(
        {"center_": [0.1, -2.0, 3.5], "scale_": [1.5, 0.25, 9.0], "feature_names": NAMES}
    )


def _fine_tuned() -> models.PayloadRegressor:
    torch.manual_seed(0)
    general = models.PayloadRegressor(models.general_config(CONFIG, "wide"), 3, LENGTH)
    return models.fine_tune_copy(general, "five", seed=2)


def test_round_trip_of_a_fine_tuned_bundle(tmp_path: Path) -> None:
    model = _fine_tuned()
    bundle = artifacts.EstimatorBundle(
        model,
        _scaler(),
        NAMES,
        LENGTH,
        lr=5e-4,
        seed=1,
        general_variant="wide",
        finetune_variant="five",
        n_unique_payloads=8,
        train_log_ids=["L120H_0003", "L120H_0007"],
        target="residual",
    )
    path = artifacts.save_bundle(tmp_path / "sub" / "finetuned.pt", bundle)
    loaded = artifacts.load_bundle(path)
    assert not loaded.model.training  # ready to predict
    assert loaded.fine_tune_hidden == models.FINE_TUNE_HIDDEN
    assert loaded.config == bundle.config == models.general_config(CONFIG, "wide")
    for (name, a), b in zip(
        model.state_dict().items(), loaded.model.state_dict().values(), strict=True
    ):
        assert torch.equal(a, b), name
    np.testing.assert_array_equal(loaded.scaler.center_, [0.1, -2.0, 3.5])
    np.testing.assert_array_equal(loaded.scaler.scale_, [1.5, 0.25, 9.0])
    assert loaded.describe() == bundle.describe()
    assert (loaded.lr, loaded.seed, loaded.n_unique_payloads) == (5e-4, 1, 8)
    assert (loaded.general_variant, loaded.finetune_variant) == ("wide", "five")
    assert loaded.train_log_ids == ["L120H_0003", "L120H_0007"]
    assert loaded.target == "residual"
    data = FakeSequences(3, 30, LENGTH, seed=0)
    np.testing.assert_array_equal(
        training.predict_kg(loaded.model, data), training.predict_kg(model, data)
    )


def test_round_trip_of_a_plain_bundle_keeps_unset_fields_unset(tmp_path: Path) -> None:
    torch.manual_seed(1)
    model = models.PayloadRegressor(CONFIG, 3, LENGTH)
    path = artifacts.save_bundle(
        tmp_path / "model.pt", artifacts.EstimatorBundle(model, _scaler(), NAMES, LENGTH)
    )
    loaded = artifacts.load_bundle(path, device="cpu")
    assert loaded.fine_tune_hidden is None and loaded.model.fine_tune_hidden is None
    assert loaded.lr is None and loaded.finetune_variant is None and loaded.train_log_ids is None
    assert loaded.feature_names == NAMES and loaded.length == LENGTH
    assert loaded.target == "absolute"


def test_a_bundle_must_match_its_model() -> None:
    torch.manual_seed(1)
    model = models.PayloadRegressor(CONFIG, 3, LENGTH)
    with pytest.raises(ValueError, match="2 feature names for a model of 3 inputs"):
        artifacts.EstimatorBundle(model, _scaler(), NAMES[:2], LENGTH)
    with pytest.raises(ValueError, match="length 12"):
        artifacts.EstimatorBundle(model, _scaler(), NAMES, 12)
    with pytest.raises(ValueError, match="scaler features"):
        artifacts.EstimatorBundle(model, _scaler(), ["a", "b", "c"], LENGTH)


def test_a_checkpoint_that_is_no_bundle_is_refused(tmp_path: Path) -> None:
    model = models.PayloadRegressor(CONFIG, 3, LENGTH)
    path = training.save_checkpoint(tmp_path / "other.pt", model, {"config": CONFIG.to_dict()})
    with pytest.raises(ValueError, match="not an estimator bundle"):
        artifacts.load_bundle(path)


class _Payload:
    """Stands for arbitrary code a pickled checkpoint could run on load."""

    def __reduce__(self):
        return (print, ("this must never run",))


def test_loading_stays_weights_only(tmp_path: Path) -> None:
    path = tmp_path / "evil.pt"
    torch.save({"format": training.CHECKPOINT_FORMAT, "payload": _Payload()}, path)
    with pytest.raises(pickle.UnpicklingError):
        artifacts.load_bundle(path)


def test_architecture_json_round_trip(tmp_path: Path) -> None:
    choice = artifacts.Architecture(CONFIG, 1.25e-3, "residual")
    path = artifacts.save_architecture(tmp_path / "specific" / "config.json", choice)
    expected = {"config": CONFIG.to_dict(), "lr": 1.25e-3, "target": "residual"}
    assert json.loads(path.read_text()) == expected
    assert artifacts.load_architecture(path) == choice
    del expected["target"]  # written before learning targets: the thesis's absolute payload
    path.write_text(json.dumps(expected))
    assert artifacts.load_architecture(path).target == "absolute"
