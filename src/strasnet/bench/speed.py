"""Inference speed of the regressor psi and of the two renderers, on the CPU and on CUDA when present.

`strasnet bench speed` (``make bench-speed``, :func:`bench`) writes ``reports/bench-speed.json``
and ``reports/bench-speed.md`` and prints the tables. What is measured, and why so:

- psi as deployed: eval mode, ``torch.inference_mode``, through the runners of
  :mod:`strasnet.inference.runtime` (backends float32, float32-cl, bf16, bf16-cl, bf16-model-cl,
  onnx), the images already on the device. *Latency* is batch 1 (one endoscope frame as it
  arrives, the paper's "about 30 ms per image on one V100"); *throughput* is images per second at
  batch 16 (a recorded video evaluated offline). The regressors are the configs of
  ``conf/regressor/`` (the paper's ResNet-50 cut after layer2, EfficientNet-Lite0; ResNet-18 on
  request), built with random weights: the arithmetic does not depend on them, and no weights
  file is needed. Each row has psi's GFLOP per frame (``FlopCounterMode``), the GFLOP/s reached
  and its fraction of the machine's float32 and bf16 GEMM rates (2048 x 2048 unless ``--gemm-n``
  says, timed in the same run, :mod:`strasnet.bench.speed_psi`), and the largest |difference| of
  its normalised joints to float32's (random weights and image: indicative of bf16's cost, not a
  trained model's error).
  The goals of issue 11 are checked at the end (:mod:`strasnet.bench.speed_goals`).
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
bracketed by ``torch.cuda.synchronize``. ``--quick`` times the goals' rows alone, at batch 1;
``--backends``, ``--sizes``, ``--regressors``, ``--parts`` and ``--latency-only`` pick rows.

Here: the run over devices, parts, sizes and backends, and what the command does with its options. What is timed is in
:mod:`strasnet.bench.speed_psi` and :mod:`strasnet.bench.speed_parts`, the goals and the loop hook
in :mod:`strasnet.bench.speed_goals`, the report in :mod:`strasnet.bench.speed_report`, the
machine's facts in :mod:`strasnet.bench.machine`.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import torch

from strasnet.bench.machine import available_devices, busy_processes, cpu_model, device_name, load_averages
from strasnet.bench.speed_goals import bench_loop, check_goals
from strasnet.bench.speed_parts import (
    BATCH,
    bench_reference_renderer,
    bench_soft_renderer,
    opengl_renderer,
    regressor_spec,
)
from strasnet.bench.speed_psi import GEMM_N, bench_psi, build_psi, gemm_rates, gflop_per_frame
from strasnet.bench.speed_predict import predict_loops
from strasnet.bench.speed_report import to_markdown, write_reports
from strasnet.errors import UsageError
from strasnet.inference.model_file import load_model
from strasnet.inference.runtime import BACKENDS, cpu_bf16_flags
from strasnet.paths import CONF_DIR
from strasnet.robot.config import Robot, default_robot

SIZES: tuple[tuple[int, int], ...] = ((570, 760), (128, 160), (64, 80))  # (height, width)
REGRESSORS = ("resnet50", "efficientnet_lite0")  # conf/regressor/<name>.yaml; resnet18 on request
PSI_BACKENDS = ("float32", "float32-cl", "bf16", "bf16-cl", "onnx", "onnx-int8")  # bf16-model-cl on request
PARTS = ("regressors", "soft", "reference")
PAPER_MS = 30.0  # paper, section IV: about 30 ms per image on one V100
SCHEMA = 2


def machine_info(devices: Sequence[str]) -> dict[str, Any]:
    """The report's ``machine`` block: CPU (and its native bf16 units), threads, torch and CUDA,
    devices, platform, load, and the other processes busy when the run started."""
    return {
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpu_bf16": cpu_bf16_flags(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
        "devices": {d: device_name(d) for d in devices},
        "python": platform.python_version(),
        "platform": platform.platform(),
        "load_average": load_averages(),
        "busy_processes": busy_processes(),
    }


# --------------------------------------------------------------------------- the run
def run_benchmark(
    sizes: Sequence[tuple[int, int]] = SIZES,
    regressors: Sequence[str] = REGRESSORS,
    devices: Sequence[str] | None = None,
    parts: Sequence[str] = PARTS,
    batch: int = BATCH,
    runs: int = 20,
    budget_s: float = 2.0,
    warmup_s: float = 0.5,
    backends: Sequence[str] = PSI_BACKENDS,
    max_call_s: float = 10.0,
    gemm_n: int = GEMM_N,
    loops: Sequence[Mapping[str, Any]] = (),
    models: Sequence[str | Path] = (),
    robot: Robot | None = None,
    conf_dir: Path = CONF_DIR,
    log: Callable[[str], None] | None = None,
    command: str | None = None,
) -> dict[str, Any]:
    """Every measurement asked for, as one JSON-ready dict (see ``reports/bench-speed.json``).

    ``loops``: whole loops to time, each a mapping of :func:`strasnet.bench.speed_goals.bench_loop`'s
    arguments (``name``, ``run``, ``frames``, ``size``, optionally ``backend``, ``device``).
    ``models``: model files (``strasnet export``) whose trained psi is timed at its own image size
    too: their ``max abs d`` column is bf16's accuracy cost on a trained model."""
    bad = [p for p in parts if p not in PARTS]
    if bad:
        raise ValueError(f"bench-speed: parts {bad} unknown; choose from {list(PARTS)}")
    bad = [b for b in backends if b not in BACKENDS or b == "auto"]
    if bad:
        raise ValueError(f"bench-speed: backends {bad} unknown; choose from {list(PSI_BACKENDS)}")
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
    # (name, Regressor options, psi builder, sizes): the configs at every size, model files at their own
    psis: list[tuple[str, dict, Callable[[], Any], list]] = [
        (name, spec, lambda name=name, spec=spec: build_psi(name, spec, robot), list(sizes)) for name, spec in specs.items()]
    for path in models:
        net, _, content = load_model(path)
        psis.append((f"model {Path(path).name}", dict(content["regressor"]), lambda net=net: net,
                     [tuple(int(v) for v in content["image_size"])]))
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
            "backends": list(backends),
            "max_call_s": max_call_s,
            "gemm_n": gemm_n,
            "cudnn_benchmark": bool(torch.backends.cudnn.benchmark),
        },
        "paper_ms_per_image": PAPER_MS,
        "gemm": {},
        "regressors": [],
        "loops": [],
        "soft_renderer": [],
        "reference_renderer": [],
    }
    for device in devices:
        if psis:
            gemm = result["gemm"][device] = gemm_rates(device, n=gemm_n, **timing)
            log(f"GEMM {device}: " + ", ".join(f"{k} {v['gflop_per_s']:.0f} GFLOP/s" for k, v in gemm.items()))
        for name, spec, make_net, net_sizes in psis:
            net = make_net().to(device)
            for size in net_sizes:
                gflop = gflop_per_frame(net, size, device)
                for backend in backends:
                    if backend == "onnx" and torch.device(device).type != "cpu":
                        continue  # ONNX Runtime: CPU provider only
                    row = bench_psi(name, spec, net, size, device, backend, gflop, gemm, batch, max_call_s, **timing)
                    result["regressors"].append(row)
                    thr = row["throughput_images_per_s"]
                    log(f"psi {name:>18} {row['runner']:>24} {device:>4} {size[0]}x{size[1]}: "
                        f"{row['latency_ms']:.1f} ms ({row['frames_per_s']:.1f} frames/s, "
                        f"{100 * row['fraction_of_bf16_gemm']:.0f} % of bf16 GEMM), "
                        + (f"{thr:.1f} images/s at batch {batch}" if thr else row["batch_skipped"])
                        + f", max |d| {row['max_abs_diff_vs_float32']:.1e}")
            del net
        if "soft" in parts:
            for size in sizes:
                row = bench_soft_renderer(robot, size, device, batch, **timing)
                result["soft_renderer"].append(row)
                log(f"soft renderer {device:>4} {size[0]}x{size[1]} batch {row['batch']}: "
                    f"{row['forward_ms']:.1f} ms forward, {row['forward_backward_ms']:.1f} ms forward+backward")
    for loop in loops:
        loop = dict(loop)
        detail = loop.pop("detail", None)  # filled by the run: predict's own summary
        row = bench_loop(**loop)
        if detail and detail.get("summary"):
            row["backend"] = row["backend"] or detail["summary"]["backend"]
            speed = detail["summary"]["speed"]
            # the loop itself; loading the model and choosing the backend happen once, before it
            row["startup_s"] = row["seconds"] - speed["wall_s"]
            row["seconds"], row["frames_per_s"] = speed["wall_s"], speed["frames_per_s"]
            row["parts_frames_per_s"] = {k: v["frames_per_s"] for k, v in speed["parts"].items()}
        result["loops"].append(row)
        log(f"loop {row['name']} {row['height']}x{row['width']}: {row['frames_per_s']:.1f} frames/s")
    if "reference" in parts:
        result["machine"]["opengl"] = opengl_renderer()
        for size in sizes:
            row = bench_reference_renderer(robot, size, **timing)
            result["reference_renderer"].append(row)
            log(f"reference renderer {size[0]}x{size[1]}: {row['frames_per_s']:.1f} frames/s")
    result["goals"] = check_goals(result)
    result["machine"]["load_average_end"] = load_averages()
    result["wall_s"] = time.perf_counter() - t_start
    return result


