"""The kinematic bottleneck (paper, Figure 2 and section II): one module, one ``forward``.

    x ----psi----> k_hat ----rho----> m_hat --+
    x, k_s --beta--> x_b ---------------------+--phi--> x_hat

psi (regressor) reads the joints from the image; rho (physical module) renders them into one mask
per instrument; beta (backgroundizer) removes the instruments of the measured joints k_s from the
image; phi (decoder) paints the predicted instruments back onto x_b. rho and beta are frozen; psi
and phi train (``strasnet.tasks.bottleneck``). The same forward serves training, validation, the
report's figures and inference.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn


class BottleneckOutput(NamedTuple):
    """What one pass through the bottleneck gives (B frames, n joints, I instruments)."""

    k_hat: torch.Tensor  # (B, n) joints, normalised to [0, 1] over the robot's ranges
    m_hat: torch.Tensor  # (B, I, H, W) masks of k_hat, in [0, 1]
    x_b: torch.Tensor  # (B, 3, H, W) the image without instruments
    x_hat: torch.Tensor  # (B, 3, H, W) the reconstruction


class _ScaleGrad(torch.autograd.Function):
    """Identity forward; the backward multiplies the incoming gradient by ``scale``."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, scale: float) -> torch.Tensor:
        ctx.scale = scale
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        return grad * ctx.scale, None


def scale_grad(x: torch.Tensor, scale: float) -> torch.Tensor:
    """``x`` unchanged, its gradient multiplied by ``scale`` on the way back."""
    return _ScaleGrad.apply(x, scale)


class KinematicBottleneck(nn.Module):
    """x, k_s -> (k_hat, m_hat, x_b, x_hat).

    Args:
        psi: images (B, 3, H, W) in [0, 1] -> normalised joints (B, n).
        rho: normalised joints (B, n) -> masks (B, I, H, W).
        beta: ``beta(x, k_s) -> (x_b, hole)``, k_s in physical units; ``None`` until a task has
            loaded its frozen inpainting network (then only ``psi`` can run).
        phi: ``phi(m_hat, x_b) -> x_hat``.
    """

    def __init__(self, psi: nn.Module, rho: nn.Module, beta: nn.Module | None, phi: nn.Module):
        super().__init__()
        self.psi, self.rho, self.beta, self.phi = psi, rho, beta, phi

    @torch.no_grad()
    def background(self, x: torch.Tensor, ks: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x_b (B, 3, H, W) and beta's hole mask (B, 1, H, W), 1 = inpainted, for images x and
        k_s (B, n, physical units). In float32 whatever autocast says: beta is frozen, so x_b is
        one function of (x, k_s) under every training precision (and a cache can hold it)."""
        if self.beta is None:
            raise RuntimeError("KinematicBottleneck: no backgroundizer loaded (the task loads it when fitting starts)")
        with torch.autocast(x.device.type, enabled=False):
            x_b, hole = self.beta(x, ks)
        return x_b, hole

    def backgroundize(self, x: torch.Tensor, ks: torch.Tensor) -> torch.Tensor:
        """x_b (B, 3, H, W): x with the instruments of k_s (B, n, physical units) inpainted away."""
        return self.background(x, ks)[0]

    def forward(
        self, x: torch.Tensor, ks: torch.Tensor, mask_grad_scale: float | None = None, x_b: torch.Tensor | None = None
    ) -> BottleneckOutput:
        """One pass. ``mask_grad_scale`` multiplies the gradient that leaves phi towards m_hat
        (and so reaches psi through rho); ``None`` leaves it alone (see
        ``BottleneckTask.step_losses`` for why training scales it). ``x_b``: the backgrounds of
        these frames if known (a cache of beta's output), else beta computes them."""
        if x_b is None:
            x_b = self.backgroundize(x, ks)  # (B, 3, H, W), frozen: no graph
        k_hat = self.psi(x)  # (B, n)
        m_hat = self.rho(k_hat)  # (B, I, H, W)
        m_in = m_hat if mask_grad_scale is None else scale_grad(m_hat, mask_grad_scale)
        x_hat = self.phi(m_in, x_b)  # (B, 3, H, W)
        return BottleneckOutput(k_hat, m_hat, x_b, x_hat)
