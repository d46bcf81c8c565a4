"""Facts about the machine a benchmark ran on, for its report: the CPU's model, the load, the
devices torch sees, the versions of the libraries that matter, and what else was running."""

from __future__ import annotations

import os
import platform
import time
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


def _cpu_ticks() -> dict[int, tuple[str, int]]:
    """(name, user + system clock ticks) of every process in /proc, by pid."""
    out = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:  # the process ended meanwhile
            continue
        name = text[text.index("(") + 1: text.rindex(")")]
        fields = text[text.rindex(")") + 2:].split()
        out[int(stat.parent.name)] = (name, int(fields[11]) + int(fields[12]))  # utime, stime
    return out


def busy_processes(interval_s: float = 0.5, top: int = 5, min_percent: float = 5.0) -> list[dict] | None:
    """What else was running: the ``top`` processes (not this one) using at least ``min_percent`` %
    of one core over ``interval_s`` seconds, busiest first (None where there is no /proc)."""
    if not Path("/proc/self/stat").is_file():
        return None
    before = _cpu_ticks()
    time.sleep(interval_s)
    after = _cpu_ticks()
    hz = os.sysconf("SC_CLK_TCK")
    me = os.getpid()
    busy = []
    for pid, (name, ticks) in after.items():
        if pid == me or pid not in before:
            continue
        percent = 100.0 * (ticks - before[pid][1]) / hz / interval_s
        if percent >= min_percent:
            busy.append({"pid": pid, "name": name, "cpu_percent": round(percent, 1)})
    return sorted(busy, key=lambda p: -p["cpu_percent"])[:top]
