"""Frames -> joints in physical units, their spread and the fit score: the model side of `predict`.

:class:`Predictor` holds one or more model files (an ensemble: seeds or cross-validation folds of
one method, checked to share robot, joints and image size by
:func:`strasnet.inference.uncertainty.load_members`), each run through the path of
:mod:`strasnet.inference.runtime` chosen by ``backend``, optional photometric test-time
augmentation (:class:`~strasnet.inference.uncertainty.PhotometricTTA`) and, when the first model
file carries the decoder, the fit score (:class:`~strasnet.inference.fit_score.FitScorer`).
With ``backend="auto"`` each member runs on the fastest path its own model file allows: a lossy one
(bf16, the int8 ONNX the file carries) only where the file's accuracy check
(:mod:`strasnet.inference.acceptance`) passed it. For a batch of frames already at the model's
size it gives:

- ``k`` (B, n): the mean over members (and augmentations) in the robot's units;
- ``std`` (B, n): their sample standard deviation, or None with one member and no augmentation;
- ``fit`` (B,): the reconstruction loss of each frame under its predicted joints, or None
  (run by ``fit_backend``: float32, float32-cl, onnx, bf16 or auto, :mod:`strasnet.inference.fit_score`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from strasnet.errors import UsageError, UserError
from strasnet.inference.acceptance import accepted_backends
from strasnet.inference.fit_score import PROBE_BATCH, FitScorer
from strasnet.inference.runtime import make_runner
from strasnet.inference.uncertainty import Ensemble, load_members

FIT_SCORE = ("auto", "on", "off")


class Predictor:
    """Images (B, 3, H, W) in [0, 1] at ``image_size`` -> physical joints, std, fit score."""

    def __init__(self, models: list[str | Path], backend: str = "auto", tta: bool = False, fit_score: str = "auto",
                 onnx: str | Path | None = None, batch: int = 1, fit_backend: str = "float32"):
        members = load_members(models)
        first = members[0]
        self.content: dict[str, Any] = first.content
        self.robot = first.robot
        self.image_size: tuple[int, int] = tuple(int(v) for v in self.content["image_size"])  # (H, W)
        # ``auto`` measures its candidates at the batch size the loop will use, and takes a lossy one
        # (bf16, int8) only where the member's own model file says its accuracy check passed it
        self.runners = [make_runner(m.psi, self.image_size, backend=backend, onnx_path=onnx if i == 0 else None,
                                    probe_batch=batch, accepted=accepted_backends(m.content) if
                                    "backend_check" in m.content else None, int8_onnx=m.content.get("int8_onnx"))
                        for i, m in enumerate(members)]
        self.ensemble = Ensemble(members, tta=bool(tta) or None, runners=self.runners) if len(members) > 1 or tta else None
        self.scorer = self._scorer(fit_score, first.path, fit_backend, batch)
        self.models = [m.path for m in members]

    def _scorer(self, fit_score: str, path: str, backend: str, batch: int) -> FitScorer | None:
        if fit_score not in FIT_SCORE:
            raise UsageError(f"fit_score must be one of {', '.join(FIT_SCORE)}, got {fit_score!r}")
        has = "decoder" in self.content
        if fit_score == "on" and not has:
            raise UserError(f"{path}: the model file carries no decoder for the fit score "
                            "(export it with `strasnet export CKPT OUT.pt --with-decoder`)")
        if not has or fit_score == "off":
            return None
        return FitScorer.from_model(self.content, where=path, backend=backend, probe_batch=min(batch, PROBE_BATCH))

    @property
    def backend(self) -> str:
        return self.runners[0].name

    @property
    def has_std(self) -> bool:
        return self.ensemble is not None

    def uncertainty(self) -> str:
        """How ``std`` is made, in words."""
        if self.ensemble is None:
            return "none (one model file, no augmentation): the std columns are empty"
        parts = [f"ensemble of {len(self.runners)} model files"] if len(self.runners) > 1 else []
        if self.ensemble.tta is not None:
            parts.append(f"{len(self.ensemble.tta)} photometric views per frame (test-time augmentation)")
        return "sample std over " + " x ".join(parts)

    @torch.inference_mode()
    def joints(self, x: torch.Tensor) -> tuple[np.ndarray, np.ndarray | None, torch.Tensor]:
        """(k (B, n), std (B, n) or None, normalised k (B, n)) of images (B, 3, H, W)."""
        if self.ensemble is None:
            k_norm = self.runners[0](x).float()
            return self.robot.joints.denormalise(k_norm).numpy(), None, k_norm
        k_norm, std = self.ensemble.predict_norm(x)
        return self.robot.joints.denormalise(k_norm).numpy(), self.robot.joints.scale(std).numpy(), k_norm

    @torch.inference_mode()
    def fit(self, x: torch.Tensor, k_norm: torch.Tensor, ks: torch.Tensor | None = None) -> np.ndarray | None:
        """(B,) fit score of each frame (:meth:`FitScorer.relative`), or None without a decoder."""
        if self.scorer is None:
            return None
        return self.scorer.relative(x, k_norm, ks).float().numpy()
