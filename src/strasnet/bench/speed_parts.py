"""What the speed benchmark times besides psi (:mod:`strasnet.bench.speed_psi`): the analytic soft
renderer (forward, forward + backward to k) and the VTK reference renderer (frames per second),
each one JSON-ready row; and where psi's configurations come from (``conf/regressor/``)."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from strasnet.bench.machine import load_average
from strasnet.bench.timing import time_calls
from strasnet.data.generate import default_supersample
from strasnet.paths import CONF_DIR
from strasnet.render import offscreen  # sets VTK's OpenGL back end before VTK is imported
from strasnet.render.reference import ReferenceRenderer
from strasnet.render.soft import SoftRenderer
from strasnet.robot.config import Robot

from vtkmodules.vtkRenderingCore import vtkRenderer  # after strasnet.render.offscreen

BATCH = 16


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


def bench_soft_renderer(
    robot: Robot, size: tuple[int, int], device: str, batch: int = BATCH, **timing: Any
) -> dict[str, Any]:
    """Time per batch of the analytic soft renderer: forward, and forward + backward to k."""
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


def opengl_renderer() -> str:
    """The OpenGL implementation VTK renders with off-screen (e.g. ``llvmpipe`` = Mesa on the CPU)."""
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
