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

Timing (:func:`time_calls`): a warm-up of at least one call, continued up to ``warmup_s`` seconds
(CUDA kernels, cuDNN's algorithm search, the allocator's first blocks), then up to ``runs`` timed
calls, stopping early once ``budget_s`` seconds have been spent (at least one call): the median is
what is reported, robust to the spikes other people's jobs cause on a shared machine, and the
number of calls behind it is reported too. On CUDA every call is bracketed by
``torch.cuda.synchronize``. A full CPU run takes about two minutes on two idle cores.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from strasnet.models.regressor import Regressor
from strasnet.paths import CONF_DIR
from strasnet.robot.config import Robot, default_robot

SIZES: tuple[tuple[int, int], ...] = ((570, 760), (96, 128), (64, 80))  # (height, width)
REGRESSORS = ("resnet50", "resnet18", "efficientnet_lite0")  # conf/regressor/<name>.yaml
PARTS = ("regressors", "soft", "reference")
BATCH = 16
PAPER_MS = 30.0  # paper, section IV: about 30 ms per image on one V100
SCHEMA = 1


# --------------------------------------------------------------------------- the machine
def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (Linux), else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def available_devices() -> list[str]:
    return ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def device_name(device: str) -> str:
    return torch.cuda.get_device_name(torch.device(device)) if device.startswith("cuda") else cpu_model()


def opengl_renderer() -> str:
    """The OpenGL implementation VTK renders with off-screen (e.g. ``llvmpipe`` = Mesa on the CPU)."""
    from strasnet.render import offscreen
    from vtkmodules.vtkRenderingCore import vtkRenderer

    window = offscreen.make_render_window()
    try:
        window.SetSize(8, 8)
        window.AddRenderer(vtkRenderer())
        window.Render()
        for line in window.ReportCapabilities().splitlines():
            if line.startswith("OpenGL renderer string:"):
                return f"{line.split(':', 1)[1].strip()} ({window.GetClassName()})"
        return window.GetClassName()
    finally:
        window.Finalize()


def load_average() -> float | None:
    """The 1-minute load average: above the core count, the other jobs slowed this measurement."""
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else None


def machine_info(devices: Sequence[str]) -> dict[str, Any]:
    return {
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
        "devices": {d: device_name(d) for d in devices},
        "python": platform.python_version(),
        "platform": platform.platform(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }


# --------------------------------------------------------------------------- timing
def time_calls(
    fn: Callable[[], Any],
    device: str = "cpu",
    runs: int = 30,
    budget_s: float = 4.0,
    warmup_s: float = 0.5,
) -> dict[str, float | int]:
    """Warm up, then time ``fn`` up to ``runs`` times within ``budget_s`` seconds (at least once).

    Returns ``median_ms``, ``min_ms``, ``runs`` (timed calls) and ``warmup_calls``.
    """
    if runs < 1 or budget_s < 0 or warmup_s < 0:
        raise ValueError(f"time_calls: runs={runs} must be >= 1, budget_s={budget_s} and warmup_s={warmup_s} >= 0")
    cuda = torch.device(device).type == "cuda"
    sync = (lambda: torch.cuda.synchronize(device)) if cuda else (lambda: None)
    start, n_warm = time.perf_counter(), 0
    while n_warm < 1 or (time.perf_counter() - start < warmup_s and n_warm < 100):
        fn()
        sync()
        n_warm += 1
    times: list[float] = []
    while len(times) < runs and (not times or sum(times) < budget_s):
        sync()
        t0 = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t0)
    return {
        "median_ms": 1e3 * statistics.median(times),
        "min_ms": 1e3 * min(times),
        "runs": len(times),
        "warmup_calls": n_warm,
    }


# --------------------------------------------------------------------------- what is timed
def regressor_spec(name: str, conf_dir: Path = CONF_DIR) -> dict[str, Any]:
    """The ``Regressor`` options of ``conf/regressor/<name>.yaml``, with random weights."""
    path = Path(conf_dir) / "regressor" / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in path.parent.glob("*.yaml"))
        raise FileNotFoundError(f"bench-speed: regressor config {path} not found; known: {', '.join(known)}")
    spec = yaml.safe_load(path.read_text()) or {}
    if not isinstance(spec, dict):
        raise ValueError(f"bench-speed: {path} must hold a mapping of Regressor options")
    if "head_hidden" in spec and not isinstance(spec["head_hidden"], int):
        spec["head_hidden"] = tuple(spec["head_hidden"])
    spec["weights"] = None  # speed does not depend on the values; no file is needed
    return spec


