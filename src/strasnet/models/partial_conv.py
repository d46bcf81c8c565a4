"""Partial convolution (Liu et al., ECCV 2018), with the semantics of NVIDIA's reference layer.

A convolution that sees only the valid (known) pixels of its window and rescales their sum to the
full window:

    out = W^T (X * M) * (window / sum(M)) + b    where sum(M) > 0
    out = 0                                       where sum(M) = 0 (bias left out too)
    new_mask = 1 where sum(M) > 0, else 0

``window`` is the number of mask entries under the kernel: ``kh * kw`` for a single-channel mask
(B, 1, H, W) broadcast over the input channels, ``C_in * kh * kw`` for a per-channel mask
(B, C_in, H, W) (NVIDIA's ``multi_channel=True``, which the U-Net decoder needs where it
concatenates features that carry different masks). Zero padding counts as invalid pixels, so
borders are renormalised like holes: with a 3 x 3 kernel and padding 1 on an all-valid image the
ratio is 9/6 = 1.5 on edges and 9/4 = 2.25 in corners.

Hole pixels are multiplied by an exact 0 before the convolution, so the output never depends on
their content; the mask itself gets no gradient (it is data, not a function of the parameters).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn


class PartialConv2d(nn.Conv2d):
    """``nn.Conv2d`` whose forward is ``(x, mask) -> (out, new_mask)``; same constructor.

    Only ``padding_mode='zeros'`` is accepted: the renormalisation counts padded pixels as holes,
    which has no meaning for reflected or circular padding. Masks are expected binary (1 = valid).
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if self.padding_mode != "zeros":
            raise ValueError(f"PartialConv2d: padding_mode='{self.padding_mode}' unsupported; use 'zeros'")
        if isinstance(self.padding, str):
            raise ValueError(f"PartialConv2d: padding='{self.padding}' unsupported; give integers")

    def mask_sum(self, mask: torch.Tensor) -> torch.Tensor:
        """Number of valid mask entries under each output window: (B, Cm, H, W) -> (B, 1, H', W')."""
        kh, kw = self.kernel_size
        ones = torch.ones(1, mask.shape[1], kh, kw, dtype=mask.dtype, device=mask.device)
        return F.conv2d(mask, ones, None, self.stride, self.padding, self.dilation)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, C_in, H, W), mask (B, 1 or C_in, H, W) with 1 = valid; None = all valid.

        Returns ``out`` (B, C_out, H', W') and ``new_mask`` (B, 1, H', W') in x's dtype.
        """
        if x.dim() != 4:
            raise ValueError(f"PartialConv2d: x must be (B, C, H, W), got {tuple(x.shape)}")
        if mask is None:
            mask = torch.ones(x.shape[0], 1, x.shape[2], x.shape[3], dtype=x.dtype, device=x.device)
        if mask.dim() != 4 or mask.shape[-2:] != x.shape[-2:] or mask.shape[0] not in (1, x.shape[0]):
            raise ValueError(
                f"PartialConv2d: mask {tuple(mask.shape)} does not match x {tuple(x.shape)}; "
                "expected (B, 1, H, W) or (B, C_in, H, W)"
            )
        if mask.shape[1] not in (1, x.shape[1]):
            raise ValueError(
                f"PartialConv2d: mask has {mask.shape[1]} channels; give 1 (broadcast) or C_in = {x.shape[1]}"
            )
        if mask.shape[1] > 1 and self.groups != 1:
            raise ValueError("PartialConv2d: a per-channel mask needs groups=1")
        mask = mask.to(x.dtype)
        kh, kw = self.kernel_size
        return self._renormalised(x * mask, self.mask_sum(mask), mask.shape[1] * kh * kw)

    def forward_parts(self, parts: Sequence[tuple[torch.Tensor, torch.Tensor]]) -> tuple[torch.Tensor, torch.Tensor]:
        """The convolution of concatenated inputs, each with one mask for all its channels.

        ``parts`` is ``[(x_j (B, C_j, H, W), m_j (B, 1, H, W)), ...]``; the result equals
        ``forward(cat(x_j), cat(m_j expanded to C_j channels))`` (a per-channel mask of
        ``sum C_j`` channels), without building that mask: its window sums are
        ``sum_j C_j * mask_sum(m_j)``, counted in float32 so they stay exact integers.
        """
        if not parts:
            raise ValueError("PartialConv2d.forward_parts: give at least one (x, mask) part")
        for x, m in parts:
            if x.dim() != 4 or m.shape != (x.shape[0], 1, *x.shape[-2:]):
                raise ValueError(f"PartialConv2d.forward_parts: mask {tuple(m.shape)} must be (B, 1, H, W) of x {tuple(x.shape)}")
        channels = sum(x.shape[1] for x, _ in parts)
        if channels != self.in_channels:
            raise ValueError(f"PartialConv2d.forward_parts: the parts have {channels} channels, the layer takes {self.in_channels}")
        x = torch.cat([x * m.to(x.dtype) for x, m in parts], 1)
        with torch.no_grad(), torch.autocast(x.device.type, enabled=False):
            msum = sum(x_j.shape[1] * self.mask_sum(m.float()) for x_j, m in parts)
        kh, kw = self.kernel_size
        return self._renormalised(x, msum, channels * kh * kw)

    def _renormalised(self, masked: torch.Tensor, msum: torch.Tensor, window: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The convolution of the masked input, rescaled by window / msum where msum > 0, plus the bias."""
        with torch.no_grad():
            valid = (msum > 0).to(masked.dtype)
            ratio = (float(window) / msum.clamp(min=1e-8)).to(masked.dtype) * valid  # 0 where nothing was valid

        raw = F.conv2d(masked, self.weight, None, self.stride, self.padding, self.dilation, self.groups)
        out = raw * ratio  # (B, C_out, H', W')
        if self.bias is not None:
            out = out + self.bias.view(1, -1, 1, 1) * valid
        return out, valid
