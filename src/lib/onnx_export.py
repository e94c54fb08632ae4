"""Export a window network to ONNX and run it with onnxruntime (CPU), e.g. on a machine controller.

A module maps windows ``(batch, length, n_features)`` float32 to ``(batch,)`` or ``(batch, k)``.
``export_onnx`` traces it with the legacy TorchScript exporter (``torch.onnx.export(...,
dynamo=False)``: offline, fast and byte-deterministic; the torch.export-based exporter also
works for ``lib.models`` but takes seconds and is not used), with a dynamic batch axis and fixed
``length`` and ``n_features``.

What is supported, and checked on every export (``verify=True``): modules whose recurrent layers
start from zero states (``nn.LSTM``/``nn.GRU`` called without ``h0``/``c0``, as ``lib.models``
does). The exporter then omits the ONNX LSTM's optional initial-state inputs, which the runtime
fills with zeros of the *run-time* batch, so its warning about batch sizes other than 1 does not
apply; the trace uses a batch-1 window as it advises. Python-side shape checks in ``forward``
become constants of the trace (their TracerWarnings are silenced), so a module that bakes the
trace's batch size into the graph (e.g. ``x.view(1, -1)``, ``squeeze()``) would run wrongly at
other batch sizes: the verification runs the exported graph at batch 1 and 3 against torch and
raises when they differ by more than ``VERIFY_TOLERANCE`` (``max_relative_difference``).

The file is written atomically (a temporary file in the same folder, then ``os.replace``), so a
reader never sees a partial model.
"""

from __future__ import annotations

import copy
import io
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch
from torch import nn

OPSET = 17
"""ONNX opset of the exported graph (onnxruntime >= 1.14 runs it)."""
INPUT_NAME = "windows"
OUTPUT_NAME = "output"
VERIFY_BATCHES: tuple[int, ...] = (1, 3)
VERIFY_TOLERANCE = 1e-4
"""Largest ``max_relative_difference`` (default floor) accepted between onnxruntime and torch."""
RELATIVE_FLOOR = 1e-3
"""Default ``floor`` of ``max_relative_difference``: magnitudes below it compare absolutely. In
the project's normalized target units (kg / full scale) it is 0.1 % FS; a float32 rounding of
1e-7 on an output of 1e-6 is then 1e-4, not a relative error of 10 %."""

_QUIET = (  # exporter messages that do not apply to the supported modules (module docstring)
    r"You are using the legacy TorchScript-based ONNX export",
    r"The feature will be removed",
    r"Exporting a model to ONNX with a batch_size other than 1",
)


