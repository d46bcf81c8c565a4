"""The backgroundizer's inpainting network: the partial-convolution U-Net of Liu et al. (2018).

Paper, section II-B: the image with the grid-expanded instrument mask blanked out is inpainted
into x_b, the background the decoder draws the instruments onto. Architecture after Liu et al.:

- encoder: ``depth`` partial convolutions of stride 2, kernels 7, 5, 5, then 3; BatchNorm (not on
  the first layer) and ReLU; widths ``base * 2^i`` capped at ``8 * base`` (Liu: base 64, depth 8);
- decoder: nearest upsampling x2, concatenation with the encoder feature and its mask of the same
  scale (the last level concatenates the input image and its mask), partial convolution 3 x 3,
  BatchNorm and LeakyReLU(0.2); the last layer maps to 3 channels with neither.

The concatenated masks stay per channel (NVIDIA's ``multi_channel``), so a skip feature is used
exactly where its own mask says it is valid; ``PartialConv2d.forward_parts`` computes that layer
from the two single-channel masks without materialising the (B, C_in, H, W) one.

Sizes not divisible by ``2^depth`` are padded at the bottom and right up to the next multiple,
the padding marked as hole (so it influences nothing), and the output is cropped back.
Images are mapped from [0, 1] to [-1, 1] inside and the output back to image units, so callers
work in [0, 1] throughout. The output is linear (no clamp), so losses keep their gradient;
:meth:`PartialConvUNet.inpaint` gives the composed, clamped image for use as a frozen stage.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from strasnet.models.partial_conv import PartialConv2d


def encoder_kernel(level: int) -> int:
    """Liu et al.'s kernel sizes: 7 for the first layer, 5 for the next two, 3 after."""
    return 7 if level == 0 else 5 if level < 3 else 3


