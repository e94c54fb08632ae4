"""lib.models: reference [7] LSTM, the search-space PayloadRegressor, fine-tuning, Keras counts."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch
from _fakes import FakeSequences
from torch import nn

from lib import models
from lib.models import (
    THESIS_BEST,
    PayloadRegressor,
    ReferenceLSTM,
    RegressorConfig,
    count_parameters,
    general_config,
    keras_equivalent_count,
    replace_head,
    set_trainable,
)
from lib.training import seed_everything, train_regressor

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


# --- PayloadRegressor: the thesis's search space -------------------------------------------

SMALL = RegressorConfig(width=0.05)


def dense(n_in: int, n_out: int) -> int:
    """Keras Dense parameters."""
    return n_in * n_out + n_out


def keras_lstm(n_in: int, hidden: int) -> int:
    """Keras LSTM parameters: 4 gates, one bias each."""
    return 4 * (n_in * hidden + hidden * hidden + hidden)


def conv1d(kernel: int, n_in: int, n_out: int) -> int:
    """Keras Conv1D parameters."""
    return kernel * n_in * n_out + n_out


def hand_keras_count_thesis_best(n_features: int, length: int) -> int:
    """Keras summary count of the thesis's best architecture, layer by layer."""
    flat = (length - 2) * 100  # valid conv, kernel 3, then Dense 100 per time step
    return (
        dense(n_features, 600)
        + keras_lstm(600, 600)
        + dense(600, 200)
        + dense(200, 250)
        + conv1d(3, 250, 300)
        + dense(300, 200)
        + dense(200, 100)
        + dense(flat, 150)
        + dense(150, 80)
        + dense(80, 80)
        + dense(80, 1)
    )


@pytest.mark.parametrize("n_features", [9, 10])
def test_thesis_best_full_width_counts_match_hand_formula(n_features: int) -> None:
    model = PayloadRegressor(THESIS_BEST, n_features, 20)
    keras = hand_keras_count_thesis_best(n_features, 20)
    assert keras_equivalent_count(model) == keras
    assert count_parameters(model) == keras + 4 * 600  # PyTorch's second LSTM bias
    assert model.flat_features == 18 * 100
    names = [name for name, _ in model.layers()]
    assert names == [
        "dense_in",
        "rnn",
        "td_dense.0",
        "td_dense.1",
        "conv",
        "td_dense_after_conv.0",
        "td_dense_after_conv.1",
        "head.0",
        "head.1",
        "head.2",
        "output",
    ]
    assert model.units == THESIS_BEST  # width 1: the actual widths are the configured ones
    with torch.no_grad():
        y = model.eval()(torch.randn(2, 20, n_features))
    assert y.shape == (2,) and torch.all(y >= 0)


def test_thesis_best_counts_for_ten_features() -> None:
    model = PayloadRegressor(THESIS_BEST, 10, 20)
    assert (count_parameters(model), keras_equivalent_count(model)) == (3_656_241, 3_653_841)


@pytest.mark.parametrize(
    "config",
    [
        SMALL,
        RegressorConfig(rnn="gru", width=0.05),
        RegressorConfig(conv_before_rnn=True, width=0.05),
        RegressorConfig(batch_norm=True, width=0.05),
        RegressorConfig(rnn="gru", conv_before_rnn=True, batch_norm=True, width=0.05),
    ],
    ids=["lstm", "gru", "conv_rnn", "batch_norm", "gru_conv_bn"],
)
def test_variants_forward_shape_non_negative_and_per_window(config: RegressorConfig) -> None:
    torch.manual_seed(0)
    model = PayloadRegressor(config, 3, 12)
    x = 3.0 * torch.randn(5, 12, 3)
    model.train()
    assert model(x).shape == (5,)
    model.eval()
    with torch.no_grad():
        y = model(x)
        alone = torch.stack([model(x[i : i + 1])[0] for i in range(5)])
    assert y.shape == (5,) and torch.all(y >= 0)
    torch.testing.assert_close(y, alone)
    assert y.std() > 0
    assert isinstance(model.rnn, nn.LSTM if config.rnn == "lstm" else nn.GRU)
    assert (model.conv_pre is not None) == config.conv_before_rnn
    n_bn = sum(isinstance(m, nn.BatchNorm1d) for _, m in model.layers())
    assert n_bn == (2 + config.conv_before_rnn if config.batch_norm else 0)


