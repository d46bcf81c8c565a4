"""Reading checkpoints: plain tensors only (``weights_only=True``), what a file says it is, the
upgrade of strasnet 0.1 files, and the frozen parts a fit takes from another stage's file.

Every checkpoint written since format 2 carries ``checkpoint["strasnet"]`` (``BaseTask.describe``):
task class, stage, method (``ours`` / ``bsup_ks`` / ``bsup_soft_ks`` / ``oracle_k``), tolerance, robot, image
size, strasnet version. A file of strasnet 0.1 (format 1) has no such block: :func:`upgrade`
infers it from the hyper-parameters and renames its weights to today's modules, in memory.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path
from typing import Any

import torch

from strasnet.errors import UserError
from strasnet.evaluation.tables import LABELS
from strasnet.models.physical import architecture_of
from strasnet.models.regressor import Regressor, build_regressor
from strasnet.robot.config import robot_from_dict
from strasnet.tasks.base import CHECKPOINT_FORMAT, INFO_KEY

# Where each regression task class keeps psi's weights in its state_dict (for files of 0.1, which
# do not say; newer files record it as "psi_prefix").
PSI_PREFIX = {"BaselineTask": "psi.", "BottleneckTask": "model.psi."}
# Stage name of each task class.
STAGE_OF = {"PhysicalModuleTask": "physical", "InpaintTask": "inpaint", "BaselineTask": "baseline", "BottleneckTask": "bottleneck"}


class CheckpointError(UserError, ValueError):
    """A checkpoint that cannot serve what was asked; the message names the file."""


def read_checkpoint(path: str | Path) -> dict:
    """A Lightning checkpoint as plain tensors and containers (never unpickles code), upgraded
    to today's format."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path}: no such file")
    if path.stat().st_size == 0:
        raise CheckpointError(f"checkpoint {path}: the file is empty")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # truncated, not a torch file, or holding arbitrary objects
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(f"checkpoint {path}: not a readable strasnet checkpoint ({reason})") from e
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt:
        raise CheckpointError(f"checkpoint {path}: not a Lightning checkpoint (no state_dict)")
    return upgrade(ckpt, path)


def info(ckpt: dict) -> dict[str, Any]:
    """The ``"strasnet"`` block of an (upgraded) checkpoint."""
    return ckpt[INFO_KEY]


def with_article(word: str) -> str:
    """``'a BSupK_s'``, ``'an ours'``, ``'an InpaintTask'``."""
    return f"{'an' if word[:1].lower() in 'aeiou' else 'a'} {word}"


def describe(meta: dict[str, Any]) -> str:
    """``'a BSupSoftK_s checkpoint (BaselineTask, t=0.1)'``, ``'an InpaintTask checkpoint'``."""
    method = meta.get("method")
    if method:
        unit = " sigma" if meta.get("tolerance_unit") == "noise" else ""  # t in multiples of the noise
        return f"{with_article(LABELS.get(method, method))} checkpoint ({meta['task']}, t={meta.get('tolerance'):g}{unit})"
    return f"{with_article(meta['task'])} checkpoint"


def expect_task(meta: dict[str, Any], task: str, path: str | Path, asked: str) -> None:
    """Refuse a checkpoint of another task class than ``task`` (``asked``: what the command said)."""
    if meta["task"] != task:
        raise CheckpointError(f"{Path(path).name} is {describe(meta)}; {asked} expects {with_article(task)}")


def checkpoint_bytes(ckpt: dict) -> io.BytesIO:
    """An in-memory file of ``ckpt`` (for Lightning's loaders, which take a path or a file)."""
    buf = io.BytesIO()
    torch.save(ckpt, buf)
    buf.seek(0)
    return buf


# --------------------------------------------------------------------------- strasnet 0.1 files


def _legacy_task(hp: dict, path: Path) -> str:
    if "inpaint_ckpt" in hp:
        return "BottleneckTask"
    if "regressor" in hp:
        return "BaselineTask"
    if "w_hole" in hp:
        return "InpaintTask"
    if "base_channels" in hp:
        return "PhysicalModuleTask"
    raise CheckpointError(f"checkpoint {path}: not a strasnet checkpoint (no task recorded, hyper-parameters {sorted(hp)})")


def _method(task: str, tolerance: float | None) -> str | None:
    if task == "BottleneckTask":
        return "ours"
    if task == "BaselineTask":
        return "bsup_ks" if float(tolerance or 0.0) == 0.0 else "bsup_soft_ks"
    return None


def _legacy_backgroundizer(state: dict, hp: dict, path: Path) -> dict:
    """beta's architecture: widths and depth from its weights, grid and expansion from the
    inpainting checkpoint the fit read (the 0.1 defaults when that file is gone)."""
    if "beta.inpainter.encoder.0.conv.weight" not in state:
        raise CheckpointError(f"checkpoint {path}: a bottleneck without the 'strasnet' block of its format and "
                              "without the backgroundizer's weights of strasnet 0.1; not a checkpoint strasnet wrote")
    n_enc = len({k.split(".")[3] for k in state if k.startswith("beta.inpainter.encoder.")})
    spec = {"base": int(state["beta.inpainter.encoder.0.conv.weight"].shape[0]), "depth": n_enc,
            "grid": [6, 8], "expansion": "grid"}
    source = Path(str(hp.get("inpaint_ckpt") or ""))
    if source.is_file():
        inp = torch.load(source, map_location="cpu", weights_only=True).get("hyper_parameters", {})
        spec.update(grid=list(inp.get("grid", spec["grid"])), expansion=inp.get("expansion", spec["expansion"]))
    else:
        warnings.warn(f"checkpoint {path}: strasnet 0.1 file; its inpainting checkpoint {source} is gone, "
                      "so beta's grid and expansion are taken as the 0.1 defaults (6 x 8, grid)", stacklevel=3)
    return spec


