"""lib.streaming: the sample-by-sample estimator equals the batch pipeline, its ONNX export
equals torch, and the ensemble checkpoint round-trips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from _cycles import CALIBRATION, FULL_SCALE_KG, RATE_HZ, SENSORS, SETTINGS, cycle_log

from lib import datasets, models, segmentation, streaming, training, uncertainty
from lib.onnx_export import OnnxModel, export_onnx, max_relative_difference

torch.set_num_threads(1)
LENGTH = 10
N_INPUTS = len(SENSORS) + 2  # + the causal mechanical estimate and its innovation
CONFIG = models.RegressorConfig(width=0.02, output="linear", batch_norm=True)


def _scaler() -> datasets.WindowScaler:
    scaler = datasets.WindowScaler()
    scaler.center_ = np.array([0.0, 0.0, 5e6, 3000.0, 0.0])
    scaler.scale_ = np.array([0.5, 0.2, 4e6, 4000.0, 300.0])
    scaler.feature_names = [*SENSORS, "mechanical_payload_kg", "mechanical_innovation_kg"]
    return scaler


@pytest.fixture(scope="module")
def ensemble() -> uncertainty.Ensemble:
    members = []
    for seed in (0, 1):
        training.seed_everything(seed)
        members.append(models.PayloadRegressor(CONFIG, N_INPUTS, LENGTH))
    module = uncertainty.Ensemble(members)
    with torch.no_grad():  # non-trivial outputs: a bias of a few % of full scale
        for k, m in enumerate(module.members):
            m.output.bias.fill_(0.01 * (k + 1))
    return module.eval()


INTERVAL = uncertainty.IntervalCalibration(0.004, {0.9: 1.7}, 100)


def _site(network: streaming.Network) -> streaming.SiteModel:
    return streaming.SiteModel(
        calibration=CALIBRATION,
        mechanics_settings=SETTINGS,
        scaler=_scaler(),
        network=network,
        interval=INTERVAL,
        features=SENSORS,
        length=LENGTH,
        full_scale_kg=FULL_SCALE_KG,
        rate_hz=RATE_HZ,
    )


def _log() -> pd.DataFrame:
    table = cycle_log(4500.0, seed=3)
    table.loc[300:310, "positive_pressure_pa"] = np.nan  # a gap: no estimate over it
    return table


def test_streaming_equals_batch_and_finds_the_same_lifts(ensemble) -> None:
    site = _site(streaming.torch_network(ensemble))
    table = _log()
    streamed, events = streaming.stream_log(streaming.SiteEstimator(site), table)
    batch = streaming.batch_estimates(site, table)
    for column in ("payload_kg", "lower_kg", "upper_kg", "mechanical_kg"):
        a, b = streamed[column].to_numpy(), batch[column].to_numpy()
        assert np.array_equal(np.isnan(a), np.isnan(b)), column
        assert np.allclose(a[np.isfinite(a)], b[np.isfinite(b)], rtol=1e-6, atol=1e-3), column
    # no estimate before the first full window, nor while a window covers the gap
    assert np.isnan(streamed.payload_kg.iloc[: LENGTH - 1]).all()
    assert np.isnan(streamed.payload_kg.iloc[300 : 311 + LENGTH - 1]).all()
    assert np.isfinite(streamed.payload_kg.iloc[400])
    est = streamed.dropna(subset=["payload_kg"])
    assert (est.upper_kg >= est.payload_kg).all() and (est.payload_kg >= est.lower_kg).all()
    found = segmentation.segment_lifts(table)
    assert len(events) == len(found) == 2
    assert np.allclose(events.start_s, found.start_s) and np.allclose(events.end_s, found.end_s)


def test_no_look_ahead(ensemble) -> None:
    """Outputs up to sample i do not change when everything after i is replaced."""
    site = _site(streaming.torch_network(ensemble))
    table = _log()
    first, _ = streaming.stream_log(streaming.SiteEstimator(site), table)
    cut = 500
    other = table.copy()
    other.loc[cut + 1 :, ["boom_angle_rad", "positive_pressure_pa"]] = 0.0
    second, _ = streaming.stream_log(streaming.SiteEstimator(site), other)
    pd.testing.assert_frame_equal(first.iloc[: cut + 1], second.iloc[: cut + 1])


def test_onnx_runtime_equals_torch(ensemble, tmp_path: Path) -> None:
    path = export_onnx(ensemble, LENGTH, N_INPUTS, tmp_path / "ensemble.onnx")
    table = _log()
    by_torch, _ = streaming.stream_log(
        streaming.SiteEstimator(_site(streaming.torch_network(ensemble))), table
    )
    by_onnx, _ = streaming.stream_log(
        streaming.SiteEstimator(_site(OnnxModel(path, threads=1))), table
    )
    ok = np.isfinite(by_torch.payload_kg.to_numpy())
    assert ok.sum() > 100
    diff = max_relative_difference(
        by_onnx.payload_kg.to_numpy()[ok], by_torch.payload_kg.to_numpy()[ok]
    )
    assert diff < 1e-4


def test_ensemble_checkpoint_round_trips(ensemble, tmp_path: Path) -> None:
    members = list(ensemble.members)
    path = streaming.save_ensemble(tmp_path / "e.pt", members, _scaler(), INTERVAL, SENSORS)
    loaded, extra = streaming.load_ensemble(path)
    x = torch.randn(4, LENGTH, N_INPUTS)
    with torch.no_grad():
        assert torch.equal(loaded(x), ensemble(x))
    assert extra["features"] == SENSORS
    assert uncertainty.IntervalCalibration.from_dict(extra["interval"]) == INTERVAL
    assert (
        datasets.WindowScaler.from_state_dict(extra["scaler"]).feature_names
        == _scaler().feature_names
    )


def test_step_latency_is_measured_per_sample(ensemble) -> None:
    engine = streaming.SiteEstimator(_site(streaming.torch_network(ensemble)))
    lat = streaming.step_latency_ms(engine, _log(), 50)
    assert lat["n"] == 50 and 0 < lat["p50_ms"] <= lat["p99_ms"] <= lat["max_ms"]
    with pytest.raises(ValueError, match=">= 1"):
        streaming.step_latency_ms(engine, _log(), 0)


def test_estimator_refuses_a_scaler_of_other_inputs(ensemble) -> None:
    scaler = _scaler()
    scaler.center_ = scaler.center_[:3]
    site = _site(streaming.torch_network(ensemble))
    with pytest.raises(ValueError, match="5 inputs"):
        streaming.SiteEstimator(streaming.SiteModel(**{**site.__dict__, "scaler": scaler}))
