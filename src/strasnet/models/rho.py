"""The physical module rho as the bottleneck uses it: normalised k (B, n) -> masks (B, I, H, W).

Two interchangeable implementations (config ``physical=analytic|learned``):
- ``analytic``: the differentiable soft renderer of the exact robot model (no training, no
  imitation error; its ``sharpness`` sets how far from a silhouette's edge gradients reach);
- ``learned``: the paper's network, a trained ``PhysicalModuleTask`` loaded frozen from its
  checkpoint.
Both are frozen: the bottleneck trains only psi and phi.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import torch
from torch import nn

from strasnet.render.soft import SoftRenderer
from strasnet.robot.config import Robot

PHYSICAL_KINDS = ("analytic", "learned")


class AnalyticRho(nn.Module):
    def __init__(self, robot: Robot, image_size: Sequence[int], sharpness: float | None = None):
        super().__init__()
        self.joints = robot.joints
        kwargs = {} if sharpness is None else {"sharpness": sharpness}
        self.renderer = SoftRenderer(robot, int(image_size[0]), int(image_size[1]), **kwargs)

    def forward(self, k_norm: torch.Tensor) -> torch.Tensor:
        return self.renderer(self.joints.denormalise(k_norm))


class LearnedRho(nn.Module):
    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, k_norm: torch.Tensor) -> torch.Tensor:
        return self.net(k_norm)


def build_rho(
    kind: str,
    robot: Robot,
    image_size: Sequence[int],
    ckpt: str | Path | None = None,
    sharpness: float | None = None,
) -> nn.Module:
    """A frozen rho of the given kind; ``learned`` needs the PhysicalModuleTask checkpoint."""
    if kind == "analytic":
        rho = AnalyticRho(robot, image_size, sharpness)
    elif kind == "learned":
        if not ckpt:
            raise ValueError("physical=learned needs stage.task.physical_ckpt=PATH (a PhysicalModuleTask checkpoint)")
        from strasnet.tasks.physical import PhysicalModuleTask
        from strasnet.tasks.registry import load_frozen

        task = load_frozen(PhysicalModuleTask, ckpt)
        if tuple(task.image_size) != tuple(int(s) for s in image_size):
            raise ValueError(
                f"physical module {ckpt} was trained at {task.image_size}, the data is {tuple(image_size)}"
            )
        rho = LearnedRho(task.net)
    else:
        raise ValueError(f"physical: expected one of {PHYSICAL_KINDS}, got '{kind}'")
    rho.eval()
    rho.requires_grad_(False)
    return rho
