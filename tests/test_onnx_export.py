"""Tests of the ONNX export: onnxruntime equals torch at batch 1 and 64, deterministic files,
shape errors; and the benchmarks' latency helper."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from lib.models import PayloadRegressor, RegressorConfig
from lib.onnx_export import OnnxModel, export_onnx, max_relative_difference

LENGTH, N_FEATURES = 20, 11
TOLERANCE = 1e-4


class LstmHead(nn.Module):
    """A small LSTM + Linear window network with k outputs (last time step)."""

    def __init__(self, n_features: int, k: int = 3) -> None:
        super().__init__()
        self.lstm = nn.LSTM(n_features, 16, batch_first=True)
        self.linear = nn.Linear(16, k)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out, _ = self.lstm(x)
        return self.linear(out[:, -1, :])


class BakedBatch(nn.Module):
    """Bakes the trace's batch size into the graph (``reshape(1, -1)`` via ``int(x.shape[0])``):
    with ``head`` the exported graph fails at batch 3, without it returns a wrong shape."""

    def __init__(self, head: bool) -> None:
        super().__init__()
        self.head = nn.Linear(LENGTH * N_FEATURES, 1) if head else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        flat = x.reshape(int(x.shape[0]), -1)
        return self.head(flat) if self.head is not None else flat.sum(dim=1, keepdim=True)


def regressor(output: str) -> PayloadRegressor:
    torch.manual_seed(0)
    config = RegressorConfig(width=0.1, batch_norm=True, output=output)
    model = PayloadRegressor(config, n_features=N_FEATURES, length=LENGTH)
    with torch.no_grad():  # non-trivial BatchNorm statistics, as after training
        for layer in (model.bn_rnn, model.bn_conv):
            layer.running_mean.uniform_(-0.5, 0.5)
            layer.running_var.uniform_(0.5, 2.0)
    return model.eval()


def windows(batch: int, seed: int = 1) -> np.ndarray:
    return np.random.default_rng(seed).standard_normal((batch, LENGTH, N_FEATURES)).astype("f4")


def torch_out(module: nn.Module, x: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return module.eval()(torch.from_numpy(x)).numpy()


MODULES = {
    "lstm_linear": lambda: (torch.manual_seed(0), LstmHead(N_FEATURES))[1],
    "regressor_softplus": lambda: regressor("softplus"),
    "regressor_linear": lambda: regressor("linear"),
}


@pytest.mark.parametrize("name", sorted(MODULES))
def test_onnxruntime_equals_torch_at_batch_1_and_64(tmp_path, name):
    module = MODULES[name]()
    path = export_onnx(module, LENGTH, N_FEATURES, tmp_path / f"{name}.onnx")
    model = OnnxModel(path, threads=1)
    assert (model.length, model.n_features) == (LENGTH, N_FEATURES)
    assert model.size_bytes == path.stat().st_size > 0
    for batch in (1, 64):
        x = windows(batch, seed=batch)
        got, expected = model(x), torch_out(module, x)
        assert got.shape == expected.shape
        assert got.dtype == np.float32
        assert max_relative_difference(got, expected) < TOLERANCE, (name, batch)
    # float64 windows are cast; batch-1 outputs keep their batch axis
    x = windows(1).astype(np.float64)
    assert model(x).shape == torch_out(module, x.astype("f4")).shape


def test_export_leaves_the_module_alone_and_is_deterministic(tmp_path):
    module = regressor("softplus").train()
    a = export_onnx(module, LENGTH, N_FEATURES, tmp_path / "a.onnx")
    b = export_onnx(module, LENGTH, N_FEATURES, tmp_path / "b.onnx")
    assert module.training  # exported from an eval-mode copy
    assert a.read_bytes() == b.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.onnx", "b.onnx"]  # no temp left
    x = windows(8)
    np.testing.assert_allclose(OnnxModel(a)(x), torch_out(module, x), rtol=1e-4, atol=1e-6)


def test_wrong_input_shape_is_a_clear_error(tmp_path):
    model = OnnxModel(export_onnx(LstmHead(N_FEATURES), LENGTH, N_FEATURES, tmp_path / "m.onnx"))
    for shape in [(LENGTH, N_FEATURES), (2, LENGTH + 1, N_FEATURES), (2, LENGTH, 3), (0, 20, 11)]:
        with pytest.raises(ValueError, match=r"expected windows of shape \(batch >= 1, 20, 11\)"):
            model(np.zeros(shape, dtype=np.float32))
    with pytest.raises(ValueError, match="threads"):
        OnnxModel(tmp_path / "m.onnx", threads=0)


def test_export_rejects_wrong_outputs_and_baked_batch_sizes(tmp_path):
    with pytest.raises(ValueError, match=r"to \(batch,\) or \(batch, k\)"):
        export_onnx(nn.Identity(), LENGTH, N_FEATURES, tmp_path / "identity.onnx")
    with pytest.raises(ValueError, match="fails at batch 3"):
        export_onnx(BakedBatch(head=True), LENGTH, N_FEATURES, tmp_path / "baked.onnx")
    with pytest.raises(ValueError, match=r"shape \(1, 1\) at batch 3"):
        export_onnx(BakedBatch(head=False), LENGTH, N_FEATURES, tmp_path / "baked.onnx")
    assert not list(tmp_path.iterdir())  # nothing written on failure


def test_max_relative_difference_floor_and_nan():
    assert max_relative_difference(np.array([1.0, 2.0]), np.array([1.0, 2.2])) == pytest.approx(
        0.2 / 2.2
    )
    # near zero the floor (1e-3) applies: 1e-7 apart is 1e-4, not 50 %
    assert max_relative_difference(np.array([1e-7]), np.array([2e-7])) == pytest.approx(1e-4)
    assert max_relative_difference(np.array([1e-7]), np.array([2e-7]), floor=1e-9) == 0.5
    assert max_relative_difference(np.array([np.nan, 1.0]), np.array([np.nan, 1.0])) == 0.0
    assert max_relative_difference(np.array([np.nan]), np.array([1.0])) == np.inf
    assert max_relative_difference(np.array([np.inf]), np.array([np.inf])) == 0.0
    assert max_relative_difference(np.zeros(0), np.zeros(0)) == 0.0
    with pytest.raises(ValueError, match="shapes differ"):
        max_relative_difference(np.zeros(2), np.zeros(3))


def load_latency():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "_latency.py"
    spec = importlib.util.spec_from_file_location("_latency", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.latency_ms


def test_latency_ms_times_every_call_and_cycles_inputs():
    latency_ms = load_latency()
    seen = []
    stats = latency_ms(seen.append, [1, 2, 3], warmup=2, repeats=7)
    assert seen == [1, 2, 3, 1, 2, 3, 1, 2, 3]  # 2 untimed + 7 timed, cycling
    assert set(stats) == {"p50_ms", "p99_ms", "mean_ms", "n"} and stats["n"] == 7
    assert 0 <= stats["p50_ms"] <= stats["p99_ms"]
    with pytest.raises(ValueError, match="empty"):
        latency_ms(seen.append, [])
