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

Numbers (``precision``): ``float32`` is the training's arithmetic; ``bf16`` runs the
convolutions of beta's inpainter, phi and Gamma under bfloat16 autocast with the networks in
channels_last (the renderer and the loss's differences stay float32), several times faster on a
CPU with native bf16 (AVX-512 BF16 / AMX). :func:`fit_precision` chooses: ``auto`` is bf16 where
the CPU has native bf16 and psi does not run in float32, else float32. bf16's scores stay within
:data:`BF16_BOUND` of float32's (relative; tests/test_fit_score_precision.py measures it on a
trained bottleneck). Without k_s, the one render of the predicted joints serves both beta's
hole (expansions ``grid`` / ``none``) and rho's masks (the analytic rho at beta's size).
"""

from __future__ import annotations

from contextlib import nullcontext
from typing import Any

import torch
from torch import nn

from strasnet.errors import UsageError
from strasnet.inference.decoder_part import build_decoder
from strasnet.inference.runtime import native_bf16
from strasnet.losses.perceptual import PerceptualLoss
from strasnet.models.rho import AnalyticRho
from strasnet.robot.config import Robot, robot_from_dict

SEED = 0  # of beta's k_s draws (expansion 'sampled')
PRECISIONS = ("auto", "float32", "bf16")
# Largest |score_bf16 - score_float32| / score_float32 of a frame that bf16 is held to. Measured: at
# most 0.022 (95th percentile 0.013, rank correlation with float32's scores 0.9996) on 64 test
# frames of the demo's trained bottleneck at 64 x 80 (beta 32 / 4, phi 16 / 3, EfficientNet-Lite0
# Gamma: the CPU benchmark's decoder), 0.0013 on the tests' tiny fit; far below the spread of the
# scores themselves (0.3 to 1.0 on those frames), which rank frames by their error with a rank
# correlation of about 0.35 (docs/predict.md).
BF16_BOUND = 0.05


def fit_precision(precision: str, backend: str = "auto", device: str | torch.device = "cpu") -> str:
    """``float32`` or ``bf16`` for the fit score: ``auto`` is bf16 on a device with native bf16
    unless psi's ``backend`` is float32 (``--float32`` makes everything float32)."""
    if precision not in PRECISIONS:
        raise UsageError(f"fit_precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    if precision != "auto":
        return precision
    return "bf16" if backend != "float32" and native_bf16(device) else "float32"


class FitScorer(nn.Module):
    """``score(x, k_hat_norm, ks=None) -> (B,)``: the reconstruction loss of every frame under
    its predicted joints. Built from a model file's content with :meth:`from_model`, or from
    the parts (any rho, beta, phi and loss with the bottleneck's interfaces)."""

    def __init__(self, robot: Robot, rho: nn.Module, beta: nn.Module, phi: nn.Module, loss: PerceptualLoss,
                 precision: str = "float32"):
        super().__init__()
        self.robot = robot
        self.rho, self.beta, self.phi, self.loss = rho, beta, phi, loss
        self.eval().requires_grad_(False)
        self.set_precision(precision)

    @classmethod
    def from_model(cls, content: dict[str, Any], where: str = "", precision: str = "float32") -> "FitScorer":
        """From a model file's content (``load_model(path)[2]``) that carries the decoder part;
        otherwise a one-line error saying how to write one."""
        robot = robot_from_dict(content["robot"])
        return cls(robot, *build_decoder(content, robot, where), precision=precision)

    def set_precision(self, precision: str) -> "FitScorer":
        """``float32`` or ``bf16`` (module docstring); the networks' memory format follows."""
        if precision not in ("float32", "bf16"):
            raise UsageError(f"FitScorer: precision must be float32 or bf16, got {precision!r}")
        self.precision = precision
        fmt = torch.channels_last if precision == "bf16" else torch.contiguous_format
        for net in (self.beta.inpainter, self.phi, self.loss):
            net.to(memory_format=fmt)
        return self

    def _numbers(self, x: torch.Tensor):
        return torch.autocast(x.device.type, dtype=torch.bfloat16) if self.precision == "bf16" else nullcontext()

    def _shared_render(self) -> bool:
        """Whether rho's masks and beta's hole come from one render of the same joints."""
        rho, beta = self.rho, self.beta
        if not isinstance(rho, AnalyticRho) or beta.expansion not in ("grid", "none"):
            return False
        a, b = rho.renderer, beta.renderer
        return (a.height, a.width, a.distortion, a.camera) == (b.height, b.width, b.distortion, b.camera)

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
        with self._numbers(x):
            if ks is None and self._shared_render():  # beta is fed k_hat: one render for both
                renderer = self.rho.renderer
                sd = renderer.signed_distance(self.rho.joints.denormalise(k_hat_norm))  # (B, I, H, W) px
                m_hat = torch.sigmoid(-renderer.sharpness * sd)  # = rho(k_hat_norm)
                x_b = self.beta.inpainter.inpaint(x, self.beta.hole_of_masks(sd < 0)).float()  # = beta(x, k_hat)
            else:
                ks = self.denormalise(k_hat_norm) if ks is None else ks.to(x)
                with torch.random.fork_rng(devices=[x.device] if x.is_cuda else []):
                    torch.manual_seed(SEED)
                    x_b = self.beta(x, ks)[0].float()  # (B, 3, H, W)
                m_hat = self.rho(k_hat_norm)  # (B, I, H, W)
            x_hat = self.phi(m_hat, x_b).float()  # (B, 3, H, W)
        return x_b, m_hat, x_hat

    @torch.no_grad()
    def score(self, x: torch.Tensor, k_hat_norm: torch.Tensor, ks: torch.Tensor | None = None) -> torch.Tensor:
        """(B,) L_r of each frame's reconstruction; lower = better fit."""
        _, _, x_hat = self.reconstruct(x, k_hat_norm, ks)
        with self._numbers(x):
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
        loss = self.loss
        with self._numbers(x):
            fx = loss.features(x)  # once for both losses
            fit = loss.per_frame_of_features(loss.features(x_hat), fx, x_hat, x)
            background = loss.per_frame_of_features(loss.features(x_b), fx, x_b, x)
        return fit / background.clamp_min(1e-12)

