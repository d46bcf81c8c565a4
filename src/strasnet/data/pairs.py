"""Pairs (k, m) for the physical module rho: kinematics drawn in the robot's ranges, masks rendered.

The validation and test pairs are fixed by the seed. Training pairs are drawn afresh every
epoch when the analytic renderer makes the masks (batched, on the training device, in
``on_after_batch_transfer``); with the reference (VTK) renderer, or with ``fresh=False``, a fixed
pool of ``train_size`` pairs is rendered once and cached on disk under ``cache_dir`` when one is
given. At 128 x 160 on two CPU threads rendering a batch of fresh pairs costs more than the
sub-pixel rho's step itself, so a pool rendered once buys two to three times the steps in the same
time (docs/networks.md, "The learned rho").
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Sequence

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, IterableDataset, get_worker_info

from strasnet.render.soft import SoftRenderer
from strasnet.robot.config import Robot, robot_from_dict

log = logging.getLogger("strasnet")
RENDERERS = ("analytic", "reference")


def sample_uniform(rng: np.random.Generator, robot: Robot, n: int) -> np.ndarray:
    """n joint vectors (n, joints) uniform in the robot's ranges, float32."""
    lo, hi = robot.joints.lower, robot.joints.upper
    return (lo + rng.random((n, len(lo))) * (hi - lo)).astype(np.float32)


def render_reference_masks(robot: Robot, image_size: Sequence[int], k: np.ndarray) -> np.ndarray:
    """Masks (N, I, H, W) uint8 {0, 1} of the VTK reference renderer."""
    # Local: VTK needs an OpenGL library, and the analytic pairs (the default) never load it.
    from strasnet.render.reference import ReferenceRenderer

    renderer = ReferenceRenderer(robot, int(image_size[0]), int(image_size[1]))
    try:
        return np.stack([renderer.render(ki).masks for ki in k]).astype(np.uint8)
    finally:
        close = getattr(renderer, "close", None)
        if close is not None:
            close()


class PairsDataset(Dataset):
    """Fixed pairs: k (N, n) physical, masks (N, I, H, W) uint8 or None (rendered later)."""

    def __init__(self, robot: Robot, k: np.ndarray, masks: np.ndarray | None):
        self.k = torch.from_numpy(k)
        self.k_norm = torch.from_numpy(robot.joints.normalise(k).astype(np.float32))
        self.masks = None if masks is None else torch.from_numpy(masks)

    def __len__(self) -> int:
        return len(self.k)

    def __getitem__(self, i: int) -> dict:
        item = {"k": self.k[i], "k_norm": self.k_norm[i]}
        if self.masks is not None:
            item["masks"] = self.masks[i].float()
        return item


class FreshKinematics(IterableDataset):
    """``n`` new uniform draws per epoch, from torch's global generator (seeded by Lightning's
    ``seed_everything``, and different in every epoch and worker)."""

    def __init__(self, robot: Robot, n: int):
        self.lower = torch.as_tensor(robot.joints.lower, dtype=torch.float32)
        self.span = torch.as_tensor(robot.joints.span, dtype=torch.float32)
        self.n = n

    def __iter__(self):
        info = get_worker_info()
        n = self.n if info is None else len(range(info.id, self.n, info.num_workers))
        u = torch.rand(n, len(self.lower))
        for row in u:
            yield {"k": self.lower + row * self.span, "k_norm": row}

    def __len__(self) -> int:
        return self.n


class KinematicPairsDataModule(L.LightningDataModule):
    def __init__(
        self,
        robot: dict,
        image_size: Sequence[int] = (64, 80),
        renderer: str = "analytic",
        train_size: int = 4096,
        val_size: int = 256,
        test_size: int = 512,
        batch_size: int = 64,
        num_workers: int = 0,
        seed: int = 0,
        cache_dir: str | None = None,
        fresh: bool = True,
    ):
        super().__init__()
        if renderer not in RENDERERS:
            raise ValueError(f"data.renderer: expected one of {RENDERERS}, got '{renderer}'")
        self.robot_cfg = robot
        self.robot = robot_from_dict(robot)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.renderer_kind = renderer
        self.train_size, self.val_size, self.test_size = train_size, val_size, test_size
        self.batch_size, self.num_workers, self.seed = batch_size, num_workers, seed
        self.cache_dir = Path(cache_dir) if cache_dir else None
        self.fresh = bool(fresh) and renderer == "analytic"  # the reference renderer always uses a pool
        self.soft = SoftRenderer(self.robot, *self.image_size)
        self.train_set = self.val_set = self.test_set = None

    # -- data ----------------------------------------------------------------------------
    def _cache_path(self, split: str, n: int, seed: int) -> Path | None:
        if self.cache_dir is None:
            return None
        key = json.dumps([self.robot_cfg, self.image_size, self.renderer_kind, split, n, seed], sort_keys=True)
        digest = hashlib.sha1(key.encode()).hexdigest()[:16]
        return self.cache_dir / f"pairs-{split}-{digest}.npz"

    def _fixed(self, split: str, n: int, seed: int) -> PairsDataset:
        path = self._cache_path(split, n, seed)
        if path is not None and path.exists():
            with np.load(path) as z:
                return PairsDataset(self.robot, z["k"], z["masks"])
        k = sample_uniform(np.random.default_rng(seed), self.robot, n)
        if self.renderer_kind == "reference":
            masks = render_reference_masks(self.robot, self.image_size, k)
        else:
            with torch.no_grad():
                masks = torch.cat(
                    [self.soft.hard(torch.from_numpy(c)) for c in np.array_split(k, max(1, n // 64))]
                ).to(torch.uint8).numpy()
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp.npz")
            np.savez_compressed(tmp, k=k, masks=masks)
            tmp.replace(path)
        return PairsDataset(self.robot, k, masks)

    def setup(self, stage: str | None = None) -> None:
        if self.val_set is None:
            # Distinct streams for the three splits; the test pairs never depend on the training.
            self.val_set = self._fixed("val", self.val_size, self.seed + 1)
            self.test_set = self._fixed("test", self.test_size, self.seed + 2)
            if self.fresh:
                self.train_set = FreshKinematics(self.robot, self.train_size)
            else:
                self.train_set = self._fixed("train", self.train_size, self.seed + 3)

    def _loader(self, ds, shuffle: bool) -> DataLoader:
        return DataLoader(
            ds,
            batch_size=self.batch_size,
            shuffle=shuffle and not isinstance(ds, IterableDataset),
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_set, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_set, shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader(self.test_set, shuffle=False)

    @torch.no_grad()
    def on_after_batch_transfer(self, batch: dict, dataloader_idx: int) -> dict:
        if "masks" not in batch:  # fresh analytic pairs: render on the batch's device
            self.soft.to(batch["k"].device)
            batch["masks"] = self.soft.hard(batch["k"]).float()
        return batch