def test_keras_count_of_gru_conv_and_batch_norm_variant() -> None:
    config = RegressorConfig(rnn="gru", conv_before_rnn=True, batch_norm=True, width=0.05)
    model = PayloadRegressor(config, 4, 10)
    c = config.scaled()
    assert (c.dense_in, c.rnn_units, c.conv_filters, c.head) == (30, 30, 15, (8, 4, 4))
    gru = 3 * (15 * 30 + 30 * 30 + 2 * 30)  # reset_after: two biases, as PyTorch
    bn = 4 * 15 + 4 * 30 + 4 * 15  # gamma, beta, moving mean, moving variance
    flat = (10 - 2) * c.td_dense_after_conv[-1]
    keras = (
        dense(4, 30)
        + conv1d(3, 30, 15)
        + gru
        + bn
        + dense(30, c.td_dense[0])
        + dense(c.td_dense[0], c.td_dense[1])
        + conv1d(3, c.td_dense[1], 15)
        + dense(15, c.td_dense_after_conv[0])
        + dense(c.td_dense_after_conv[0], c.td_dense_after_conv[1])
        + dense(flat, 8)
        + dense(8, 4)
        + dense(4, 4)
        + dense(4, 1)
    )
    assert keras_equivalent_count(model) == keras
    assert count_parameters(model) == keras - 2 * (15 + 30 + 15)  # running stats are buffers
    bn_alone = nn.BatchNorm1d(7)
    assert (count_parameters(bn_alone), keras_equivalent_count(bn_alone)) == (14, 28)


def test_conv_before_rnn_keeps_the_time_axis_and_valid_conv_shrinks_it() -> None:
    model = PayloadRegressor(RegressorConfig(conv_before_rnn=True, conv_kernel=5, width=0.05), 3, 9)
    assert model.conv_length == 9 - 4
    assert model.flat_features == 5 * model.units.td_dense_after_conv[-1]
    model.eval()
    with torch.no_grad():
        assert model(torch.randn(2, 9, 3)).shape == (2,)


def test_width_scaling_rounds_half_up_and_keeps_at_least_one() -> None:
    c = RegressorConfig(width=0.01).scaled()
    assert (c.dense_in, c.rnn_units, c.conv_filters) == (6, 6, 3)
    assert c.td_dense == (2, 3) and c.td_dense_after_conv == (2, 1) and c.head == (2, 1, 1)
    assert c.width == 1.0 and c.scaled() == c
    tiny = RegressorConfig(width=1e-6).scaled()
    assert min(tiny.head + (tiny.dense_in, tiny.rnn_units)) == 1


def test_regularization_loss_positive_and_proportional_to_conv_l2() -> None:
    torch.manual_seed(0)
    a = PayloadRegressor(RegressorConfig(width=0.05, conv_l2=1e-4), 3, 8)
    torch.manual_seed(0)
    b = PayloadRegressor(RegressorConfig(width=0.05, conv_l2=3e-4), 3, 8)
    ra, rb = a.regularization_loss(), b.regularization_loss()
    assert ra.item() > 0
    torch.testing.assert_close(rb, 3 * ra)
    torch.testing.assert_close(ra, 1e-4 * a.conv.weight.pow(2).sum())
    assert (
        PayloadRegressor(RegressorConfig(width=0.05, conv_l2=0.0), 3, 8).regularization_loss() == 0
    )
    ra.backward()
    assert a.conv.weight.grad is not None and a.conv.bias.grad is None  # kernel only


