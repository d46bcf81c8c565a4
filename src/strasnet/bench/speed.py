"""Inference speed of the regressor psi and of the two renderers, on the CPU and on CUDA when present.

``python -m strasnet.bench.speed`` (``make bench-speed``) writes ``reports/bench-speed.json`` and
``reports/bench-speed.md`` and prints the tables. What is measured, and why so:

- psi as deployed: eval mode, ``torch.inference_mode``, float32, the images already on the device.
  *Latency* is batch 1 (one endoscope frame as it arrives, the paper's "about 30 ms per image on
  one V100"); *throughput* is images per second at batch 16 (a recorded video evaluated offline).
  The regressors are the configs of ``conf/regressor/`` (the paper's ResNet-50 cut after layer2,
  ResNet-18, EfficientNet-Lite0), built with random weights: the arithmetic does not depend on
  them, and no weights file is needed.
- the analytic soft renderer (``render/soft.py``): time per batch of 16 random joint vectors,
  forward alone (evaluation: hard masks, IoU) and forward + backward to k (training: the
  bottleneck needs d m / d k).
- the reference renderer (``render/reference.py``, VTK off-screen, the dataset generator's):
  frames per second with the generator's supersampling for the size, shaded image and masks read
  back to numpy, one frame per call as the generator renders them.

Timing (:func:`strasnet.bench.timing.time_calls`): a warm-up of at least one call, continued up
to ``warmup_s`` seconds (CUDA kernels, cuDNN's algorithm search, the allocator's first blocks),
then up to ``runs`` timed calls, stopping early once ``budget_s`` seconds have been spent (at least
one call): the median is what is reported, robust to the spikes other people's jobs cause on a
shared machine, and the number of calls behind it is reported too. On CUDA every call is
bracketed by ``torch.cuda.synchronize``. A full CPU run takes about two minutes on two idle cores.

Here: the run over devices, parts and sizes, and the command line. What is timed is in
:mod:`strasnet.bench.speed_parts`, the report in :mod:`strasnet.bench.speed_report`, the machine's
facts in :mod:`strasnet.bench.machine`.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import torch

from strasnet.bench.machine import available_devices, cpu_model, device_name, load_averages
from strasnet.bench.speed_parts import (
    BATCH,
    bench_reference_renderer,
    bench_regressor,
    bench_soft_renderer,
    opengl_renderer,
    regressor_spec,
)
from strasnet.bench.speed_report import to_markdown, write_reports
from strasnet.paths import CONF_DIR
from strasnet.robot.config import Robot, default_robot

SIZES: tuple[tuple[int, int], ...] = ((570, 760), (96, 128), (64, 80))  # (height, width)
REGRESSORS = ("resnet50", "resnet18", "efficientnet_lite0")  # conf/regressor/<name>.yaml
PARTS = ("regressors", "soft", "reference")
PAPER_MS = 30.0  # paper, section IV: about 30 ms per image on one V100
SCHEMA = 1


def machine_info(devices: Sequence[str]) -> dict[str, Any]:
    """The report's ``machine`` block: CPU, threads, torch and CUDA, devices, platform, load."""
    return {
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
        "devices": {d: device_name(d) for d in devices},
        "python": platform.python_version(),
        "platform": platform.platform(),
        "load_average": load_averages(),
    }