def bench_regressor(
    name: str,
    spec: dict[str, Any],
    robot: Robot,
    size: tuple[int, int],
    device: str,
    batch: int = BATCH,
    **timing: Any,
) -> dict[str, Any]:
    """Latency (batch 1) and throughput (``batch``) of one regressor at one size on one device."""
    try:
        net = Regressor(n_instruments=len(robot.instruments), instrument_names=robot.instrument_names, **spec)
    except TypeError as err:
        raise ValueError(f"bench-speed: conf/regressor/{name}.yaml: {err}") from err
    load = load_average()
    net = net.eval().to(device)
    n_params = sum(p.numel() for p in net.parameters())
    h, w = size
    g = torch.Generator().manual_seed(0)
    with torch.inference_mode():
        one = torch.rand(1, 3, h, w, generator=g).to(device)  # (1, 3, H, W)
        lat = time_calls(lambda: net(one), device, **timing)
        many = torch.rand(batch, 3, h, w, generator=g).to(device)  # (B, 3, H, W)
        thr = time_calls(lambda: net(many), device, **timing)
    del net, one, many
    if torch.device(device).type == "cuda":
        torch.cuda.empty_cache()
    return {
        "name": name,
        "backbone": spec.get("backbone", "resnet50"),
        "cut": spec.get("cut"),
        "parameters_M": n_params / 1e6,
        "device": device,
        "height": h,
        "width": w,
        "latency_ms": lat["median_ms"],
        "latency_min_ms": lat["min_ms"],
        "latency_runs": lat["runs"],
        "frames_per_s": 1e3 / lat["median_ms"],
        "batch": batch,
        "batch_ms": thr["median_ms"],
        "batch_runs": thr["runs"],
        "throughput_images_per_s": batch * 1e3 / thr["median_ms"],
        "load_1min": load,
    }


def bench_soft_renderer(
    robot: Robot, size: tuple[int, int], device: str, batch: int = BATCH, **timing: Any
) -> dict[str, Any]:
    """Time per batch of the analytic soft renderer: forward, and forward + backward to k."""
    from strasnet.render.soft import SoftRenderer

    h, w = size
    load = load_average()
    b = batch
    renderer = SoftRenderer(robot, h, w).to(device)
    g = torch.Generator().manual_seed(0)
    k = robot.joints.denormalise(torch.rand(b, robot.n_joints, generator=g)).to(device)  # (b, n) physical
    with torch.inference_mode():
        fwd = time_calls(lambda: renderer(k), device, **timing)
    k_grad = k.clone().requires_grad_(True)

    def forward_backward() -> None:
        k_grad.grad = None
        renderer(k_grad).sum().backward()  # (b, I, H, W) -> scalar -> d / dk

    fb = time_calls(forward_backward, device, **timing)
    return {
        "device": device,
        "height": h,
        "width": w,
        "batch": b,
        "forward_ms": fwd["median_ms"],
        "forward_runs": fwd["runs"],
        "forward_backward_ms": fb["median_ms"],
        "forward_backward_runs": fb["runs"],
        "forward_ms_per_frame": fwd["median_ms"] / b,
        "load_1min": load,
    }


