"""The fit score: how well the predicted joints explain the frame (the autoencoder checks itself).

For a frame x and the regressor's joints k_hat, the bottleneck's own reconstruction path (paper,
section II) rebuilds the frame from the joints alone::

    x_b   = beta(x, k_s)          the frame with the instruments of k_s inpainted away
    m_hat = rho(k_hat)            the instruments the joints say are there
    x_hat = phi(m_hat, x_b)       those instruments painted back onto x_b
    score = L_r(x_hat, x)         per frame: lower = the joints fit the frame better
    relative = L_r(x_hat, x) / L_r(x_b, x)   the same over the background's own loss (``predict``)

The score is exactly the training's reconstruction loss L_r (the perceptual loss with the fit's
own feature network Gamma, or the pixel loss of a fit with ``perceptual_backbone=none``),
evaluated per frame instead of averaged over a batch: the mean of the scores of a batch is the
batch's L_r. Gamma's weights travel in the model file's decoder part (the weights the fit used),
so the score needs no ImageNet file offline and is not silently a different loss from training.

Without measured joints (``ks=None``, e.g. a user's video) beta is fed the prediction k_hat
itself: the hole is then cut where the prediction puts the instruments. A wrong prediction
still scores badly (the real instruments stay in x_b where the hole missed them, and phi paints
instruments where the frame has background), but less sharply than with k_s, whose hole covers
the real instruments; a score computed with k_s and one without are not comparable.

Scores are deterministic: beta's ``sampled`` expansion draws its k_s noise from a fixed seed.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from strasnet.inference.decoder_part import build_decoder
from strasnet.losses.perceptual import PerceptualLoss
from strasnet.robot.config import Robot, robot_from_dict

SEED = 0  # of beta's k_s draws (expansion 'sampled')


class FitScorer(nn.Module):
    """``score(x, k_hat_norm, ks=None) -> (B,)``: the reconstruction loss of every frame under
    its predicted joints. Built from a model file's content with :meth:`from_model`, or from
    the parts (any rho, beta, phi and loss with the bottleneck's interfaces)."""

    def __init__(self, robot: Robot, rho: nn.Module, beta: nn.Module, phi: nn.Module, loss: PerceptualLoss):
        super().__init__()
        self.robot = robot
        self.rho, self.beta, self.phi, self.loss = rho, beta, phi, loss
        self.eval().requires_grad_(False)

    @classmethod
    def from_model(cls, content: dict[str, Any], where: str = "") -> "FitScorer":
        """From a model file's content (``load_model(path)[2]``) that carries the decoder part;
        otherwise a one-line error saying how to write one."""
        robot = robot_from_dict(content["robot"])
        return cls(robot, *build_decoder(content, robot, where))

    def train(self, mode: bool = True) -> "FitScorer":
        return super().train(False)  # frozen: BatchNorm statistics are the fit's

    def denormalise(self, k_norm: torch.Tensor) -> torch.Tensor:
        return self.robot.joints.denormalise(k_norm)

    @torch.no_grad()
    def reconstruct(self, x: torch.Tensor, k_hat_norm: torch.Tensor, ks: torch.Tensor | None = None):
        """(x_b, m_hat, x_hat) of frames x (B, 3, H, W) in [0, 1] under joints k_hat_norm (B, n)
        normalised; ``ks`` (B, n) physical units, or None to feed beta k_hat (module docstring)."""
        n = self.robot.n_joints
        size = (self.beta.renderer.height, self.beta.renderer.width)
        if x.dim() != 4 or x.shape[1] != 3 or tuple(x.shape[-2:]) != size:
            raise ValueError(f"FitScorer: x must be (B, 3, {size[0]}, {size[1]}) in [0, 1] (the model's size), "
                             f"got {tuple(x.shape)}")
        if k_hat_norm.shape != (x.shape[0], n):
            raise ValueError(f"FitScorer: k_hat_norm must be ({x.shape[0]}, {n}), got {tuple(k_hat_norm.shape)}")
        k_hat_norm = k_hat_norm.to(x)
        ks = self.denormalise(k_hat_norm) if ks is None else ks.to(x)
        with torch.random.fork_rng(devices=[x.device] if x.is_cuda else []):
            torch.manual_seed(SEED)
            x_b, _ = self.beta(x, ks)  # (B, 3, H, W)
        m_hat = self.rho(k_hat_norm)  # (B, I, H, W)
        x_hat = self.phi(m_hat, x_b)  # (B, 3, H, W)
        return x_b, m_hat, x_hat

    @torch.no_grad()
    def score(self, x: torch.Tensor, k_hat_norm: torch.Tensor, ks: torch.Tensor | None = None) -> torch.Tensor:
        """(B,) L_r of each frame's reconstruction; lower = better fit."""
        _, _, x_hat = self.reconstruct(x, k_hat_norm, ks)
        return self.loss.per_frame(x_hat, x)

    @torch.no_grad()
    def relative(self, x: torch.Tensor, k_hat_norm: torch.Tensor, ks: torch.Tensor | None = None) -> torch.Tensor:
        """(B,) L_r(x_hat, x) / L_r(x_b, x): the reconstruction's loss over that of the background
        alone, what `strasnet predict` writes as the fit score. L_r of a frame depends on its
        content (texture, light, how much instrument it shows) as much as on the joints; the
        ratio asks how much of the frame the predicted instruments explain: near 0 when phi's
        instruments restore what beta removed, near (or above) 1 when they do not. On the
        demo's held-out frames it ranked frames by their true error with Spearman 0.35 against
        -0.14 for L_r itself (docs/predict.md)."""
        x_b, _, x_hat = self.reconstruct(x, k_hat_norm, ks)
        return self.loss.per_frame(x_hat, x) / self.loss.per_frame(x_b, x).clamp_min(1e-12)

