"""Frames -> joints in physical units, their spread and the fit score: the model side of `predict`.

:class:`Predictor` holds one or more model files (an ensemble: seeds or cross-validation folds of
one method, checked to share robot, joints and image size), each run through the fastest measured
path of :mod:`strasnet.inference.runtime` (``backend``), optional photometric test-time
augmentation and, when the first model file carries the decoder, the fit score. For a batch of
frames already at the model's size it gives:

- ``k`` (B, n): the mean over members (and augmentations) in the robot's units;
- ``std`` (B, n): their standard deviation, or None with one member and no augmentation;
- ``fit`` (B,): the reconstruction loss of each frame under its predicted joints, or None.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from strasnet.inference.fit_score import FitScorer
from strasnet.inference.model_file import load_model
from strasnet.inference.runtime import make_runner
from strasnet.inference.uncertainty import check_compatible, photometric_views
from strasnet.robot.config import Robot


class Predictor:
    """Normalised images (B, 3, H, W) in [0, 1] at ``image_size`` -> physical joints."""

    def __init__(self, models: list[str | Path], backend: str = "auto", tta: int = 0, fit_score: str = "auto",
                 seed: int = 0, onnx: str | Path | None = None):
        if not models:
            raise ValueError("Predictor: no model file")
        loaded = [load_model(m) for m in models]
        check_compatible([(Path(m), content) for m, (_, _, content) in zip(models, loaded)])
        psi, robot, content = loaded[0]
        self.content: dict[str, Any] = content
        self.robot: Robot = robot
        self.image_size: tuple[int, int] = tuple(int(v) for v in content["image_size"])  # (H, W)
        j = content["joints"]
        self.lower = torch.tensor(j["lower"], dtype=torch.float32)
        self.span = torch.tensor(j["upper"], dtype=torch.float32) - self.lower
        self.runners = [make_runner(p, self.image_size, backend=backend, onnx_path=onnx if i == 0 else None)
                        for i, (p, _, _) in enumerate(loaded)]
        self.tta = int(tta)
        if self.tta < 0:
            raise ValueError(f"tta must be >= 0, got {tta}")
        self.generator = torch.Generator().manual_seed(seed)
        self.scorer = self._scorer(fit_score, Path(models[0]))
        self.models = [str(m) for m in models]

    def _scorer(self, fit_score: str, path: Path) -> FitScorer | None:
        if fit_score not in ("auto", "on", "off"):
            raise ValueError(f"fit_score must be auto, on or off, got {fit_score!r}")
        has = "decoder" in self.content
        if fit_score == "on" and not has:
            from strasnet.errors import UserError

            raise UserError(f"{path}: the model file carries no decoder for the fit score "
                            "(export it with `strasnet export CKPT OUT.pt --with-decoder`)")
        return FitScorer.from_model(self.content) if has and fit_score != "off" else None

    @property
    def backend(self) -> str:
        return self.runners[0].name

    def uncertainty(self) -> str:
        """How ``std`` is made, in words."""
        parts = []
        if len(self.runners) > 1:
            parts.append(f"ensemble of {len(self.runners)} model files")
        if self.tta:
            parts.append(f"{self.tta} photometric test-time augmentations")
        return " x ".join(parts) if parts else "none (one model file, no augmentation): std left empty"

    def physical(self, k_norm: torch.Tensor) -> torch.Tensor:
        return self.lower + k_norm.float() * self.span

    def joints(self, x: torch.Tensor) -> tuple[np.ndarray, np.ndarray | None, torch.Tensor]:
        """(mean k (B, n), std (B, n) or None, mean normalised k (B, n)) of images (B, 3, H, W)."""
        views = [x] + (photometric_views(x, self.tta, self.generator) if self.tta else [])
        outs = torch.stack([run(v) for run in self.runners for v in views])  # (M, B, n) normalised
        mean_norm = outs.mean(0)
        k = self.physical(mean_norm)
        std = (outs.std(0, correction=0) * self.span) if outs.shape[0] > 1 else None
        return k.numpy(), (std.numpy() if std is not None else None), mean_norm

    def fit(self, x: torch.Tensor, k_norm: torch.Tensor) -> np.ndarray | None:
        """(B,) fit score of each frame, or None without a decoder."""
        if self.scorer is None:
            return None
        return self.scorer.score(x, k_norm).float().numpy()
