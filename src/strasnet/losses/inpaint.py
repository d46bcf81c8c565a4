"""Training loss of the backgroundizer's inpainting network.

The paper (section II-B) trains its partial-convolution network "with a perceptual loss" after
Liu et al. (2018) and Gatys et al.; Liu et al.'s loss is the reference for the other terms:

    L = w_valid L_valid + w_hole L_hole + w_perc L_perc + w_style L_style + w_tv L_tv

- L_valid, L_hole: L1 of (out - target) on known / hole pixels, each a mean over all pixels and
  channels (Liu's normalisation, so the hole term grows with the hole's area);
- L_perc: the perceptual distance of :class:`~strasnet.losses.perceptual.PerceptualLoss` (mean
  squared feature difference, the paper's L_r) from the target, of both the raw output and the
  composition (known pixels kept), as in Liu et al.;
- L_style: L1 between Gram matrices (normalised by C * H * W) of the same features, both images;
- L_tv: total variation of the composition over the pixel pairs touching the hole (Liu's
  one-pixel dilation of the hole), mean over all pairs.

Defaults: Liu et al.'s valid 1, hole 6, perceptual 0.05, tv 0.1; the style term is OFF (0) by
default. Liu's feature terms were L1 on VGG-16 features, where style 120 balanced the rest; here
the perceptual term is the paper's squared distance on the chosen backbone and EfficientNet-Lite0's
block outputs (linear, after BatchNorm) are large: on a 64 x 80 photograph with a 12 % grid hole
filled by its mean colour the terms are hole 0.031, tv 0.003, perceptual 39, style 0.38: Liu's
style weight 120 would make style 20 times all the rest together. Set ``style`` (e.g. 1) and retune per backbone; the
task that trains the network should log the terms (``forward`` returns all of them). A weight of
0 skips its term (and no feature network is needed when both feature weights are 0).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from strasnet.losses.perceptual import PerceptualLoss
from strasnet.models.inpaint import PartialConvUNet


def gram(feat: torch.Tensor) -> torch.Tensor:
    """Gram matrix normalised by the feature size: (B, C, H, W) -> (B, C, C)."""
    b, c, h, w = feat.shape
    f = feat.reshape(b, c, h * w)
    return f @ f.transpose(1, 2) / (c * h * w)


def hole_tv(image: torch.Tensor, hole: torch.Tensor) -> torch.Tensor:
    """Mean absolute difference of neighbours over the pairs with at least one hole pixel."""
    dx = (image[..., :, 1:] - image[..., :, :-1]).abs()  # (B, C, H, W-1)
    dy = (image[..., 1:, :] - image[..., :-1, :]).abs()  # (B, C, H-1, W)
    mx = torch.maximum(hole[..., :, 1:], hole[..., :, :-1])
    my = torch.maximum(hole[..., 1:, :], hole[..., :-1, :])
    return ((dx * mx).sum() + (dy * my).sum()) / (dx.numel() + dy.numel())


class InpaintingLoss(nn.Module):
    """Loss of an inpainted image: ``forward(out, target, hole) -> dict`` with ``'loss'`` the total.

    Args:
        perceptual: a :class:`PerceptualLoss`, a backbone name to build one with ImageNet weights
            (``'efficientnet_lite0'`` default, ``'vgg16'``), or ``None`` (feature terms off).
        valid, hole, perceptual_weight, style, tv: term weights (see the module docstring).
    """

    def __init__(
        self,
        perceptual: PerceptualLoss | str | None = "efficientnet_lite0",
        valid: float = 1.0,
        hole: float = 6.0,
        perceptual_weight: float = 0.05,
        style: float = 0.0,
        tv: float = 0.1,
    ) -> None:
        super().__init__()
        self.weights = {"valid": valid, "hole": hole, "perceptual": perceptual_weight, "style": style, "tv": tv}
        bad = {k: v for k, v in self.weights.items() if v < 0}
        if bad:
            raise ValueError(f"InpaintingLoss: negative weights {bad}")
        needs_features = perceptual_weight > 0 or style > 0
        if isinstance(perceptual, str):
            perceptual = PerceptualLoss(backbone=perceptual) if needs_features else None
        if needs_features and perceptual is None:
            raise ValueError("InpaintingLoss: perceptual_weight / style > 0 need a perceptual network; got None")
        self.perceptual = perceptual

    def forward(self, out: torch.Tensor, target: torch.Tensor, hole: torch.Tensor) -> dict[str, torch.Tensor]:
        """out, target (B, 3, H, W) in image units, hole (B, 1, H, W) 1 = hole -> named terms + 'loss'."""
        if out.shape != target.shape or hole.shape != (out.shape[0], 1, *out.shape[-2:]):
            raise ValueError(
                f"InpaintingLoss: out {tuple(out.shape)}, target {tuple(target.shape)}, hole {tuple(hole.shape)} "
                "must be (B, 3, H, W), (B, 3, H, W), (B, 1, H, W)"
            )
        hole = hole.to(out.dtype)
        comp = PartialConvUNet.compose(target, out, hole)
        diff = (out - target).abs()
        terms = {"valid": (diff * (1.0 - hole)).mean(), "hole": (diff * hole).mean()}
        if self.weights["tv"] > 0:
            terms["tv"] = hole_tv(comp, hole)
        if self.perceptual is not None and (self.weights["perceptual"] > 0 or self.weights["style"] > 0):
            p = self.perceptual
            f_t = p.target_features(target)
            f_out, f_comp = p.features(out), p.features(comp)
            if self.weights["perceptual"] > 0:
                terms["perceptual"] = p.distance(f_out, f_t) + p.distance(f_comp, f_t)
            if self.weights["style"] > 0:
                style = out.new_zeros(())
                for w, a, c, t in zip(p.layer_weights, f_out, f_comp, f_t):
                    g_t = gram(t)
                    style = style + w * (F.l1_loss(gram(a), g_t) + F.l1_loss(gram(c), g_t))
                terms["style"] = style
        terms["loss"] = sum(self.weights[k] * v for k, v in terms.items())
        return terms
