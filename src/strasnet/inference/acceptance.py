"""Whether a faster number format keeps a trained psi's accuracy: `strasnet check-backends MODEL DATA`.

:func:`check_backends` runs psi in float32 and in each backend of
:mod:`strasnet.inference.runtime` on a dataset split with the true joints k
(:mod:`strasnet.inference.backend_scores`) and judges each by :data:`RULE`: it passes when, for
every joint j, ``|MAE_b(j) - MAE_f32(j)| <= max(mae_rel * MAE_f32(j), noise_frac * sigma_j)``
(sigma_j: the robot's k_s noise sigma of joint j, in its units) and, for every instrument,
``|IoU_b - IoU_f32| <= iou_abs``. Beside the verdict it reports each backend's per-frame
deviation from float32's joints (max, 95th percentile, mean of |d|), which the rule does not
judge: a backend may move single frames more than it moves the MAE. :func:`write_check` stores the
result in the model file (``backend_check``, with the int8 ONNX that was checked as
``int8_onnx``); :func:`accepted_backends` reads it back, and ``predict --backend auto`` takes a
lossy backend (bf16, int8) only where it says passed.

Why these numbers. 2 % of float32's MAE is below the seed-to-seed spread of a trained psi's test
MAE (``reports/bench-accuracy.json``: seeds 0 and 1, 300 test frames at 128 x 160, four methods and
six joints: median 3.1 %, 0.1 to 7.1 % of the MAE), so a backend within it changes the MAE less
than training again with another seed does. 5 % of sigma_j (``conf/robot/stras.yaml``: 0.40 mm,
1.03 deg, 0.055 mm left; 0.20 mm, 0.82 deg, 0.049 mm right) is the floor for accurate models,
where 2 % of the MAE would ask for less than rounding itself: it is about the largest
seed-to-seed spread there (0.046 sigma, right r; median 0.015 sigma) and a sixteenth of the MAE of
the raw k_s (0.8 sigma, the mean of |N(0, sigma)|). The floor decides wherever the MAE is under
2.5 sigma, i.e. for every trained model of that report (0.2 to 0.9 sigma). The IoU bound 0.005 is
under the seed-to-seed spread of the IoU there (0.002 to 0.019, median 0.007). Both are compared
on the same frames, so a change is the backend's own, not the sampling noise of the split.
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

import strasnet
from strasnet.errors import UsageError, UserError
from strasnet.inference.backend_scores import deviation, score_backends, split_records
from strasnet.inference.model_file import load_model, read_content
from strasnet.inference.quantize import file_weight_bits, int8_model
from strasnet.inference.runners import int8_arithmetic
from strasnet.inference.runtime import BACKENDS, make_runner, unavailable
from strasnet.paths import write_atomically

RULE: dict[str, float] = {"mae_rel": 0.02, "noise_frac": 0.05, "iou_abs": 0.005}
RULE_TEXT = ("passes when every joint's MAE against k moves by at most max(mae_rel x float32's MAE, noise_frac x "
             "the joint's k_s noise sigma) and every instrument's IoU by at most iou_abs")
CHECKED = tuple(b for b in BACKENDS if b not in ("float32", "auto"))  # what a check measures by default
ROUNDING = 1e-9  # relative slack on the bounds: a change exactly at a bound passes whatever float rounding did


def judge(reference: Mapping[str, Mapping], scores: Mapping[str, Mapping], sigma: Mapping[str, float],
          rule: Mapping[str, float] | None = None) -> dict[str, Any]:
    """A backend's ``d_mae`` / ``allowed_d_mae`` per joint, ``d_iou`` per instrument, ``failures``
    (one line each) and ``passed``, from its ``mae`` / ``iou`` and float32's (``reference``) by
    ``rule`` (default :data:`RULE`); ``sigma``: each joint's k_s noise sigma. An instrument no
    frame shows (IoU None) is not judged."""
    rule = RULE if rule is None else rule
    d_mae, allowed, d_iou, failures = {}, {}, {}, []
    for j, ref in reference["mae"].items():
        d_mae[j] = float(scores["mae"][j]) - float(ref)
        allowed[j] = max(rule["mae_rel"] * float(ref), rule["noise_frac"] * float(sigma[j]))
        if abs(d_mae[j]) > allowed[j] * (1 + ROUNDING):
            failures.append(f"{j}: MAE moved by {d_mae[j]:+.4g}, allowed {allowed[j]:.4g}")
    for inst, ref in reference["iou"].items():
        got = scores["iou"].get(inst)
        d_iou[inst] = None if ref is None or got is None else float(got) - float(ref)
        if d_iou[inst] is not None and abs(d_iou[inst]) > rule["iou_abs"] * (1 + ROUNDING):
            failures.append(f"{inst}: IoU moved by {d_iou[inst]:+.4f}, allowed {rule['iou_abs']}")
    return {"d_mae": d_mae, "allowed_d_mae": allowed, "d_iou": d_iou, "failures": failures, "passed": not failures}


def _backends(asked: Sequence[str] | None) -> list[str]:
    out = []
    for b in CHECKED if asked is None else asked:
        if b not in BACKENDS or b == "auto":
            raise UsageError(f"--backends: '{b}' is not a backend; choose among {', '.join(CHECKED)}")
        if b != "float32" and b not in out:  # float32 is the reference, always run
            out.append(b)
    return out


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _int8_bytes(content: Mapping[str, Any]) -> bytes | None:
    t = content.get("int8_onnx")
    return t.cpu().numpy().tobytes() if isinstance(t, torch.Tensor) else None


def _int8_file(psi, content: dict, data: Path, int8: str | Path | None, out: Path) -> tuple[Path | None, str]:
    """The int8 ONNX file to check and where it comes from: ``int8``, else the model file's own or
    one made here (:func:`strasnet.inference.quantize.int8_model`), written at ``out``; (None, the
    reason) when none can be."""
    if int8 is not None:
        return Path(int8), f"the file {int8}"
    embedded = _int8_bytes(content)
    if embedded is not None:
        out.write_bytes(embedded)
        return out, "the model file's int8_onnx"
    try:
        path, calibrated = int8_model(psi, content, out, data)
    except UserError as e:
        return None, f"no int8 file, and none could be made here: {e}"
    return path, f"made here, {calibrated}"


def check_backends(model: str | Path, data: str | Path, split: str = "test", backends: Sequence[str] | None = None,
                   int8: str | Path | None = None, frames: int | None = None, batch: int = 8,
                   log: Callable[[str], None] | None = None, int8_out: str | Path | None = None,
                   device: str = "cpu") -> dict[str, Any]:
    """The accuracy check of ``model``'s backends on ``split`` of the dataset ``data`` (JSON-ready;
    see the module's docstring): float32 as the reference, each of ``backends`` (default
    :data:`CHECKED`) judged by :data:`RULE`, those that cannot run here under ``skipped`` with the
    reason. ``int8``: the int8 ONNX file to check (default: the model file's ``int8_onnx``, else
    one made here, kept at ``int8_out`` when given); ``frames``: only the first N frames of the split;
    ``device``: where the torch backends run (the float32 reference runs on the CPU; ONNX Runtime
    backends on the CPU only)."""
    if frames is not None and frames < 1:
        raise UsageError(f"--frames must be >= 1, got {frames}")
    if batch < 1:
        raise UsageError(f"--batch must be >= 1, got {batch}")
    if int8 is not None and not Path(int8).is_file():
        raise UserError(f"--int8 {int8}: no such file")
    asked, skipped = _backends(backends), {}
    say = log or (lambda line: None)
    psi, robot, content = load_model(model)
    ds, records = split_records(data, split, content["joints"]["names"], frames)
    size = tuple(int(v) for v in content["image_size"])
    with tempfile.TemporaryDirectory(prefix="strasnet-check-") as tmp:
        runners: dict[str, Any] = {"float32": make_runner(psi, size, "float32")}
        int8_info: dict[str, str] = {}
        for b in asked:
            reason = unavailable(b, exporting=b == "onnx" or (b == "onnx-int8" and int8 is None))
            source: Path | None = None
            if reason is None and b == "onnx-int8":
                out = Path(int8_out) if int8_out is not None else Path(tmp) / "int8.onnx"
                source, how = _int8_file(psi, content, Path(data), int8, out)
                reason = None if source is not None else how
                if source is not None:
                    int8_info = {"source": how, "sha256": sha256(source.read_bytes()),
                                 "weight_bits": file_weight_bits(source), "int8_arithmetic": int8_arithmetic()}
            if reason is not None:
                skipped[b] = reason
                say(f"skipped {b}: {reason}")
                continue
            runners[b] = make_runner(psi, size, b, onnx_path=source, device="cpu" if b.startswith("onnx") else device)
        say(f"scoring {', '.join(runners)} on {len(records)} frames of {data} ({split})")
        scores = score_backends(runners, robot, ds, records, size, batch, log=say)
    ref = scores.pop("float32")
    names = list(robot.joints.names)
    sigma = dict(zip(names, (float(s) for s in robot.joints.noise_sigma)))
    out: dict[str, Any] = {}
    for b, s in scores.items():
        out[b] = {"name": runners[b].name, "mae": s["mae"], "iou": s["iou"], **judge(ref, s, sigma),
                  "per_frame": deviation(s["k"], ref["k"], names), "seconds": s["seconds"]}
        if b == "onnx-int8":
            out[b]["int8"] = int8_info
    return {"rule": {**RULE, "text": RULE_TEXT}, "model": str(model), "data": str(data), "split": split,
            "frames": len(records), "image_size": list(size), "sigma": sigma,
            "units": dict(zip(names, robot.joints.units)), "strasnet_version": strasnet.__version__,
            "reference": {"backend": "float32", "mae": ref["mae"], "iou": ref["iou"], "seconds": ref["seconds"]},
            "backends": out, "skipped": skipped}


def writable_model(model: str | Path) -> Path:
    """``model`` as a Path, or a one-line :class:`UserError` when it cannot be rewritten in place."""
    path = Path(model)
    if not path.is_file():
        raise UserError(f"model file {path}: no such file")
    if not os.access(path, os.W_OK) or not os.access(path.parent, os.W_OK):
        raise UserError(f"model file {path}: not writable (the check is stored in it; copy it somewhere writable)")
    return path


def write_check(model: str | Path, check: dict, int8: str | Path | None = None) -> Path:
    """``model`` rewritten atomically with ``content["backend_check"] = check`` and, given ``int8``
    (the int8 ONNX the check measured), its bytes as ``content["int8_onnx"]`` (a uint8 tensor);
    the file still loads with ``torch.load(..., weights_only=True)``."""
    path = writable_model(model)
    content = read_content(path)
    content["backend_check"] = json.loads(json.dumps(check))  # plain containers: what weights_only reads
    if int8 is not None:
        data = Path(int8).read_bytes()
        measured = ((check.get("backends") or {}).get("onnx-int8") or {}).get("int8", {}).get("sha256")
        if measured is not None and measured != sha256(data):
            raise UserError(f"--int8 {int8}: not the int8 file this check measured")
        content["int8_onnx"] = torch.frombuffer(bytearray(data), dtype=torch.uint8)
    mode = stat.S_IMODE(path.stat().st_mode)

    def save(tmp: Path) -> None:
        torch.save(content, tmp)
        os.chmod(tmp, mode)

    return write_atomically(path, save)


def accepted_backends(content: Mapping[str, Any]) -> dict[str, bool]:
    """Backend -> passed, from the model file's ``backend_check`` (empty without one); onnx-int8's
    pass holds only for the int8 ONNX the check measured (False when the file carries another) and,
    on a CPU whose int8 kernels saturate (no VNNI: :func:`~strasnet.inference.runners.int8_arithmetic`),
    only for 7-bit weights or a check made on such a CPU (an 8-bit file checked on a CPU with VNNI
    computes other numbers here)."""
    check = content.get("backend_check")
    if not isinstance(check, Mapping):
        return {}
    out = {b: bool(r.get("passed")) for b, r in (check.get("backends") or {}).items() if b in BACKENDS}
    embedded = _int8_bytes(content)
    if out.get("onnx-int8") and embedded is not None:
        int8 = check["backends"]["onnx-int8"].get("int8") or {}  # what the check knew of the file it measured
        out["onnx-int8"] = int8.get("sha256") == sha256(embedded)
        if out["onnx-int8"] and int8_arithmetic() == "saturating":
            out["onnx-int8"] = int8.get("int8_arithmetic") == "saturating" or file_weight_bits(embedded) == 7
    return out


def describe_check(check: Mapping[str, Any]) -> list[str]:
    """The check as lines for the console: float32's scores, then one row per backend (each joint's
    MAE change / its allowed change, each instrument's IoU change, passed), then the skipped ones."""
    ref, units = check["reference"], check.get("units", {})
    joints, insts = list(ref["mae"]), list(ref["iou"])
    mae = ", ".join(f"{j} {v:.3f} {units.get(j, '')}".rstrip() for j, v in ref["mae"].items())
    iou = ", ".join(f"{i} {'-' if v is None else f'{v:.3f}'}" for i, v in ref["iou"].items())
    lines = [f"accuracy check on {check['data']} ({check['split']}, {check['frames']} frames): a backend "
             f"{check['rule']['text']} (mae_rel {check['rule']['mae_rel']}, noise_frac {check['rule']['noise_frac']}, "
             f"iou_abs {check['rule']['iou_abs']})",
             f"float32: MAE {mae}; IoU {iou}"]
    head = ["backend", *(f"dMAE {j}" for j in joints), *(f"dIoU {i}" for i in insts), "passed"]
    rows = [head]
    for b, r in check["backends"].items():
        cells = [f"{r['d_mae'][j]:+.3f}/{r['allowed_d_mae'][j]:.3f}" for j in joints]
        cells += ["-" if r["d_iou"][i] is None else f"{r['d_iou'][i]:+.4f}" for i in insts]
        rows.append([b, *cells, "yes" if r["passed"] else "NO"])
    widths = [max(len(row[c]) for row in rows) for c in range(len(head))]
    lines += ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
    for b, r in check["backends"].items():
        lines += [f"{b}: {f}" for f in r["failures"]]
    lines += [f"skipped {b}: {why}" for b, why in check["skipped"].items()]
    return lines
