"""Networks for payload estimation, and parameter counts comparable with the thesis's Keras models.

All models take windows ``(batch, time, features)`` of scaled features and return ``(batch,)``
payloads in normalized target units (kg / the machine's full-scale load, see
``lib.training.TargetScale``); a softplus output keeps estimates non-negative, as a payload is.

``ReferenceLSTM`` is the network of the thesis's reference [7] (forestry-crane payload LSTM),
used in section 3.5.3 for feature shuffling (Figure 3.6): time-distributed Dense 24 (ReLU),
LSTM 100, Dense 30 (ReLU) on the last time step, and a Dense 1 softplus output.

``PayloadRegressor`` builds one architecture of the thesis's search space (3.2: LSTM or GRU
layers, convolutional layers combined with recurrent ones, batch normalization, dropout) from a
``RegressorConfig``. Its default, ``THESIS_BEST``, is the thesis's best architecture:
TD Dense 600 -> LSTM 600 -> TD Dense 200 -> TD Dense 250 -> Conv1D 300 (k 3, L2) -> Dense 200
-> Dense 100 -> Dropout 0.3 -> Flatten -> Dropout 0.2 -> Dense 150 -> Dense 80 -> Dense 80 ->
Dense 1 (softplus); ReLU everywhere else. Choices and departures:

- The thesis's LSTM "used a sigmoid activation function". PyTorch's ``nn.LSTM`` has a fixed tanh
  cell/output activation, so the standard LSTM (and GRU) is used.
- The conv after the RNN uses "valid" padding (Keras's default): the time axis shrinks by
  ``kernel - 1``, so Flatten sees ``(length - (kernel - 1)) * channels`` values (time-major, as
  Keras flattens ``(time, channels)``). The optional conv before the RNN (the "Conv+RNN" family,
  ``conv_before_rnn``) uses "same" padding, ``conv_filters`` channels and sits between the input
  Dense and the RNN.
- ``conv_l2`` is a Keras-style kernel regularizer, ``conv_l2 * sum(w**2)`` over every conv's
  kernel (not its bias), returned by ``regularization_loss()`` (added by ``train_regressor``).
- ``batch_norm`` puts a BatchNorm1d over channels after the RNN and after every (activated) conv.
- Weights use PyTorch's default initialization, not Keras's glorot-uniform / orthogonal.
- ``width`` multiplies every layer width (round half up, at least 1) for cheap CPU profiles.

Layers, as fine-tuning counts them (``PayloadRegressor.layers()``): each weight-bearing module is
one Keras-equivalent layer: every Linear (a time-distributed Dense is one layer), LSTM, GRU,
Conv1d and BatchNorm1d. Dropout and Flatten hold no weights and are not listed.

Parameter counts: a Keras LSTM has one bias vector per gate (4·hidden values), PyTorch's has two
(``bias_ih`` and ``bias_hh``, 8·hidden), which are redundant: only their sum enters the gates.
``keras_equivalent_count`` removes the extra 4·hidden per LSTM layer and direction so counts
match Keras's ``model.summary()``. A Keras GRU with ``reset_after=True`` (the TF2 default) is the
same cell as PyTorch's GRU and also holds two bias vectors (shape ``(2, 3·hidden)``), so GRUs need
no correction. A Keras BatchNormalization counts 4 values per channel (gamma, beta and the
non-trainable moving mean and variance); PyTorch's parameters are only weight and bias (the
running statistics are buffers), so 2·channels are added per BatchNorm tracking running stats.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import torch
from torch import nn

REFERENCE_DENSE_IN = 24  # time-distributed dense before the LSTM
REFERENCE_LSTM_HIDDEN = 100
REFERENCE_DENSE_OUT = 30  # dense on the LSTM's last time step

RNN_KINDS = ("lstm", "gru")
GENERAL_VARIANTS = ("original", "wide")
TRAINABLE_VARIANTS = {"all": None, "five": 5, "four": 4}  # None: every layer trains
WIDE_TOP_FACTOR = 1.5  # "wide" general model: dense_in and rnn_units x 1.5
WIDE_EXTRA_HEAD_LAYERS = 2  # "wide" general model: two more Dense layers at the bottom
FINE_TUNE_HIDDEN = 15  # thesis 3.3.2: neurons of the Dense layer that replaces the output


class ReferenceLSTM(nn.Module):
    """Dense 24 (ReLU, per time step) -> LSTM 100 -> Dense 30 (ReLU) -> Dense 1 (softplus)."""

    def __init__(self, n_features: int) -> None:
        super().__init__()
        if n_features < 1:
            raise ValueError(f"n_features must be >= 1, got {n_features}")
        self.n_features = int(n_features)
        # nn.Linear acts on the last axis, so on (batch, time, features) it is time-distributed.
        self.dense_in = nn.Linear(self.n_features, REFERENCE_DENSE_IN)
        self.lstm = nn.LSTM(REFERENCE_DENSE_IN, REFERENCE_LSTM_HIDDEN, batch_first=True)
        self.dense_out = nn.Linear(REFERENCE_LSTM_HIDDEN, REFERENCE_DENSE_OUT)
        self.head = nn.Linear(REFERENCE_DENSE_OUT, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Windows (batch, time, features) -> payload (batch,) in normalized target units."""
        if x.ndim != 3 or x.shape[-1] != self.n_features:
            raise ValueError(
                f"expected (batch, time, {self.n_features}) input, got {tuple(x.shape)}"
            )
        h = torch.relu(self.dense_in(x))
        out, _ = self.lstm(h)
        h = torch.relu(self.dense_out(out[:, -1, :]))
        return nn.functional.softplus(self.head(h)).squeeze(-1)


