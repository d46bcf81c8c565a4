"""How psi runs at inference: ``make_runner`` and ``auto``, the fastest path the model file allows.

``make_runner(psi, image_size, backend)`` wraps a regressor (left untouched: the runner works on
its own copy, :mod:`strasnet.inference.runners`) into a callable ``images float32 (B, 3, H, W) in
[0, 1] -> normalised joints float32 (B, n)`` on the CPU, run under ``torch.inference_mode``. The
backends:

- ``float32``: psi as trained (NCHW);
- ``float32-cl``: the model and the input in channels_last (NHWC), which lets oneDNN use its
  blocked convolutions on the CPU without reordering every layer (measured faster than NCHW here);
- ``bf16``: bfloat16 autocast (convolutions and matrix products in bf16, the rest float32);
- ``bf16-cl``: bf16 autocast with channels_last model and input, the fast path on CPUs with
  AVX-512 BF16 / AMX units; ``bf16-model-cl``: the weights themselves converted to bf16
  (``.to(torch.bfloat16)``) with channels_last, no autocast;
- ``onnx``: ONNX Runtime (CPU) on an exported psi (``onnx_path``, or exported here to a temporary
  file when none is given: needs ``onnxscript``); :class:`OnnxUnavailable` without the package;
- ``onnx-int8``: ONNX Runtime on psi quantised to int8 (:mod:`strasnet.inference.quantize`): the
  file ``onnx_path``, or ``int8_onnx``, the bytes a model file carries;
- ``auto``: each candidate built and timed on a probe batch of the model's size, the fastest kept.
  The exact paths (float32, float32-cl; ONNX Runtime given an ONNX file or ``try_onnx=True``) are
  candidates when their joints agree with float32 within :data:`TOLERANCE` on the probe. The lossy
  paths (:data:`LOSSY`: bf16, bf16 weights, int8) are candidates only where the model file's
  accuracy check passed them (``accepted``: backend -> passed, what
  :func:`strasnet.inference.acceptance.accepted_backends` reads from the file; None, a file
  without a check: the exact paths only); int8 also needs ``int8_onnx``. On a CPU the bf16
  candidates are tried only where the CPU has native bf16 arithmetic (AVX-512 BF16 or AMX):
  without them torch emulates bf16, measured 4 to 10 times slower than float32. The probe's
  numbers, and why each left-out backend was left out, are kept in ``Runner.probe``.
  ``backend="float32"`` is the switch back.

With ``device="cuda"`` the same names run on the GPU (``Runner.name`` ``cuda-float32``,
``cuda-bf16-channels_last`` ...; the bf16 ones gated by the same check); ONNX Runtime runs on the
CPU only.
"""

from __future__ import annotations

import importlib.util
import statistics
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from strasnet.inference.onnx_export import OnnxUnavailable
from strasnet.inference.runners import (  # noqa: F401  (the runners' names, read from here by their users)
    BACKENDS, CPU_BF16_FLAGS, EXACT, LOSSY, NAMES, TOLERANCE, Runner, RunnerError, build_runner,
    cpu_bf16_flags, native_bf16, onnxruntime_module)

NO_CHECK = "no accuracy check in the model file: strasnet check-backends MODEL DATA"


def _bf16_missing(device: torch.device) -> str | None:
    if native_bf16(device):
        return None
    return ("this GPU has no native bf16" if device.type == "cuda" else
            "this CPU has no native bf16 (no avx512_bf16 / amx_bf16 in /proc/cpuinfo): "
            "torch emulates it, several times slower than float32")


def _onnx_missing(exporting: bool) -> str | None:
    try:
        onnxruntime_module()
    except OnnxUnavailable as e:
        return str(e)
    if exporting and importlib.util.find_spec("onnxscript") is None:
        return "onnxscript (the ONNX exporter's) is not installed: pip install -e '.[onnx]'"
    return None


def unavailable(backend: str, device: str | torch.device = "cpu", exporting: bool = True) -> str | None:
    """Why ``backend`` cannot run (usefully) on ``device`` here, or None: bf16 without native bf16,
    ONNX Runtime off the CPU or not installed (``exporting``: psi is to be exported, which needs
    onnxscript too)."""
    device = torch.device(device)
    if backend.startswith("bf16"):
        return _bf16_missing(device)
    if backend.startswith("onnx"):
        return f"ONNX Runtime runs on the CPU here, not on {device}" if device.type != "cpu" else _onnx_missing(exporting)
    return None


def _check_gate(backend: str, accepted: Mapping[str, bool] | None) -> str | None:
    """Why the lossy ``backend`` is no ``auto`` candidate by the model file's check, or None."""
    if accepted is None:
        return NO_CHECK
    if backend not in accepted:
        return f"not in the model file's accuracy check: strasnet check-backends MODEL DATA --backends {backend}"
    if not accepted[backend]:
        why = "failed the model file's accuracy check (its backend_check: MAE or IoU moved beyond the rule)"
        if backend == "onnx-int8":
            why += (", or its int8 file has 8-bit weights checked on a CPU with VNNI, which this CPU's int8 kernels "
                    "saturate (run strasnet check-backends here)")
        return why
    return None


