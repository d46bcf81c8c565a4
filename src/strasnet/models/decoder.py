"""The decoder phi: (predicted masks m_hat, backgroundized image x_b) -> reconstructed image x_hat.

Paper, section II-D: a "UU-net", a U-net (Ronneberger et al. 2015) with two separate contracting
paths, one for m_hat and one for x_b, and one expanding path that at every level concatenates the
upsampled features with the features of *both* contracting paths at that level. Keeping the paths
separate lets the mask path stay a clean function of the kinematics: the only way the
reconstruction loss reaches the regressor is through d x_hat / d m_hat, so the mask must not be
mixed with, and drowned by, the image at the first layer.

Choices the paper leaves open (docs/networks.md):
- Level l of both contracting paths has ``base * 2**l`` channels, l = 0 .. depth; ``depth`` max
  poolings. The bottom level concatenates the two deepest maps.
- Upsampling is bilinear to the exact size of the skip features, then a 3x3 convolution: any
  input size works (odd sizes, sizes not divisible by 2**depth), no padding or cropping, and no
  transposed-convolution checkerboard.
- ``norm='batch'`` by default (U-net practice with batches of tens); ``'group'`` or ``'none'``
  make the output of a sample independent of the rest of its batch.
- Output: 1x1 convolution and a sigmoid, so x_hat lies in [0, 1] like the input images.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

NORMS = ("batch", "group", "none")


def _norm(kind: str, channels: int) -> nn.Module:
    if kind == "batch":
        return nn.BatchNorm2d(channels)
    if kind == "group":
        return nn.GroupNorm(min(8, channels), channels)
    return nn.Identity()


class DoubleConv(nn.Sequential):
    """Two (3x3 conv, norm, ReLU), the U-net's unit at every level."""

    def __init__(self, cin: int, cout: int, norm: str) -> None:
        bias = norm == "none"  # a norm layer right after makes a conv bias redundant
        super().__init__(
            nn.Conv2d(cin, cout, 3, padding=1, bias=bias),
            _norm(norm, cout),
            nn.ReLU(inplace=True),
            nn.Conv2d(cout, cout, 3, padding=1, bias=bias),
            _norm(norm, cout),
            nn.ReLU(inplace=True),
        )


class ContractingPath(nn.Module):
    """One U-net encoder; returns the features of every level, finest first."""

    def __init__(self, in_channels: int, widths: list[int], norm: str) -> None:
        super().__init__()
        ins = [in_channels] + widths[:-1]
        self.levels = nn.ModuleList(DoubleConv(a, b, norm) for a, b in zip(ins, widths))

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        feats = []
        for i, level in enumerate(self.levels):
            if i > 0:
                x = F.max_pool2d(x, 2)  # (B, C, H / 2, W / 2), floor for odd sizes
            x = level(x)  # (B, widths[i], H_i, W_i)
            feats.append(x)
        return feats


class UpLevel(nn.Module):
    """Upsample to the skip size, then concatenate with both skips and fuse."""

    def __init__(self, cin: int, skip_channels: int, cout: int, norm: str) -> None:
        super().__init__()
        self.reduce = nn.Conv2d(cin, cout, 3, padding=1)
        self.fuse = DoubleConv(cout + 2 * skip_channels, cout, norm)

    def forward(self, x: torch.Tensor, skip_mask: torch.Tensor, skip_image: torch.Tensor) -> torch.Tensor:
        x = F.interpolate(x, size=skip_mask.shape[-2:], mode="bilinear", align_corners=False)
        x = self.reduce(x)  # (B, cout, H_l, W_l)
        x = torch.cat([x, skip_mask, skip_image], dim=1)  # (B, cout + 2 * skip, H_l, W_l)
        return self.fuse(x)  # (B, cout, H_l, W_l)


class UUNet(nn.Module):
    """phi: ``forward(mask (B, I, H, W), x_b (B, 3, H, W)) -> x_hat (B, 3, H, W)`` in [0, 1].

    Args:
        mask_channels: I, one mask channel per instrument.
        image_channels: channels of x_b and of x_hat.
        base: channels of the finest level; level l has ``base * 2**l``.
        depth: number of poolings (levels = depth + 1). The input must be at least
            ``2**depth`` pixels in each direction.
        norm: ``'batch'``, ``'group'`` or ``'none'``.
    """

    def __init__(
        self,
        mask_channels: int = 2,
        image_channels: int = 3,
        base: int = 16,
        depth: int = 4,
        norm: str = "batch",
    ) -> None:
        super().__init__()
        if norm not in NORMS:
            raise ValueError(f"UUNet: norm={norm!r}; choose one of {list(NORMS)}")
        if depth < 1 or base < 1 or mask_channels < 1 or image_channels < 1:
            raise ValueError(
                f"UUNet: depth={depth}, base={base}, mask_channels={mask_channels}, "
                f"image_channels={image_channels}; all must be >= 1"
            )
        self.mask_channels, self.image_channels, self.depth = mask_channels, image_channels, depth
        widths = [base * 2**level for level in range(depth + 1)]
        self.mask_path = ContractingPath(mask_channels, widths, norm)
        self.image_path = ContractingPath(image_channels, widths, norm)
        self.bottom = DoubleConv(2 * widths[-1], widths[-1], norm)
        # Expanding levels from the second-deepest up to the finest.
        self.up = nn.ModuleList(
            UpLevel(widths[level + 1], widths[level], widths[level], norm) for level in reversed(range(depth))
        )
        self.out = nn.Conv2d(widths[0], image_channels, kernel_size=1)

    def forward(self, mask: torch.Tensor, x_b: torch.Tensor) -> torch.Tensor:
        self._check(mask, x_b)
        fm = self.mask_path(mask)  # depth + 1 x (B, base * 2**l, H_l, W_l)
        fi = self.image_path(x_b)
        x = self.bottom(torch.cat([fm[-1], fi[-1]], dim=1))  # (B, widths[-1], H_d, W_d)
        for up, level in zip(self.up, reversed(range(self.depth))):
            x = up(x, fm[level], fi[level])  # (B, widths[level], H_level, W_level)
        return torch.sigmoid(self.out(x))  # (B, image_channels, H, W)

    def _check(self, mask: torch.Tensor, x_b: torch.Tensor) -> None:
        if mask.dim() != 4 or mask.shape[1] != self.mask_channels:
            raise ValueError(f"UUNet: mask must be (B, {self.mask_channels}, H, W), got {tuple(mask.shape)}")
        if x_b.dim() != 4 or x_b.shape[1] != self.image_channels:
            raise ValueError(f"UUNet: x_b must be (B, {self.image_channels}, H, W), got {tuple(x_b.shape)}")
        if mask.shape[0] != x_b.shape[0] or mask.shape[-2:] != x_b.shape[-2:]:
            raise ValueError(
                f"UUNet: mask {tuple(mask.shape)} and x_b {tuple(x_b.shape)} differ in batch or size"
            )
        if min(mask.shape[-2:]) < 2**self.depth:
            raise ValueError(
                f"UUNet: input {tuple(mask.shape[-2:])} smaller than 2**depth = {2**self.depth} pixels"
            )
