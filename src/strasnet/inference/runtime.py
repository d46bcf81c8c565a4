"""How psi runs at inference: one :class:`Runner` per numeric path, and ``auto``, the fastest measured.

``make_runner(psi, image_size, backend)`` wraps a regressor (left untouched: the runner works on
its own copy) into a callable ``images float32 (B, 3, H, W) in [0, 1] -> normalised joints float32
(B, n)`` on the CPU, run under ``torch.inference_mode``. The backends:

- ``float32``: psi as trained (NCHW);
- ``float32-cl``: the model and the input in channels_last (NHWC), which lets oneDNN use its
  blocked convolutions on the CPU without reordering every layer (measured faster than NCHW here);
- ``bf16``: bfloat16 autocast (convolutions and matrix products in bf16, the rest float32);
- ``bf16-cl``: bf16 autocast with channels_last model and input, the fast path on CPUs with
  AVX-512 BF16 / AMX units; ``bf16-model-cl``: the weights themselves converted to bf16
  (``.to(torch.bfloat16)``) with channels_last, no autocast;
- ``onnx``: ONNX Runtime (CPU) on an exported psi (``onnx_path``, or exported here to a temporary
  file when none is given: needs ``onnxscript``); :class:`OnnxUnavailable` without the package;
- ``auto``: each candidate built and timed on a probe batch of the model's size, the fastest kept
  among those whose joints agree with float32 within their tolerance (:data:`TOLERANCE`); ONNX
  Runtime is a candidate given an ONNX file or ``try_onnx=True``. On a
  CPU the bf16 candidates are tried only where the CPU has native bf16 arithmetic (AVX-512 BF16 or
  AMX): without them torch emulates bf16, measured 4 to 10 times slower than float32. The
  probe's numbers are kept in ``Runner.probe``. ``backend="float32"`` is the switch back.

With ``device="cuda"`` the same names run on the GPU (``Runner.name`` ``cuda-float32``,
``cuda-bf16-channels_last`` ...); ONNX Runtime runs on the CPU only.
"""

from __future__ import annotations

import copy
import importlib.util
import statistics
import tempfile
import time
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
# Largest |difference| to float32 each backend may show on normalised joints (fractions of the
# joint ranges) and still count as the same model (``auto`` drops a backend beyond it;
# ``make_runner(tolerance=...)`` sets another). float32 paths differ by summation order only; ONNX's
# bound is the export's parity test. bf16 keeps 8 bits of mantissa; measured on random psi made to
# behave like trained ones (bench.speed_psi.settle: joints spread with std 0.2): max 0.008 to 0.024
# on the tiny regressors of tests/test_runtime.py, 0.02 to 0.07 on the full ResNet-18 / ResNet-50
# heads and 0.13 to 0.18 on EfficientNet-Lite0 at 16 x 20 to 128 x 160 (bf16 weights: up to 2x
# more); a pessimistic case, the heads' readout of a random trunk amplifying the rounding. 0.05 is
# well below the k_s noise the method trains through (default robot: std 0.08 to 0.21 of the
# ranges), and a trained model's own difference is what ``Runner.probe`` reports.
TOLERANCE = {"float32": 0.0, "float32-cl": 1e-4, "bf16": 0.05, "bf16-cl": 0.05, "bf16-model-cl": 0.1, "onnx": 1e-4,
             "onnx-int8": 0.05}  # int8: measured 0.03 on the demo's trained psi (inference/quantize.py)
CPU_BF16_FLAGS = ("avx512_bf16", "amx_bf16")


class RunnerError(UserError, ValueError):
    """A runner asked for what it cannot do (unknown backend, wrong image size, ONNX on CUDA)."""


def _onnxruntime() -> Any:
    """The ``onnxruntime`` module, or :class:`OnnxUnavailable` naming the extra to install."""
    try:
        import onnxruntime
    except ImportError as e:
        raise OnnxUnavailable("runner onnx: onnxruntime is not installed: pip install -e '.[onnx]' "
                              "(onnx, onnxruntime, onnxscript), or choose backend float32-cl / bf16-cl") from e
    return onnxruntime


