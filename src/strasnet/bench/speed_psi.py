"""What the speed benchmark measures of psi: the machine's GEMM rates, psi's GFLOP per frame, and
one row per regressor, size, device and backend (latency at batch 1, throughput at a batch).

- :func:`gemm_rates`: a square ``n x n`` matrix product (2 n^3 floating point operations) in
  float32 and in bfloat16, timed in the same run as psi, so each row can say which fraction of
  the machine's rate it reaches (a CPU without AVX-512 BF16 / AMX emulates bf16: its bf16 rate is
  then below its float32 rate, and the report shows it).
- :func:`gflop_per_frame`: ``torch.utils.flop_counter.FlopCounterMode`` over one float32 forward
  at batch 1 (convolutions and matrix products, 2 operations per multiply-add; heads included).
- :func:`bench_psi`: psi through :func:`strasnet.inference.runtime.make_runner` for one backend,
  with the largest |difference| of its normalised joints to float32's on the same image.
  The throughput call is left out (``batch_ms`` None, ``batch_skipped`` saying why) when the
  latency says one batch would take longer than ``max_call_s``: emulated bf16 at 570 x 760 runs
  seconds per frame.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import torch
from torch.utils.flop_counter import FlopCounterMode

from strasnet.bench.machine import load_average
from strasnet.bench.timing import time_calls
from strasnet.inference.onnx_export import export_onnx
from strasnet.inference.runtime import TOLERANCE, make_runner
from strasnet.models.regressor import Regressor
from strasnet.robot.config import Robot

GEMM_N = 2048
GEMM_DTYPES = {"float32": torch.float32, "bf16": torch.bfloat16}


def gemm_rates(device: str = "cpu", n: int = GEMM_N, **timing: Any) -> dict[str, dict[str, float]]:
    """GFLOP/s of an ``n x n`` @ ``n x n`` product per dtype (``float32``, ``bf16``) on ``device``."""
    out = {}
    g = torch.Generator().manual_seed(0)
    for key, dtype in GEMM_DTYPES.items():
        a = torch.randn(n, n, generator=g).to(device, dtype)  # (n, n)
        b = torch.randn(n, n, generator=g).to(device, dtype)  # (n, n)
        t = time_calls(lambda: a @ b, device, **timing)
        out[key] = {"n": n, "ms": t["median_ms"], "runs": t["runs"], "gflop_per_s": 2 * n**3 / t["median_ms"] / 1e6}
    return out


def gflop_per_frame(net: torch.nn.Module, size: tuple[int, int], device: str = "cpu") -> float:
    """GFLOP of one float32 forward of ``net`` at batch 1 (FlopCounterMode: 2 per multiply-add)."""
    x = torch.rand(1, 3, *size).to(device)  # (1, 3, H, W)
    with torch.inference_mode(), FlopCounterMode(display=False) as counter:
        net(x)
    return counter.get_total_flops() / 1e9


def build_psi(name: str, spec: dict[str, Any], robot: Robot) -> Regressor:
    """psi of ``conf/regressor/<name>.yaml`` (random weights), eval mode."""
    try:
        net = Regressor(n_instruments=len(robot.instruments), instrument_names=robot.instrument_names, **spec)
    except TypeError as err:
        raise ValueError(f"bench-speed: conf/regressor/{name}.yaml: {err}") from err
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
    max_call_s: float = 20.0,
    **timing: Any,
) -> dict[str, Any]:
    """Latency (batch 1) and throughput (``batch``) of ``net`` on one backend, and its accuracy cost."""
    h, w = size
    load = load_average()
    with tempfile.TemporaryDirectory(prefix="strasnet-bench-") as tmp:
        onnx_path = None
        if backend == "onnx":
            content = {"image_size": [h, w], "method": "bench", "tolerance": 0.0, "joints": {}}
            onnx_path = export_onnx(net, content, Path(tmp) / "psi.onnx")
        runner = make_runner(net, size, backend, onnx_path=onnx_path, device=device)
        g = torch.Generator().manual_seed(0)
        one = torch.rand(1, 3, h, w, generator=g)  # (1, 3, H, W) on the CPU: the runner moves it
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
            skipped = f"one batch of {batch} would take ~{expected_s:.0f} s (> {max_call_s:g} s)"
        else:
            many = torch.rand(batch, 3, h, w, generator=g).to(device)  # (B, 3, H, W)
            thr = time_calls(lambda: runner(many), device, **timing)
        del runner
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

