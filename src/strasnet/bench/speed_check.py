"""The accuracy check in the speed benchmark: which of psi's backends count for a goal.

A backend counts for a speed goal when the accuracy check
(``strasnet.inference.acceptance.check_backends``)
passed for it on a trained model at the goal's size: on the test split, every joint's MAE within
its allowance of float32's and every instrument's IoU within 0.005 (the check's ``rule``).
float32 is the check's reference and counts as itself; a backend left out of the check does not
count.

- :func:`checked_backends`: which of the timed backends a check runs, and why the others are left
  out (float32 is the reference; bf16 on a CPU without native bf16 is emulated, seconds a frame at
  570 x 760, and never the fastest; ONNX without onnxruntime; ONNX off the CPU);
- :func:`run_check`: for one trained model file and device, the int8 ONNX file when ``onnx-int8``
  is checked (calibrated on :data:`CALIBRATION_FRAMES` frames of the check dataset's train split,
  the file the ``onnx-int8`` row then times), then the check on the test split; what it returned,
  its seconds, or why it did not run;
- :func:`numbers`: one backend's check in the report's terms: passed, the largest |d MAE| as a
  fraction of its allowance (and its joint), the d IoU of the largest magnitude, and the per-frame
  largest and 95th-percentile |d| per unit (mm, deg).
"""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from strasnet.errors import UserError
from strasnet.inference.acceptance import check_backends
from strasnet.inference.model_file import load_model
from strasnet.inference.onnx_export import OnnxUnavailable
from strasnet.inference.quantize import calibration_images, export_int8
from strasnet.inference.runtime import native_bf16

# frames whose activation ranges set int8's scales (quantize.py's default is 128): at 570 x 760 the
# calibration takes about 2 s a frame for ResNet-50 / layer2 on 2 cores (measured: 12 frames 27 s,
# 2.7 GB at most, as for 4 frames)
CALIBRATION_FRAMES = 16
CheckFn = Callable[..., dict[str, Any]]


def checked_backends(backends: Sequence[str], device: str) -> tuple[list[str], dict[str, str]]:
    """The backends of ``backends`` a check on ``device`` runs, and those it leaves out, with why."""
    on_cpu = torch.device(device).type == "cpu"
    checked, left_out = [], {}
    for b in backends:
        if b == "float32":
            left_out[b] = "the check's reference"
        elif b.startswith("onnx") and not on_cpu:
            left_out[b] = "ONNX Runtime runs on the CPU only"
        elif b.startswith("onnx") and importlib.util.find_spec("onnxruntime") is None:
            left_out[b] = "onnxruntime is not installed"
        elif b.startswith("bf16") and on_cpu and not native_bf16("cpu"):
            left_out[b] = "this CPU has no native bf16: emulated, slower than float32"
        else:
            checked.append(b)
    return checked, left_out


def run_check(name: str, model: str | Path, data: str | Path, backends: Sequence[str], device: str, work: str | Path,
              frames: int | None = None, check: CheckFn = check_backends,
              log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The accuracy check of ``backends`` for the model file ``model`` on ``device`` (see the
    module's docstring); ``work``: where the int8 file goes. JSON-ready."""
    log = log or print
    checked, left_out = checked_backends(backends, device)
    entry: dict[str, Any] = {"name": name, "model": str(model), "data": str(data), "device": device, "backends": checked,
                             "left_out": left_out, "int8_onnx": None, "int8_s": None, "seconds": None, "check": None,
                             "error": None}
    if "onnx-int8" in checked:
        t0 = time.perf_counter()
        try:
            net, _, content = load_model(model)
            images = calibration_images(content, data, frames=CALIBRATION_FRAMES)
            path = Path(work) / f"{name}_{device}_int8.onnx"
            path.parent.mkdir(parents=True, exist_ok=True)
            entry["int8_onnx"] = str(export_int8(net, content, path, images))
            entry["int8_s"] = round(time.perf_counter() - t0, 1)
            log(f"check {name}: int8 ONNX calibrated on {len(images)} train frames ({entry['int8_s']:.0f} s)")
        except OnnxUnavailable as e:
            checked.remove("onnx-int8")
            left_out["onnx-int8"] = str(e)
    if not checked:
        return entry
    log(f"check {name} on {device}: {', '.join(checked)} against float32 on {data} (test split)")
    t0 = time.perf_counter()
    try:
        entry["check"] = check(model, data, split="test", backends=list(checked), int8=entry["int8_onnx"],
                               frames=frames, device=device, log=log)
    except UserError as e:  # the check could not run (e.g. the dataset has no test split)
        entry["error"] = str(e)
        log(f"check {name}: not run: {e}")
    entry["seconds"] = round(time.perf_counter() - t0, 1)
    if entry["check"] is not None:
        passed = {b: v["passed"] for b, v in entry["check"]["backends"].items()}
        log(f"check {name} ({entry['seconds']:.0f} s): " + ", ".join(f"{b} {'passed' if ok else 'FAILED'}"
                                                                      for b, ok in passed.items()))
    return entry


def _by_unit(values: Mapping[str, float], units: Mapping[str, str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for joint, v in values.items():
        unit = units.get(joint, "?")
        out[unit] = max(out.get(unit, 0.0), abs(float(v)))
    return out


def numbers(entry: Mapping[str, Any] | None, backend: str, units: Mapping[str, str]) -> dict[str, Any] | None:
    """``backend``'s result in the check ``entry`` (:func:`run_check`'s) in the report's terms;
    ``units``: joint name -> unit. float32: the reference; None where no check was asked for."""
    if backend == "float32":
        return {"passed": True, "reference": True}
    if entry is None:
        return None
    check = entry.get("check")
    got = (check or {}).get("backends", {}).get(backend)
    if got is None:
        why = (entry.get("left_out", {}).get(backend) or (check or {}).get("skipped", {}).get(backend)
               or entry.get("error") or "not in the check")
        return {"passed": None, "why": why}
    fractions = {j: abs(d) / got["allowed_d_mae"][j] if got["allowed_d_mae"][j] > 0 else float("inf")
                 for j, d in got["d_mae"].items()}
    worst = max(fractions, key=fractions.get) if fractions else None
    d_iou = max(got["d_iou"].values(), key=abs) if got["d_iou"] else None
    per_frame = got.get("per_frame", {})
    return {"passed": bool(got["passed"]), "mae_fraction": fractions.get(worst), "mae_joint": worst,
            "d_iou": d_iou, "max_abs_d": _by_unit(per_frame.get("max_abs_d", {}), units),
            "p95_abs_d": _by_unit(per_frame.get("p95_abs_d", {}), units), "failures": list(got.get("failures", []))}


def joint_units(model: str | Path) -> dict[str, str]:
    """Joint name -> unit, from the model file."""
    _, _, content = load_model(model)
    joints = content["joints"]
    return dict(zip(joints["names"], joints["units"]))
