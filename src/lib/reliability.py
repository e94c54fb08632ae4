"""Sensor-data reliability classifiers (thesis 3.4, 4.4): CNN, autoencoder (AE), TL-CNN, gating.

A window is *reliable* when the payload estimator's error on it is below 1 % of the machine's
full-scale load (1%RER, strict as in ``lib.metrics``). ``normalized_error`` is that error in
units of the allowed error (1.0 = exactly 1 % of full scale); ``reliable`` is ``< 1``.
Positive class (as in ``lib.metrics``): "reliable", the window is passed on to the estimator,
so a false positive is an unreliable window let through and FPR = FP / (FP + TN).

Units of the CNN (3.4.1): ``error_targets`` stores as each window's label (kg) the estimator's
absolute error in kg, ``normalized_error * 0.01 * full_scale_kg``; ``lib.training`` divides
labels by full scale, so the trained output of ``ReliabilityCNN`` is ``normalized_error * 0.01``
(the error as a fraction of full scale, APE_max), ``predict_kg`` gives the predicted absolute
error in kg, train_regressor's "MAE kg" is the MAE of that predicted error in kg, and
``predict_normalized_error`` divides back to units of the allowed error. The network computes
``0.01 * softplus(z)`` so its pre-activation stays of order one.

AE (3.4.2): trained on reliable windows only (``select_windows``); the score is the per-window
reconstruction MSE, higher = less typical = unreliable. Thresholds on either score are chosen
for the highest validation accuracy (``best_threshold``); ``classify`` applies one.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from numpy.typing import ArrayLike
from torch import nn

from lib.metrics import RER_THRESHOLD, bool_1d, finite_1d
from lib.training import (
    PREDICT_BATCH_SIZE,
    EpochStats,
    as_batch,
    batch_indices,
    check_fit_args,
    choose_device,
    fit_epochs,
    inference,
    predict_kg,
    resolve_device,
)

if TYPE_CHECKING:
    from lib.datasets import SequenceData

ALLOWED_ERROR_FRACTION = RER_THRESHOLD
"""Allowed estimation error as a fraction of full scale (0.01, eq 3.26)."""


# ---------------------------------------------------------------------------------------------
# validation helpers


def _full_scale(full_scale_kg: ArrayLike, n: int) -> np.ndarray:
    """Full-scale load per window (a scalar is broadcast), positive and finite."""
    scale = np.asarray(full_scale_kg, dtype=np.float64)
    if scale.ndim == 0:
        scale = np.full(n, float(scale))
    if scale.shape != (n,):
        raise ValueError(f"full_scale_kg has shape {scale.shape}, expected () or ({n},)")
    if not np.all(np.isfinite(scale)) or np.any(scale <= 0):
        raise ValueError("full_scale_kg must be positive and finite")
    return scale


# ---------------------------------------------------------------------------------------------
# labels (3.4.1)


def normalized_error(
    pred_kg: ArrayLike, true_kg: ArrayLike, full_scale_kg: ArrayLike
) -> np.ndarray:
    """|pred - true| in units of the allowed error 0.01 * full scale (1.0 = exactly allowed).

    Computed as APE_max / 0.01 (same rounding as ``lib.metrics.ape_max``), so ``reliable`` agrees
    bit for bit with ``lib.metrics.reliability_labels``. ``full_scale_kg``: scalar or per window.
    """
    pred = finite_1d("pred_kg", pred_kg)
    true = finite_1d("true_kg", true_kg)
    if pred.shape != true.shape:
        raise ValueError(f"shape mismatch: pred_kg {pred.shape} vs true_kg {true.shape}")
    scale = _full_scale(full_scale_kg, pred.shape[0])
    return (np.abs(true - pred) / scale) / ALLOWED_ERROR_FRACTION


def reliable(normalized: ArrayLike) -> np.ndarray:
    """True where the normalized error is below 1 (strict, as 1%RER in ``lib.metrics``)."""
    values = np.asarray(normalized, dtype=np.float64)
    if values.ndim != 1:
        raise ValueError(f"normalized must be one-dimensional, got shape {values.shape}")
    if np.any(np.isnan(values)):
        raise ValueError("normalized contains NaN")
    return values < 1.0


def error_targets(data: SequenceData, normalized_error: ArrayLike) -> SequenceData:
    """Copy of ``data`` labelled for the CNN: window label (kg) = normalized error * 0.01 * FS.

    That label is the estimator's absolute error in kg, so ``train_regressor`` (label / full
    scale) trains the CNN output to ``normalized_error * 0.01``. Labels live on each window's last
    sample; rows that label no window are NaN so a stale payload can never be read as an error.
    Distinct windows must have distinct last rows (i.e. distinct starts), else ValueError: two
    windows could not carry different errors. Features are shared with ``data``.
    """
    n = len(data)
    if n == 0:
        raise ValueError("error_targets: data holds no window")
    values = finite_1d("normalized_error", normalized_error)
    if values.shape[0] != n:
        raise ValueError(f"normalized_error has {values.shape[0]} values for {n} windows")
    if np.any(values < 0):
        raise ValueError("normalized_error must be >= 0")
    last = np.asarray(data.starts, dtype=np.int64) + (data.length - 1)
    if np.unique(last).size != n:
        raise ValueError(
            "error_targets: windows share a last row (duplicate starts); each window needs its "
            "own label row"
        )
    scale_kg = np.asarray(data.full_scale_kg(), dtype=np.float64)
    targets = np.full(data.targets_kg.shape[0], np.nan, dtype=np.float32)
    targets[last] = (values * ALLOWED_ERROR_FRACTION * scale_kg).astype(np.float32)
    return replace(data, targets_kg=targets, feature_names=list(data.feature_names))


def select_windows(data: SequenceData, mask: ArrayLike) -> SequenceData:
    """The windows of ``data`` where ``mask`` is True (e.g. reliable ones to train the AE).

    Samples and logs are shared with ``data``, only the window starts are subset.
    """
    keep = bool_1d("mask", mask, len(data))
    if not keep.any():
        raise ValueError("select_windows: mask keeps no window")
    return replace(
        data, starts=np.asarray(data.starts)[keep], feature_names=list(data.feature_names)
    )


# ---------------------------------------------------------------------------------------------
# CNN classifier (4.4, figure 4.6)


def _scaled(n: int, width: float) -> int:
    """Units of a layer of nominal size n under the width multiplier (at least 1)."""
    return max(1, round(n * width))


class ReliabilityCNN(nn.Module):
    """11 layers: [TD Dense 64, Conv1d 64 k3, Dropout .4] x (64, 48, 32), Flatten, Dense 1.

    ReLU everywhere but the softplus output; valid padding (Keras default), so ``length`` >= 7.
    Input (batch, time, features); output (batch,) predicted normalized error * 0.01 (fraction of
    full scale, the unit ``train_regressor`` trains in), computed as ``0.01 * softplus(z)``.
    """

    def __init__(
        self,
        n_features: int,
        length: int = 20,
        width: float = 1.0,
        dropout: float = 0.4,
        kernel_size: int = 3,
    ) -> None:
        super().__init__()
        if n_features < 1 or width <= 0 or not 0 <= dropout < 1 or kernel_size < 1:
            raise ValueError("need n_features >= 1, width > 0, 0 <= dropout < 1, kernel >= 1")
        out_length = length - 3 * (kernel_size - 1)
        if out_length < 1:
            raise ValueError(f"length {length} too short for three valid convolutions")
        self.n_features = n_features
        self.length = length
        self.dense = nn.ModuleList()
        self.conv = nn.ModuleList()
        self.drop = nn.ModuleList()
        channels = n_features
        for units in (64, 48, 32):
            size = _scaled(units, width)
            self.dense.append(nn.Linear(channels, size))
            self.conv.append(nn.Conv1d(size, size, kernel_size))
            self.drop.append(nn.Dropout(dropout))
            channels = size
        self.head = nn.Linear(channels * out_length, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(batch, time, features) -> (batch,) normalized error * 0.01."""
        if x.ndim != 3 or x.shape[1] != self.length or x.shape[2] != self.n_features:
            raise ValueError(
                f"expected input (batch, {self.length}, {self.n_features}), got {tuple(x.shape)}"
            )
        h = x
        for dense, conv, drop in zip(self.dense, self.conv, self.drop, strict=True):
            h = torch.relu(dense(h))  # time-distributed: Linear acts on the last dim
            h = torch.relu(conv(h.transpose(1, 2))).transpose(1, 2)
            h = drop(h)
        # Flatten in Keras order (time-major, channels last) so a ported weight matrix fits.
        z = self.head(h.reshape(h.shape[0], -1)).squeeze(-1)
        return ALLOWED_ERROR_FRACTION * nn.functional.softplus(z)


