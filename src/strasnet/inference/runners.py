"""psi on one numeric path: :class:`Runner` and the builders behind each name of :data:`BACKENDS`.

A runner is a callable ``images float32 (B, 3, H, W) in [0, 1] -> normalised joints float32
(B, n)`` on the CPU, run under ``torch.inference_mode`` on its own copy of psi (the regressor
given is left untouched). The paths and their names are described in
:mod:`strasnet.inference.runtime`, which also holds ``make_runner`` and ``auto``.
"""

from __future__ import annotations

import copy
import tempfile
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from strasnet.errors import UserError
from strasnet.inference.onnx_export import INPUT, OUTPUT, OnnxUnavailable

BACKENDS = ("float32", "float32-cl", "bf16", "bf16-cl", "bf16-model-cl", "onnx", "onnx-int8", "auto")
NAMES = {"float32": "float32", "float32-cl": "float32-channels_last", "bf16": "bf16",
         "bf16-cl": "bf16-channels_last", "bf16-model-cl": "bf16-model-channels_last", "onnx": "onnxruntime",
         "onnx-int8": "onnxruntime-int8"}
# The paths that compute what float32 computes (up to summation order), and those that round more
# (bf16's 8 bits of mantissa, int8's 256 levels): ``auto`` takes a lossy one only where the model
# file's accuracy check passed it (strasnet.inference.acceptance).
EXACT = ("float32", "float32-cl", "onnx")
LOSSY = ("bf16", "bf16-cl", "bf16-model-cl", "onnx-int8")
# Largest |difference| to float32 each backend may show on normalised joints (fractions of the
# joint ranges) on ``auto``'s probe images: the guard on the exact paths (``auto`` drops one beyond
# it; ``make_runner(tolerance=...)`` sets another, for every candidate). float32 paths differ by
# summation order only; ONNX's bound is the export's parity test. The lossy paths' values are what
# their runners report: measured on random psi made to behave like trained ones
# (bench.speed_psi.settle: joints spread with std 0.2), bf16 moved joints by 0.008 to 0.024 on the
# tiny regressors of tests/test_runtime.py, 0.02 to 0.07 on the full ResNet-18 / ResNet-50 heads
# and 0.13 to 0.18 on EfficientNet-Lite0 at 16 x 20 to 128 x 160 (bf16 weights: up to 2x more), a
# pessimistic case; whether a trained model keeps its accuracy is the accuracy check's question.
TOLERANCE = {"float32": 0.0, "float32-cl": 1e-4, "bf16": 0.05, "bf16-cl": 0.05, "bf16-model-cl": 0.1, "onnx": 1e-4,
             "onnx-int8": 0.05}
CPU_INT8_FLAGS = ("avx512_vnni", "avx_vnni", "amx_int8")  # int8 dot products (/proc/cpuinfo names)
CPU_BF16_FLAGS = ("avx512_bf16", "amx_bf16")


class RunnerError(UserError, ValueError):
    """A runner asked for what it cannot do (unknown backend, wrong image size, ONNX on CUDA)."""


def onnxruntime_module() -> Any:
    """The ``onnxruntime`` module, or :class:`OnnxUnavailable` naming the extra to install."""
    try:
        import onnxruntime
    except ImportError as e:
        raise OnnxUnavailable("runner onnx: onnxruntime is not installed: pip install -e '.[onnx]' "
                              "(onnx, onnxruntime, onnxscript), or choose backend float32-cl / bf16-cl") from e
    return onnxruntime


def cpu_flags(wanted: tuple[str, ...], cpuinfo: str | Path = "/proc/cpuinfo") -> list[str]:
    """Those of ``wanted`` that the first ``flags`` line of ``cpuinfo`` lists, in ``wanted``'s order
    (none where the file is missing: not Linux)."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        return []
    flags = set(next((line.split(":", 1)[1].split() for line in text.splitlines() if line.startswith("flags")), []))
    return [f for f in wanted if f in flags]


def cpu_bf16_flags(cpuinfo: str | Path = "/proc/cpuinfo") -> list[str]:
    """The CPU's native bf16 features (``avx512_bf16``, ``amx_bf16``) listed in ``cpuinfo``."""
    return cpu_flags(CPU_BF16_FLAGS, cpuinfo)


def int8_arithmetic(cpuinfo: str | Path = "/proc/cpuinfo") -> str:
    """How ONNX Runtime's int8 kernels add uint8 x int8 products on this CPU: ``vnni`` (int32 dot
    products: AVX-512 VNNI, AVX-VNNI or AMX) or ``saturating`` (AVX2's vpmaddubsw: pairs of products
    summed in int16 with saturation, exact only while a pair stays below 2^15, i.e. with 7-bit
    weights)."""
    return "vnni" if cpu_flags(CPU_INT8_FLAGS, cpuinfo) else "saturating"