def bench_reference_renderer(robot: Robot, size: tuple[int, int], **timing: Any) -> dict[str, Any]:
    """Frames per second of the VTK reference renderer, one random frame per call."""
    from strasnet.data.generate import default_supersample
    from strasnet.render.reference import ReferenceRenderer

    h, w = size
    load = load_average()
    ss = default_supersample(h)
    rng = np.random.default_rng(0)
    ks = itertools.cycle(robot.joints.denormalise(rng.uniform(size=(64, robot.n_joints))))  # (n,) each
    with ReferenceRenderer(robot, h, w, supersample=ss) as renderer:
        t = time_calls(lambda: renderer.render(next(ks)), "cpu", **timing)
    return {
        "height": h,
        "width": w,
        "supersample": ss,
        "ms_per_frame": t["median_ms"],
        "frames_per_s": 1e3 / t["median_ms"],
        "frames": t["runs"],
        "load_1min": load,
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
    result["machine"]["load_average_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    result["wall_s"] = time.perf_counter() - t_start
    return result


# --------------------------------------------------------------------------- the report
def _size(row: dict[str, Any]) -> str:
    return f"{row['height']} x {row['width']}"


def _load(row: dict[str, Any]) -> str:
    load = row.get("load_1min")
    return "-" if load is None else f"{load:.1f}"


def to_markdown(result: dict[str, Any]) -> str:
    """The report: the machine, then one table per part (only those that were run)."""
    m, s = result["machine"], result["settings"]
    load = m.get("load_average")
    load_end = m.get("load_average_end")
    lines = [
        "# Inference speed of psi and the renderers",
        "",
        f"Written by `{result.get('command') or 'strasnet.bench.speed.run_benchmark'}` on {result['date']} "
        f"(`make bench-speed`; {result.get('wall_s', 0):.0f} s).",
        "",
        f"- CPU: {m['cpu']}, {m['cpu_count']} cores seen, torch threads {m['torch_threads']}",
        f"- torch {m['torch']} (built for CUDA {m['cuda'] or 'none'}), Python {m['python']}, {m['platform']}",
        "- devices: " + "; ".join(f"{d}: {name}" for d, name in m["devices"].items()),
    ]
    if "opengl" in m:
        lines.append(f"- OpenGL (reference renderer): {m['opengl']}")
    if load:
        end = f", at the end {load_end[0]:.2f}" if load_end else ""
        lines.append(
            f"- load average (1 min) at the start {load[0]:.2f}{end}; the tables' `load` column is the "
            "1-minute load when each row started, this benchmark's own threads included (about the thread "
            "count once it runs): a value well above the core count means other jobs shared the cores"
        )
    lines += [
        f"- timing: warm-up >= 1 call and {s['warmup_s']} s, then the median of up to {s['runs']} calls "
        f"within {s['budget_s']} s (at least one); {s['dtype']}",
        "",
    ]
    if result["regressors"]:
        batch = result["regressors"][0]["batch"]
        lines += [
            "## Regressor psi (eval, `torch.inference_mode`)",
            "",
            f"The paper: about {result['paper_ms_per_image']:.0f} ms per image at 570 x 760 on one V100 "
            "(ResNet-50 cut after layer2 and two heads). Random weights (the time does not depend on them).",
            "",
            f"| regressor | trunk | parameters | device | size | latency ms (batch 1) | frames / s | "
            f"ms / batch of {batch} | images / s (batch {batch}) | load |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for r in result["regressors"]:
            lines.append(
                f"| {r['name']} | {r['backbone']} / {r['cut'] or 'default'} | {r['parameters_M']:.2f} M | {r['device']} "
                f"| {_size(r)} | {r['latency_ms']:.1f} (n={r['latency_runs']}) | {r['frames_per_s']:.1f} "
                f"| {r['batch_ms']:.0f} (n={r['batch_runs']}) | {r['throughput_images_per_s']:.1f} | {_load(r)} |"
            )
        lines.append("")
    if result["soft_renderer"]:
        lines += [
            "## Analytic soft renderer (random joints)",
            "",
            "| device | size | batch | forward ms / batch | forward + backward ms / batch | forward ms / frame | load |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        for r in result["soft_renderer"]:
            lines.append(
                f"| {r['device']} | {_size(r)} | {r['batch']} | {r['forward_ms']:.1f} (n={r['forward_runs']}) "
                f"| {r['forward_backward_ms']:.1f} (n={r['forward_backward_runs']}) | {r['forward_ms_per_frame']:.1f} | {_load(r)} |"
            )
        lines.append("")
    if result["reference_renderer"]:
        lines += [
            "## Reference renderer (VTK off-screen; shaded image and masks read back, one frame per call)",
            "",
            "| size | supersample | ms / frame | frames / s | frames timed | load |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        for r in result["reference_renderer"]:
            lines.append(
                f"| {_size(r)} | {r['supersample']} | {r['ms_per_frame']:.1f} | {r['frames_per_s']:.1f} | {r['frames']} | {_load(r)} |"
            )
        lines.append("")
    return "\n".join(lines)


def write_reports(result: dict[str, Any], out_dir: str | os.PathLike = "reports") -> tuple[Path, Path]:
    """``bench-speed.json`` and ``bench-speed.md`` in ``out_dir`` (created if needed)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    json_path, md_path = out / "bench-speed.json", out / "bench-speed.md"
    json_path.write_text(json.dumps(result, indent=2) + "\n")
    md_path.write_text(to_markdown(result))
    return json_path, md_path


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
