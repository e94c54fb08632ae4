"""lib.models: the reference [7] LSTM's shapes and outputs; Keras-comparable parameter counts."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from lib.models import ReferenceLSTM, count_parameters, keras_equivalent_count

torch.set_num_threads(1)


def hand_count_reference(n_features: int) -> tuple[int, int]:
    """(PyTorch, Keras) parameter counts of ReferenceLSTM, written out layer by layer."""
    dense_in = n_features * 24 + 24
    lstm_weights = 4 * 100 * (24 + 100)  # W_ih (400 x 24) and W_hh (400 x 100)
    dense_out = 100 * 30 + 30
    head = 30 * 1 + 1
    torch_count = dense_in + lstm_weights + 2 * 4 * 100 + dense_out + head  # b_ih and b_hh
    keras_count = dense_in + lstm_weights + 1 * 4 * 100 + dense_out + head  # one bias per gate
    return torch_count, keras_count


@pytest.mark.parametrize(("n_features", "torch_count", "keras_count"), [(11, 53749, 53349)])
def test_reference_counts_match_hand_computed_numbers(
    n_features: int, torch_count: int, keras_count: int
) -> None:
    model = ReferenceLSTM(n_features)
    assert count_parameters(model) == torch_count
    assert keras_equivalent_count(model) == keras_count
    assert hand_count_reference(n_features) == (torch_count, keras_count)


@pytest.mark.parametrize("n_features", [1, 3, 9])
def test_reference_counts_for_other_feature_counts(n_features: int) -> None:
    model = ReferenceLSTM(n_features)
    assert (count_parameters(model), keras_equivalent_count(model)) == hand_count_reference(
        n_features
    )


def test_keras_count_handles_stacked_bidirectional_lstm_and_frozen_parameters() -> None:
    lstm = nn.LSTM(5, 8, num_layers=2, bidirectional=True)
    # layer 0: 2 directions x (4*8*(5+8) + 2*4*8); layer 1 input is 16: 2 x (4*8*(16+8) + 2*4*8)
    torch_count = 2 * (4 * 8 * 13 + 64) + 2 * (4 * 8 * 24 + 64)
    assert count_parameters(lstm) == torch_count
    assert keras_equivalent_count(lstm) == torch_count - 4 * 8 * 2 * 2
    no_bias = nn.LSTM(5, 8, bias=False)
    assert keras_equivalent_count(no_bias) == count_parameters(no_bias) == 4 * 8 * 13
    frozen = ReferenceLSTM(2)
    frozen.head.weight.requires_grad_(False)
    assert count_parameters(frozen, trainable_only=True) == count_parameters(frozen) - 30


def test_reference_architecture_layers() -> None:
    model = ReferenceLSTM(11)
    assert (model.dense_in.in_features, model.dense_in.out_features) == (11, 24)
    assert (model.lstm.input_size, model.lstm.hidden_size, model.lstm.num_layers) == (24, 100, 1)
    assert model.lstm.batch_first
    assert (model.dense_out.in_features, model.dense_out.out_features) == (100, 30)
    assert (model.head.in_features, model.head.out_features) == (30, 1)


def test_reference_forward_uses_the_last_lstm_step() -> None:
    torch.manual_seed(3)
    model = ReferenceLSTM(4).eval()
    x = torch.randn(5, 12, 4)
    with torch.no_grad():
        per_step = torch.relu(model.dense_in(x))  # time-distributed: every step, same weights
        out, _ = model.lstm(per_step)
        last = torch.relu(model.dense_out(out[:, -1, :]))
        expected = nn.functional.softplus(model.head(last)).squeeze(-1)
        torch.testing.assert_close(model(x), expected)
        mean_step = torch.relu(model.dense_out(out.mean(dim=1)))
        assert not torch.allclose(model(x), nn.functional.softplus(model.head(mean_step))[:, 0])


def test_reference_output_shape_positive_and_per_window() -> None:
    torch.manual_seed(0)
    model = ReferenceLSTM(4).eval()
    x = 3.0 * torch.randn(6, 20, 4)
    with torch.no_grad():
        y = model(x)
        alone = torch.stack([model(x[i : i + 1])[0] for i in range(6)])
    assert y.shape == (6,)
    assert torch.all(y > 0)  # softplus output
    torch.testing.assert_close(y, alone)  # no mixing across the batch
    assert y.std() > 0  # depends on the input


def test_reference_reads_the_whole_window_through_the_lstm() -> None:
    torch.manual_seed(1)
    model = ReferenceLSTM(3).eval()
    x = torch.randn(1, 20, 3)
    x_early = x.clone()
    x_early[0, 0, :] += 5.0  # only the first time step changes
    with torch.no_grad():
        assert model(x_early).item() != model(x).item()


def test_reference_gradients_reach_every_parameter() -> None:
    torch.manual_seed(2)
    model = ReferenceLSTM(3)
    model(torch.randn(8, 10, 3)).sum().backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.any(p.grad != 0), name


def test_reference_rejects_wrong_input_shapes() -> None:
    model = ReferenceLSTM(3)
    with pytest.raises(ValueError, match="expected"):
        model(torch.randn(2, 10, 4))
    with pytest.raises(ValueError, match="expected"):
        model(torch.randn(10, 3))
    with pytest.raises(ValueError):
        ReferenceLSTM(0)
