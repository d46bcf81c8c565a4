"""The speed goals of issue 11, checked against a benchmark's rows, and the hook for whole loops.

Goals (benchmarks, not timed tests): on the CPU, psi ResNet-50 / layer2 at 570 x 760, batch 1,
at least 15 frames/s; EfficientNet-Lite0 / block4 at 570 x 760 at least 33 frames/s (the paper's
V100 rate); the whole ``predict`` loop at the model's own size at least 100 frames/s; on CUDA, psi
at 570 x 760 at least 300 frames/s. A goal counts the fastest backend, with its joints' largest
difference to float32 and whether that is within the backend's tolerance (on the benchmark's
random psi a pessimistic figure: see ``strasnet.inference.runtime.TOLERANCE``); it also gets the
*ceiling*: the frames/s psi's GFLOP per
frame would allow at the machine's best measured GEMM rate (float32 or bf16), which says whether
a goal can be met on this machine at all.

:func:`bench_loop` times a callable that processes ``frames`` frames (the predict loop: decode,
preprocessing, psi, filter, drawing) and returns a row for ``result["loops"]``; rows named
``predict`` at a size other than 570 x 760 are held against the 100 frames/s goal.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from strasnet.bench.machine import load_average

FULL = (570, 760)
GOALS: tuple[dict[str, Any], ...] = (
    {"goal": "psi ResNet-50 / layer2, 570 x 760, batch 1 (CPU)", "part": "psi", "name": "resnet50",
     "device": "cpu", "size": FULL, "frames_per_s": 15.0},
    {"goal": "psi EfficientNet-Lite0 / block4, 570 x 760, batch 1 (CPU)", "part": "psi", "name": "efficientnet_lite0",
     "device": "cpu", "size": FULL, "frames_per_s": 33.0},
    {"goal": "whole predict loop at the model's own size (CPU)", "part": "loop", "name": "predict",
     "device": "cpu", "size": None, "frames_per_s": 100.0},
    {"goal": "psi ResNet-50 / layer2, 570 x 760, batch 1 (CUDA)", "part": "psi", "name": "resnet50",
     "device": "cuda", "size": FULL, "frames_per_s": 300.0},
)


def _matches(row: dict[str, Any], goal: dict[str, Any]) -> bool:
    if row["name"] != goal["name"] or not str(row["device"]).startswith(goal["device"]):
        return False
    size = (row["height"], row["width"])
    return size == goal["size"] if goal["size"] else size != FULL


def _agrees(row: dict[str, Any]) -> bool | None:
    diff = row.get("max_abs_diff_vs_float32")
    return None if diff is None else diff <= row.get("tolerance", 0.0)


def check_goals(result: dict[str, Any]) -> list[dict[str, Any]]:
    """One entry per goal: the fastest row whose joints agree with float32 (within its backend's
    tolerance), its frames/s and backend, the ceiling, met / not met (``met`` None where nothing
    was measured for it, e.g. no CUDA here); ``faster_disagreeing`` names a faster row that does
    not agree (a goal is not met by changing the answer)."""
    gemm = result.get("gemm") or {}
    best_rate = {dev: max(v["gflop_per_s"] for v in rates.values()) for dev, rates in gemm.items()}
    out = []
    for goal in GOALS:
        rows = result.get("regressors", []) if goal["part"] == "psi" else result.get("loops", [])
        rows = [r for r in rows if _matches(r, goal)]
        entry = {"goal": goal["goal"], "target_frames_per_s": goal["frames_per_s"], "met": None,
                 "frames_per_s": None, "backend": None, "max_abs_diff_vs_float32": None, "agrees": None,
                 "ceiling_frames_per_s": None}
        agree = [r for r in rows if _agrees(r) is not False]
        fastest = max(rows, key=lambda r: r["frames_per_s"]) if rows else None
        if fastest is not None and fastest not in agree:  # faster, but its joints are not float32's
            entry["faster_disagreeing"] = {"backend": fastest.get("backend"), "frames_per_s": fastest["frames_per_s"],
                                           "max_abs_diff_vs_float32": fastest.get("max_abs_diff_vs_float32")}
        if agree:
            best = max(agree, key=lambda r: r["frames_per_s"])
            entry.update(frames_per_s=best["frames_per_s"], backend=best.get("backend"),
                         met=best["frames_per_s"] >= goal["frames_per_s"],
                         max_abs_diff_vs_float32=best.get("max_abs_diff_vs_float32"), agrees=_agrees(best))
            rate = best_rate.get(best["device"])
            if rate and best.get("gflop_per_frame"):
                entry["ceiling_frames_per_s"] = rate / best["gflop_per_frame"]
        out.append(entry)
    return out


def bench_loop(
    name: str,
    run: Callable[[int], Any],
    frames: int,
    size: tuple[int, int],
    backend: str | None = None,
    device: str = "cpu",
    warmup_frames: int = 1,
) -> dict[str, Any]:
    """Frames per second of ``run(frames)``, a whole loop over ``frames`` frames, after
    ``run(warmup_frames)`` once (0: no warm-up); one row of ``result["loops"]``."""
    if frames < 1:
        raise ValueError(f"bench_loop: frames={frames} must be >= 1")
    load = load_average()
    if warmup_frames > 0:
        run(warmup_frames)
    t0 = time.perf_counter()
    run(frames)
    seconds = time.perf_counter() - t0
    return {"name": name, "backend": backend, "device": device, "height": size[0], "width": size[1],
            "frames": frames, "seconds": seconds, "frames_per_s": frames / seconds, "load_1min": load}