def cpu_bf16_flags(cpuinfo: str | Path = "/proc/cpuinfo") -> list[str]:
    """The CPU's native bf16 features (``avx512_bf16``, ``amx_bf16``) listed in ``cpuinfo``."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        return []
    flags = next((line.split(":", 1)[1].split() for line in text.splitlines() if line.startswith("flags")), [])
    return [f for f in CPU_BF16_FLAGS if f in flags]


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


def _onnx_runner(psi: nn.Module, size: tuple[int, int], onnx_path: str | Path | None, device: torch.device,
                 backend: str = "onnx") -> Runner:
    if device.type != "cpu":
        raise RunnerError(f"runner {backend}: ONNX Runtime runs on the CPU here, not on {device}; use backend bf16-cl or float32")
    ort = _onnxruntime()
    if onnx_path is None and backend == "onnx-int8":
        raise RunnerError("runner onnx-int8: needs its int8 ONNX file (write one with `strasnet export CKPT OUT.pt "
                          "--int8 psi_int8.onnx`, then onnx=psi_int8.onnx)")
    if onnx_path is None:  # export this psi to a temporary file: the session reads it once
        from strasnet.inference.onnx_export import export_onnx

        with tempfile.TemporaryDirectory(prefix="strasnet-onnx-") as tmp:
            content = {"image_size": list(size), "method": "unknown", "tolerance": 0.0, "joints": {}}
            path = export_onnx(copy.deepcopy(psi).eval().cpu(), content, Path(tmp) / "psi.onnx")
            session = _session(ort, path)
    else:
        if not Path(onnx_path).is_file():
            raise RunnerError(f"runner {backend}: {onnx_path}: no such file (write one with `strasnet export CKPT OUT.pt "
                              "--onnx OUT.onnx`, or --int8 OUT.onnx)")
        session = _session(ort, onnx_path)

    def forward(x: torch.Tensor) -> torch.Tensor:
        (out,) = session.run([OUTPUT], {INPUT: x.contiguous().numpy()})
        return torch.from_numpy(out)

    return Runner(NAMES[backend], backend, device, size, forward, False, torch.float32, TOLERANCE[backend])


def _session(ort: Any, path: str | Path) -> Any:
    options = ort.SessionOptions()
    options.intra_op_num_threads = torch.get_num_threads()  # the threads torch was given
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def _build(psi: nn.Module, size: tuple[int, int], backend: str, onnx_path: str | Path | None, device: torch.device) -> Runner:
    if backend in ("onnx", "onnx-int8"):
        return _onnx_runner(psi, size, onnx_path, device, backend)
    return _torch_runner(psi, size, backend, device)


def auto_candidates(device: torch.device, onnx_path: str | Path | None = None,
                    try_onnx: bool = False) -> tuple[list[str], dict[str, str]]:
    """The backends ``auto`` measures on ``device``, and those it leaves out with the reason
    (ONNX Runtime with an ONNX file, or with ``try_onnx`` and the export's packages installed)."""
    skipped: dict[str, str] = {}
    candidates = ["float32", "float32-cl"]
    if native_bf16(device):
        candidates += ["bf16-cl", "bf16-model-cl"] if device.type == "cpu" else ["bf16", "bf16-cl"]
    else:
        skipped["bf16-cl"] = ("this GPU has no native bf16" if device.type == "cuda" else
                              "this CPU has no native bf16 (no avx512_bf16 / amx_bf16 in /proc/cpuinfo): "
                              "torch emulates it, several times slower than float32")
    if device.type == "cpu":
        if onnx_path is None and not try_onnx:
            skipped["onnx"] = "no ONNX file given (onnx_path) and try_onnx off"
        else:
            try:
                _onnxruntime()
                if onnx_path is None and importlib.util.find_spec("onnxscript") is None:
                    skipped["onnx"] = "onnxscript (the ONNX exporter's) is not installed: pip install -e '.[onnx]'"
                else:
                    candidates.append("onnx")
            except OnnxUnavailable as e:
                skipped["onnx"] = str(e)
    return candidates, skipped


def _median_ms(fn: Callable[[], Any], runs: int) -> float:
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _auto(psi: nn.Module, size: tuple[int, int], onnx_path: str | Path | None, device: torch.device,
          probe_batch: int, probe_runs: int, tolerance: float | None = None, try_onnx: bool = False) -> Runner:
    candidates, skipped = auto_candidates(device, onnx_path, try_onnx)
    g = torch.Generator().manual_seed(0)
    x = torch.rand(probe_batch, 3, *size, generator=g)  # (B, 3, H, W) probe images
    measured: dict[str, dict[str, Any]] = {}
    best: Runner | None = None
    reference: torch.Tensor | None = None
    for backend in candidates:
        runner = _build(psi, size, backend, onnx_path, device)
        if tolerance is not None and backend != "float32":
            runner.tolerance = float(tolerance)
        out = runner(x)  # warm-up call, and the joints compared with float32's
        reference = out if reference is None else reference  # float32 comes first
        diff = float((out - reference).abs().max())
        ms = _median_ms(lambda: runner(x), probe_runs)
        ok = diff <= runner.tolerance
        measured[backend] = {"name": runner.name, "ms": ms, "max_abs_diff": diff, "accepted": ok}
        if ok and (best is None or ms < measured[best.backend]["ms"]):
            best = runner
    assert best is not None  # float32 always agrees with itself
    best.probe = {"batch": probe_batch, "runs": probe_runs, "measured": measured, "skipped": skipped, "chosen": best.backend}
    return best


def make_runner(
    psi: nn.Module,
    image_size: tuple[int, int] | list[int],
    backend: str = "auto",
    onnx_path: str | Path | None = None,
    device: str | torch.device = "cpu",
    probe_batch: int = 1,
    probe_runs: int = 2,
    tolerance: float | None = None,
    try_onnx: bool = False,
) -> Runner:
    """A :class:`Runner` of ``psi`` for images of ``image_size`` (height, width) on ``device``.

    ``backend`` is one of :data:`BACKENDS`; ``auto`` measures its candidates on ``probe_batch``
    random images (one warm-up and ``probe_runs`` timed calls each) and keeps the fastest that
    agrees with float32 (:func:`auto_candidates` says which it tries, ``Runner.probe`` what it saw).
    ``tolerance`` replaces :data:`TOLERANCE` for the non-float32 backends (normalised joint units).
    ``try_onnx``: without ``onnx_path``, ``auto`` also exports psi to a temporary ONNX file and
    measures ONNX Runtime (seconds of export, repaid after a few dozen frames: on this 2-core CPU
    without native bf16 it was the fastest path, 1.5 to 2 times torch's).
    """
    if backend not in BACKENDS:
        raise RunnerError(f"runner: backend '{backend}' unknown; choose one of {', '.join(BACKENDS)}")
    device = torch.device(device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise RunnerError(f"runner: device '{device}' asked for but CUDA is not available here")
    size = (int(image_size[0]), int(image_size[1]))
    if backend == "auto":
        return _auto(psi, size, onnx_path, device, probe_batch, probe_runs, tolerance, try_onnx)
    runner = _build(psi, size, backend, onnx_path, device)
    if tolerance is not None and backend != "float32":
        runner.tolerance = float(tolerance)
    return runner