def max_relative_difference(a: np.ndarray, b: np.ndarray, floor: float = RELATIVE_FLOOR) -> float:
    """Largest ``|a - b| / max(|a|, |b|, floor)`` over elements (0 for empty arrays); NaN in the
    same places counts as equal, NaN in one only as ``inf``. ``floor`` guards near-zero values."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"shapes differ: {a.shape} vs {b.shape}")
    if not floor > 0:
        raise ValueError(f"floor must be > 0, got {floor}")
    if a.size == 0:
        return 0.0
    nan_a, nan_b = np.isnan(a), np.isnan(b)
    if np.any(nan_a != nan_b):
        return float("inf")
    both = ~nan_a
    a, b = a[both], b[both]
    if a.size == 0:
        return 0.0
    with np.errstate(invalid="ignore"):
        diff = np.where(a == b, 0.0, np.abs(a - b))  # equal infinities: 0, not inf - inf
    scale = np.maximum(np.maximum(np.abs(a), np.abs(b)), floor)
    return float(np.max(diff / scale))


def _check_windows(windows: np.ndarray, length: int, n_features: int) -> np.ndarray:
    """``windows`` as a C-contiguous float32 ``(batch, length, n_features)`` array, or an error."""
    x = np.asarray(windows)
    if x.ndim != 3 or x.shape[0] < 1 or x.shape[1:] != (length, n_features):
        raise ValueError(
            f"expected windows of shape (batch >= 1, {length}, {n_features}), got {x.shape}"
        )
    return np.ascontiguousarray(x, dtype=np.float32)


def _session(model: bytes | str, threads: int) -> ort.InferenceSession:
    """A CPU onnxruntime session with ``threads`` intra-op and inter-op threads (sequential)."""
    if int(threads) < 1:
        raise ValueError(f"threads must be >= 1, got {threads}")
    options = ort.SessionOptions()
    options.intra_op_num_threads = int(threads)
    options.inter_op_num_threads = int(threads)
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.log_severity_level = 3  # errors only
    return ort.InferenceSession(model, sess_options=options, providers=["CPUExecutionProvider"])


def _write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in its folder and ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _verify(module: nn.Module, model: bytes, length: int, n_features: int) -> None:
    """Run the exported graph at ``VERIFY_BATCHES`` against torch; raise when they differ."""
    session = _session(model, threads=1)
    rng = np.random.default_rng(0)
    for batch in VERIFY_BATCHES:
        x = rng.standard_normal((batch, length, n_features)).astype(np.float32)
        with torch.no_grad():
            expected = module(torch.from_numpy(x)).numpy()
        try:
            got = session.run(None, {INPUT_NAME: x})[0]
        except Exception as error:  # onnxruntime's errors derive from Exception only
            raise ValueError(
                f"exported model fails at batch {batch} (batch size baked into the graph?): {error}"
            ) from error
        if got.shape != expected.shape:
            raise ValueError(
                f"exported model returns shape {got.shape} at batch {batch}, torch "
                f"{expected.shape}: forward bakes the trace's batch size into the graph"
            )
        diff = max_relative_difference(got, expected)
        if not diff <= VERIFY_TOLERANCE:
            raise ValueError(
                f"exported model differs from torch at batch {batch}: max relative difference "
                f"{diff:.3g} > {VERIFY_TOLERANCE} (batch size baked into the graph?)"
            )


def export_onnx(
    module: nn.Module,
    length: int,
    n_features: int,
    path: Path | str,
    *,
    opset: int = OPSET,
    verify: bool = True,
) -> Path:
    """Export ``module`` (a copy, eval mode, CPU) to ONNX at ``path`` (atomic write) with a
    dynamic batch axis; the same module gives the same bytes. Returns the path."""
    if int(length) < 1 or int(n_features) < 1:
        raise ValueError(f"length and n_features must be >= 1, got {length}, {n_features}")
    length, n_features = int(length), int(n_features)
    path = Path(path)
    model = copy.deepcopy(module).cpu().eval()
    dummy = torch.zeros(1, length, n_features, dtype=torch.float32)
    with torch.no_grad():
        probe = model(dummy)
    if not isinstance(probe, torch.Tensor) or probe.ndim not in (1, 2) or probe.shape[0] != 1:
        shape = tuple(probe.shape) if isinstance(probe, torch.Tensor) else type(probe).__name__
        raise ValueError(
            f"module must map (batch, {length}, {n_features}) to (batch,) or (batch, k); "
            f"got {shape} for batch 1"
        )
    out_axes = {0: "batch"}
    buffer = io.BytesIO()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
        for message in _QUIET:
            warnings.filterwarnings("ignore", message=message)
        torch.onnx.export(
            model,
            (dummy,),
            buffer,
            dynamo=False,
            export_params=True,
            opset_version=int(opset),
            do_constant_folding=True,
            input_names=[INPUT_NAME],
            output_names=[OUTPUT_NAME],
            dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: out_axes},
        )
    data = buffer.getvalue()
    onnx.checker.check_model(onnx.load_from_string(data))
    if verify:
        _verify(model, data, length, n_features)
    _write_atomic(path, data)
    return path


class OnnxModel:
    """An exported window network in an onnxruntime CPU session: ``model(windows)`` maps
    ``(batch, length, n_features)`` float32 to the module's output (numpy, float32)."""

    def __init__(self, path: Path | str, threads: int = 1) -> None:
        self.path = Path(path)
        self.threads = int(threads)
        self._session = _session(str(self.path), self.threads)
        inputs = self._session.get_inputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 3:
            raise ValueError(f"{self.path}: expected one (batch, length, n_features) input")
        self.input_name = inputs[0].name
        _, length, n_features = inputs[0].shape
        if not (isinstance(length, int) and isinstance(n_features, int)):
            raise ValueError(f"{self.path}: length and n_features must be fixed, got {length}")
        self.length, self.n_features = length, n_features

    @property
    def size_bytes(self) -> int:
        """Size of the ONNX file (bytes)."""
        return self.path.stat().st_size

    def __call__(self, windows: np.ndarray) -> np.ndarray:
        """The network's output for ``windows`` (cast to float32; wrong shapes are an error)."""
        x = _check_windows(windows, self.length, self.n_features)
        return self._session.run(None, {self.input_name: x})[0]