class PConvBlock(nn.Module):
    """Partial convolution -> optional BatchNorm -> optional activation, carrying the mask."""

    def __init__(self, c_in: int, c_out: int, kernel: int, stride: int, bn: bool, act: nn.Module | None) -> None:
        super().__init__()
        self.conv = PartialConv2d(c_in, c_out, kernel, stride=stride, padding=kernel // 2, bias=not bn)
        self.bn = nn.BatchNorm2d(c_out) if bn else None
        self.act = act

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self._finish(*self.conv(x, mask))

    def forward_parts(self, parts: list[tuple[torch.Tensor, torch.Tensor]]) -> tuple[torch.Tensor, torch.Tensor]:
        """The block on concatenated inputs with one mask each (``PartialConv2d.forward_parts``)."""
        return self._finish(*self.conv.forward_parts(parts))

    def _finish(self, x: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.bn is not None:
            x = self.bn(x)
        if self.act is not None:
            x = self.act(x)
        return x, mask


class PartialConvUNet(nn.Module):
    """Inpainting network: image (B, 3, H, W) in [0, 1] and hole mask (B, 1, H, W), 1 = hole.

    Args:
        in_channels: image channels (3).
        base: width of the first layer (Liu et al.: 64).
        depth: number of stride-2 encoder layers (Liu et al.: 8 at 512 x 512). It sets how far
            from the nearest known pixel a hole pixel still gets information: measured about
            29 px at depth 4 (a 6 x 8 cell is 11 x 10 px at 64 x 80), roughly doubling per
            level; pixels beyond that come out mid-grey (0.5). Depth 7 suits 570 x 760.
        max_channels: cap of the widths; default ``8 * base``.
        freeze_encoder_bn: keep the encoder's BatchNorm in eval mode while training (Liu et al.'s
            fine-tuning stage, where batch statistics of holed images are no longer trusted).
    """

    def __init__(
        self,
        in_channels: int = 3,
        base: int = 64,
        depth: int = 7,
        max_channels: int | None = None,
        freeze_encoder_bn: bool = False,
    ) -> None:
        super().__init__()
        if depth < 1 or base < 1:
            raise ValueError(f"PartialConvUNet: depth={depth}, base={base}; both must be >= 1")
        cap = max_channels if max_channels is not None else 8 * base
        widths = [min(base * 2**i, cap) for i in range(depth)]
        self.in_channels, self.depth, self.freeze_encoder_bn = in_channels, depth, freeze_encoder_bn

        self.encoder = nn.ModuleList()
        c_prev = in_channels
        for i, c in enumerate(widths):
            self.encoder.append(PConvBlock(c_prev, c, encoder_kernel(i), 2, bn=i > 0, act=nn.ReLU(inplace=True)))
            c_prev = c

        # decoder[i] works at the scale of skip i (skip 0 = the input image, skip i = encoder i-1)
        # and outputs as many channels as that skip has; the last one outputs the image.
        skips = [in_channels] + widths[:-1]
        self.decoder = nn.ModuleList()
        c_below = widths[-1]
        for i in reversed(range(depth)):
            last = i == 0
            c_out = in_channels if last else skips[i]
            act = None if last else nn.LeakyReLU(0.2, inplace=True)
            self.decoder.append(PConvBlock(c_below + skips[i], c_out, 3, 1, bn=not last, act=act))
            c_below = c_out
        self.decoder = nn.ModuleList(reversed(self.decoder))  # index = scale

    def train(self, mode: bool = True) -> "PartialConvUNet":
        super().train(mode)
        if mode and self.freeze_encoder_bn:
            for block in self.encoder:
                if block.bn is not None:
                    block.bn.eval()
        return self

    def forward(self, image: torch.Tensor, hole: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) in [0, 1], hole (B, 1, H, W) -> raw inpainted image (B, 3, H, W), linear."""
        if image.dim() != 4 or image.shape[1] != self.in_channels:
            raise ValueError(f"PartialConvUNet: image must be (B, {self.in_channels}, H, W), got {tuple(image.shape)}")
        if hole.shape != (image.shape[0], 1, *image.shape[-2:]):
            raise ValueError(f"PartialConvUNet: hole mask must be {(image.shape[0], 1, *image.shape[-2:])}, got {tuple(hole.shape)}")
        h, w = image.shape[-2:]
        step = 2**self.depth
        ph, pw = -h % step, -w % step
        valid = 1.0 - hole.to(image.dtype)
        x = image * 2.0 - 1.0
        if ph or pw:  # padded pixels are holes: value 0, mask 0
            x = F.pad(x, (0, pw, 0, ph))
            valid = F.pad(valid, (0, pw, 0, ph))

        feats, masks = [x], [valid]
        for block in self.encoder:
            x, m = block(feats[-1], masks[-1])  # (B, C_i, H / 2^(i+1), W / 2^(i+1))
            feats.append(x)
            masks.append(m)

        x, m = feats.pop(), masks.pop()
        for i in reversed(range(self.depth)):
            skip, skip_m = feats[i], masks[i]
            x = F.interpolate(x, scale_factor=2.0, mode="nearest")  # (B, C, 2h, 2w)
            m = F.interpolate(m, scale_factor=2.0, mode="nearest")
            x, m = self.decoder[i].forward_parts([(x, m), (skip, skip_m)])  # (B, C_skip, ...)

        out = (x + 1.0) * 0.5  # back to image units
        return out[..., :h, :w]

    @staticmethod
    def compose(image: torch.Tensor, out: torch.Tensor, hole: torch.Tensor) -> torch.Tensor:
        """Known pixels from ``image``, hole pixels from ``out`` (Liu et al.'s I_comp)."""
        hole = hole.to(image.dtype)
        return image * (1.0 - hole) + out * hole

    def inpaint(self, image: torch.Tensor, hole: torch.Tensor) -> torch.Tensor:
        """The backgroundized image x_b: composed and clamped to [0, 1]."""
        return self.compose(image, self(image, hole), hole).clamp(0.0, 1.0)
