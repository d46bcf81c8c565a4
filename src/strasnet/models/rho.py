"""The physical module rho as the bottleneck uses it: normalised k (B, n) -> masks (B, I, H, W).

Two interchangeable implementations (config ``physical=analytic|learned``):
- ``analytic``: the differentiable soft renderer of the exact robot model (no training, no
  imitation error; its ``sharpness`` sets how far from a silhouette's edge gradients reach);
- ``learned``: the paper's network (:class:`~strasnet.models.physical.PhysicalModule`), built
  from the architecture of a trained ``PhysicalModuleTask``; its weights are loaded by the task.
Both are frozen: the bottleneck trains only psi and phi.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import torch
from torch import nn

from strasnet.models.physical import PhysicalModule, architecture_of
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
    sharpness: float | None = None,
    architecture: Mapping[str, Any] | None = None,
) -> nn.Module:
    """A frozen rho of the given kind; ``learned`` needs the ``architecture`` of the trained
    physical module (its task's hyper-parameters named in ``models.physical.ARCHITECTURE``)."""
    if kind == "analytic":
        rho: nn.Module = AnalyticRho(robot, image_size, sharpness)
    elif kind == "learned":
        if not architecture:
            raise ValueError("physical=learned needs stage.task.physical_ckpt=PATH (a PhysicalModuleTask checkpoint)")
        rho = LearnedRho(
            PhysicalModule(
                n_joints=robot.n_joints,
                n_instruments=len(robot.instruments),
                height=int(image_size[0]),
                width=int(image_size[1]),
                **architecture_of(architecture),
            )
        )
    else:
        raise ValueError(f"physical: expected one of {PHYSICAL_KINDS}, got '{kind}'")
    rho.eval()
    rho.requires_grad_(False)
    return rho
