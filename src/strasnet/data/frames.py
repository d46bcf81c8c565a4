"""The frames of a dataset as torch tensors: :class:`FrameDataset` and its collate function.

Images are resized on the fly (area interpolation for images, nearest for masks, so masks stay
binary); the DataModules of ``strasnet.data.datamodule`` serve them in batches.
"""

from __future__ import annotations

from typing import Any, Sequence

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset as TorchDataset
from torch.utils.data import default_collate

from strasnet.data.format.reader import Dataset
from strasnet.data.format.schema import FrameRecord


def fit_image(array: np.ndarray, size: tuple[int, int], interpolation: int = cv2.INTER_AREA) -> np.ndarray:
    """``array`` (H0, W0, ...) resized to ``size`` = (H, W), or itself when it has that size."""
    h, w = size
    if array.shape[:2] == (h, w):
        return array
    return cv2.resize(array, (w, h), interpolation=interpolation)  # cv2 takes (width, height)


def image_batch(images: Sequence[np.ndarray], size: tuple[int, int]) -> torch.Tensor:
    """(B, 3, H, W) float32 in [0, 1] of RGB uint8 images (H0, W0, 3), each resized to ``size``
    with area interpolation: what psi sees in training (:class:`FrameDataset`) and in
    ``strasnet predict``."""
    h, w = size
    out = np.empty((len(images), h, w, 3), dtype=np.uint8)
    for i, img in enumerate(images):
        out[i] = fit_image(img, size)
    return torch.from_numpy(out).permute(0, 3, 1, 2).float().div_(255.0)


class FrameDataset(TorchDataset):
    """Frames of a dataset as tensors, resized to ``image_size`` = (H, W).

    An item: ``image`` (3, H, W) float in [0, 1]; ``ks``/``ks_norm`` (n,) float32 physical and
    normalised measured joints; ``k``/``k_norm`` (n,) ground truth (zeros when unknown) with
    ``has_k``; ``masks`` (I, H, W) float {0, 1} (zeros when unknown) with ``has_masks``;
    ``frame`` int64 id; ``day`` as in frames.csv (int or str); ``augmented`` bool, False here
    (True for a training frame changed by ``strasnet.data.augment.AugmentedFrames``).
    """

    def __init__(
        self, dataset: Dataset, records: Sequence[FrameRecord], image_size: tuple[int, int]
    ):
        self.dataset = dataset
        self.records = list(records)
        self.image_size = image_size
        self.robot = dataset.robot

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, idx: int) -> dict[str, Any]:
        rec = self.records[idx]
        n = self.robot.n_joints
        image = image_batch([self.dataset.read_image(rec)], self.image_size)[0]  # (3, H, W)
        joints = self.robot.joints
        ks = rec.ks.astype(np.float32)
        k = k_norm = np.zeros(n, np.float32)  # unknown ground truth: zeros, has_k False
        if rec.k is not None:
            k, k_norm = rec.k.astype(np.float32), joints.normalise(rec.k).astype(np.float32)
        h, w = self.image_size
        if rec.masks is not None:
            raw = self.dataset.read_masks(rec)  # (I, H0, W0) bool
            masks = np.stack(
                [fit_image(m.astype(np.uint8), self.image_size, cv2.INTER_NEAREST) for m in raw]
            ).astype(np.float32)  # (I, H, W)
        else:
            masks = np.zeros((len(self.robot.instruments), h, w), np.float32)
        return {
            "image": image,
            "ks": torch.from_numpy(ks),
            "ks_norm": torch.from_numpy(joints.normalise(rec.ks).astype(np.float32)),
            "k": torch.from_numpy(k),
            "k_norm": torch.from_numpy(k_norm),
            "has_k": torch.tensor(rec.k is not None),
            "masks": torch.from_numpy(masks),
            "has_masks": torch.tensor(rec.masks is not None),
            "frame": torch.tensor(rec.frame, dtype=torch.int64),
            "day": rec.day,
            "augmented": torch.tensor(False),
        }


def collate_frames(items: list[dict[str, Any]]) -> dict[str, Any]:
    """Default collation, except ``day`` stays a list (days may be strings)."""
    days = [it["day"] for it in items]
    batch = default_collate([{k: v for k, v in it.items() if k != "day"} for it in items])
    batch["day"] = days
    return batch
