"""Photometric augmentation of the training frames: against psi memorising the noise of k_s.

All three regressors (BSupK_s, BSupSoftK_s, ours) fit k_s's noise after a few epochs: every
training frame comes with the same k_s every epoch, so psi can learn the frame instead of the
pose. :class:`PhotometricAugment` changes what a frame looks like from epoch to epoch without
moving anything in it: brightness, contrast, saturation, hue, a Gaussian blur and Gaussian pixel
noise (torchvision.transforms.v2's functional ops, plus the noise drawn here). Every change is a
function of each pixel's own colour (plus one global mean), or a blur with a symmetric kernel, so
no instrument moves, the joints k and k_s stay true, and masks are left alone. Images stay in
[0, 1] (every op clamps, the last step too).

What is random is a function of (seed, epoch, frame id) alone (:func:`frame_generator`), not
of the loader's workers, the device, the batch order or a resumed fit: the training loader yields
``(index, epoch)`` keys (:class:`EpochKeys`, an :class:`~strasnet.data.order.EpochSampler`
whose items carry their epoch into worker processes) and :class:`AugmentedFrames` draws each
frame's changes from them. Only the train split is augmented (``StrasDataModule`` wraps its train
set alone); validation and test frames are never changed, so the label-free criteria and the
ground-truth metrics see the frames as recorded.

Every item carries ``augmented`` (bool): True for an augmented training frame. A cache keyed by
frame id (the bottleneck's x_b) must not serve an augmented frame's entry from another epoch and
switches itself off on it. For the bottleneck, the image that beta backgroundizes and the image
that L_r reconstructs are the same augmented ``batch["image"]``: phi learns to paint the
instruments of the frame as psi saw it, and the target never differs from the input in colour.

Configuration: the ``data/augment`` Hydra group (``conf/data/augment/none.yaml``, the default:
off; ``photometric.yaml``), read by :func:`build_augment`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Iterator, Mapping

import numpy as np
import torch
import torchvision.transforms.v2.functional as TF
from torch.utils.data import Dataset as TorchDataset

from strasnet.data.order import EpochSampler
from strasnet.errors import UsageError

# Mixed into every frame's seed so that augmentation draws nothing another consumer of
# (seed, epoch, frame) draws.
_DOMAIN = 0x5A7A


@dataclass(frozen=True)
class PhotometricAugment:
    """Random photometric changes of one image (3, H, W) in [0, 1], drawn from a generator.

    brightness:       gain drawn in [1 - b, 1 + b]
    contrast:         blend with the image's mean grey, factor in [1 - c, 1 + c]
    saturation:       blend with the pixel's own grey, factor in [1 - s, 1 + s]
    hue:              hue shift in [-h, h], in turns of the colour circle (torchvision's unit, <= 0.5)
    blur_sigma:       Gaussian blur of std drawn in [0.1 * blur_sigma, blur_sigma] [px of the batch
                      image, i.e. at ``data.image_size``], applied with ``blur_probability``
    blur_probability: chance that a frame is blurred
    noise:            std of Gaussian pixel noise drawn in [0, noise] per frame (in [0, 1] units)

    The defaults are those of ``conf/data/augment/photometric.yaml``; zero switches an op off.
    """

    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.02
    blur_sigma: float = 1.0
    blur_probability: float = 0.3
    noise: float = 0.02

    def __post_init__(self) -> None:
        for name in ("brightness", "contrast", "saturation"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise UsageError(f"data.augment.{name}={getattr(self, name)}: must be in [0, 1)")
        if not 0.0 <= self.hue <= 0.5:
            raise UsageError(f"data.augment.hue={self.hue}: must be in [0, 0.5] (turns of the colour circle)")
        if self.blur_sigma < 0 or self.noise < 0 or not 0.0 <= self.blur_probability <= 1.0:
            raise UsageError(
                f"data.augment: blur_sigma={self.blur_sigma} and noise={self.noise} must be >= 0, "
                f"blur_probability={self.blur_probability} in [0, 1]"
            )

    def draw(self, g: torch.Generator) -> dict[str, float]:
        """This frame's changes: the same draws, in the same order, whichever ops are off."""
        u = torch.rand(7, generator=g, dtype=torch.float64).tolist()

        def around_one(width: float, v: float) -> float:
            return 1.0 + width * (2.0 * v - 1.0)

        blur = self.blur_sigma * (0.1 + 0.9 * u[5]) if u[4] < self.blur_probability and self.blur_sigma > 0 else 0.0
        return {
            "brightness": around_one(self.brightness, u[0]),
            "contrast": around_one(self.contrast, u[1]),
            "saturation": around_one(self.saturation, u[2]),
            "hue": self.hue * (2.0 * u[3] - 1.0),
            "blur_sigma": blur,
            "noise": self.noise * u[6],
        }

    def __call__(self, image: torch.Tensor, g: torch.Generator) -> torch.Tensor:
        """``image`` (3, H, W) float in [0, 1] -> the changed image, same shape, in [0, 1]."""
        p = self.draw(g)
        out = TF.adjust_brightness(image, p["brightness"])
        out = TF.adjust_contrast(out, p["contrast"])
        out = TF.adjust_saturation(out, p["saturation"])
        if p["hue"] != 0.0:
            out = TF.adjust_hue(out, p["hue"])
        if p["blur_sigma"] > 0.0:
            radius = max(1, math.ceil(3.0 * p["blur_sigma"]))
            out = TF.gaussian_blur(out, [2 * radius + 1] * 2, [p["blur_sigma"]] * 2)  # reflected border
        if p["noise"] > 0.0:
            out = out + p["noise"] * torch.randn(out.shape, generator=g, dtype=out.dtype)
        return out.clamp_(0.0, 1.0)


def frame_generator(seed: int, epoch: int, frame: int) -> torch.Generator:
    """A generator that is a function of (seed, epoch, frame id) alone."""
    state = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, _DOMAIN, int(epoch), int(frame)]).generate_state(2, np.uint32)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