# --------------------------------------------------------------------------- the run
def run_benchmark(
    sizes: Sequence[tuple[int, int]] = SIZES,
    regressors: Sequence[str] = REGRESSORS,
    devices: Sequence[str] | None = None,
    parts: Sequence[str] = PARTS,
    batch: int = BATCH,
    runs: int = 30,
    budget_s: float = 4.0,
    warmup_s: float = 0.5,
    robot: Robot | None = None,
    conf_dir: Path = CONF_DIR,
    log: Callable[[str], None] | None = None,
    command: str | None = None,
) -> dict[str, Any]:
    """Every measurement asked for, as one JSON-ready dict (see ``reports/bench-speed.json``)."""
    bad = [p for p in parts if p not in PARTS]
    if bad:
        raise ValueError(f"bench-speed: parts {bad} unknown; choose from {list(PARTS)}")
    devices = list(devices) if devices is not None else available_devices()
    for d in devices:
        if torch.device(d).type == "cuda" and not torch.cuda.is_available():
            raise ValueError(f"bench-speed: device '{d}' asked for but CUDA is not available here")
    if batch < 1:
        raise ValueError(f"bench-speed: batch={batch} must be >= 1")
    robot = robot or default_robot()
    log = log or (lambda _msg: None)
    timing = {"runs": runs, "budget_s": budget_s, "warmup_s": warmup_s}
    specs = {name: regressor_spec(name, conf_dir) for name in regressors} if "regressors" in parts else {}
    t_start = time.perf_counter()
    result: dict[str, Any] = {
        "schema": SCHEMA,
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "command": command,
        "machine": machine_info(devices),
        "settings": {
            **timing,
            "batch": batch,
            "sizes": [list(s) for s in sizes],
            "dtype": "float32",
            "cudnn_benchmark": bool(torch.backends.cudnn.benchmark),
        },
        "paper_ms_per_image": PAPER_MS,
        "regressors": [],
        "soft_renderer": [],
        "reference_renderer": [],
    }
    for device in devices:
        for name, spec in specs.items():
            for size in sizes:
                row = bench_regressor(name, spec, robot, size, device, batch, **timing)
                result["regressors"].append(row)
                log(f"psi {name:>18} {device:>4} {size[0]}x{size[1]}: {row['latency_ms']:.1f} ms, "
                    f"{row['throughput_images_per_s']:.1f} images/s at batch {batch}")
        if "soft" in parts:
            for size in sizes:
                row = bench_soft_renderer(robot, size, device, batch, **timing)
                result["soft_renderer"].append(row)
                log(f"soft renderer {device:>4} {size[0]}x{size[1]} batch {row['batch']}: "
                    f"{row['forward_ms']:.1f} ms forward, {row['forward_backward_ms']:.1f} ms forward+backward")
    if "reference" in parts:
        result["machine"]["opengl"] = opengl_renderer()
        for size in sizes:
            row = bench_reference_renderer(robot, size, **timing)
            result["reference_renderer"].append(row)
            log(f"reference renderer {size[0]}x{size[1]}: {row['frames_per_s']:.1f} frames/s")
    result["machine"]["load_average_end"] = load_averages()
    result["wall_s"] = time.perf_counter() - t_start
    return result


def parse_size(text: str) -> tuple[int, int]:
    """``'570x760'`` (height x width) -> (570, 760)."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--sizes: '{text}' is not HEIGHTxWIDTH (e.g. 570x760)") from None
    if h < 4 or w < 4:
        raise argparse.ArgumentTypeError(f"--sizes: '{text}' is smaller than 4 x 4")
    return h, w


def _csv(text: str) -> list[str]:
    return [v.strip() for v in text.split(",") if v.strip()]


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m strasnet.bench.speed", description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", type=lambda t: [parse_size(v) for v in _csv(t)],
                   default=list(SIZES), help="HxW,HxW,... (default 570x760,96x128,64x80)")
    p.add_argument("--regressors", type=_csv, default=list(REGRESSORS),
                   help="names of conf/regressor/*.yaml (default resnet50,resnet18,efficientnet_lite0)")
    p.add_argument("--devices", type=_csv, default=None, help="cpu,cuda (default: cpu, and cuda when available)")
    p.add_argument("--parts", type=_csv, default=list(PARTS), help="regressors,soft,reference (default all)")
    p.add_argument("--batch", type=int, default=BATCH, help="throughput and soft-renderer batch (default 16)")
    p.add_argument("--runs", type=int, default=30, help="most timed calls per measurement (default 30)")
    p.add_argument("--budget-s", type=float, default=4.0, help="seconds of timed calls per measurement (default 4)")
    p.add_argument("--warmup-s", type=float, default=0.5, help="seconds of warm-up calls, at least one (default 0.5)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    p.add_argument("--out", default="reports", help="folder of bench-speed.json / .md (default reports)")
    args = p.parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    cudnn_was = torch.backends.cudnn.benchmark
    torch.backends.cudnn.benchmark = True  # fixed sizes: let cuDNN pick its fastest algorithms
    try:
        result = run_benchmark(
            sizes=args.sizes,
            regressors=args.regressors,
            devices=args.devices,
            parts=args.parts,
            batch=args.batch,
            runs=args.runs,
            budget_s=args.budget_s,
            warmup_s=args.warmup_s,
            log=lambda msg: print(msg, file=sys.stderr, flush=True),
            command=" ".join(["python -m strasnet.bench.speed", *(sys.argv[1:] if argv is None else argv)]),
        )
    finally:
        torch.backends.cudnn.benchmark = cudnn_was
    json_path, md_path = write_reports(result, args.out)
    print(to_markdown(result))
    print(f"wrote {json_path} and {md_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
