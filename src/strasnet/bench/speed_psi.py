"""What the speed benchmark measures of psi: its GFLOP per frame, and one row per regressor, size,
device and backend (latency at batch 1, throughput at a batch).

- the machine's GEMM rates per number format are :mod:`strasnet.bench.speed_gemm`'s; each row's
  format (:data:`FORMAT`) says which rate bounds it.
- :func:`gflop_per_frame`: ``torch.utils.flop_counter.FlopCounterMode`` over one float32 forward
  at batch 1 (convolutions and matrix products, 2 operations per multiply-add; heads included).
- :func:`build_psi`: psi with random weights, :func:`settle`\ d to behave like a trained one.
- :func:`bench_psi`: psi through :func:`strasnet.inference.runtime.make_runner` for one backend,
  with the largest |difference| of its normalised joints to float32's on the same image (an
  indication only: what decides whether a backend counts is the accuracy check on a trained
  model, :mod:`strasnet.bench.speed_check`). ``onnx-int8`` runs a given int8 file (a trained
  model's, calibrated on its frames) or one quantised here on pattern images.
  The throughput call is left out (``batch_ms`` None, ``batch_skipped`` saying why) when the
  latency says one batch would take longer than ``max_call_s``: emulated bf16 at 570 x 760 runs
  seconds per frame.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch.utils.flop_counter import FlopCounterMode

from strasnet.bench.machine import load_average
from strasnet.bench.timing import time_calls
from strasnet.inference.onnx_export import export_onnx
from strasnet.inference.quantize import quantize_onnx
from strasnet.inference.runtime import TOLERANCE, make_runner
from strasnet.models.regressor import Regressor
from strasnet.robot.config import Robot

# the number format each backend's convolutions and matrix products compute in
FORMAT = {"float32": "float32", "float32-cl": "float32", "onnx": "float32", "bf16": "bf16", "bf16-cl": "bf16",
          "bf16-model-cl": "bf16", "onnx-int8": "int8"}


def format_share(row: dict[str, Any], gemm: dict[str, dict[str, Any]]) -> float | None:
    """A psi row's GFLOP/s over the GEMM rate of its number format (``row["format"]``: float32, bf16
    or int8, what that format reaches here) in ``gemm`` (one device's rates); None without that rate."""
    rate = (gemm.get(row.get("format")) or {}).get("gflop_per_s")
    return row["gflop_per_s"] / rate if rate else None


def gflop_per_frame(net: torch.nn.Module, size: tuple[int, int], device: str = "cpu") -> float:
    """GFLOP of one float32 forward of ``net`` at batch 1 (FlopCounterMode: 2 per multiply-add)."""
    x = torch.rand(1, 3, *size).to(device)  # (1, 3, H, W)
    with torch.inference_mode(), FlopCounterMode(display=False) as counter:
        net(x)
    return counter.get_total_flops() / 1e9


def pattern_images(n: int, size: tuple[int, int], seed: int = 1) -> torch.Tensor:
    """(n, 3, H, W) in [0, 1]: a colour per image plus a smooth pattern (unlike uniform noise,
    whose pooled features hardly differ from one image to the next)."""
    g = torch.Generator().manual_seed(seed)
    colour = torch.rand(n, 3, 1, 1, generator=g)
    pattern = F.interpolate(torch.rand(n, 3, 4, 5, generator=g), size=size, mode="bilinear", align_corners=False)
    return (0.6 * colour + 0.4 * pattern).clamp(0, 1)


def settle(net: Regressor, images: torch.Tensor, spread: float = 0.2) -> Regressor:
    """Make a random psi behave like a trained one, so that its joints' difference to float32 says
    something: batch-norm statistics taken from ``images`` (activations of order 1, as after
    training, instead of shrinking tenfold per stage), then each head's last layer scaled and
    shifted so that every joint spreads with std ``spread`` around 0.5 over the images, like real
    normalised joints. Eval mode, no gradients."""
    for m in net.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.reset_running_stats()
            m.momentum = None  # cumulative average over the calls below
    with torch.no_grad():
        net.train()
        net(images)
        net.eval()
        for step in ("scale", "shift"):
            out = net(images)  # (N, n)
            j = 0
            for head in net.heads.values():
                last = head.fc[-1]
                o = out[:, j: j + last.out_features]  # (N, J)
                if step == "scale":
                    last.weight.mul_((spread / o.std(0).clamp_min(1e-12))[:, None])
                else:
                    last.bias.add_(0.5 - o.mean(0))
                j += last.out_features
    return net.requires_grad_(False)


def build_psi(name: str, spec: dict[str, Any], robot: Robot, settle_size: tuple[int, int] | None = (128, 160),
              seed: int = 0) -> Regressor:
    """psi of ``conf/regressor/<name>.yaml`` (random weights drawn from ``seed``), eval mode,
    :func:`settle`\ d on 8 pattern images of ``settle_size`` (None: left as initialised)."""
    torch.manual_seed(seed)
    try:
        net = Regressor(n_instruments=len(robot.instruments), instrument_names=robot.instrument_names, **spec)
    except TypeError as err:
        raise ValueError(f"bench-speed: conf/regressor/{name}.yaml: {err}") from err
    if settle_size is not None:
        settle(net, pattern_images(8, settle_size))
    return net.eval().requires_grad_(False)


def bench_psi(
    name: str,
    spec: dict[str, Any],
    net: Regressor,
    size: tuple[int, int],
    device: str,
    backend: str,
    gflop: float,
    gemm: dict[str, dict[str, float]],
    batch: int = 16,
    max_call_s: float = 10.0,
    int8_onnx: str | Path | None = None,
    **timing: Any,
) -> dict[str, Any]:
    """Latency (batch 1) and throughput (``batch``) of ``net`` on one backend, and its joints'
    largest difference to float32 on one image; ``onnx-int8`` runs ``int8_onnx`` when given."""
    h, w = size
    load = load_average()
    with tempfile.TemporaryDirectory(prefix="strasnet-bench-") as tmp:
        onnx_path = None
        if backend == "onnx-int8" and int8_onnx is not None:
            onnx_path = Path(int8_onnx)
        elif backend in ("onnx", "onnx-int8"):
            content = {"image_size": [h, w], "method": "bench", "tolerance": 0.0, "joints": {}}
            onnx_path = export_onnx(net, content, Path(tmp) / "psi.onnx")
            if backend == "onnx-int8":  # calibrated on pattern images: a trained psi gets its own frames
                calibration = pattern_images(16, size, seed=3).numpy()
                onnx_path = quantize_onnx(onnx_path, Path(tmp) / "psi_int8.onnx", calibration)
        runner = make_runner(net, size, backend, onnx_path=onnx_path, device=device)
        g = torch.Generator().manual_seed(0)
        one = pattern_images(1, size, seed=2)  # (1, 3, H, W) on the CPU: the runner moves it
        with torch.inference_mode():
            ref = net.to(device)(one.to(device)).float().cpu()  # (1, n) float32, NCHW
        diff = float((runner(one) - ref).abs().max())
        runner_name = runner.name
        if torch.device(device).type == "cuda":
            one = one.to(device)  # time psi, not the host-to-device copy
        lat = time_calls(lambda: runner(one), device, **timing)
        expected_s = lat["median_ms"] * batch / 1e3
        thr, skipped = None, None
        if max_call_s <= 0:
            skipped = "latency only"
        elif expected_s > max_call_s:
            skipped = f"expected {expected_s:.0f} s a batch (> {max_call_s:g} s)"
        else:
            many = torch.rand(batch, 3, h, w, generator=g).to(device)  # (B, 3, H, W)
            thr = time_calls(lambda: runner(many), device, **timing)
        runner = None  # frees psi's copy before the CUDA cache is emptied
    if torch.device(device).type == "cuda":
        torch.cuda.empty_cache()
    fps = 1e3 / lat["median_ms"]
    achieved = gflop * fps  # GFLOP/s at batch 1
    return {
        "name": name,
        "backbone": spec.get("backbone", "resnet50"),
        "cut": spec.get("cut"),
        "parameters_M": sum(p.numel() for p in net.parameters()) / 1e6,
        "device": device,
        "backend": backend,
        "format": FORMAT[backend],
        "runner": runner_name,
        "height": h,
        "width": w,
        "gflop_per_frame": gflop,
        "latency_ms": lat["median_ms"],
        "latency_min_ms": lat["min_ms"],
        "latency_runs": lat["runs"],
        "frames_per_s": fps,
        "gflop_per_s": achieved,
        "fraction_of_bf16_gemm": achieved / gemm["bf16"]["gflop_per_s"],
        "fraction_of_float32_gemm": achieved / gemm["float32"]["gflop_per_s"],
        "batch": batch,
        "batch_ms": thr["median_ms"] if thr else None,
        "batch_runs": thr["runs"] if thr else 0,
        "batch_skipped": skipped,
        "throughput_images_per_s": batch * 1e3 / thr["median_ms"] if thr else None,
        "max_abs_diff_vs_float32": diff,
        "tolerance": TOLERANCE[backend],
        "load_1min": load,
    }

