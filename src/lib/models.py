"""Networks for payload estimation, and parameter counts comparable with the thesis's Keras models.

``ReferenceLSTM`` is the network of the thesis's reference [7] (forestry-crane payload LSTM),
used in section 3.5.3 for feature shuffling (Figure 3.6): time-distributed Dense 24 (ReLU),
LSTM 100, Dense 30 (ReLU) on the last time step, and a Dense 1 softplus output. It takes
windows ``(batch, time, features)`` of scaled features and returns ``(batch,)`` payloads in
normalized target units (kg / the machine's full-scale load, see ``lib.training.TargetScale``);
softplus keeps estimates non-negative, as a payload is.

Parameter counts: a Keras LSTM has one bias vector per gate (4·hidden values), PyTorch's has two
(``bias_ih`` and ``bias_hh``, 8·hidden), which are redundant: only their sum enters the gates.
``keras_equivalent_count`` removes the extra 4·hidden per LSTM layer and direction so counts
match Keras's ``model.summary()``.
"""

from __future__ import annotations

import torch
from torch import nn

REFERENCE_DENSE_IN = 24  # time-distributed dense before the LSTM
REFERENCE_LSTM_HIDDEN = 100
REFERENCE_DENSE_OUT = 30  # dense on the LSTM's last time step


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


def count_parameters(model: nn.Module, trainable_only: bool = False) -> int:
    """Number of parameters of a PyTorch model (all, or only those requiring grad)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)


def keras_equivalent_count(model: nn.Module) -> int:
    """PyTorch count minus the redundant second LSTM bias (4·hidden per layer and direction)."""
    extra = 0
    for module in model.modules():
        if isinstance(module, nn.LSTM) and module.bias:
            directions = 2 if module.bidirectional else 1
            extra += 4 * module.hidden_size * module.num_layers * directions
    return count_parameters(model) - extra
