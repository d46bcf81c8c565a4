"""Inference speed of the regressor psi, of whole predict loops and of the two renderers, on the
CPU and on CUDA when present; which backends count for the speed goals, by an accuracy check.

`strasnet bench speed` (``make bench-speed``, :mod:`strasnet.bench.speed_command`) writes
``reports/bench-speed.json`` and ``reports/bench-speed.md`` and prints the tables. What is
measured, and why so:

- psi as deployed: eval mode, ``torch.inference_mode``, through the runners of
  :mod:`strasnet.inference.runtime` (backends float32, float32-cl, bf16, bf16-cl, bf16-model-cl,
  onnx, onnx-int8), the images already on the device. *Latency* is batch 1 (one endoscope frame
  as it arrives, the paper's "about 30 ms per image on one V100"); *throughput* is images per
  second at batch 16 (a recorded video evaluated offline). The regressors are the configs of
  ``conf/regressor/`` (the paper's ResNet-50 cut after layer2, EfficientNet-Lite0; ResNet-18 on
  request). At the goals' size, 570 x 760, each goal regressor is a *trained* model
  (``trained``: made by :mod:`strasnet.bench.speed_trained` when none is given) whose backends
  are first checked for accuracy on a test split (:mod:`strasnet.bench.speed_check`); its rows
  carry the check, and only a passed check (or float32, the reference) counts for a goal. The
  other sizes are timed with random weights (the arithmetic does not depend on them). Each row
  has psi's GFLOP per frame (``FlopCounterMode``), the GFLOP/s reached and its fraction of the
  machine's float32 and bf16 GEMM rates (2048 x 2048 unless ``--gemm-n`` says, timed in the same
  run with the int8 rate, :mod:`strasnet.bench.speed_psi`), and the largest |difference| of its
  normalised joints to float32's on one image (an indication; the check decides).
  The goals are checked at the end (:mod:`strasnet.bench.speed_goals`).
- whole ``strasnet predict`` loops on generated clips (:mod:`strasnet.bench.speed_predict`):
  frames per second end to end and per part.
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
bracketed by ``torch.cuda.synchronize``.

Here: the run over devices, checks, parts, sizes and backends (:func:`run_benchmark`). What is
timed is in :mod:`strasnet.bench.speed_psi` and :mod:`strasnet.bench.speed_parts`, the goals and
the loop hook in :mod:`strasnet.bench.speed_goals`, the report in :mod:`strasnet.bench.speed_report`,
the machine's facts in :mod:`strasnet.bench.machine`.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable, Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import torch

from strasnet.bench.machine import available_devices, busy_processes, cpu_model, device_name, load_averages
from strasnet.bench.speed_check import CheckFn, joint_units, numbers, run_check
from strasnet.bench.speed_goals import bench_loop, check_goals
from strasnet.bench.speed_parts import (
    BATCH,
    bench_reference_renderer,
    bench_soft_renderer,
    opengl_renderer,
    regressor_spec,
)
from strasnet.bench.speed_gemm import GEMM_N, gemm_rates
from strasnet.bench.speed_psi import bench_psi, build_psi, format_share, gflop_per_frame
from strasnet.errors import UsageError
from strasnet.inference.model_file import load_model
from strasnet.inference.runners import CPU_INT8_FLAGS, cpu_flags
from strasnet.inference.runtime import BACKENDS, cpu_bf16_flags, native_bf16
from strasnet.paths import CONF_DIR
from strasnet.robot.config import Robot, default_robot

SIZES: tuple[tuple[int, int], ...] = ((570, 760), (128, 160), (64, 80))  # (height, width)
REGRESSORS = ("resnet50", "efficientnet_lite0")  # conf/regressor/<name>.yaml; resnet18 on request
PSI_BACKENDS = ("float32", "float32-cl", "bf16", "bf16-cl", "onnx", "onnx-int8")  # bf16-model-cl on request
PARTS = ("regressors", "loops", "soft", "reference")
PAPER_MS = 30.0  # paper, section IV: about 30 ms per image on one V100
SCHEMA = 3
WORK = Path("outputs/bench-speed")  # the trained models, their dataset, int8 files, the loops' clips


def machine_info(devices: Sequence[str]) -> dict[str, Any]:
    """The report's ``machine`` block: CPU (its native bf16 units, its int8 dot products), threads,
    torch and CUDA, devices, platform, load, and the other processes busy when the run started."""
    return {
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpu_bf16": cpu_bf16_flags(),
        "native_bf16": native_bf16("cpu"),
        "cpu_int8": cpu_flags(CPU_INT8_FLAGS),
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
    trained: Mapping[str, str | Path] | None = None,
    check_data: str | Path | None = None,
    check: CheckFn | None = None,
    check_frames: int | None = None,
    work: str | Path = WORK,
    robot: Robot | None = None,
    conf_dir: Path = CONF_DIR,
    log: Callable[[str], None] | None = None,
    command: str | None = None,
) -> dict[str, Any]:
    """Every measurement asked for, as one JSON-ready dict (see ``reports/bench-speed.json``).

    ``loops``: whole loops to time, each a mapping of :func:`strasnet.bench.speed_goals.bench_loop`'s
    arguments (``name``, ``run``, ``frames``, ``size``, optionally ``backend``, ``device``, ``model_size``).
    ``models``: model files (``strasnet export``) whose trained psi is timed at its own image size too.
    ``trained``: regressor name -> a trained model file of that regressor: its backends are
    checked for accuracy on ``check_data``'s test split (``check``: the check function,
    :func:`strasnet.bench.speed_check.run_check`'s), and its rows at its own size are timed on its
    weights (the int8 row on the checked int8 file) and carry the check (``row["check"]``); the
    regressor's other sizes are timed with random weights. ``work``: where the int8 files go."""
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
    trained = {name: Path(path) for name, path in (trained or {}).items() if name in specs}
    psis = psi_list(specs, trained, models, sizes, robot)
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
        "checks": [],
        "regressors": [],
        "loops": [],
        "soft_renderer": [],
        "reference_renderer": [],
    }
    checks: dict[tuple[str, str], dict[str, Any]] = {}  # (regressor, device) -> its check
    for device in devices:
        for name, model in trained.items():
            if check_data is None:
                raise ValueError(f"bench-speed: the trained {name} ({model}) needs a dataset for its accuracy check")
            kwargs = {"check": check} if check is not None else {}
            checks[name, device] = run_check(name, model, check_data, backends, device, work, check_frames, log=log,
                                             **kwargs)
            result["checks"].append(checks[name, device])
        if psis or (loops and torch.device(device).type == "cpu"):  # the ceilings of psi and of the CPU loops
            gemm = result["gemm"][device] = gemm_rates(device, n=gemm_n, **timing)
            log(f"GEMM {device}: " + ", ".join(f"{k} {v['gflop_per_s']:.0f} G{'OP' if k == 'int8' else 'FLOP'}/s"
                                               for k, v in gemm.items()))
        for psi in psis:
            net = psi["make"]().to(device)
            entry = checks.get((psi["name"], device)) if psi["weights"] == "trained" else None
            for size in psi["sizes"]:
                gflop = gflop_per_frame(net, size, device)
                for backend in backends:
                    if backend.startswith("onnx") and torch.device(device).type != "cpu":
                        continue  # ONNX Runtime: CPU provider only
                    int8 = entry["int8_onnx"] if entry else None
                    row = bench_psi(psi["name"], psi["spec"], net, size, device, backend, gflop, gemm, batch,
                                    max_call_s, int8_onnx=int8, **timing)
                    row["weights"], row["model"] = psi["weights"], psi["model"]
                    row["check"] = row_check(entry, checks.get((psi["name"], "cpu")), backend, psi["units"])
                    result["regressors"].append(row)
                    log(row_line(row, batch, gemm))
            del net
        if "soft" in parts:
            for size in sizes:
                row = bench_soft_renderer(robot, size, device, batch, **timing)
                result["soft_renderer"].append(row)
                log(f"soft renderer {device:>4} {size[0]}x{size[1]} batch {row['batch']}: "
                    f"{row['forward_ms']:.1f} ms forward, {row['forward_backward_ms']:.1f} ms forward+backward")
    for loop in loops:
        result["loops"].append(time_loop(loop))
        row = result["loops"][-1]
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