def native_bf16(device: str | torch.device = "cpu") -> bool:
    """Whether bf16 arithmetic runs in hardware on ``device`` (else torch emulates it, slowly)."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return bool(cpu_bf16_flags())


@dataclass
class Runner:
    """psi on one numeric path: ``runner(images (B, 3, H, W) in [0, 1]) -> (B, n)`` float32 on the CPU."""

    name: str
    backend: str
    device: torch.device
    image_size: tuple[int, int]
    forward: Callable[[torch.Tensor], torch.Tensor] = field(repr=False)
    channels_last: bool = False
    dtype: torch.dtype = torch.float32  # of the tensor handed to ``forward``
    tolerance: float = 0.0
    probe: dict[str, Any] | None = None  # auto: what was measured, and why this one

    def __call__(self, images: torch.Tensor) -> torch.Tensor:
        if images.dim() != 4 or images.shape[1] != 3 or tuple(images.shape[2:]) != self.image_size:
            h, w = self.image_size
            raise RunnerError(f"runner {self.name}: images must be (B, 3, {h}, {w}), got {tuple(images.shape)}")
        with torch.inference_mode():
            x = images.to(self.device, self.dtype, non_blocking=True)  # (B, 3, H, W)
            if self.channels_last:
                x = x.contiguous(memory_format=torch.channels_last)
            return self.forward(x).float().cpu()  # (B, n)


class Float32(nn.Module):
    """Runs ``inner`` in float32 whatever autocast or the model's dtype says (the heads' last layers:
    their output in bf16 would round the joints to 2^-8 of their value, 0.4 % of a joint's range)."""

    def __init__(self, inner: nn.Module) -> None:
        super().__init__()
        self.inner = inner.float()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        with torch.autocast(x.device.type, enabled=False):
            return self.inner(x.float())


def _float32_outputs(model: nn.Module) -> nn.Module:
    """psi with each instrument head's fully connected layers in float32 (a few thousand
    multiply-adds per frame: free), so the bf16 paths round only the convolutions."""
    for head in getattr(model, "heads", {}).values():
        if hasattr(head, "fc") and not isinstance(head.fc, Float32):
            head.fc = Float32(head.fc)
    return model


def _torch_runner(psi: nn.Module, size: tuple[int, int], backend: str, device: torch.device) -> Runner:
    cl = backend.endswith("-cl")
    model = copy.deepcopy(psi).eval().requires_grad_(False).to(device)
    dtype = torch.bfloat16 if backend == "bf16-model-cl" else torch.float32
    model = model.to(dtype)
    if cl:
        model = model.to(memory_format=torch.channels_last)
    if backend.startswith("bf16"):
        model = _float32_outputs(model)
    autocast = backend in ("bf16", "bf16-cl")

    def forward(x: torch.Tensor) -> torch.Tensor:
        ctx = torch.autocast(device.type, dtype=torch.bfloat16) if autocast else nullcontext()
        with ctx:
            return model(x)

    prefix = "cuda-" if device.type == "cuda" else ""
    return Runner(prefix + NAMES[backend], backend, device, size, forward, cl, dtype, TOLERANCE[backend])


def _onnx_runner(psi: nn.Module, size: tuple[int, int], onnx_model: str | Path | bytes | None,
                 device: torch.device, backend: str = "onnx") -> Runner:
    if device.type != "cpu":
        raise RunnerError(f"runner {backend}: ONNX Runtime runs on the CPU here, not on {device}; use backend bf16-cl or float32")
    ort = onnxruntime_module()
    if onnx_model is None and backend == "onnx-int8":
        raise RunnerError("runner onnx-int8: needs its int8 ONNX file (write one with `strasnet export CKPT OUT.pt "
                          "--int8 psi_int8.onnx`, then onnx=psi_int8.onnx; or carry one in the model file with "
                          "`strasnet check-backends MODEL DATA`)")
    if onnx_model is None:  # export this psi to a temporary file: the session reads it once
        from strasnet.inference.onnx_export import export_onnx

        with tempfile.TemporaryDirectory(prefix="strasnet-onnx-") as tmp:
            content = {"image_size": list(size), "method": "unknown", "tolerance": 0.0, "joints": {}}
            path = export_onnx(copy.deepcopy(psi).eval().cpu(), content, Path(tmp) / "psi.onnx")
            session = _session(ort, path)
    elif isinstance(onnx_model, bytes):  # the model's bytes (a model file's int8_onnx)
        session = _session(ort, onnx_model)
    else:
        if not Path(onnx_model).is_file():
            raise RunnerError(f"runner {backend}: {onnx_model}: no such file (write one with `strasnet export CKPT OUT.pt "
                              "--onnx OUT.onnx`, or --int8 OUT.onnx)")
        session = _session(ort, onnx_model)

    def forward(x: torch.Tensor) -> torch.Tensor:
        (out,) = session.run([OUTPUT], {INPUT: x.contiguous().numpy()})
        return torch.from_numpy(out)

    return Runner(NAMES[backend], backend, device, size, forward, False, torch.float32, TOLERANCE[backend])


def _session(ort: Any, model: str | Path | bytes) -> Any:
    options = ort.SessionOptions()
    options.intra_op_num_threads = torch.get_num_threads()  # the threads torch was given
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(model if isinstance(model, bytes) else str(model), options,
                                providers=["CPUExecutionProvider"])


def build_runner(psi: nn.Module, size: tuple[int, int], backend: str, onnx_model: str | Path | bytes | None,
                 device: torch.device) -> Runner:
    """The runner of one backend (not ``auto``); ``onnx_model``: the ONNX file (or its bytes) of
    ``onnx`` / ``onnx-int8`` (None: ``onnx`` exports psi to a temporary file)."""
    if backend in ("onnx", "onnx-int8"):
        return _onnx_runner(psi, size, onnx_model, device, backend)
    return _torch_runner(psi, size, backend, device)
