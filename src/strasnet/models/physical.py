"""The learned physical module rho: normalised joints -> one soft mask per instrument.

Paper, section II-C: a generator-like network imitates forward kinematics + camera + rasteriser.
One fully connected layer maps the joint vector to a small seed feature map; a fully
convolutional stack then alternates a 3 x 3 convolution and a stride-2 transposed convolution
(x2 upsampling each), and a last 3 x 3 convolution with a sigmoid gives the masks. Trained with
binary cross-entropy on pairs (k, m) from the renderer (use :meth:`PhysicalModule.logits` with
``BCEWithLogitsLoss``: it is the numerically safe form of the paper's BCE on sigmoid outputs).

Any image size works: the seed map is ``ceil(H / 2^d) x ceil(W / 2^d)`` and the output is cropped
to (H, W). The number of upsamplings ``d`` defaults to the smallest that brings the seed's longer
side to at most ``max_seed`` (8) pixels, e.g. d = 4 at 64 x 80 (seed 4 x 5) and d = 7 at
570 x 760 (seed 5 x 6, grown to 640 x 768 and cropped). Widths double towards the seed from ``base_channels``
at full resolution, capped at ``max_channels``.

One output channel per instrument (paper: one image with a single channel; per-instrument masks
are what this code base's data and IoU metrics carry; their union is the paper's mask).

``subpixel = s > 1`` ends the stack at 1 / s of the size instead (the convolutions at full
resolution are most of the cost): its last 3 x 3 convolution gives ``s * s`` channels per
instrument, which ``nn.PixelShuffle(s)`` rearranges into the s x s pixels that each cell stands
for (a sub-pixel convolution). Edges stay at full-resolution precision, since every output pixel
has its own filter.

``per_instrument = True`` runs one stack for every instrument: instrument i's row is its own
``n_joints / n_instruments`` joints (the joint vector holds them instrument by instrument, as the
robot config does) and a one-hot of i, and the stack gives that instrument's mask alone. Each
instrument's silhouette depends on its own joints only, so the stack learns a function of 3
joints rather than of 6, and both instruments train its weights (docs/networks.md, "The learned
rho"). ``ARCHITECTURE`` names the arguments a trained module must be rebuilt with, and their types.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import torch
from torch import nn

ARCHITECTURE = {"base_channels": int, "max_channels": int, "subpixel": int, "per_instrument": bool}


def architecture_of(hparams: Mapping[str, Any]) -> dict[str, int | bool]:
    """The :data:`ARCHITECTURE` entries of a PhysicalModuleTask's hyper-parameters (files written
    before ``subpixel`` or ``per_instrument`` existed lack them: those modules are the defaults,
    1 and False)."""
    return {k: kind(hparams[k]) for k, kind in ARCHITECTURE.items() if k in hparams}


def default_depth(height: int, width: int, max_seed: int = 8) -> int:
    """Smallest number of x2 upsamplings whose seed map has its longer side <= ``max_seed``."""
    d = 0
    while math.ceil(max(height, width) / 2**d) > max_seed:
        d += 1
    return max(d, 1)


class PhysicalModule(nn.Module):
    """rho: k normalised (B, n_joints) -> masks (B, n_instruments, height, width) in (0, 1).

    Args:
        n_joints: length of the joint vector (6 for STRAS), normalised to [0, 1].
        n_instruments: output channels, one mask per instrument (robot order).
        height, width: output size in pixels.
        base_channels: width of the full-resolution stage.
        depth: number of x2 upsamplings; ``None`` picks :func:`default_depth`.
        max_channels: cap of the widths near the seed.
        norm: BatchNorm after every convolution (generator style); off gives a per-sample mapping
            that is identical in train and eval mode.
        subpixel: the stack works at 1 / subpixel of (height, width) and a sub-pixel
            convolution gives the full size (1: the paper's full-resolution stack).
        per_instrument: one stack shared by the instruments, each row one instrument's joints and
            its one-hot (False: the paper's one stack from the whole k to every mask).
    """

    def __init__(
        self,
        n_joints: int = 6,
        n_instruments: int = 2,
        height: int = 64,
        width: int = 80,
        base_channels: int = 32,
        depth: int | None = None,
        max_channels: int = 512,
        norm: bool = True,
        subpixel: int = 1,
        per_instrument: bool = False,
    ) -> None:
        super().__init__()
        if min(n_joints, n_instruments, height, width, base_channels, subpixel) < 1:
            raise ValueError(
                f"PhysicalModule: n_joints={n_joints}, n_instruments={n_instruments}, height={height}, "
                f"width={width}, base_channels={base_channels}, subpixel={subpixel}; all must be >= 1"
            )
        if per_instrument and n_joints % n_instruments:
            raise ValueError(f"PhysicalModule: per_instrument needs the same number of joints per instrument; "
                             f"got n_joints={n_joints} for n_instruments={n_instruments}")
        inner_h, inner_w = math.ceil(height / subpixel), math.ceil(width / subpixel)  # the stack's output
        d = default_depth(inner_h, inner_w) if depth is None else int(depth)
        if d < 1:
            raise ValueError(f"PhysicalModule: depth={depth}; must be >= 1")
        self.n_joints, self.n_instruments, self.height, self.width, self.depth = n_joints, n_instruments, height, width, d
        self.subpixel, self.per_instrument = subpixel, bool(per_instrument)
        # per_instrument: a row is one instrument's joints and its one-hot; the stack draws one mask
        n_in, n_out = (n_joints // n_instruments + n_instruments, 1) if per_instrument else (n_joints, n_instruments)
        self.seed_hw = (math.ceil(inner_h / 2**d), math.ceil(inner_w / 2**d))
        widths = [min(base_channels * 2 ** (d - j), max_channels) for j in range(d + 1)]  # seed -> full res
        self.seed_channels = widths[0]

        self.fc = nn.Sequential(
            nn.Linear(n_in, widths[0] * self.seed_hw[0] * self.seed_hw[1]),
            nn.ReLU(inplace=True),
        )

        def norm_act(c: int) -> list[nn.Module]:
            return ([nn.BatchNorm2d(c)] if norm else []) + [nn.ReLU(inplace=True)]

        layers: list[nn.Module] = []
        for j in range(d):
            c_in, c_out = widths[j], widths[j + 1]
            layers += [nn.Conv2d(c_in, c_in, 3, padding=1, bias=not norm), *norm_act(c_in)]
            # kernel 4, stride 2, padding 1: exactly doubles the size, no checkerboard offset
            layers += [nn.ConvTranspose2d(c_in, c_out, 4, stride=2, padding=1, bias=not norm), *norm_act(c_out)]
        layers.append(nn.Conv2d(widths[-1], n_out * subpixel**2, 3, padding=1))
        if subpixel > 1:
            layers.append(nn.PixelShuffle(subpixel))  # (I s^2, h, w) -> (I, h s, w s)
        self.body = nn.Sequential(*layers)

    def logits(self, k: torch.Tensor) -> torch.Tensor:
        """Pre-sigmoid masks: (B, n_joints) -> (B, n_instruments, height, width)."""
        if k.dim() != 2 or k.shape[1] != self.n_joints:
            raise ValueError(f"PhysicalModule: k must be (B, {self.n_joints}) normalised joints, got {tuple(k.shape)}")
        b, n_inst = k.shape[0], self.n_instruments
        rows = k
        if self.per_instrument:  # (B, n) -> (B I, n / I + I): each instrument's joints and one-hot
            one_hot = torch.eye(n_inst, dtype=k.dtype, device=k.device).repeat(b, 1)
            rows = torch.cat([k.reshape(b * n_inst, -1), one_hot], 1)
        seed = self.fc(rows).view(rows.shape[0], self.seed_channels, *self.seed_hw)  # (rows, C0, h0, w0)
        out = self.body(seed)  # (rows, I or 1, h0 * 2^d * subpixel, w0 * 2^d * subpixel)
        out = out.reshape(b, n_inst, *out.shape[-2:])
        return out[..., : self.height, : self.width]

    def forward(self, k: torch.Tensor) -> torch.Tensor:
        """Soft masks in (0, 1): (B, n_joints) -> (B, n_instruments, height, width)."""
        return torch.sigmoid(self.logits(k))
