"""BottleneckTask: the kinematic bottleneck (paper, sections II and IV-A).

    x --psi--> k_hat --rho--> m_hat --+
    x, k_s --beta--> x_b -------------+--phi--> x_hat      L_r = || Gamma(x) - Gamma(x_hat) ||^2

rho (physical module) and beta (backgroundizer) are frozen. Per batch, alternating, one step
each (manual optimisation, two Adam optimisers):
  1. psi on  alpha_a L_a(k_hat, k_s) + alpha_r L_r   (gradient through phi and rho into psi)
  2. phi on  L_r with k_hat detached                 (phi learns to paint instruments on x_b)
Both gradients come from one forward and one backward (see ``training_step``).
Label-free selection: ``val/select`` = alpha_a L_a + alpha_r L_r on the validation split.
"""

from __future__ import annotations

from typing import Any, Sequence

import torch

from strasnet.losses.perceptual import PerceptualLoss
from strasnet.models.decoder import UUNet
from strasnet.models.rho import build_rho
from strasnet.tasks.regression import RegressionTask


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
    return _ScaleGrad.apply(x, scale)


class BottleneckTask(RegressionTask):
    def __init__(
        self,
        robot: dict,
        image_size: Sequence[int],
        inpaint_ckpt: str,
        tolerance: float = 0.1,
        physical: str = "analytic",
        physical_ckpt: str | None = None,
        rho_sharpness: float | None = None,
        decoder_base: int = 16,
        decoder_depth: int = 3,
        lr: float = 5e-4,
        lr_decoder: float = 1e-5,
        alpha_a: float = 10.0,
        alpha_r: float = 0.001,
        perceptual_backbone: str = "efficientnet_lite0",
        perceptual_weights: str | None = "imagenet",
        **kwargs: Any,
    ):
        super().__init__(robot, image_size, tolerance=tolerance, lr=lr, **kwargs)
        self.save_hyperparameters()
        from strasnet.tasks.inpaint import InpaintTask
        from strasnet.tasks.registry import load_frozen

        inpaint = load_frozen(InpaintTask, inpaint_ckpt)
        if tuple(inpaint.image_size) != self.image_size:
            raise ValueError(f"inpaint_ckpt {inpaint_ckpt} was trained at {inpaint.image_size}, the data is {self.image_size}")
        self.beta = inpaint.backgroundizer
        self.rho = build_rho(physical, self.robot, self.image_size, physical_ckpt, rho_sharpness)
        self.phi = UUNet(mask_channels=len(self.robot.instruments), base=decoder_base, depth=decoder_depth)
        self.loss_r = PerceptualLoss(backbone=perceptual_backbone, weights=perceptual_weights)

    def train(self, mode: bool = True):
        super().train(mode)
        # Frozen parts stay in eval mode (BatchNorm statistics must not drift).
        for frozen in (self.beta, self.rho, self.loss_r):
            frozen.eval()
        return self

    # -- the autoencoder -------------------------------------------------------------------
    @torch.no_grad()
    def backgroundize(self, batch: dict) -> torch.Tensor:
        x_b, _ = self.beta(batch["image"], batch["ks"])
        return x_b

    def reconstruct(self, k_hat_norm: torch.Tensor, x_b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        m_hat = self.rho(k_hat_norm)  # (B, I, H, W)
        return self.phi(m_hat, x_b), m_hat

    def training_step(self, batch: dict, batch_idx: int) -> None:
        opt_psi, opt_phi = self.optimizers()
        l_a, l_r, loss_psi, loss_both = self.step_losses(batch)
        if torch.isfinite(loss_psi):
            opt_psi.zero_grad(set_to_none=True)
            opt_phi.zero_grad(set_to_none=True)
            self.manual_backward(loss_both)
            for opt in (opt_psi, opt_phi):  # 1. regressor step, 2. decoder step
                if self.grad_clip:
                    self.clip_gradients(opt, gradient_clip_val=self.grad_clip, gradient_clip_algorithm="norm")
                opt.step()
            self.update_ema()
        else:  # skip both steps
            self.count_skipped_step()

        self.log_dict(
            {"train/loss_a": l_a, "train/loss_r": l_r, "train/loss_psi": loss_psi, "train/loss_phi": l_r},
            on_step=True, on_epoch=True,
        )
        self.log("train/loss_r_phi", l_r, prog_bar=True)

    def step_losses(self, batch: dict) -> tuple[torch.Tensor, ...]:
        """``(L_a, L_r, loss_psi, loss_both)`` of a training batch.

        Both steps of the alternation come from one forward and one backward: phi's step
        minimises L_r at psi's masks (detached) with phi as it was before psi's step, which is
        exactly this forward (psi's step does not change phi). So ``loss_both = alpha_a L_a + L_r``
        is backpropagated with the gradient that leaves phi towards m_hat scaled by alpha_r: psi
        receives d loss_psi / d psi and phi d L_r / d phi, as two separate passes would give them
        (tests/test_bottleneck_step.py), for one decoder forward and backward instead of two.
        """
        x = batch["image"]
        x_b = self.backgroundize(batch)
        alpha_a, alpha_r = self.hparams.alpha_a, self.hparams.alpha_r
        k_hat = self.regressor(x)
        m_hat = self.rho(k_hat)
        x_hat = self.phi(scale_grad(m_hat, alpha_r), x_b)
        l_a = self.loss_a(k_hat, batch["ks_norm"])
        l_r = self.loss_r(x_hat, x)
        return l_a, l_r, alpha_a * l_a + alpha_r * l_r, alpha_a * l_a + l_r

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        x = batch["image"]
        x_b = self.backgroundize(batch)
        k_hat_norm = self.psi(x)
        x_hat, m_hat = self.reconstruct(k_hat_norm, x_b)
        l_a = self.loss_a(k_hat_norm, batch["ks_norm"])
        l_r = self.loss_r(x_hat, x)
        self.log_dict({"val/loss_a": l_a, "val/loss_r": l_r}, sync_dist=True)
        self.log("val/select", self.hparams.alpha_a * l_a + self.hparams.alpha_r * l_r, prog_bar=True, sync_dist=True)
        k_hat = self.robot.joints.denormalise(k_hat_norm)
        self.update_gt_metrics(batch, k_hat)
        if batch_idx == 0:
            ks_mask = self.eval_renderer.hard(batch["ks"]).float()
            self.log_image_grid("val/image_ks_pred_xb_recon", [x, ks_mask, m_hat, x_b, x_hat])

    def configure_optimizers(self):
        opt_psi, s_psi = self.make_optimizer(self.regressor.parameters(), self.lr)
        opt_phi, s_phi = self.make_optimizer(self.phi.parameters(), self.hparams.lr_decoder)
        if s_psi is None:
            return [opt_psi, opt_phi]
        return [opt_psi, opt_phi], [s_psi, s_phi]
