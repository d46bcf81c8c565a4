"""The backgroundizer beta (paper, section II-B): x, k_s -> x_b, the image without instruments.

m_s is rendered from k_s with the analytic renderer (the exact robot model, binarised: the
paper's "robot-renderer model equivalent to rho"), expanded to account for the error of k_s,
and the covered part of x is inpainted by a partial-convolution U-Net.

Expansion: ``grid`` is the paper's a x b grid (a cell is 1 if any pixel of m_s in it is 1);
``uncertainty`` (beyond the paper, its own future work) is the union of the masks of k_s and
of samples of k_s + N(0, sigma^2) with the robot's k_s noise model, optionally followed by the
grid.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from strasnet.render.grid import expand_to_grid, uncertainty_union_mask
from strasnet.models.inpaint import PartialConvUNet
from strasnet.render.soft import SoftRenderer
from strasnet.robot.config import Robot

EXPANSIONS = ("grid", "uncertainty", "uncertainty+grid")


class Backgroundizer(nn.Module):
    def __init__(
        self,
        robot: Robot,
        image_size: Sequence[int],
        inpainter: PartialConvUNet,
        grid: Sequence[int] = (6, 8),
        expansion: str = "grid",
        uncertainty_samples: int = 16,
    ):
        super().__init__()
        if expansion not in EXPANSIONS:
            raise ValueError(f"backgroundizer expansion: expected one of {EXPANSIONS}, got '{expansion}'")
        self.robot = robot
        self.grid = (int(grid[0]), int(grid[1]))
        self.expansion = expansion
        self.uncertainty_samples = uncertainty_samples
        self.renderer = SoftRenderer(robot, int(image_size[0]), int(image_size[1]))
        self.inpainter = inpainter
        self.register_buffer(
            "sigma", torch.as_tensor(robot.joints.noise_sigma, dtype=torch.float32), persistent=False
        )

    @torch.no_grad()
    def hole_mask(self, ks: torch.Tensor) -> torch.Tensor:
        """k_s (B, n) physical -> expanded hole mask (B, 1, H, W), 1 = to inpaint."""
        if self.expansion == "grid":
            m_s = self.renderer.hard(ks).float()  # (B, I, H, W)
            return expand_to_grid(m_s, *self.grid)
        union = uncertainty_union_mask(
            ks, lambda k: self.renderer.hard(k).float(), self.sigma.to(ks), self.uncertainty_samples
        )
        return expand_to_grid(union, *self.grid) if self.expansion.endswith("grid") else union

    def forward(self, image: torch.Tensor, ks: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """image (B, 3, H, W) in [0, 1], k_s (B, n) -> x_b (B, 3, H, W), hole (B, 1, H, W)."""
        hole = self.hole_mask(ks)
        return self.inpainter.inpaint(image, hole), hole
