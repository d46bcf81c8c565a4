"""Facts about the machine a benchmark ran on, for its report: the CPU's model, the load, the
devices torch sees and the versions of the libraries that matter."""

from __future__ import annotations

import os
import platform
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import torch

PACKAGES = ("torch", "torchvision", "lightning", "torchmetrics", "hydra-core", "opencv-python-headless", "vtk", "pyvista", "numpy")


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (Linux), else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def load_averages() -> list[float] | None:
    """The 1-, 5- and 15-minute load averages (None where the system has none)."""
    return list(os.getloadavg()) if hasattr(os, "getloadavg") else None


def load_average() -> float | None:
    """The 1-minute load average: above the core count, the other jobs slowed this measurement."""
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else None


def available_devices() -> list[str]:
    """``cpu``, and ``cuda`` when torch sees a GPU."""
    return ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def device_name(device: str) -> str:
    """The GPU's name for a CUDA device, else the CPU's model."""
    return torch.cuda.get_device_name(torch.device(device)) if device.startswith("cuda") else cpu_model()


def versions(packages: tuple[str, ...] = PACKAGES) -> dict[str, str]:
    """Python's version and each installed package's (``not installed`` where missing)."""
    out = {"python": platform.python_version()}
    for name in packages:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out
