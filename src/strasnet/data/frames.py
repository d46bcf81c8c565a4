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


class FrameDataset(TorchDataset):
    """Frames of a dataset as tensors, resized to ``image_size`` = (H, W).

    An item: ``image`` (3, H, W) float in [0, 1]; ``ks``/``ks_norm`` (n,) float32 physical and
    normalised measured joints; ``k``/``k_norm`` (n,) ground truth (zeros when unknown) with
    ``has_k``; ``masks`` (I, H, W) float {0, 1} (zeros when unknown) with ``has_masks``;
    ``frame`` int64 id; ``day`` as in frames.csv (int or str).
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

    def _resize(self, array: np.ndarray, interpolation: int) -> np.ndarray:
        h, w = self.image_size
        if array.shape[:2] == (h, w):
            return array
        return cv2.resize(array, (w, h), interpolation=interpolation)  # cv2 takes (width, height)

    def __getitem__(self, idx: int) -> dict[str, Any]:
        rec = self.records[idx]
        n = self.robot.n_joints
        img = self._resize(self.dataset.read_image(rec), cv2.INTER_AREA)  # (H, W, 3) uint8
        image = torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1).float() / 255.0
        joints = self.robot.joints
        ks = rec.ks.astype(np.float32)
        k = k_norm = np.zeros(n, np.float32)  # unknown ground truth: zeros, has_k False
        if rec.k is not None:
            k, k_norm = rec.k.astype(np.float32), joints.normalise(rec.k).astype(np.float32)
        h, w = self.image_size
        if rec.masks is not None:
            raw = self.dataset.read_masks(rec)  # (I, H0, W0) bool
            masks = np.stack(
                [self._resize(m.astype(np.uint8), cv2.INTER_NEAREST) for m in raw]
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
        }


def collate_frames(items: list[dict[str, Any]]) -> dict[str, Any]:
    """Default collation, except ``day`` stays a list (days may be strings)."""
    days = [it["day"] for it in items]
    batch = default_collate([{k: v for k, v in it.items() if k != "day"} for it in items])
    batch["day"] = days
    return batch