def _scale_width(units: int, width: float) -> int:
    """Layer width times the multiplier, rounded half up, at least 1."""
    return max(1, math.floor(units * width + 0.5))


OUTPUTS = ("softplus", "linear")
"""Output activation: softplus keeps a payload estimate >= 0 (the thesis); a residual over the
mechanical estimate (``lib.targets``) is signed, so it needs a linear output."""

_BATCH_NORMS = (nn.BatchNorm1d, nn.BatchNorm2d, nn.BatchNorm3d, nn.SyncBatchNorm)
_WIDTH_FIELDS = ("dense_in", "rnn_units", "conv_filters")
_WIDTH_TUPLE_FIELDS = ("td_dense", "td_dense_after_conv", "head")


@dataclass(frozen=True)
class RegressorConfig:
    """One architecture of the thesis's search space (3.2); defaults: the best one, full width."""

    rnn: str = "lstm"
    conv_before_rnn: bool = False
    dense_in: int = 600
    rnn_units: int = 600
    td_dense: tuple[int, ...] = (200, 250)
    conv_filters: int = 300
    conv_kernel: int = 3
    conv_l2: float = 1e-4
    td_dense_after_conv: tuple[int, ...] = (200, 100)
    dropout_before_flatten: float = 0.3
    dropout_after_flatten: float = 0.2
    head: tuple[int, ...] = (150, 80, 80)
    batch_norm: bool = False
    width: float = 1.0
    output: str = "softplus"  # OUTPUTS: softplus for a payload (>= 0), linear for a residual

    def __post_init__(self) -> None:
        for name in _WIDTH_TUPLE_FIELDS:  # lists (e.g. from JSON) become hashable tuples
            object.__setattr__(self, name, tuple(int(u) for u in getattr(self, name)))
        if self.rnn not in RNN_KINDS:
            raise ValueError(f"rnn must be one of {RNN_KINDS}, got {self.rnn!r}")
        if self.output not in OUTPUTS:
            raise ValueError(f"output must be one of {OUTPUTS}, got {self.output!r}")
        if not (math.isfinite(self.width) and self.width > 0):
            raise ValueError(f"width must be finite and > 0, got {self.width}")
        for name in _WIDTH_FIELDS:
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in _WIDTH_TUPLE_FIELDS:
            if any(u < 1 for u in getattr(self, name)):
                raise ValueError(f"every width in {name} must be >= 1, got {getattr(self, name)}")
        if self.conv_kernel < 1:
            raise ValueError(f"conv_kernel must be >= 1, got {self.conv_kernel}")
        if not self.conv_l2 >= 0:
            raise ValueError(f"conv_l2 must be >= 0, got {self.conv_l2}")
        for name in ("dropout_before_flatten", "dropout_after_flatten"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"{name} must be in [0, 1), got {getattr(self, name)}")

    def scaled(self) -> RegressorConfig:
        """The same architecture with ``width`` applied to every layer width (and width 1)."""
        changes: dict[str, Any] = {
            n: _scale_width(getattr(self, n), self.width) for n in _WIDTH_FIELDS
        }
        for name in _WIDTH_TUPLE_FIELDS:
            changes[name] = tuple(_scale_width(u, self.width) for u in getattr(self, name))
        return replace(self, width=1.0, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (tuples as lists), e.g. for optuna user attrs or checkpoint extras."""
        out = asdict(self)
        for name in _WIDTH_TUPLE_FIELDS:
            out[name] = list(out[name])
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RegressorConfig:
        """Inverse of ``to_dict``; missing keys take defaults, unknown keys are an error."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown RegressorConfig fields {unknown}; known: {sorted(known)}")
        return cls(**data)