def auto_candidates(device: torch.device, onnx_path: str | Path | None = None, try_onnx: bool = False,
                    accepted: Mapping[str, bool] | None = None, int8: bool = False) -> tuple[list[str], dict[str, str]]:
    """The backends ``auto`` measures on ``device``, and those it leaves out with the reason:
    ONNX Runtime with an ONNX file, or with ``try_onnx`` and the export's packages installed; a
    lossy backend where ``accepted`` (the model file's check) passed it, int8 with its file
    (``int8``: one was given)."""
    skipped: dict[str, str] = {}
    candidates = ["float32", "float32-cl"]
    missing = _bf16_missing(device)
    if missing:
        skipped["bf16-cl"] = missing
    else:
        for backend in ["bf16-cl", "bf16-model-cl"] if device.type == "cpu" else ["bf16", "bf16-cl"]:
            gate = _check_gate(backend, accepted)
            if gate is None:
                candidates.append(backend)
            else:
                skipped[backend] = gate
    if device.type == "cpu":
        if onnx_path is None and not try_onnx:
            skipped["onnx"] = "no ONNX file given (onnx_path) and try_onnx off"
        else:
            reason = _onnx_missing(exporting=onnx_path is None)
            if reason is None:
                candidates.append("onnx")
            else:
                skipped["onnx"] = reason
        reason = _check_gate("onnx-int8", accepted) or (
            None if int8 else "the model file carries no int8 ONNX (int8_onnx; strasnet check-backends writes it)"
        ) or _onnx_missing(exporting=False)
        if reason is None:
            candidates.append("onnx-int8")
        else:
            skipped["onnx-int8"] = reason
    return candidates, skipped


def probe_ms(runner: Runner, x: torch.Tensor, runs: int) -> float:
    """Median milliseconds of ``runs`` calls of ``runner`` on ``x`` (``auto``'s measure)."""
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        runner(x)
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _auto(psi: nn.Module, size: tuple[int, int], onnx_path: str | Path | None, device: torch.device,
          probe_batch: int, probe_runs: int, tolerance: float | None, try_onnx: bool,
          accepted: Mapping[str, bool] | None, int8: str | Path | bytes | None) -> Runner:
    candidates, skipped = auto_candidates(device, onnx_path, try_onnx, accepted, int8 is not None)
    g = torch.Generator().manual_seed(0)
    x = torch.rand(probe_batch, 3, *size, generator=g)  # (B, 3, H, W) probe images
    measured: dict[str, dict[str, Any]] = {}
    best: Runner | None = None
    reference: torch.Tensor | None = None
    for backend in candidates:
        runner = build_runner(psi, size, backend, int8 if backend == "onnx-int8" else onnx_path, device)
        if tolerance is not None and backend != "float32":
            runner.tolerance = float(tolerance)
        out = runner(x)  # warm-up call, and the joints compared with float32's
        reference = out if reference is None else reference  # float32 comes first
        diff = float((out - reference).abs().max())
        ms = probe_ms(runner, x, probe_runs)
        # the exact paths must agree on the probe; a lossy one was judged by the model file's check
        guarded = backend in EXACT or tolerance is not None
        ok = diff <= runner.tolerance if guarded else True
        measured[backend] = {"name": runner.name, "ms": ms, "max_abs_diff": diff, "accepted": ok,
                             "by": "tolerance" if guarded else "accuracy check"}
        if ok and (best is None or ms < measured[best.backend]["ms"]):
            best = runner
    assert best is not None  # float32 always agrees with itself
    check = "none in the model file" if accepted is None else dict(accepted)
    best.probe = {"batch": probe_batch, "runs": probe_runs, "measured": measured, "skipped": skipped,
                  "check": check, "chosen": best.backend}
    return best


def _onnx_source(model: str | Path | bytes | torch.Tensor | None) -> str | Path | bytes | None:
    """An ONNX model as a path or bytes (a model file carries it as a uint8 tensor)."""
    if isinstance(model, torch.Tensor):
        return model.cpu().numpy().tobytes()
    return bytes(model) if isinstance(model, (bytearray, memoryview)) else model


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
    accepted: Mapping[str, bool] | None = None,
    int8_onnx: str | Path | bytes | torch.Tensor | None = None,
) -> Runner:
    """A :class:`Runner` of ``psi`` for images of ``image_size`` (height, width) on ``device``.

    ``backend`` is one of :data:`BACKENDS`; ``auto`` measures its candidates on ``probe_batch``
    random images (one warm-up and ``probe_runs`` timed calls each) and keeps the fastest allowed
    (:func:`auto_candidates` says which it tries, ``Runner.probe`` what it saw). ``accepted``: the
    model file's accuracy check, backend -> passed (None: no check, no lossy candidate);
    ``int8_onnx``: the int8 ONNX (file, bytes or a model file's uint8 tensor) of ``onnx-int8``.
    ``tolerance`` replaces :data:`TOLERANCE` for the non-float32 backends (normalised joint units;
    in ``auto`` it then guards every candidate). ``try_onnx``: without ``onnx_path``, ``auto`` also
    exports psi to a temporary ONNX file and measures ONNX Runtime (seconds of export, repaid after
    a few dozen frames: on this 2-core CPU without native bf16 it was the fastest path, 1.5 to 2
    times torch's).
    """
    if backend not in BACKENDS:
        raise RunnerError(f"runner: backend '{backend}' unknown; choose one of {', '.join(BACKENDS)}")
    device = torch.device(device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise RunnerError(f"runner: device '{device}' asked for but CUDA is not available here")
    size = (int(image_size[0]), int(image_size[1]))
    int8 = _onnx_source(int8_onnx)
    if backend == "auto":
        return _auto(psi, size, onnx_path, device, probe_batch, probe_runs, tolerance, try_onnx, accepted, int8)
    source = onnx_path if onnx_path is not None or backend != "onnx-int8" else int8
    runner = build_runner(psi, size, backend, source, device)
    if tolerance is not None and backend != "float32":
        runner.tolerance = float(tolerance)
    return runner
