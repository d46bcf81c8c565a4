"""The speed goals, checked against a benchmark's rows, and the hook for whole loops.

Goals (benchmarks, not timed tests), on the machine at hand:

- psi ResNet-50 / layer2 at 570 x 760, batch 1, CPU: at least 15 frames/s; EfficientNet-Lite0 /
  block4 at 570 x 760: at least 33 frames/s (the paper's V100 rate);
- ``predict`` with its overlay and the fit score, a 570 x 760 video in, the model at 128 x 160
  (the CPU benchmark's size), CPU: at least 50 frames/s end to end on a CPU with native bf16
  (``strasnet.inference.runtime.native_bf16``), 25 on one without;
- the whole ``predict`` loop at the model's own size, CPU: at least 100 frames/s;
- psi ResNet-50 / layer2 at 570 x 760, batch 1, CUDA, in half precision (the bf16 backends):
  at least 300 frames/s ("not measured" without a GPU).

A psi goal counts a backend only when its accuracy check passed on a trained model
(``row["check"]``, :func:`strasnet.bench.speed_check.numbers`; float32 is the reference): the
fastest such backend is the goal's, with its check's numbers; faster backends whose check failed
are named, and so are faster ones left unchecked (neither counts). Each psi goal also gets its
*ceilings*: the frames/s psi's GFLOP per frame would allow at the machine's GEMM rate in each
number format (float32, bf16, int8: :mod:`strasnet.bench.speed_psi`), and the highest among the
formats accepted for it (a backend of that format passed): a goal above that ceiling cannot be
met on this machine in any accepted format, and the report says so. A loop goal's ceilings are
those of its networks together (psi's and the fit score's GFLOP per frame, the row's
``gflop_per_frame``), with float32 and the formats its backends ran in accepted; where the row
also has the cost of its other parts alone (``parts_alone_ms``: decoding, resizing, drawing,
encoding, :func:`strasnet.bench.speed_predict.parts_alone`), its ceilings *with the parts* count
those too: on C cores (``os.cpu_count``), with the networks at the GEMM rate R of T threads
(T cores, so R / T a core) and the other parts costing at least their time alone in core-seconds,
a frame takes at least T G / R + sum(t) core-seconds, so frames/s <= min(R / G, C / (T G / R +
sum(t))). The accepted format's ceiling with the parts is then the one the goal is held to.

:func:`bench_loop` times a callable that processes ``frames`` frames (the predict loop: decode,
preprocessing, psi, filter, fit score, drawing, encoding) and returns a row for ``result["loops"]``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from strasnet.bench.machine import load_average

FULL = (570, 760)
OVERLAY_MODEL = (128, 160)  # the CPU benchmark's model size (experiment=bench_cpu)
OVERLAY_LOOP = "predict + overlay + fit score"
GOALS: tuple[dict[str, Any], ...] = (
    {"goal": "psi ResNet-50 / layer2, 570 x 760, batch 1 (CPU)", "part": "psi", "name": "resnet50",
     "device": "cpu", "size": FULL, "frames_per_s": 15.0},
    {"goal": "psi EfficientNet-Lite0 / block4, 570 x 760, batch 1 (CPU)", "part": "psi", "name": "efficientnet_lite0",
     "device": "cpu", "size": FULL, "frames_per_s": 33.0},
    {"goal": "predict with overlay and fit score, 570 x 760 video, model at 128 x 160 (CPU)", "part": "loop",
     "name": OVERLAY_LOOP, "device": "cpu", "size": FULL, "model_size": OVERLAY_MODEL, "frames_per_s": 50.0,
     "without_native_bf16": 25.0},
    {"goal": "whole predict loop at the model's own size (CPU)", "part": "loop", "name": "predict",
     "device": "cpu", "size": None, "frames_per_s": 100.0},
    {"goal": "psi ResNet-50 / layer2, 570 x 760, batch 1, half precision (CUDA)", "part": "psi", "name": "resnet50",
     "device": "cuda", "size": FULL, "formats": ("bf16",), "frames_per_s": 300.0},
)


def target(goal: dict[str, Any], native_bf16: bool) -> float:
    """The goal's frames/s on this machine: a goal with ``without_native_bf16`` asks that on a CPU
    without native bf16 instead."""
    return goal["frames_per_s"] if native_bf16 or "without_native_bf16" not in goal else goal["without_native_bf16"]


def _matches(row: dict[str, Any], goal: dict[str, Any]) -> bool:
    if row["name"] != goal["name"] or not str(row["device"]).startswith(goal["device"]):
        return False
    if "formats" in goal and row.get("format") not in goal["formats"]:
        return False
    if "model_size" in goal and tuple(row.get("model_size") or ()) != goal["model_size"]:
        return False
    size = (row["height"], row["width"])
    return size == goal["size"] if goal["size"] else size != FULL


def counts(row: dict[str, Any]) -> bool | None:
    """Whether a psi row counts for a goal: True (float32, or its check passed), False (its check
    failed), None (not checked)."""
    if row.get("backend") == "float32":
        return True
    return (row.get("check") or {}).get("passed")


def ceilings(rows: list[dict[str, Any]], gemm: dict[str, dict[str, Any]], formats: tuple[str, ...] | None) -> dict:
    """frames/s psi's GFLOP per frame allow at each format's GEMM rate (``formats``: those only)."""
    gflop = next((r["gflop_per_frame"] for r in rows if r.get("gflop_per_frame")), None)
    if not gflop:
        return {}
    return {f: v["gflop_per_s"] / gflop for f, v in gemm.items() if formats is None or f in formats}


def _psi_goal(entry: dict[str, Any], rows: list[dict[str, Any]], goal: dict[str, Any], gemm: dict) -> None:
    counted = [r for r in rows if counts(r)]
    best = max(counted, key=lambda r: r["frames_per_s"]) if counted else None
    floor = best["frames_per_s"] if best else 0.0
    faster = sorted((r for r in rows if r["frames_per_s"] > floor and not counts(r)), key=lambda r: -r["frames_per_s"])
    entry["faster_failed"] = [{"backend": r["backend"], "frames_per_s": r["frames_per_s"], "check": r["check"]}
                              for r in faster if counts(r) is False]
    entry["faster_unchecked"] = [{"backend": r["backend"], "frames_per_s": r["frames_per_s"],
                                  "why": (r.get("check") or {}).get("why", "no accuracy check")}
                                 for r in faster if counts(r) is None]
    entry["ceilings"] = ceilings(rows, gemm.get(goal["device"], {}), goal.get("formats"))
    accepted = {r.get("format") for r in counted} & set(entry["ceilings"])
    if accepted:
        fmt_best = max(accepted, key=entry["ceilings"].get)
        entry.update(ceiling_format=fmt_best, ceiling_frames_per_s=entry["ceilings"][fmt_best],
                     above_ceiling=entry["target_frames_per_s"] > entry["ceilings"][fmt_best])
    if best is not None:
        entry.update(frames_per_s=best["frames_per_s"], backend=best["backend"], check=best.get("check"),
                     weights=best.get("weights"), met=best["frames_per_s"] >= entry["target_frames_per_s"])
    elif rows:
        entry["met"] = False  # measured, but no backend of it passed the check


def backend_format(name: str | None) -> str:
    """The number format a backend (by its name or its runner's) computes in: int8, bf16 or float32."""
    name = str(name or "")
    return "int8" if "int8" in name else "bf16" if "bf16" in name else "float32"


def _loop_ceilings(entry: dict[str, Any], row: dict[str, Any], gemm: dict[str, dict[str, Any]],
                   machine: dict[str, Any]) -> None:
    """A loop's ceilings: the frames/s its networks' GFLOP per frame (psi's and, when the fit score
    ran, the fit score's: ``row["gflop_per_frame"]``) allow at each format's GEMM rate, all of them in
    that format, and with the row's ``parts_alone_ms`` those with its other parts (module docstring);
    accepted: float32 (the exact paths) and the formats the loop's backends ran in."""
    gflop = row.get("gflop_per_frame") or {}
    total = sum(v for v in gflop.values() if v)
    if not total:
        return
    entry["ceilings"] = ceilings = {f: v["gflop_per_s"] / total for f, v in gemm.items()}
    entry["gflop_per_frame"] = dict(gflop)
    parts = row.get("parts_alone_ms")
    if parts:
        threads = int(machine.get("torch_threads") or 1)
        cores = max(int(machine.get("cpu_count") or threads), threads)
        other_s = sum(parts.values()) / 1e3  # core-seconds a frame, at least
        entry["parts_alone_ms"] = dict(parts)
        entry["ceilings_with_parts"] = ceilings = {f: min(v, cores / (threads / v + other_s))
                                                   for f, v in entry["ceilings"].items()}
    ran = [row.get("backend")] + ([row["fit_score_backend"]] if row.get("fit_score_backend") else [])
    accepted = ({"float32"} | {backend_format(b) for b in ran}) & set(ceilings)
    if accepted:
        best = max(accepted, key=ceilings.get)
        entry.update(ceiling_format=best, ceiling_frames_per_s=ceilings[best],
                     above_ceiling=entry["target_frames_per_s"] > ceilings[best])


def check_goals(result: dict[str, Any]) -> list[dict[str, Any]]:
    """One entry per goal: the fastest counted row (see the module's docstring), its frames/s,
    backend and check, met / not met (``met`` None where nothing was measured for it, e.g. no CUDA
    here), the faster rows that did not count, and the ceilings."""
    bf16 = bool((result.get("machine") or {}).get("native_bf16"))
    gemm = result.get("gemm") or {}
    out = []
    for goal in GOALS:
        rows = result.get("regressors", []) if goal["part"] == "psi" else result.get("loops", [])
        rows = [r for r in rows if _matches(r, goal)]
        entry = {"goal": goal["goal"], "part": goal["part"], "device": goal["device"],
                 "target_frames_per_s": target(goal, bf16), "met": None, "frames_per_s": None, "backend": None,
                 "check": None, "ceilings": {}, "ceiling_frames_per_s": None, "ceiling_format": None,
                 "above_ceiling": None, "faster_failed": [], "faster_unchecked": []}
        if "without_native_bf16" in goal:
            entry["target_rule"] = (f"{goal['frames_per_s']:g} frames/s on a CPU with native bf16, "
                                    f"{goal['without_native_bf16']:g} without; this one: {'with' if bf16 else 'without'}")
        if goal["part"] == "psi":
            _psi_goal(entry, rows, goal, gemm)
        elif rows:
            best = max(rows, key=lambda r: r["frames_per_s"])
            entry.update(frames_per_s=best["frames_per_s"], backend=best.get("backend"),
                         met=best["frames_per_s"] >= entry["target_frames_per_s"],
                         parts_frames_per_s=best.get("parts_frames_per_s"))
            _loop_ceilings(entry, best, gemm.get(goal["device"], {}), result.get("machine") or {})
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
    model_size: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Frames per second of ``run(frames)``, a whole loop over ``frames`` frames of ``size``, after
    ``run(warmup_frames)`` once (0: no warm-up); one row of ``result["loops"]``. ``model_size``: the
    size psi runs at (the frames are resized to it)."""
    if frames < 1:
        raise ValueError(f"bench_loop: frames={frames} must be >= 1")
    load = load_average()
    if warmup_frames > 0:
        run(warmup_frames)
    t0 = time.perf_counter()
    run(frames)
    seconds = time.perf_counter() - t0
    return {"name": name, "backend": backend, "device": device, "height": size[0], "width": size[1],
            "model_size": list(model_size) if model_size else None, "frames": frames, "seconds": seconds,
            "frames_per_s": frames / seconds, "load_1min": load}
