"""The model file: one self-contained file for inference, written from a regressor's checkpoint.

``strasnet export CKPT OUT.pt`` (and every fit of a regressor, next to its checkpoints) writes a
plain dictionary that ``torch.load(..., weights_only=True)`` reads with no other file present:

- ``psi``: psi's weights (the checkpoint's averaged weights when the fit kept an EMA) and
  ``regressor``, its configuration (trunk, cut, heads);
- ``robot``: the robot configuration as in its YAML; ``camera``: the intrinsics at the model's
  ``image_size`` (height, width);
- ``joints``: names, kinds, units and the ranges that normalise them (psi predicts
  ``(k - lower) / (upper - lower)``); ``input``: images RGB in [0, 1], normalised inside psi;
- ``method`` (``ours`` / ``bsup_ks`` / ``bsup_soft_ks`` / ``oracle_k``), ``tolerance`` and
  ``tolerance_unit`` (``range``: normalised units; ``noise``: multiples of each joint's noise sigma);
- ``provenance``: strasnet version, git revision (when the code is a git checkout), the task's
  hyper-parameters, the training run's composed config (its ``.hydra/config.yaml``), and the
  SHA-256 of the training dataset's frames.csv (when that file is still there);
- ``decoder`` (only with ``--with-decoder``, a BottleneckTask's file): rho, beta, phi and the
  reconstruction loss's feature network, architecture and weights, for the fit score
  (:mod:`strasnet.inference.decoder_part`);
- ``backend_check`` (written by ``strasnet check-backends MODEL DATA``): the accuracy check of the
  faster number formats on a dataset split, as :func:`strasnet.inference.acceptance.check_backends`
  returns it (plain dictionaries, lists, strings and numbers); ``predict --backend auto`` takes a
  bf16 or int8 path only where it says passed;
- ``int8_onnx`` (written with the check): the int8 ONNX psi that the check measured, its bytes as a
  uint8 tensor, which ``--backend onnx-int8`` / ``auto`` run with no other file.

The last three keys are optional: files without them are the same version 1, and every reader of
version 1 reads files with them.
"""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path
from typing import Any

import torch
import yaml

import strasnet
from strasnet.models.regressor import Regressor, build_regressor
from strasnet.paths import write_atomically
from strasnet.robot.config import Robot, robot_from_dict
from strasnet.inference.decoder_part import decoder_from_checkpoint
from strasnet.tasks.checkpoint import CheckpointError, describe, info, read_checkpoint, sub_state

MODEL_FORMAT = "strasnet-model"
MODEL_VERSION = 1


def git_revision(where: Path) -> str | None:
    """The commit of the checkout holding ``where`` (``+dirty`` when it has changes), or None."""
    try:
        rev = subprocess.run(["git", "-C", str(where), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if rev.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _training_config(ckpt_path: Path) -> dict | None:
    """The composed config of the run that wrote ``ckpt_path`` (``<run>/checkpoints/x.ckpt``)."""
    saved = ckpt_path.resolve().parent.parent / ".hydra" / "config.yaml"
    try:
        return yaml.safe_load(saved.read_text()) if saved.is_file() else None
    except yaml.YAMLError:
        return None


def _dataset(ckpt: dict) -> dict:
    root = (ckpt.get("datamodule_hyper_parameters") or {}).get("root")
    if not root:
        return {"root": None, "frames_csv_sha256": None, "note": "the fit's data module names no dataset folder"}
    frames = Path(str(root)) / "frames.csv"
    if not frames.is_file():
        return {"root": str(root), "frames_csv_sha256": None, "note": f"{frames} is not there any more"}
    return {"root": str(root), "frames_csv_sha256": file_sha256(frames)}


def model_from_checkpoint(ckpt_path: str | Path, with_decoder: bool = False) -> dict[str, Any]:
    """The model file's content for a BaselineTask / BottleneckTask checkpoint; ``with_decoder``
    adds the ``decoder`` part (a BottleneckTask's only, else a one-line error)."""
    ckpt_path = Path(ckpt_path)
    ckpt = read_checkpoint(ckpt_path)
    meta = info(ckpt)
    if "psi_prefix" not in meta:
        raise CheckpointError(f"{ckpt_path.name} is {describe(meta)}; a model file holds a regressor "
                              "(a BaselineTask or BottleneckTask checkpoint)")
    hp = ckpt["hyper_parameters"]
    robot = robot_from_dict(hp["robot"])
    h, w = (int(v) for v in meta["image_size"])
    cam = robot.camera.resized(h, w)
    joints = robot.joints
    decoder = {"decoder": decoder_from_checkpoint(ckpt, ckpt_path)} if with_decoder else {}
    return {
        "format": MODEL_FORMAT,
        "version": MODEL_VERSION,
        "method": meta["method"],
        "tolerance": float(meta["tolerance"]),
        "tolerance_unit": meta.get("tolerance_unit", "range"),
        "image_size": [h, w],
        "input": {"channels": "RGB", "range": [0.0, 1.0], "normalisation": "inside psi (its trunk's mean / std)"},
        "psi": sub_state(ckpt["state_dict"], meta["psi_prefix"]),
        "regressor": dict(meta.get("regressor") or {}),
        "robot": hp["robot"],
        "camera": {"width": cam.width, "height": cam.height, "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy,
                   "dist": list(cam.dist)},
        "joints": {"names": list(joints.names), "kinds": list(joints.kinds), "units": list(joints.units),
                   "lower": [float(v) for v in joints.lower], "upper": [float(v) for v in joints.upper]},
        "provenance": {
            "strasnet_version": strasnet.__version__,
            "checkpoint_strasnet_version": meta.get("strasnet_version"),
            "git_revision": git_revision(Path(strasnet.__file__).parent),
            "checkpoint": str(ckpt_path.resolve()),
            "task": meta["task"],
            "task_hyper_parameters": hp,
            "training_config": _training_config(ckpt_path),
            "training_dataset": _dataset(ckpt),
        },
        **decoder,
    }


def export_model(ckpt_path: str | Path, out: str | Path, with_decoder: bool = False) -> Path:
    """Write the model file of ``ckpt_path`` to ``out`` (written under a temporary name, then
    renamed: a failed export leaves nothing); ``with_decoder``: see :func:`model_from_checkpoint`."""
    content = model_from_checkpoint(ckpt_path, with_decoder)
    return write_atomically(out, lambda tmp: torch.save(content, tmp))


def read_content(path: str | Path) -> dict[str, Any]:
    """A model file's content (``torch.load(..., weights_only=True)``), checked to be one this
    strasnet reads; a one-line :class:`CheckpointError` naming the file otherwise."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"model file {path}: no such file")
    try:
        content = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # truncated, not a torch file, or holding arbitrary objects
        raise CheckpointError(f"model file {path}: not readable ({str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__})") from e
    if not isinstance(content, dict) or content.get("format") != MODEL_FORMAT:
        raise CheckpointError(f"model file {path}: not a strasnet model file (write one with `strasnet export CKPT OUT.pt`)")
    if int(content.get("version", 0)) > MODEL_VERSION:
        raise CheckpointError(f"model file {path}: version {content['version']} is newer than this strasnet reads ({MODEL_VERSION})")
    return content


def load_model(path: str | Path) -> tuple[Regressor, Robot, dict[str, Any]]:
    """psi (eval mode, frozen), the robot and the model file's content (with ``weights_only=True``)."""
    content = read_content(path)
    robot = robot_from_dict(content["robot"])
    net = build_regressor(content["regressor"], robot, load_weights=False)
    net.load_state_dict(content["psi"])
    net.eval().requires_grad_(False)
    return net, robot, content
