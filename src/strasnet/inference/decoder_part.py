"""The model file's optional ``decoder`` part (``strasnet export --with-decoder``): rho, beta, phi
and the reconstruction loss's feature network Gamma of a BottleneckTask, architecture and weights.

With it the model file can rebuild the bottleneck's reconstruction path on its own (no
checkpoint, no inpainting checkpoint, no ImageNet file; ``torch.load(..., weights_only=True)``),
which is what :class:`~strasnet.inference.fit_score.FitScorer` needs. Layout (plain containers and
tensors only)::

    decoder = {
      "version": 1,
      "rho":  {"kind": "analytic" | "learned", "sharpness": float | None,
               "architecture": {"base_channels", "max_channels", "subpixel"} | None, "state": {...}},
      "beta": {"base", "depth", "grid": [a, b], "expansion", "uncertainty_samples", "box_tolerance",
               "box_levels", "state": {...}},
      "phi":  {"mask_channels", "image_channels", "base", "depth", "norm", "state": {...}},
      "loss_r": {"backbone", "layers", "layer_weights", "pixel", "weights", "state": {...}},
    }

``loss_r.state`` holds Gamma's weights exactly as the bottleneck's checkpoint saved them (the
ImageNet weights its fit loaded, or the random network a fit with ``perceptual_weights=null``
trained against: ``weights`` says which), so the fit score is the training's own L_r. A model file
of version 1 without this part stays valid; only the fit score needs it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

from torch import nn

from strasnet.losses.perceptual import PerceptualLoss
from strasnet.models.backgroundizer import Backgroundizer, expansion_options
from strasnet.models.decoder import UUNet
from strasnet.models.inpaint import PartialConvUNet
from strasnet.models.rho import build_rho
from strasnet.robot.config import Robot
from strasnet.tasks.checkpoint import CheckpointError, describe, info, sub_state

DECODER_VERSION = 1


class DecoderParts(NamedTuple):
    """The frozen reconstruction path, in eval mode."""

    rho: nn.Module  # normalised k (B, n) -> masks (B, I, H, W)
    beta: Backgroundizer  # x (B, 3, H, W), k_s (B, n) physical -> (x_b, hole)
    phi: UUNet  # masks, x_b -> x_hat (B, 3, H, W)
    loss: PerceptualLoss  # L_r of the fit (pixel loss when its backbone was 'none')


def decoder_from_checkpoint(ckpt: dict, ckpt_path: str | Path) -> dict[str, Any]:
    """The ``decoder`` part of a BottleneckTask checkpoint (read with ``read_checkpoint``)."""
    meta = info(ckpt)
    name = Path(ckpt_path).name
    if meta["task"] != "BottleneckTask":
        raise CheckpointError(f"--with-decoder: {name} is {describe(meta)}; only a BottleneckTask checkpoint "
                              "(method ours) has a decoder (rho, beta, phi)")
    hp, state = ckpt["hyper_parameters"], ckpt["state_dict"]
    spec = hp.get("backgroundizer")
    if not spec:
        raise CheckpointError(f"--with-decoder: {name} records no backgroundizer (beta) architecture; "
                              "it was saved before its fit loaded the inpainting stage")
    kind = hp.get("physical", "analytic")
    if kind == "learned" and not hp.get("physical_module"):
        raise CheckpointError(f"--with-decoder: {name} has a learned rho but records no physical_module architecture")
    backbone = hp.get("perceptual_backbone", "efficientnet_lite0")
    probe = PerceptualLoss(backbone=backbone, weights="imagenet", defer_weights=True)  # its layers, no file read
    gamma = sub_state(state, "loss_r.")
    missing = sorted(set(probe.state_dict()) - set(gamma))
    if missing:
        raise CheckpointError(f"--with-decoder: {name} lacks the weights of its perceptual network "
                              f"'{backbone}' (e.g. loss_r.{missing[0]}); the fit score could not be its L_r")
    n_instruments = len(meta.get("instruments") or [])
    return {
        "version": DECODER_VERSION,
        "rho": {"kind": kind, "sharpness": hp.get("rho_sharpness"), "architecture": hp.get("physical_module"),
                "state": sub_state(state, "model.rho.")},
        "beta": {"base": int(spec["base"]), "depth": int(spec["depth"]), **expansion_options(spec),
                 "state": sub_state(state, "model.beta.")},
        "phi": {"mask_channels": n_instruments, "image_channels": 3, "base": int(hp.get("decoder_base", 16)),
                "depth": int(hp.get("decoder_depth", 3)), "norm": "batch", "state": sub_state(state, "model.phi.")},
        "loss_r": {"backbone": backbone, "layers": list(probe.layers), "layer_weights": list(probe.layer_weights),
                   "pixel": probe.pixel, "pixel_weight": float(hp.get("pixel_weight", 0.0)),
                   "weights": hp.get("perceptual_weights", "imagenet"),
                   "state": {k: gamma[k] for k in probe.state_dict()}},
    }


def _load(module: nn.Module, state: dict, what: str, where: str) -> None:
    try:
        module.load_state_dict(state)
    except RuntimeError as e:
        first = str(e).strip().splitlines()[0]
        raise CheckpointError(f"model file {where}: its decoder part's {what} does not fit its architecture ({first})") from e


def build_decoder(content: dict[str, Any], robot: Robot, where: str = "") -> DecoderParts:
    """rho, beta, phi and L_r from a model file's content (frozen, eval mode)."""
    where = where or str((content.get("provenance") or {}).get("checkpoint", "?"))
    part = content.get("decoder")
    if not part:
        raise CheckpointError(f"model file {where}: carries no decoder (rho, beta, phi), so no fit score; "
                              "write it with `strasnet export CKPT OUT.pt --with-decoder` from a bottleneck checkpoint")
    if int(part.get("version", 0)) > DECODER_VERSION:
        raise CheckpointError(f"model file {where}: decoder part version {part['version']} is newer than this "
                              f"strasnet reads ({DECODER_VERSION})")
    size = [int(v) for v in content["image_size"]]
    r = part["rho"]
    rho = build_rho(r["kind"], robot, size, r["sharpness"], r["architecture"])
    _load(rho, r["state"], "rho", where)
    b = part["beta"]
    inpainter = PartialConvUNet(in_channels=3, base=b["base"], depth=b["depth"])
    beta = Backgroundizer(robot, size, inpainter, **expansion_options(b))
    _load(beta, b["state"], "beta", where)
    p = part["phi"]
    phi = UUNet(mask_channels=p["mask_channels"], image_channels=p["image_channels"], base=p["base"], depth=p["depth"],
                norm=p["norm"])
    _load(phi, p["state"], "phi", where)
    g = part["loss_r"]
    # weights="imagenet" + defer_weights: no file is read and no warning; the weights come from the file
    loss = PerceptualLoss(backbone=g["backbone"], layers=None if g["backbone"] == "none" else g["layers"],
                          weights="imagenet", layer_weights=g["layer_weights"], pixel=g["pixel"], defer_weights=True,
                          pixel_weight=g.get("pixel_weight", 0.0))
    _load(loss, g["state"], "perceptual network", where)
    loss.weights = g["weights"]  # what the fit used ('imagenet', a path, or None = random), for the record
    parts = DecoderParts(rho, beta, phi, loss)
    for m in parts:
        m.eval().requires_grad_(False)
    return parts