def predict_normalized_error(
    model: nn.Module,
    data: SequenceData,
    batch_size: int = PREDICT_BATCH_SIZE,
    device: torch.device | str | None = None,
) -> np.ndarray:
    """Predicted normalized error per window (1.0 = allowed error) of a CNN trained on
    ``error_targets`` labels; ``data`` may be the original or the relabelled set."""
    predicted_error_kg = predict_kg(model, data, batch_size=batch_size, device=device)
    scale_kg = np.asarray(data.full_scale_kg(), dtype=np.float64)
    return predicted_error_kg / (ALLOWED_ERROR_FRACTION * scale_kg)


def transfer_classifier(general: ReliabilityCNN) -> ReliabilityCNN:
    """TL-CNN (3.4.3): an independent copy of the general classifier, every layer trainable,
    to fine-tune on one machine with ``train_regressor`` (the general one stays untouched)."""
    tuned = copy.deepcopy(general)
    for parameter in tuned.parameters():
        parameter.requires_grad_(True)
    tuned.train()
    return tuned


# ---------------------------------------------------------------------------------------------
# autoencoder (4.4, figure 4.8)


class DenseAutoencoder(nn.Module):
    """Flattened window -> Dense 16, 8, 4 -> Dense 8, 16, length*features; Dropout .2 between.

    ReLU on every layer but the output: the thesis says "all layers used ReLU", but a ReLU output
    cannot reproduce the negative values of robust-scaled features, so the output is linear.
    Input and output (batch, time, features).
    """

    def __init__(self, n_features: int, length: int = 20, dropout: float = 0.2) -> None:
        super().__init__()
        if n_features < 1 or length < 1 or not 0 <= dropout < 1:
            raise ValueError("need n_features >= 1, length >= 1, 0 <= dropout < 1")
        self.n_features = n_features
        self.length = length
        size = n_features * length
        self.encoder = nn.Sequential(
            nn.Linear(size, 16),
            nn.ReLU(),
            nn.Dropout(dropout),
            nn.Linear(16, 8),
            nn.ReLU(),
            nn.Dropout(dropout),
            nn.Linear(8, 4),
            nn.ReLU(),
        )
        self.decoder = nn.Sequential(
            nn.Linear(4, 8),
            nn.ReLU(),
            nn.Dropout(dropout),
            nn.Linear(8, 16),
            nn.ReLU(),
            nn.Dropout(dropout),
            nn.Linear(16, size),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(batch, time, features) -> reconstruction of the same shape."""
        if x.ndim != 3 or x.shape[1] != self.length or x.shape[2] != self.n_features:
            raise ValueError(
                f"expected input (batch, {self.length}, {self.n_features}), got {tuple(x.shape)}"
            )
        return self.decoder(self.encoder(x.reshape(x.shape[0], -1))).reshape(x.shape)


def reconstruction_error(
    model: nn.Module,
    data: SequenceData,
    batch_size: int = PREDICT_BATCH_SIZE,
    device: torch.device | str | None = None,
) -> np.ndarray:
    """Per-window reconstruction MSE (mean over time and features, squared feature units).

    Eval mode, no grad, batches of ``batch_size`` windows; the AE's unreliability score.
    """
    if batch_size < 1:
        raise ValueError("batch_size must be >= 1")
    n = len(data)
    if n == 0:
        raise ValueError("reconstruction_error: data holds no window")
    device = resolve_device(model, device)
    model.to(device)
    out = np.empty(n, dtype=np.float64)
    with inference(model):
        for idx in batch_indices(n, batch_size):
            x = as_batch(data.windows(idx), device)
            out[idx] = ((model(x) - x) ** 2).mean(dim=(1, 2)).double().cpu().numpy()
    return out


def train_autoencoder(
    model: nn.Module,
    train: SequenceData,
    val: SequenceData,
    *,
    epochs: int,
    batch_size: int,
    lr: float,
    patience: int,
    seed: int,
    max_train_windows: int | None = None,
    device: torch.device | str | None = None,
    progress: Callable[[str], None] | None = print,
) -> dict[str, Any]:
    """Fit the AE with Adam + MSE; early stopping on val reconstruction MSE, best weights kept.

    Pass only reliable windows (``select_windows``), thesis 3.4.2. Batches are materialized one
    at a time with ``windows(idx)``; ``seed`` drives the shuffle and dropout, weight init is the
    caller's. ``max_train_windows`` caps windows per epoch (a fresh random subset each epoch).
    Returns ``history`` (per epoch: train_mse, val_mse, seconds), ``best_epoch`` (1-based),
    ``best_val_mse``, ``stopped_early`` and ``seconds``.
    """
    check_fit_args(train, val, epochs, batch_size, patience, max_train_windows)
    device = torch.device(device) if device is not None else choose_device()
    model.to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)

    def step(idx: np.ndarray) -> torch.Tensor:
        x = as_batch(train.windows(idx), device)
        loss = nn.functional.mse_loss(model(x), x)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        return loss.detach().double() * idx.size  # summed per-window MSE of the batch

    history: list[dict[str, float]] = []

    def on_epoch(e: EpochStats) -> None:
        history.append(
            {"epoch": e.epoch, "train_mse": e.train, "val_mse": e.val, "seconds": e.seconds}
        )
        if progress is not None:
            progress(
                f"epoch {e.epoch:3d}/{epochs}  train MSE {e.train:.5f}  val MSE {e.val:.5f}  "
                f"{e.seconds:6.1f} s{'  *' if e.improved else ''}"
            )

    fit = fit_epochs(
        model,
        len(train),
        epochs=epochs,
        batch_size=batch_size,
        patience=patience,
        seed=seed,
        max_train_windows=max_train_windows,
        device=device,
        step=step,
        validate=lambda: float(np.mean(reconstruction_error(model, val, device=device))),
        metric="MSE",
        on_epoch=on_epoch,
    )
    return {
        "history": history,
        "best_epoch": fit.best_epoch,
        "best_val_mse": fit.best_val,
        "stopped_early": fit.stopped_early,
        "seconds": fit.seconds,
    }


# ---------------------------------------------------------------------------------------------
# thresholds


def best_threshold(
    score: ArrayLike, reliable_true: ArrayLike, higher_means_unreliable: bool = True
) -> tuple[float, float]:
    """(threshold, accuracy_pct) with the highest accuracy of ``classify`` on these windows.

    Every distinct cut of the sorted scores is evaluated with cumulative sums (O(n log n)); the
    threshold is the midpoint between the two scores around the cut (just beside the extreme
    score when everything or nothing is reliable). Ties: the cut that calls the fewest windows
    reliable wins, the conservative choice that never raises FPR.
    """
    values = finite_1d("score", score)
    truth = bool_1d("reliable_true", reliable_true, values.shape[0])
    s = values if higher_means_unreliable else -values  # now: reliable iff s < threshold
    order = np.argsort(s, kind="stable")
    s, truth_sorted = s[order], truth[order]
    n = s.shape[0]
    group_end = np.append(np.flatnonzero(np.diff(s) != 0), n - 1)  # last index per value
    reliable_upto = np.concatenate([[0], np.cumsum(truth_sorted)[group_end]])
    count_upto = np.concatenate([[0], group_end + 1])
    n_unreliable = n - int(np.count_nonzero(truth))
    # cut k: the k smallest distinct values are called reliable
    correct = reliable_upto + n_unreliable - (count_upto - reliable_upto)
    k = int(np.argmax(correct))  # first maximum = fewest windows called reliable
    uniq = s[group_end]
    if k == 0:
        threshold = float(uniq[0])
    elif k == uniq.shape[0]:
        threshold = float(np.nextafter(uniq[-1], np.inf))
    else:
        low, high = float(uniq[k - 1]), float(uniq[k])
        mid = low / 2 + high / 2  # no overflow; lies in [low, high]
        threshold = mid if mid > low else high
    if not higher_means_unreliable:
        threshold = -threshold
    return threshold, float(100.0 * correct[k] / n)


def classify(
    score: ArrayLike, threshold: float, higher_means_unreliable: bool = True
) -> np.ndarray:
    """Predicted reliable: ``score < threshold`` (``score > threshold`` for a score where
    higher means more reliable)."""
    values = finite_1d("score", score)
    if math.isnan(threshold):
        raise ValueError("threshold is NaN")
    return values < threshold if higher_means_unreliable else values > threshold


# ---------------------------------------------------------------------------------------------
# gating (5.6)


def gate_summary(
    pred_kg: ArrayLike, true_kg: ArrayLike, full_scale_kg: ArrayLike, keep: ArrayLike
) -> dict[str, float | int | None]:
    """End-to-end effect of passing only ``keep`` windows to the estimator (thesis 5.6).

    ``coverage_pct`` share kept; 1%RER and MAE over all windows and over the kept ones; kept
    values are None (JSON null, never NaN) when nothing is kept.
    """
    error = normalized_error(pred_kg, true_kg, full_scale_kg)
    pred = np.asarray(pred_kg, dtype=np.float64)
    true = np.asarray(true_kg, dtype=np.float64)
    kept = bool_1d("keep", keep, error.shape[0])
    abs_kg = np.abs(true - pred)
    ok = reliable(error)
    n, n_kept = int(error.shape[0]), int(np.count_nonzero(kept))
    return {
        "n": n,
        "n_kept": n_kept,
        "coverage_pct": 100.0 * n_kept / n,
        "rer1_pct_all": float(100.0 * np.mean(ok)),
        "rer1_pct_kept": float(100.0 * np.mean(ok[kept])) if n_kept else None,
        "mae_kg_all": float(np.mean(abs_kg)),
        "mae_kg_kept": float(np.mean(abs_kg[kept])) if n_kept else None,
    }


# ---------------------------------------------------------------------------------------------
# labels on windows the estimator has not seen (3.4.1)


def out_of_fold_errors(
    data: SequenceData,
    fit: Callable[[SequenceData], nn.Module],
    n_folds: int,
    seed: int,
    device: torch.device | str | None = None,
) -> np.ndarray:
    """Normalized estimator error on every window of ``data``, each from a model that never saw
    its log: logs are dealt into ``n_folds`` folds (seeded shuffle); ``fit(train_part)`` trains an
    estimator on the other folds and it predicts the held-out fold (cross-fitting).

    This gives "previously unseen" labels (thesis 3.4.1) for the classifiers' own training
    logs too, instead of spending most logs on a label-only hold-out.
    """
    if n_folds < 2:
        raise ValueError(f"n_folds must be >= 2, got {n_folds}")
    log_ids = data.logs["log_id"].astype(str).tolist()
    if len(log_ids) < n_folds:
        raise ValueError(f"{len(log_ids)} log(s) cannot fill {n_folds} folds")
    order = np.random.default_rng(seed).permutation(len(log_ids))
    fold_of = {log_ids[i]: k % n_folds for k, i in enumerate(order)}
    window_log = data.window_logs()["log_id"].astype(str).to_numpy()
    errors = np.full(len(data), np.nan)
    for fold in range(n_folds):
        held = [lid for lid in log_ids if fold_of[lid] == fold]
        rest = [lid for lid in log_ids if fold_of[lid] != fold]
        mask = np.isin(window_log, held)
        if not mask.any():
            continue
        model = fit(data.subset_logs(rest))
        part = select_windows(data, mask)
        pred_kg = predict_kg(model, part, device=device)
        errors[mask] = normalized_error(pred_kg, part.window_targets_kg(), part.full_scale_kg())
    if np.isnan(errors).any():
        raise ValueError("out_of_fold_errors: some windows got no estimate")
    return errors
