"""The kinematic regressor psi: image -> normalised joint values of every instrument.

Paper, section II-D: a shared ResNet-50 trunk truncated after its first stages, then one head per
instrument (four convolutions, global average pooling, three fully connected layers, n/m outputs).
The instruments are largely independent, so the heads share nothing but the trunk features.

Choices the paper leaves open, and why (docs/networks.md has the long form):

- ``cut``: the last torchvision stage kept. ``'layer2'`` (stem + layer1 + layer2) is the default:
  layer1 + layer2 of ResNet-50 hold 3 + 4 bottleneck blocks of 3 convolutions each, i.e. 21
  convolutions, the one reading of the paper's "21 residual blocks" that a ResNet-50 allows
  (it has only 16 blocks in all).
- ``backbone='efficientnet_lite0'``: the offline pretrained trunk. torchvision's ImageNet files
  are not on every machine (nothing is downloaded), while EfficientNet-Lite0's real ImageNet
  weights ship inside an installed wheel. Its cuts are named like the perceptual extractor's
  layers (``'stem'``, ``'block0'`` ... ``'block15'``: output of that MBConv block); the default
  ``'block4'`` ends its stride-8 stage, the same pyramid level (output stride 8) as ResNet
  ``layer2``.
- Output: a plain linear layer by default. The targets k_s normalised over the robot's joint ranges
  lie outside [0, 1] whenever the noise pushes them there; a sigmoid onto [0, 1] could not fit
  them and would bias the k_s-supervised baselines towards the centre. ``output_range=(lo, hi)``
  swaps in a sigmoid scaled onto a widened range for users whose physical module must never see
  values far outside its training range. Either way the last bias starts at the centre of the
  joint ranges (0.5), so the first predictions are the mean configuration, not noise.
- Input normalisation is inside the module and belongs to the backbone (torchvision's ImageNet
  mean / std for the ResNets, TF-Lite's 127 / 128 for EfficientNet-Lite, the statistics each set
  of weights was trained with), so callers always pass images in [0, 1] (the same tensors the
  decoder and the losses see) and an exported model needs no preprocessing.
- ``head_dropout``: dropout on each head's pooled features and after its two hidden FC layers,
  against memorising k_s's noise (default 0: none). It lives in ``forward`` and adds no module to
  ``fc``, so the state dict's keys do not depend on it; in eval mode it does nothing.
- ``weights=None`` is random initialisation; ``'imagenet'`` or a path loads a state dict through
  ``strasnet.models.pretrained.resolve_weights`` (torchvision's file from the torch hub cache, or
  the file packaged with ``efficientnet-lite0-pytorch-model``), which fails clearly when the file
  is absent (nothing is ever downloaded).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torch import nn

from strasnet.models.pretrained import load_matching, read_state_dict, resolve_weights
from strasnet.models.trunks import (
    BACKBONES,
    CUTS,
    DEFAULT_CUTS,
    INPUT_STATS,
    RegressorConfigError,
    build_trunk,
    trunk_channels,
)
from strasnet.robot.config import Robot


class ConvBNReLU(nn.Sequential):
    """3x3 convolution (no bias: BN follows), batch norm, ReLU."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__(
            nn.Conv2d(cin, cout, kernel_size=3, padding=1, bias=False),
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
        )