THESIS_BEST = RegressorConfig()


class PayloadRegressor(nn.Module):
    """The thesis's search-space network for one ``RegressorConfig`` (see the module docstring)."""

    def __init__(self, config: RegressorConfig, n_features: int, length: int) -> None:
        super().__init__()
        if n_features < 1:
            raise ValueError(f"n_features must be >= 1, got {n_features}")
        if length - (config.conv_kernel - 1) < 1:
            raise ValueError(
                f"length {length} is too short for a valid conv of kernel {config.conv_kernel}"
            )
        self.config = config
        self.n_features = int(n_features)
        self.length = int(length)
        c = config.scaled()
        self.units = c  # actual widths
        self.batch_norm = c.batch_norm

        self.dense_in = nn.Linear(self.n_features, c.dense_in)
        rnn_in = c.dense_in
        self.conv_pre: nn.Conv1d | None = None
        self.bn_pre: nn.BatchNorm1d | None = None
        if c.conv_before_rnn:
            self.conv_pre = nn.Conv1d(c.dense_in, c.conv_filters, c.conv_kernel, padding="same")
            self.bn_pre = nn.BatchNorm1d(c.conv_filters) if c.batch_norm else None
            rnn_in = c.conv_filters
        rnn_cls = nn.LSTM if c.rnn == "lstm" else nn.GRU
        self.rnn = rnn_cls(rnn_in, c.rnn_units, batch_first=True)
        self.bn_rnn = nn.BatchNorm1d(c.rnn_units) if c.batch_norm else None
        self.td_dense = nn.ModuleList()
        width = c.rnn_units
        for units in c.td_dense:
            self.td_dense.append(nn.Linear(width, units))
            width = units
        self.conv = nn.Conv1d(width, c.conv_filters, c.conv_kernel)  # "valid" padding
        self.bn_conv = nn.BatchNorm1d(c.conv_filters) if c.batch_norm else None
        self.td_dense_after_conv = nn.ModuleList()
        width = c.conv_filters
        for units in c.td_dense_after_conv:
            self.td_dense_after_conv.append(nn.Linear(width, units))
            width = units
        self.dropout_before_flatten = nn.Dropout(c.dropout_before_flatten)
        self.conv_length = self.length - (c.conv_kernel - 1)
        self.flat_features = self.conv_length * width
        self.dropout_after_flatten = nn.Dropout(c.dropout_after_flatten)
        self.head = nn.ModuleList()
        width = self.flat_features
        for units in c.head:
            self.head.append(nn.Linear(width, units))
            width = units
        self.fine_tune_hidden: nn.Linear | None = None  # set by replace_head
        self.output = nn.Linear(width, 1)

    def layers(self) -> list[tuple[str, nn.Module]]:
        """Weight-bearing Keras-equivalent layers, input to output (what fine-tuning counts)."""
        out: list[tuple[str, nn.Module]] = [("dense_in", self.dense_in)]
        if self.conv_pre is not None:
            out.append(("conv_pre", self.conv_pre))
        if self.bn_pre is not None:
            out.append(("bn_pre", self.bn_pre))
        out.append(("rnn", self.rnn))
        if self.bn_rnn is not None:
            out.append(("bn_rnn", self.bn_rnn))
        out += [(f"td_dense.{i}", m) for i, m in enumerate(self.td_dense)]
        out.append(("conv", self.conv))
        if self.bn_conv is not None:
            out.append(("bn_conv", self.bn_conv))
        out += [(f"td_dense_after_conv.{i}", m) for i, m in enumerate(self.td_dense_after_conv)]
        out += [(f"head.{i}", m) for i, m in enumerate(self.head)]
        if self.fine_tune_hidden is not None:
            out.append(("fine_tune_hidden", self.fine_tune_hidden))
        out.append(("output", self.output))
        return out

    def regularization_loss(self) -> torch.Tensor:
        """Keras-style L2 on the conv kernels: conv_l2 * sum(w**2) (biases are not penalized)."""
        penalty = self.conv.weight.pow(2).sum()
        if self.conv_pre is not None:
            penalty = penalty + self.conv_pre.weight.pow(2).sum()
        return self.config.conv_l2 * penalty

    def train(self, mode: bool = True) -> PayloadRegressor:
        """Set train/eval mode; a fully frozen BatchNorm stays in eval mode, as in Keras."""
        super().train(mode)
        if mode:
            for _, layer in self.layers():
                params = list(layer.parameters())
                frozen = bool(params) and not any(p.requires_grad for p in params)
                if isinstance(layer, nn.BatchNorm1d) and frozen:
                    layer.eval()  # frozen: running statistics are not updated either
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Windows (batch, length, n_features) -> payload (batch,) in normalized target units."""
        if x.ndim != 3 or x.shape[1] != self.length or x.shape[2] != self.n_features:
            raise ValueError(
                f"expected (batch, {self.length}, {self.n_features}) input, got {tuple(x.shape)}"
            )
        h = torch.relu(self.dense_in(x))  # (batch, time, channels) throughout, but in convs
        if self.conv_pre is not None:
            h = torch.relu(self.conv_pre(h.transpose(1, 2)))
            if self.bn_pre is not None:
                h = self.bn_pre(h)
            h = h.transpose(1, 2)
        h, _ = self.rnn(h)
        if self.bn_rnn is not None:
            h = self.bn_rnn(h.transpose(1, 2)).transpose(1, 2)
        for layer in self.td_dense:
            h = torch.relu(layer(h))
        h = torch.relu(self.conv(h.transpose(1, 2)))
        if self.bn_conv is not None:
            h = self.bn_conv(h)
        h = h.transpose(1, 2)
        for layer in self.td_dense_after_conv:
            h = torch.relu(layer(h))
        h = self.dropout_before_flatten(h)
        h = h.flatten(1)  # time-major, as Keras's Flatten on (time, channels)
        h = self.dropout_after_flatten(h)
        for layer in self.head:
            h = torch.relu(layer(h))
        if self.fine_tune_hidden is not None:
            h = torch.relu(self.fine_tune_hidden(h))
        out = self.output(h)
        if self.config.output == "softplus":
            out = nn.functional.softplus(out)
        return out.squeeze(-1)


def general_config(base: RegressorConfig, variant: str) -> RegressorConfig:
    """General-model variant of thesis 3.3.1: "original" (unchanged) or "wide".

    "wide": "the number of neurons in the top layers was increased and additional dense layers
    were added at the bottom". Read with thesis Figure 3.2 (input at the top): dense_in and
    rnn_units x 1.5 (round half up), and the head gains two Dense layers of its last width.
    """
    if variant not in GENERAL_VARIANTS:
        raise ValueError(f"variant must be one of {GENERAL_VARIANTS}, got {variant!r}")
    if variant == "original":
        return base
    if not base.head:
        raise ValueError("the 'wide' variant extends the head, which is empty in this config")
    return replace(
        base,
        dense_in=_scale_width(base.dense_in, WIDE_TOP_FACTOR),
        rnn_units=_scale_width(base.rnn_units, WIDE_TOP_FACTOR),
        head=base.head + (base.head[-1],) * WIDE_EXTRA_HEAD_LAYERS,
    )


def replace_head(model: PayloadRegressor, hidden: int = FINE_TUNE_HIDDEN) -> PayloadRegressor:
    """Fine-tuning head (thesis 3.3.2), in place: output -> Dense(hidden, ReLU) + new Dense(1).

    Both new layers are initialized with torch's current RNG (seed before calling for
    reproducibility) and placed on the old output's device; the output activation stays.
    ``hidden`` is not scaled by the config's width. Raises if the head was already replaced.
    """
    if hidden < 1:
        raise ValueError(f"hidden must be >= 1, got {hidden}")
    if model.fine_tune_hidden is not None:
        raise ValueError("the model's head was already replaced")
    old = model.output
    device, dtype = old.weight.device, old.weight.dtype
    model.fine_tune_hidden = nn.Linear(old.in_features, hidden).to(device=device, dtype=dtype)
    model.output = nn.Linear(hidden, 1).to(device=device, dtype=dtype)
    return model


def set_trainable(model: PayloadRegressor, variant: str) -> int:
    """Fine-tuning variant (thesis 3.3.2): train "all" layers, or only the first and last N.

    "five"/"four": every layer of ``model.layers()`` except the first N and the last N (N = 5 or
    4; the last N include a replaced head) is frozen (requires_grad False; a frozen BatchNorm
    also stops updating its running statistics). Returns the number of trainable parameters.
    """
    if variant not in TRAINABLE_VARIANTS:
        raise ValueError(f"variant must be one of {sorted(TRAINABLE_VARIANTS)}, got {variant!r}")
    n = TRAINABLE_VARIANTS[variant]
    layers = model.layers()
    for i, (_, layer) in enumerate(layers):
        trainable = n is None or i < n or i >= len(layers) - n
        for p in layer.parameters():
            p.requires_grad_(trainable)
    model.train(model.training)  # re-applies the frozen-BatchNorm eval mode
    return count_parameters(model, trainable_only=True)


def fine_tune_copy(
    general: PayloadRegressor, variant: str, seed: int, hidden: int = FINE_TUNE_HIDDEN
) -> PayloadRegressor:
    """A fine-tuning model (thesis 3.3.2): a deep copy of ``general`` (never modified) with the
    new Dense(hidden) + output head, seeded, and ``set_trainable(variant)`` applied."""
    model = copy.deepcopy(general)
    torch.manual_seed(seed)
    replace_head(model, hidden)
    set_trainable(model, variant)
    return model


def count_parameters(model: nn.Module, trainable_only: bool = False) -> int:
    """Number of parameters of a PyTorch model (all, or only those requiring grad)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)


def keras_equivalent_count(model: nn.Module) -> int:
    """PyTorch count made comparable with Keras's summary: LSTM bias and BatchNorm stats fixed.

    LSTM: minus the redundant second bias (4·hidden per layer and direction). GRU: unchanged
    (Keras reset_after=True also has two biases). BatchNorm: plus 2·channels (moving mean/var).
    """
    correction = 0
    for module in model.modules():
        if isinstance(module, nn.LSTM) and module.bias:
            directions = 2 if module.bidirectional else 1
            correction -= 4 * module.hidden_size * module.num_layers * directions
        elif isinstance(module, _BATCH_NORMS) and module.track_running_stats:
            correction += 2 * module.num_features
    return count_parameters(model) + correction