def psi_list(specs: Mapping[str, dict], trained: Mapping[str, Path], models: Sequence[str | Path],
             sizes: Sequence[tuple[int, int]], robot: Robot) -> list[dict[str, Any]]:
    """The psi to time: per regressor config, its trained model at the model's size (when given)
    and random weights at the other sizes; each model file of ``models`` at its own size."""
    out: list[dict[str, Any]] = []
    for name, spec in specs.items():
        rest = list(sizes)
        if name in trained:
            net, _, content = load_model(trained[name])
            size = tuple(int(v) for v in content["image_size"])
            have = {k: content["regressor"].get(k) for k in ("backbone", "cut")}
            if have != {k: spec.get(k) for k in ("backbone", "cut")}:
                raise UsageError(f"--trained {name}={trained[name]}: the model file is a {have['backbone']} / "
                                 f"{have['cut']}, not conf/regressor/{name}.yaml's {spec.get('backbone')} / {spec.get('cut')}")
            out.append({"name": name, "spec": spec, "make": lambda net=net: net, "sizes": [size], "weights": "trained",
                        "model": str(trained[name]), "units": joint_units(trained[name])})
            rest = [s for s in rest if tuple(s) != size]
        if rest:
            out.append({"name": name, "spec": spec, "make": lambda name=name, spec=spec: build_psi(name, spec, robot),
                        "sizes": rest, "weights": "random", "model": None, "units": {}})
    for path in models:
        net, _, content = load_model(path)
        out.append({"name": f"model {Path(path).name}", "spec": dict(content["regressor"]), "make": lambda net=net: net,
                    "sizes": [tuple(int(v) for v in content["image_size"])], "weights": "model file",
                    "model": str(path), "units": {}})
    return out