def test_config_json_round_trip_and_hashable() -> None:
    config = RegressorConfig(rnn="gru", td_dense=(5,), head=(7, 3), batch_norm=True, width=0.3)
    text = json.dumps(config.to_dict())
    data = json.loads(text)
    assert data["head"] == [7, 3]
    back = RegressorConfig.from_dict(data)
    assert back == config and isinstance(back.head, tuple)
    assert hash(back) == hash(config)
    assert RegressorConfig.from_dict({}) == THESIS_BEST
    with pytest.raises(ValueError, match="unknown RegressorConfig fields"):
        RegressorConfig.from_dict({"rnn_layers": 2})


def test_clear_errors() -> None:
    with pytest.raises(ValueError, match="rnn must be one of"):
        RegressorConfig(rnn="transformer")
    for bad in (0.0, -0.5, float("nan")):
        with pytest.raises(ValueError, match="width"):
            RegressorConfig(width=bad)
    with pytest.raises(ValueError, match="dropout_before_flatten"):
        RegressorConfig(dropout_before_flatten=1.0)
    with pytest.raises(ValueError, match="head"):
        RegressorConfig(head=(3, 0))
    model = PayloadRegressor(SMALL, 3, 10)
    with pytest.raises(ValueError, match=r"expected \(batch, 10, 3\)"):
        model(torch.randn(2, 10, 4))
    with pytest.raises(ValueError, match="expected"):
        model(torch.randn(2, 11, 3))
    with pytest.raises(ValueError, match="expected"):
        model(torch.randn(10, 3))
    with pytest.raises(ValueError, match="too short"):
        PayloadRegressor(SMALL, 3, 2)
    with pytest.raises(ValueError, match="n_features"):
        PayloadRegressor(SMALL, 0, 10)


def test_general_config_variants() -> None:
    assert general_config(THESIS_BEST, "original") == THESIS_BEST
    wide = general_config(THESIS_BEST, "wide")
    assert (wide.dense_in, wide.rnn_units) == (900, 900)
    assert wide.head == (150, 80, 80, 80, 80)
    assert wide.td_dense == THESIS_BEST.td_dense and wide.conv_filters == THESIS_BEST.conv_filters
    small_wide = general_config(SMALL, "wide")
    assert small_wide.width == SMALL.width
    model = PayloadRegressor(small_wide, 3, 10)
    assert len(model.layers()) == len(PayloadRegressor(SMALL, 3, 10).layers()) + 2
    with pytest.raises(ValueError, match="original"):
        general_config(THESIS_BEST, "deep")


def test_replace_head_changes_only_the_output() -> None:
    torch.manual_seed(0)
    model = PayloadRegressor(SMALL, 3, 10)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    old_output = model.output
    torch.manual_seed(1)
    assert replace_head(model) is model
    after = model.state_dict()
    kept = {k for k in before if not k.startswith("output.")}
    assert all(torch.equal(before[k], after[k]) for k in kept)
    assert set(after) - kept == {
        "fine_tune_hidden.weight",
        "fine_tune_hidden.bias",
        "output.weight",
        "output.bias",
    }
    assert model.output is not old_output
    assert (model.fine_tune_hidden.in_features, model.fine_tune_hidden.out_features) == (
        old_output.in_features,
        15,
    )
    assert (model.output.in_features, model.output.out_features) == (15, 1)
    assert [n for n, _ in model.layers()][-2:] == ["fine_tune_hidden", "output"]
    twin = PayloadRegressor(SMALL, 3, 10)
    torch.manual_seed(1)
    replace_head(twin)
    torch.testing.assert_close(twin.output.weight, model.output.weight)  # torch's RNG
    model.eval()
    with torch.no_grad():
        y = model(torch.randn(4, 10, 3))
    assert y.shape == (4,) and torch.all(y >= 0)
    with pytest.raises(ValueError, match="already"):
        replace_head(model)


def layer_params(layer: nn.Module) -> int:
    return sum(p.numel() for p in layer.parameters())