def parse_size(text: str) -> tuple[int, int]:
    """``'570x760'`` (height x width) -> (570, 760)."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise UsageError(f"--sizes: '{text}' is not HEIGHTxWIDTH (e.g. 570x760)") from None
    if h < 4 or w < 4:
        raise UsageError(f"--sizes: '{text}' is smaller than 4 x 4")
    return h, w


def csv_list(text: str | None) -> list[str] | None:
    """``'a, b,c'`` -> ``['a', 'b', 'c']``; None stays None."""
    return None if text is None else [v.strip() for v in text.split(",") if v.strip()]


# --quick: the rows of the goals alone, at batch 1
QUICK = {"sizes": [(570, 760)], "parts": ["regressors"], "backends": ["float32-cl", "bf16-cl", "onnx"],
         "budget_s": 1.0, "latency_only": True}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def bench(sizes: str | None = None, regressors: str = ",".join(REGRESSORS), backends: str | None = None,
          models: str | None = None, predict_model: str | None = None, devices: str | None = None,
          parts: str | None = None, batch: int = BATCH, latency_only: bool = False, max_call_s: float = 10.0,
          quick: bool = False, runs: int = 20, budget_s: float | None = None, warmup_s: float = 0.5,
          gemm_n: int = GEMM_N, threads: int | None = None, out: str | Path = "reports",
          command: str | None = None) -> tuple[Path, Path]:
    """`strasnet bench speed`: the options as the command takes them (comma-separated lists,
    None for the default or ``--quick``'s), the run, the report in ``out``; returns its paths."""
    preset = QUICK if quick else {}
    given = {"sizes": None if sizes is None else [parse_size(v) for v in csv_list(sizes)],
             "parts": csv_list(parts), "budget_s": budget_s, "backends": csv_list(backends)}
    pick = lambda key, default: given[key] if given[key] is not None else preset.get(key, default)  # noqa: E731
    if threads is not None:
        torch.set_num_threads(threads)
    cudnn_was = torch.backends.cudnn.benchmark
    torch.backends.cudnn.benchmark = True  # fixed sizes: let cuDNN pick its fastest algorithms
    try:
        result = run_benchmark(
            sizes=pick("sizes", list(SIZES)),
            regressors=csv_list(regressors),
            devices=csv_list(devices),
            parts=pick("parts", list(PARTS)),
            batch=batch,
            runs=runs,
            budget_s=pick("budget_s", 2.0),
            warmup_s=warmup_s,
            backends=pick("backends", list(PSI_BACKENDS)),
            models=csv_list(models) or [],
            loops=predict_loops(predict_model, log=_log) if predict_model else (),
            gemm_n=gemm_n,
            max_call_s=0.0 if (latency_only or preset.get("latency_only")) else max_call_s,
            log=_log,
            command=command,
        )
    finally:
        torch.backends.cudnn.benchmark = cudnn_was
    json_path, md_path = write_reports(result, out)
    print(to_markdown(result))
    print(f"wrote {json_path} and {md_path}")
    return json_path, md_path