def row_check(entry: dict[str, Any] | None, on_cpu: dict[str, Any] | None, backend: str,
              units: Mapping[str, str]) -> dict[str, Any] | None:
    """A row's check (:func:`strasnet.bench.speed_check.numbers`): its device's, or, where the check
    could not run on that device (a GPU: the check runs on the CPU), the same backend's check on
    the CPU, marked ``checked_on: cpu`` (the same number format, other kernels)."""
    got = numbers(entry, backend, units) if entry else None
    if got and got.get("passed") is None and entry.get("error") and on_cpu is not None and on_cpu is not entry:
        cpu = numbers(on_cpu, backend, units)
        if cpu and cpu.get("passed") is not None:
            return {**cpu, "checked_on": "cpu"}
    return got


def row_line(row: dict[str, Any], batch: int, gemm: dict[str, dict[str, Any]]) -> str:
    """One psi row as a progress line (``gemm``: its device's GEMM rates)."""
    thr = row["throughput_images_per_s"]
    check = row.get("check") or {}
    verdict = {True: "check passed", False: "check FAILED", None: "unchecked"}[check.get("passed")]
    return (f"psi {row['name']:>18} {row['runner']:>24} {row['device']:>4} {row['height']}x{row['width']}: "
            f"{row['latency_ms']:.1f} ms ({row['frames_per_s']:.1f} frames/s, "
            f"{100 * format_share(row, gemm):.0f} % of {row['format']} GEMM), "
            + (f"{thr:.1f} images/s at batch {batch}" if thr else row["batch_skipped"])
            + f", max |d| {row['max_abs_diff_vs_float32']:.1e}, {row['weights']} weights, {verdict}")


def time_loop(loop: Mapping[str, Any]) -> dict[str, Any]:
    """One whole loop's row; a predict loop's seconds and parts are predict's own (start-up apart)."""
    loop = dict(loop)
    detail = loop.pop("detail", None)  # filled by the run: predict's own summary
    gflop = loop.pop("gflop_per_frame", None)  # of the loop's networks, by network
    alone = loop.pop("parts_alone_ms", None)  # its other parts' ms a frame, each alone
    row = bench_loop(**loop)
    if alone:
        row["parts_alone_ms"] = dict(alone)
    if detail and detail.get("summary"):
        row["backend"] = row["backend"] or detail["summary"]["backend"]
        row["fit_score_backend"] = detail["summary"].get("fit_score_backend")
        if gflop:
            row["gflop_per_frame"] = {k: v for k, v in gflop.items() if k == "psi" or row["fit_score_backend"]}
        speed = detail["summary"]["speed"]
        # the loop itself; loading the model and choosing the backend happen once, before it
        row["startup_s"] = row["seconds"] - speed["wall_s"]
        row["seconds"], row["frames_per_s"] = speed["wall_s"], speed["frames_per_s"]
        row["parts_frames_per_s"] = {k: v["frames_per_s"] for k, v in speed["parts"].items()}
    return row