@pytest.mark.parametrize(("variant", "n"), [("all", None), ("five", 5), ("four", 4)])
def test_set_trainable_counts_first_and_last_layers(variant: str, n: int | None) -> None:
    model = replace_head(PayloadRegressor(SMALL, 3, 10))
    layers = model.layers()
    assert len(layers) == 12
    trainable = set_trainable(model, variant)
    keep = range(len(layers)) if n is None else [*range(n), *range(len(layers) - n, len(layers))]
    assert trainable == sum(layer_params(layers[i][1]) for i in keep)
    assert trainable == count_parameters(model, trainable_only=True)
    for i, (name, layer) in enumerate(layers):
        for p in layer.parameters():
            assert p.requires_grad == (i in keep), name
    if variant == "four":
        frozen = [name for i, (name, _) in enumerate(layers) if i not in keep]
        assert frozen == ["conv", "td_dense_after_conv.0", "td_dense_after_conv.1", "head.0"]
    assert set_trainable(model, "all") == count_parameters(model)
    with pytest.raises(ValueError, match=r"\['all', 'five', 'four'\]"):
        set_trainable(model, "six")


def test_frozen_layers_do_not_change_when_trained() -> None:
    train = FakeSequences(n_logs=4, samples_per_log=20, length=8, seed=0)
    val = FakeSequences(n_logs=2, samples_per_log=20, length=8, seed=1)
    seed_everything(0)
    model = replace_head(PayloadRegressor(RegressorConfig(batch_norm=True, width=0.1), 3, 8))
    set_trainable(model, "four")
    frozen_names = {
        n for i, (n, _) in enumerate(model.layers()) if 4 <= i < len(model.layers()) - 4
    }
    assert "bn_conv" in frozen_names and "bn_rnn" not in frozen_names
    before = {k: v.clone() for k, v in model.state_dict().items()}
    train_regressor(
        model,
        train,
        val,
        epochs=1,
        batch_size=len(train),
        lr=1e-2,
        patience=1,
        seed=0,
        progress=None,
    )  # one optimizer step
    after = model.state_dict()
    for name, _ in model.layers():
        prefix = name + "."
        changed = any(
            not torch.equal(before[k], after[k])
            for k in before
            if k.startswith(prefix) and not k.endswith("num_batches_tracked")
        )
        assert changed == (name not in frozen_names), name
    assert not model.train().bn_conv.training and model.bn_rnn.training
    assert np.isfinite(model.regularization_loss().item())


def test_fine_tune_copy_leaves_the_general_model_alone():
    from lib.models import PayloadRegressor, RegressorConfig, fine_tune_copy

    general = PayloadRegressor(RegressorConfig(width=0.02), 4, 20)
    before = {k: v.clone() for k, v in general.state_dict().items()}
    a = fine_tune_copy(general, "four", seed=3)
    b = fine_tune_copy(general, "four", seed=3)
    assert general.fine_tune_hidden is None and a.fine_tune_hidden is not None
    for k, v in general.state_dict().items():
        assert torch.equal(v, before[k])
    for (k, va), vb in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert torch.equal(va, vb), k  # same seed, same new head
    frozen = [n for n, p in a.named_parameters() if not p.requires_grad]
    assert frozen and all(p.requires_grad for p in general.parameters())


def test_a_linear_output_can_go_negative_a_softplus_cannot() -> None:
    torch.manual_seed(0)
    config = models.RegressorConfig(width=0.02)
    x = torch.randn(64, 20, 3)
    soft = models.PayloadRegressor(config, 3, 20).eval()
    linear = models.PayloadRegressor(replace(config, output="linear"), 3, 20).eval()
    with torch.no_grad():
        soft.output.bias.fill_(-5.0)  # a negative pre-activation
    linear.load_state_dict(soft.state_dict())  # the same weights, another activation
    with torch.no_grad():
        raw = linear(x)
        assert (soft(x) >= 0).all() and (raw < 0).any()
        torch.testing.assert_close(soft(x), torch.nn.functional.softplus(raw))
    assert models.RegressorConfig.from_dict(replace(config, output="linear").to_dict()) == replace(
        config, output="linear"
    )
    with pytest.raises(ValueError, match="output must be one of"):
        models.RegressorConfig(output="tanh")
