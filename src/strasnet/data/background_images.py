"""Background-only images for the inpainting stage, each with a random k_s to cut its holes.

Sources: the ``backgrounds/`` folder of a generated dataset (the images the generator blended
the instruments onto: the paper's semi-synthetic case), or any folder of instrument-free frames
(the paper's 6000 real backgrounds). ``augment='heavy'`` turns one image into a training set
(the paper's phantom case); its validation and test images are then fixed augmentations of the
same picture, which says how well holes are filled, not how well the net generalises.

The k_s of an item is a uniform draw in the robot's ranges plus the k_s noise model, so the
grid-expanded holes look like those the backgroundizer meets in the bottleneck training.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from strasnet.data.backgrounds.augment import Augmentation
from strasnet.data.backgrounds.files import BackgroundError, fit_to_size, list_background_images, read_rgb
from strasnet.data.format.meta import load_meta
from strasnet.data.format.schema import BACKGROUNDS_DIR, META_FILE, DatasetError
from strasnet.robot.config import Robot, robot_from_dict

AUGMENTATIONS = {"none": None, "light": Augmentation(), "heavy": Augmentation.heavy()}


def sample_ks(rng: np.random.Generator, robot: Robot) -> np.ndarray:
    """One k_s (n,): uniform k in the ranges plus N(0, sigma) of the robot's noise model."""
    lo, hi, sigma = robot.joints.lower, robot.joints.upper, robot.joints.noise_sigma
    k = lo + rng.random(len(lo)) * (hi - lo)
    return (k + rng.normal(size=len(lo)) * sigma).astype(np.float32)


class BackgroundDataset(Dataset):
    def __init__(
        self,
        files: Sequence[Path],
        robot: Robot,
        image_size: tuple[int, int],
        length: int,
        augmentation: Augmentation | None,
        seed: int | None,
    ):
        self.files, self.robot, self.image_size = list(files), robot, image_size
        self.length, self.augmentation, self.seed = length, augmentation, seed
        self._cache: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return self.length

    def _image(self, i: int) -> np.ndarray:
        if i not in self._cache:
            self._cache[i] = read_rgb(self.files[i])
        return self._cache[i]

    def __getitem__(self, idx: int) -> dict:
        # Fixed draws for evaluation sets (seed given), fresh ones for training.
        seed = (self.seed, idx) if self.seed is not None else torch.randint(2**62, ()).item()
        rng = np.random.default_rng(seed)
        i = idx % len(self.files)
        h, w = self.image_size
        img = self._image(i)
        img = self.augmentation(rng, img, h, w) if self.augmentation else fit_to_size(img, h, w)
        return {
            "image": torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1).float() / 255,
            "ks": torch.from_numpy(sample_ks(rng, self.robot)),
        }


class BackgroundsDataModule(L.LightningDataModule):
    def __init__(
        self,
        robot: dict,
        image_size: Sequence[int] = (64, 80),
        root: str | None = None,
        images: str | None = None,
        augment: str = "none",
        samples_per_epoch: int | None = None,
        val_fraction: float = 0.1,
        test_fraction: float = 0.1,
        batch_size: int = 12,
        num_workers: int = 0,
        seed: int = 0,
    ):
        super().__init__()
        if (root is None) == (images is None):
            raise ValueError("data: give exactly one of data.root (a generated dataset) or data.images (a folder)")
        if augment not in AUGMENTATIONS:
            raise ValueError(f"data.augment: expected one of {list(AUGMENTATIONS)}, got '{augment}'")
        self.robot = robot_from_dict(robot)
        if root is not None and (Path(root) / META_FILE).is_file():
            # A dataset carries its own robot: its backgrounds are drawn with that robot's holes.
            problems: list = []
            _, dataset_robot = load_meta(Path(root), problems)
            if dataset_robot is None:
                raise DatasetError(root, problems or "meta.yaml holds no robot")
            self.robot = dataset_robot
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.folder = Path(images) if images is not None else Path(root) / BACKGROUNDS_DIR
        self.augmentation = AUGMENTATIONS[augment]
        self.samples_per_epoch = samples_per_epoch
        self.val_fraction, self.test_fraction = val_fraction, test_fraction
        self.batch_size, self.num_workers, self.seed = batch_size, num_workers, seed
        self.sets: dict[str, BackgroundDataset] = {}

    def setup(self, stage: str | None = None) -> None:
        if self.sets:
            return
        try:
            files = list_background_images(self.folder)
        except BackgroundError as e:
            raise BackgroundError(f"{e} (the inpainting stage needs background-only images)") from e
        order = np.random.default_rng(self.seed).permutation(len(files))
        n_val = int(round(len(files) * self.val_fraction))
        n_test = int(round(len(files) * self.test_fraction))
        if len(files) - n_val - n_test < 1 or n_val < 1 or n_test < 1:
            if self.augmentation is None:
                raise BackgroundError(
                    f"backgrounds folder {self.folder}: {len(files)} images are too few for train/val/test; "
                    "add images or use data.augment=heavy"
                )
            split = {"train": files, "val": files, "test": files}  # one picture, augmented
        else:
            pick = lambda idx: [files[j] for j in sorted(idx)]  # noqa: E731
            split = {
                "val": pick(order[:n_val]),
                "test": pick(order[n_val : n_val + n_test]),
                "train": pick(order[n_val + n_test :]),
            }
        n_train = self.samples_per_epoch or len(split["train"])
        n_eval = lambda s: max(len(split[s]), 4 * self.batch_size if self.augmentation else 0)  # noqa: E731
        self.sets = {
            "train": BackgroundDataset(split["train"], self.robot, self.image_size, n_train, self.augmentation, None),
            "val": BackgroundDataset(split["val"], self.robot, self.image_size, n_eval("val"), self.augmentation, self.seed + 1),
            "test": BackgroundDataset(split["test"], self.robot, self.image_size, n_eval("test"), self.augmentation, self.seed + 2),
        }

    def _loader(self, split: str) -> DataLoader:
        return DataLoader(
            self.sets[split],
            batch_size=self.batch_size,
            shuffle=split == "train",
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train")

    def val_dataloader(self) -> DataLoader:
        return self._loader("val")

    def test_dataloader(self) -> DataLoader:
        return self._loader("test")