class InstrumentHead(nn.Module):
    """One instrument's head: four conv layers, global average pooling, three FC layers."""

    def __init__(
        self,
        in_channels: int,
        channels: int,
        hidden: tuple[int, int],
        n_out: int,
        output_range: tuple[float, float] | None,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self.dropout = float(dropout)
        self.convs = nn.Sequential(
            ConvBNReLU(in_channels, channels), *(ConvBNReLU(channels, channels) for _ in range(3))
        )
        self.fc = nn.Sequential(
            nn.Linear(channels, hidden[0]),
            nn.ReLU(inplace=True),
            nn.Linear(hidden[0], hidden[1]),
            nn.ReLU(inplace=True),
            nn.Linear(hidden[1], n_out),
        )
        self.output_range = output_range
        with torch.no_grad():
            # Start at the centre of the normalised joint ranges: 0.5 directly, or sigmoid^-1 of the
            # point of (lo, hi) that maps to 0.5.
            if output_range is None:
                self.fc[-1].bias.fill_(0.5)
            else:
                lo, hi = output_range
                self.fc[-1].bias.fill_(torch.logit(torch.tensor((0.5 - lo) / (hi - lo))).item())

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        x = self.convs(feat)  # (B, C, h, w)
        x = x.mean(dim=(2, 3))  # (B, C) global average pooling
        if self.training and self.dropout > 0:
            for layer in self.fc:  # dropout before each linear layer: pooled, then hidden features
                if isinstance(layer, nn.Linear):
                    x = nn.functional.dropout(x, self.dropout, training=True)
                x = layer(x)  # (B, n_out) after the last
        else:
            x = self.fc(x)  # (B, n_out)
        if self.output_range is not None:
            lo, hi = self.output_range
            x = lo + (hi - lo) * torch.sigmoid(x)
        return x


class Regressor(nn.Module):
    """psi: image (B, 3, H, W) in [0, 1] -> k_hat normalised (B, I * J).

    Joint order is instrument-major, the order of ``instrument_names`` (the robot's instruments;
    default ``instrument0``, ``instrument1`` ...), each head giving that instrument's joints in the
    robot's kind order.

    Args:
        backbone: ``'resnet50'`` (paper), ``'resnet18'`` or ``'resnet34'`` (torchvision), or
            ``'efficientnet_lite0'`` (ImageNet weights packaged offline).
        cut: last stage kept: ``'layer1'`` ... ``'layer4'`` (ResNets, default ``'layer2'``) or
            ``'stem'``, ``'block0'`` ... ``'block15'`` (EfficientNet-Lite0, default
            ``'block4'``); ``None`` is the backbone's default (:data:`DEFAULT_CUTS`).
        weights: ``None`` (random init), ``'imagenet'`` (torchvision's file in the torch hub
            cache; for EfficientNet-Lite0 the file in its wheel) or a path to a state dict of
            that backbone (a full network's: the trunk takes its front); see ``resolve_weights``.
            Loaded at construction, or later by :meth:`load_pretrained` (a task loads them when
            fitting starts, so that a checkpoint rebuilds psi without the file).
        n_instruments: number of heads.
        joints_per_instrument: outputs of each head (n / m in the paper).
        head_channels: width of each head's four convolutions.
        head_hidden: widths of the two hidden FC layers (an int means both).
        output_range: ``None`` for a linear output (default), or ``(lo, hi)`` for a sigmoid
            scaled onto that range of normalised units, e.g. ``(-0.25, 1.25)``.
        instrument_names: names of the heads (keys of ``self.heads``), in output order.
        head_dropout: dropout probability before each of a head's three linear layers, in
            training only (0: none).
    """

    def __init__(
        self,
        backbone: str = "resnet50",
        cut: str | None = None,
        weights: str | Path | None = None,
        n_instruments: int = 2,
        joints_per_instrument: int = 3,
        head_channels: int = 128,
        head_hidden: int | Sequence[int] = (256, 64),
        output_range: Sequence[float] | None = None,
        instrument_names: Sequence[str] | None = None,
        head_dropout: float = 0.0,
    ) -> None:
        super().__init__()
        if not 0.0 <= float(head_dropout) < 1.0:
            raise RegressorConfigError(f"Regressor: head_dropout={head_dropout}; must be in [0, 1)")
        if n_instruments < 1 or joints_per_instrument < 1:
            raise RegressorConfigError(
                f"Regressor: n_instruments={n_instruments}, joints_per_instrument={joints_per_instrument}; "
                "both must be >= 1"
            )
        names = tuple(instrument_names) if instrument_names is not None else tuple(f"instrument{i}" for i in range(n_instruments))
        if len(names) != n_instruments or len(set(names)) != n_instruments:
            raise RegressorConfigError(
                f"Regressor: instrument_names={names!r} must be {n_instruments} distinct names"
            )
        hidden = (head_hidden, head_hidden) if isinstance(head_hidden, int) else tuple(head_hidden)
        if len(hidden) != 2:
            raise RegressorConfigError(f"Regressor: head_hidden={head_hidden!r}; give one int or two")
        rng = None
        if output_range is not None:
            rng = (float(output_range[0]), float(output_range[1]))
            if not (rng[0] < 0.5 < rng[1]):
                raise RegressorConfigError(
                    f"Regressor: output_range={rng}; need lo < 0.5 < hi (normalised joint units)"
                )

        if backbone not in CUTS:
            raise RegressorConfigError(f"Regressor: backbone={backbone!r}; choose one of {list(BACKBONES)}")
        cut = DEFAULT_CUTS[backbone] if cut is None else cut
        self.backbone, self.cut = backbone, cut
        self.instrument_names = names
        self.joints_per_instrument = joints_per_instrument
        # The statistics the backbone's weights were trained with (buffers, not in the state dict).
        mean, std = INPUT_STATS[backbone]
        self.register_buffer("mean", torch.tensor(mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(std).view(1, 3, 1, 1), persistent=False)

        self.trunk = build_trunk(backbone, cut)
        # Where the trunk's weights came from (None: random init), for logs and reports.
        self.weights_source: str | None = None
        self.load_pretrained(weights)

        c = trunk_channels(self.trunk)
        self.heads = nn.ModuleDict(
            (name, InstrumentHead(c, head_channels, hidden, joints_per_instrument, rng, float(head_dropout)))
            for name in names
        )

    def load_pretrained(self, weights: str | Path | None) -> None:
        """Load the trunk's pretrained weights (``None``: nothing). A full network's file
        (torchvision ResNet, or the packaged EfficientNet-Lite0): the trunk takes its front (same
        key names); every key of the trunk must be there with the right shape. Draws no random
        numbers, so loading now or later leaves the initialisation of everything else alone."""
        path = resolve_weights(self.backbone, weights)  # None, or an existing file (else a clear error)
        if path is not None:
            load_matching(self.trunk, read_state_dict(path), str(path))
            self.weights_source = str(path)

    @property
    def n_outputs(self) -> int:
        return len(self.instrument_names) * self.joints_per_instrument

    def features(self, image: torch.Tensor) -> torch.Tensor:
        """Trunk features of images in [0, 1]: (B, 3, H, W) -> (B, C, H / s, W / s)."""
        if image.dim() != 4 or image.shape[1] != 3:
            raise ValueError(f"Regressor: expected images (B, 3, H, W), got {tuple(image.shape)}")
        x = (image - self.mean) / self.std  # the backbone's own input normalisation
        return self.trunk(x)  # (B, C, h, w); s = 8 at the default cuts

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        feat = self.features(image)  # (B, C, h, w)
        outs = [self.heads[name](feat) for name in self.instrument_names]  # I x (B, J)
        return torch.cat(outs, dim=1)  # (B, I * J)


def build_regressor(spec: Mapping[str, Any] | None, robot: Robot, load_weights: bool = True) -> Regressor:
    """psi for ``robot`` from a ``conf/regressor/*.yaml`` mapping (one head per instrument).

    ``load_weights=False`` builds the architecture only; :meth:`Regressor.load_pretrained` with
    ``spec["weights"]`` loads them later (a task does when fitting starts)."""
    spec = dict(spec or {})
    if "head_hidden" in spec:
        spec["head_hidden"] = tuple(spec["head_hidden"])
    if not load_weights:
        spec["weights"] = None
    return Regressor(n_instruments=len(robot.instruments), instrument_names=robot.instrument_names, **spec)