def upgrade(ckpt: dict, path: str | Path) -> dict:
    """A format-1 checkpoint (strasnet 0.1) in today's layout; newer ones are returned as they are."""
    if INFO_KEY in ckpt:
        return ckpt
    path = Path(path)
    hp = dict(ckpt.get("hyper_parameters") or {})
    task = _legacy_task(hp, path)
    state = ckpt["state_dict"]
    if task in PSI_PREFIX:
        hp.pop("ema_decay", None)
        prefix = PSI_PREFIX[task]
        # 0.1 kept psi's EMA beside psi; validation, test and export used the average.
        source = "ema.module." if any(k.startswith("ema.module.") for k in state) else "regressor."
        new = {}
        for k, v in state.items():
            if k.startswith(source):
                new[prefix + k[len(source):]] = v
            elif k.startswith(("ema.", "regressor.")):
                continue
            elif task == "BottleneckTask" and k.split(".")[0] in ("beta", "rho", "phi"):
                new["model." + k] = v
            else:
                new[k] = v
        if task == "BottleneckTask":
            hp["backgroundizer"] = _legacy_backgroundizer(state, hp, path)
            if hp.get("physical") == "learned":
                phys = Path(str(hp.get("physical_ckpt") or ""))
                if not phys.is_file():
                    raise CheckpointError(f"checkpoint {path}: strasnet 0.1 file with a learned rho whose architecture "
                                          f"is recorded only in {phys}, which is gone; put that file back to load it")
                php = torch.load(phys, map_location="cpu", weights_only=True)["hyper_parameters"]
                hp["physical_module"] = architecture_of(php)
        state = new
    robot = robot_from_dict(hp["robot"])
    tolerance = hp.get("tolerance")
    meta = {
        "format": 1,
        "upgraded_to": CHECKPOINT_FORMAT,
        "task": task,
        "stage": STAGE_OF[task],
        "robot": robot.name,
        "instruments": list(robot.instrument_names),
        "joints": list(robot.joints.names),
        "image_size": list(hp["image_size"]),
        "strasnet_version": "0.1",
    }
    if task in PSI_PREFIX:
        meta.update(method=_method(task, tolerance), tolerance=float(tolerance), psi_prefix=PSI_PREFIX[task],
                    regressor=hp.get("regressor") or {})
    return {**ckpt, "hyper_parameters": hp, "state_dict": state, INFO_KEY: meta}


# --------------------------------------------------------------------------- parts of other stages


def stage_state(path: str | Path, task: str, asked: str, image_size: tuple[int, int]) -> tuple[dict, dict]:
    """(hyper-parameters, state_dict) of a frozen stage's checkpoint, checked to be a ``task``
    trained at ``image_size``."""
    ckpt = read_checkpoint(path)
    meta = info(ckpt)
    expect_task(meta, task, path, asked)
    if tuple(meta["image_size"]) != tuple(image_size):
        raise CheckpointError(f"{asked}={path} was trained at {tuple(meta['image_size'])}, the data is {tuple(image_size)}")
    return ckpt["hyper_parameters"], ckpt["state_dict"]


def sub_state(state: dict, prefix: str) -> dict:
    """The entries of ``state`` under ``prefix``, with the prefix removed."""
    return {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}


def regressor_checkpoint(path: str | Path, named: str) -> tuple[dict, dict]:
    """(checkpoint, its description) of a BaselineTask / BottleneckTask file, else an error that
    calls the file ``named``."""
    ckpt = read_checkpoint(path)
    meta = info(ckpt)
    if "psi_prefix" not in meta:
        raise CheckpointError(f"{named} is {describe(meta)}; a regressor (BaselineTask or BottleneckTask) is needed")
    return ckpt, meta


def psi_state(path: str | Path, asked: str) -> dict:
    """psi's weights (the averaged ones when the fit kept an EMA) of a BaselineTask /
    BottleneckTask checkpoint, to start another regressor's fit from (``asked``: the option)."""
    ckpt, meta = regressor_checkpoint(path, f"{asked}={path}")
    return sub_state(ckpt["state_dict"], meta["psi_prefix"])


def load_regressor(path: str | Path) -> tuple[Regressor, dict]:
    """psi of a BottleneckTask / BaselineTask checkpoint (its averaged weights when it kept an
    EMA), in eval mode and frozen, with the checkpoint's description."""
    ckpt, meta = regressor_checkpoint(path, Path(path).name)
    robot = robot_from_dict(ckpt["hyper_parameters"]["robot"])
    net = build_regressor(meta.get("regressor") or {}, robot, load_weights=False)
    net.load_state_dict(sub_state(ckpt["state_dict"], meta["psi_prefix"]))
    net.eval().requires_grad_(False)
    return net, {**meta, "robot_config": ckpt["hyper_parameters"]["robot"]}

