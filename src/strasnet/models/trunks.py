"""The trunks psi can stand on: torchvision ResNets and EfficientNet-Lite0, cut after a stage.

A trunk is the front of an ImageNet classifier kept up to a ``cut`` (ResNet ``layer1`` ...
``layer4``; EfficientNet-Lite0 ``stem``, ``block0`` ... ``block15``), under the module names of its
source package so that a pretrained state dict loads key for key. The defaults end at output
stride 8 (ResNet ``layer2``, the paper's; EfficientNet-Lite0 ``block4``). ``INPUT_STATS`` are the
image statistics each backbone's pretrained weights expect.
"""

from __future__ import annotations

from collections import OrderedDict

import torch
from torch import nn
from torchvision import models as tvm

from strasnet.errors import UserError
from strasnet.models.pretrained import (
    EFFICIENTNET_LITE_MEAN,
    EFFICIENTNET_LITE_STD,
    IMAGENET_MEAN,
    IMAGENET_STD,
    build_efficientnet_lite0,
)

RESNETS = {"resnet18": tvm.resnet18, "resnet34": tvm.resnet34, "resnet50": tvm.resnet50}
# torchvision's children of a ResNet, in order; a cut keeps the stem and every stage up to it.
STEM = ("conv1", "bn1", "relu", "maxpool")
STAGES = ("layer1", "layer2", "layer3", "layer4")
# EfficientNet-Lite0: the stem, then 16 MBConv blocks; 'blockN' is the output of block N (0-based),
# the names of the perceptual loss's EfficientNet layers. Output strides: stem 2, block0 2,
# block1-2 4, block3-4 8, block5-10 16, block11-15 32.
EFFICIENTNET_LITE0_CUTS = ("stem",) + tuple(f"block{i}" for i in range(16))

CUTS: dict[str, tuple[str, ...]] = {**{name: STAGES for name in RESNETS}, "efficientnet_lite0": EFFICIENTNET_LITE0_CUTS}
BACKBONES = tuple(CUTS)
# The default cut of each backbone: output stride 8, the end of a stage (ResNet layer2, the paper's;
# EfficientNet-Lite0 block4, the last block of its stride-8 stage).
DEFAULT_CUTS = {**{name: "layer2" for name in RESNETS}, "efficientnet_lite0": "block4"}
# Input statistics each backbone's pretrained weights expect, in [0, 1] image units.
INPUT_STATS: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    **{name: (IMAGENET_MEAN, IMAGENET_STD) for name in RESNETS},
    "efficientnet_lite0": (EFFICIENTNET_LITE_MEAN, EFFICIENTNET_LITE_STD),
}


class RegressorConfigError(UserError, ValueError):
    """A bad option of :class:`Regressor` (names the option and the accepted values)."""


class EfficientNetLiteTrunk(nn.Module):
    """EfficientNet-Lite0's stem and its MBConv blocks up to a cut, under the package's names.

    The modules are those of ``efficientnet_lite_pytorch`` (TensorFlow "SAME" padding computed
    per input, so any H, W works with the padding the weights were trained with) and keep its
    state-dict names (``_conv_stem``, ``_bn0``, ``_blocks.N.*``), so the packaged ImageNet file
    loads key for key. Two deliberate differences from the package's ``extract_features``:
    no drop-connect (stochastic depth; the cut network is shallow and a regressor's training
    should be deterministic given the batch), and batch-norm momentum 0.1 (PyTorch's, as in the
    ResNet trunks and the heads) instead of TensorFlow's 0.01, so the running statistics follow
    the surgical images within tens of steps rather than hundreds; eps stays 1e-3, part of what
    the weights were trained with.
    """

    def __init__(self, cut: str = "block4") -> None:
        super().__init__()
        if cut not in EFFICIENTNET_LITE0_CUTS:
            raise RegressorConfigError(
                f"Regressor: cut={cut!r} for backbone 'efficientnet_lite0'; choose one of "
                f"'stem', 'block0' ... 'block15'"
            )
        full = build_efficientnet_lite0(weights=None)  # architecture only; weights load below
        n_blocks = EFFICIENTNET_LITE0_CUTS.index(cut)  # 'stem' -> 0 blocks, 'blockN' -> N + 1
        self._conv_stem, self._bn0 = full._conv_stem, full._bn0
        self._stem_act = nn.ReLU6()
        self._blocks = nn.ModuleList(list(full._blocks)[:n_blocks])  # head and classifier dropped
        for m in self.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.momentum = 0.1

    @property
    def out_channels(self) -> int:
        return self._blocks[-1]._bn2.num_features if len(self._blocks) else self._bn0.num_features

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self._stem_act(self._bn0(self._conv_stem(x)))  # (B, 32, H/2, W/2)
        for block in self._blocks:
            x = block(x)  # no drop-connect rate: deterministic
        return x  # (B, C, H/s, W/s); s = 8, C = 40 for cut block4


def build_trunk(backbone: str = "resnet50", cut: str | None = None) -> nn.Module:
    """The trunk of ``backbone`` up to ``cut`` (``None``: the backbone's default cut).

    ResNets: an ``nn.Sequential`` of torchvision's stem and stages under torchvision's module
    names (``conv1``, ``layer1.0.conv1`` ...), so a torchvision state dict loads key for key, with
    no renaming to get wrong. EfficientNet-Lite0: :class:`EfficientNetLiteTrunk`, likewise under
    the names of its package.
    """
    if backbone not in CUTS:
        raise RegressorConfigError(f"Regressor: backbone={backbone!r}; choose one of {list(BACKBONES)}")
    cut = DEFAULT_CUTS[backbone] if cut is None else cut
    if backbone == "efficientnet_lite0":
        return EfficientNetLiteTrunk(cut)
    if cut not in STAGES:
        raise RegressorConfigError(f"Regressor: cut={cut!r} for backbone {backbone!r}; choose one of {list(STAGES)}")
    full = RESNETS[backbone](weights=None)
    keep = STEM + STAGES[: STAGES.index(cut) + 1]
    return nn.Sequential(OrderedDict((name, getattr(full, name)) for name in keep))


def trunk_channels(trunk: nn.Module) -> int:
    """Channels of the trunk's output: those of its last stage's (or block's) last batch norm."""
    if isinstance(trunk, EfficientNetLiteTrunk):
        return trunk.out_channels
    last_block = list(trunk.children())[-1][-1]
    bn = last_block.bn3 if hasattr(last_block, "bn3") else last_block.bn2  # Bottleneck | BasicBlock
    return bn.num_features
