"""Per-joint uncertainty of psi's prediction: an ensemble of model files and/or test-time
augmentation (TTA), as a standard deviation in the joints' physical units.

- **Ensemble**: several model files of the same problem (the seeds of a protocol, or the
  cross-validation folds); every member predicts the frame, the spread of their predictions is
  the std. Members must share the robot (name, joints, their ranges, camera) and the image size,
  else a one-line error names the file that differs.
- **TTA**: one model (or every member) also predicts photometric variants of the frame
  (:class:`PhotometricTTA`: brightness, contrast, gamma, saturation). Only photometric changes:
  each output pixel is a function of the same pixel of the input (and of per-image statistics),
  so no instrument moves and the true joints of every variant are the frame's. A flip, shift,
  rotation or crop would change the joints the image shows under the fixed camera (a mirrored
  instrument is another configuration, or another instrument), so the spread would mix the
  model's doubt with a change of the answer.

Both give the sample std (``ddof=1``) over the S = members x variants predictions; the mean over
them is the point estimate. Which to use: an ensemble when several model files exist (it sees
the doubt that training leaves: what the data did not pin down), TTA when there is one file
(cheaper to have, but it only sees sensitivity to appearance); ``strasnet.bench.uncertainty``
measures how well each ranks the frames by their true error.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import torch
from torch import nn

from strasnet.errors import UsageError, UserError
from strasnet.inference.model_file import load_model
from strasnet.robot.config import Robot


class MismatchedModels(UserError, ValueError):
    """Model files that cannot form one ensemble; the message names the file."""


class Member(NamedTuple):
    psi: nn.Module  # images (B, 3, H, W) in [0, 1] -> normalised joints (B, n)
    robot: Robot
    content: dict[str, Any]  # the model file's content
    path: str


def _signature(content: dict[str, Any]) -> dict[str, Any]:
    """What members must share, each with how it reads in an error message."""
    j = content["joints"]
    return {
        "image size": "x".join(str(int(v)) for v in content["image_size"]),
        "robot": str((content.get("robot") or {}).get("name")),
        "joints": ", ".join(j["names"]),
        "joint ranges": str([[float(a), float(b)] for a, b in zip(j["lower"], j["upper"])]),
        "camera": str({k: content["camera"][k] for k in sorted(content["camera"])}),
    }


def check_compatible(members: Sequence[Member]) -> None:
    """A one-line :class:`MismatchedModels` naming the first member that differs from the first."""
    ref = _signature(members[0].content)
    for m in members[1:]:
        sig = _signature(m.content)
        for what, value in sig.items():
            if value != ref[what]:
                raise MismatchedModels(f"model file {m.path}: {what} {value}, but {members[0].path} has {ref[what]}; "
                                       "an ensemble needs the same robot, joints and image size")


def load_members(models: Sequence[str | Path | Member]) -> list[Member]:
    """Model files (or members already loaded), checked to be compatible."""
    members = []
    for m in models:
        if isinstance(m, Member):
            members.append(m)
        else:
            psi, robot, content = load_model(m)
            members.append(Member(psi, robot, content, str(m)))
    if not members:
        raise UsageError("uncertainty: no model file given")
    check_compatible(members)
    return members


class PhotometricTTA:
    """Photometric variants of a batch: ``__call__(x (B, 3, H, W) in [0, 1]) -> (T, B, 3, H, W)``,
    the first the frame itself. Each variant is a fixed pointwise map (no randomness):

    - ``brightness`` f: x * f;
    - ``contrast`` f: mean + f (x - mean), mean over the frame's pixels and channels;
    - ``gamma`` g: x ** g;
    - ``saturation`` f: grey + f (x - grey), grey the pixel's luminance (Rec. 601 weights).

    Results are clamped to [0, 1].
    """

    DEFAULT = (("brightness", 0.85), ("brightness", 1.15), ("contrast", 0.8), ("contrast", 1.25),
               ("gamma", 0.8), ("gamma", 1.25), ("saturation", 0.6))
    KINDS = ("brightness", "contrast", "gamma", "saturation")

    def __init__(self, variants: Sequence[tuple[str, float]] = DEFAULT):
        bad = [kind for kind, _ in variants if kind not in self.KINDS]
        if bad:
            raise UsageError(f"TTA: unknown variant {bad[0]!r}; choose from {list(self.KINDS)}")
        self.variants = [(str(kind), float(f)) for kind, f in variants]

    def __len__(self) -> int:
        return 1 + len(self.variants)

    @staticmethod
    def apply(x: torch.Tensor, kind: str, f: float) -> torch.Tensor:
        if kind == "brightness":
            y = x * f
        elif kind == "contrast":
            mean = x.mean(dim=(1, 2, 3), keepdim=True)  # (B, 1, 1, 1)
            y = mean + f * (x - mean)
        elif kind == "gamma":
            y = x.clamp_min(0) ** f
        else:  # saturation
            w = x.new_tensor([0.299, 0.587, 0.114]).view(1, 3, 1, 1)
            grey = (x * w).sum(1, keepdim=True)  # (B, 1, H, W)
            y = grey + f * (x - grey)
        return y.clamp(0.0, 1.0)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return torch.stack([x] + [self.apply(x, kind, f) for kind, f in self.variants])  # (T, B, 3, H, W)


class Ensemble:
    """``predict(x) -> (mean, std)``, each (B, n) in the joints' physical units, over every member
    (model file) and, with ``tta``, every photometric variant of the frames.

    Args:
        models: model files (or loaded :class:`Member`); at least two unless ``tta`` is given.
        tta: a :class:`PhotometricTTA`, ``True`` for its default variants, or ``None``.
        runners: one callable per member in place of its psi (``strasnet.inference.runtime``:
            bf16, ONNX Runtime, ...); each takes and gives what psi does.
    """

    def __init__(self, models: Sequence[str | Path | Member], tta: PhotometricTTA | bool | None = None,
                 device: str | torch.device = "cpu", runners: Sequence | None = None):
        self.members = load_members(models)
        self.runners = list(runners) if runners is not None else [m.psi for m in self.members]
        if len(self.runners) != len(self.members):
            raise ValueError(f"Ensemble: {len(self.runners)} runners for {len(self.members)} members")
        self.tta = PhotometricTTA() if tta is True else (tta or None)
        if len(self.members) < 2 and self.tta is None:
            raise UsageError("uncertainty: one model file and no TTA give no spread; give two or more model files "
                             "(seeds, folds) or turn on test-time augmentation")
        self.device = torch.device(device)
        for m in self.members:
            m.psi.to(self.device)
        self.robot = self.members[0].robot
        self.image_size = tuple(int(v) for v in self.members[0].content["image_size"])

    @torch.inference_mode()
    def samples(self, x: torch.Tensor) -> torch.Tensor:
        """(M, T, B, n) normalised predictions of M members on T variants (T = 1 without TTA)."""
        if x.dim() != 4 or x.shape[1] != 3 or tuple(x.shape[-2:]) != self.image_size:
            raise ValueError(f"Ensemble: x must be (B, 3, {self.image_size[0]}, {self.image_size[1]}), got {tuple(x.shape)}")
        x = x.to(self.device, torch.float32)
        views = self.tta(x) if self.tta is not None else x[None]  # (T, B, 3, H, W)
        t, b = views.shape[:2]
        flat = views.reshape(t * b, *views.shape[2:])
        return torch.stack([run(flat).float().reshape(t, b, -1) for run in self.runners])

    def predict_norm(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, std), each (B, n) in normalised joint units."""
        s = self.samples(x)
        s = s.reshape(-1, *s.shape[2:])  # (S, B, n)
        return s.mean(0), s.std(0, correction=1)

    def predict(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, std), each (B, n) in physical units (the std scaled by each joint's range)."""
        mean, std = self.predict_norm(x)
        return self.robot.joints.denormalise(mean), self.robot.joints.scale(std)