def build_augment(spec: Mapping[str, Any] | None) -> PhotometricAugment | None:
    """The ``data.augment`` block -> a :class:`PhotometricAugment`, or ``None`` when it is absent
    or ``enabled: false``. Unknown keys raise a :class:`UsageError` naming them."""
    spec = dict(spec or {})
    if not spec.pop("enabled", False):
        return None
    known = {f.name for f in fields(PhotometricAugment)}
    unknown = sorted(set(spec) - known)
    if unknown:
        raise UsageError(f"data.augment: unknown key(s) {unknown}; known: enabled, {', '.join(sorted(known))}")
    return PhotometricAugment(**{k: float(v) for k, v in spec.items()})


class EpochKeys(EpochSampler):
    """The training frames' order of :class:`EpochSampler` (or ``range(n)`` with ``shuffle=False``),
    as ``(index, epoch)`` keys: worker processes, which never see ``set_epoch``, learn the epoch of
    every item from its key."""

    def __init__(self, n: int, seed: int, shuffle: bool = True):
        super().__init__(n, seed)
        self.shuffle = bool(shuffle)

    def __iter__(self) -> Iterator[tuple[int, int]]:  # type: ignore[override]
        epoch = self.epoch
        if self.shuffle:
            for i in super().__iter__():  # advances self.epoch when exhausted
                yield i, epoch
        else:
            yield from ((i, epoch) for i in range(self.n))
            self.epoch += 1


class AugmentedFrames(TorchDataset):
    """A frame dataset whose images are augmented: ``frames[idx]`` with its image changed by
    ``augment`` under :func:`frame_generator` (seed, epoch, frame id) and ``augmented`` True.
    Keys are ``(index, epoch)`` (:class:`EpochKeys`) or a plain index (epoch 0)."""

    def __init__(self, frames: TorchDataset, augment: PhotometricAugment, seed: int):
        self.frames, self.augment, self.seed = frames, augment, int(seed)

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, Any]:
        idx, epoch = key if isinstance(key, tuple) else (key, 0)
        item = dict(self.frames[idx])
        g = frame_generator(self.seed, epoch, int(item["frame"]))
        item["image"] = self.augment(item["image"], g)
        item["augmented"] = torch.tensor(True)
        return item
