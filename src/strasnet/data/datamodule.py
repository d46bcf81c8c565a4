"""LightningDataModules over a dataset folder: semi-synthetic, phantom and in-vivo.

Every module validates the whole dataset in ``setup`` before anything else, so a broken
conversion fails with the full list of problems instead of a crash hours into training. Batches
are dicts (see :class:`strasnet.data.frames.FrameDataset`); images are resized on the fly to
``image_size`` (area interpolation for images, nearest for masks, so masks stay binary), and
``.camera`` is the robot's camera for that size.

Splits: ``train`` / ``val`` / ``test`` come from frames.csv. ``val_fraction`` moves a seeded
fraction of the train frames to validation (for datasets without a val split). ``fold=<day>``
holds one day out (leave-one-day-out cross-validation): train and val use the other days'
train and val frames, test uses the held-out day's frames that have masks.

``augment`` (the ``data.augment`` block, ``conf/data/augment/``): photometric augmentation of the
train split only, a function of (seed, epoch, frame); validation, test and predict frames are
never changed (:mod:`strasnet.data.augment`). Every batch has ``augmented`` (bool per frame).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import lightning as L
import numpy as np
from torch.utils.data import DataLoader

from strasnet.data.augment import AugmentedFrames, EpochKeys, build_augment
from strasnet.data.format.meta import load_meta
from strasnet.data.format.reader import Dataset, read_dataset
from strasnet.data.format.schema import DatasetError, FrameRecord, Problem
from strasnet.data.frames import FrameDataset, collate_frames
from strasnet.data.order import EpochSampler
from strasnet.data.validate import KIND_REQUIREMENTS, validate_dataset
from strasnet.robot.config import Camera, Robot

__all__ = [
    "FrameDataset",
    "InVivoDataModule",
    "PhantomDataModule",
    "SemiSyntheticDataModule",
    "StrasDataModule",
    "collate_frames",
]


def _size(value) -> tuple[int, int] | None:
    if value is None:
        return None
    h, w = (int(v) for v in value)
    if h <= 0 or w <= 0:
        raise ValueError(f"image_size {list(value)} must be [height, width] > 0")
    return h, w


class StrasDataModule(L.LightningDataModule):
    """A dataset folder as train / val / test / predict dataloaders (see the module docstring).

    Subclasses name their dataset ``kind``; what that kind must hold (``require_k``,
    ``require_masks``, ``cv_days``) is :data:`strasnet.data.validate.KIND_REQUIREMENTS`, the
    same table ``strasnet check-data --kind`` uses, and ``setup`` refuses a dataset without it.
    """

    kind: str | None = None

    def __init__(
        self,
        root: str | Path,
        batch_size: int = 8,
        num_workers: int = 0,
        image_size: Sequence[int] | None = None,
        fold: int | str | None = None,
        pin_memory: bool = False,
        seed: int = 0,
        val_fraction: float = 0.0,
        check_images: bool = True,
        shuffle: bool = True,
        drop_last: bool = False,
        augment: dict | None = None,
    ):
        super().__init__()
        if not 0.0 <= float(val_fraction) < 1.0:
            raise ValueError(f"val_fraction {val_fraction} must be in [0, 1)")
        if int(batch_size) < 1:
            raise ValueError(f"batch_size {batch_size} must be >= 1")
        self.root = Path(root)
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self._image_size = _size(image_size)
        self.fold = fold
        self.pin_memory = bool(pin_memory)
        self.seed = int(seed)
        self.val_fraction = float(val_fraction)
        self.check_images = bool(check_images)
        self.shuffle = bool(shuffle)
        self.drop_last = bool(drop_last)
        self.augment = build_augment(augment)  # None: the train frames as recorded
        self.save_hyperparameters()
        self._meta: dict | None = None
        self._robot: Robot | None = None
        self._data: Dataset | None = None
        self._validated = False
        self.train_set = self.val_set = self.test_set = None

    # --- what the dataset is, readable before setup -------------------------------------
    @property
    def _requirements(self) -> dict[str, bool]:
        return KIND_REQUIREMENTS.get(self.kind, {}) if self.kind else {}

    @property
    def require_k(self) -> bool:
        return self._requirements.get("require_k", False)

    @property
    def require_masks(self) -> bool:
        return self._requirements.get("require_masks", False)

    @property
    def cv_days(self) -> bool:
        return self._requirements.get("cv_days", False)

    def _read_meta(self) -> None:
        if self._robot is None:
            problems: list[Problem] = []
            meta, robot = load_meta(self.root, problems)
            if problems:
                raise DatasetError(self.root, problems)
            self._meta, self._robot = meta, robot

    @property
    def meta(self) -> dict:
        self._read_meta()
        return self._meta

    @property
    def robot(self) -> Robot:
        """The robot of meta.yaml (its camera as written there; :attr:`camera` is the one of
        the batches)."""
        self._read_meta()
        return self._robot

    @property
    def image_size(self) -> tuple[int, int]:
        """(H, W) of the batches: ``image_size`` if given, else the dataset's own."""
        if self._image_size is not None:
            return self._image_size
        h, w = self.meta["image_size"]
        return int(h), int(w)

    @property
    def camera(self) -> Camera:
        """The robot's camera resized to :attr:`image_size`."""
        return self.robot.camera.resized(*self.image_size)

    @property
    def data(self) -> Dataset:
        if self._data is None:
            self._data = read_dataset(self.root)
        return self._data

    @property
    def days(self) -> list[int | str]:
        return self.data.days

    # --- splits ---------------------------------------------------------------------------
    def _fold_day(self):
        """The held-out day matching ``fold`` (Hydra may give '2' for day 2 or the reverse)."""
        if self.fold is None:
            return None
        for d in self.days:
            if str(d) == str(self.fold):
                return d
        raise DatasetError(self.root, f"fold={self.fold!r}: no such day (days: {self.days})")

    def split_records(self) -> dict[str, list[FrameRecord]]:
        """The records of each stage (train / val / test) after fold and val_fraction."""
        data, held = self.data, self._fold_day()
        if held is None:
            train = data.select("train")
            val = data.select("val")
            test = data.select("test", has_masks=True if self.require_masks else None)
        else:
            train = data.select("train", exclude_day=held)
            val = data.select("val", exclude_day=held)
            test = data.select(day=held, has_masks=True)
        if self.val_fraction > 0 and train:
            rng = np.random.default_rng(self.seed)
            n_val = int(round(self.val_fraction * len(train)))
            moved = set(rng.permutation(len(train))[:n_val].tolist())
            val = val + [r for i, r in enumerate(train) if i in moved]
            train = [r for i, r in enumerate(train) if i not in moved]
        if not train:
            where = f" with fold={self.fold!r}" if self.fold is not None else ""
            raise DatasetError(self.root, f"no train frame{where}")
        return {"train": train, "val": val, "test": test}

    def setup(self, stage: str | None = None) -> None:
        """Validate the whole dataset (raising :class:`DatasetError` with every problem), then
        build the splits. Runs once; later calls are no-ops."""
        if self.train_set is not None:
            return
        if not self._validated:
            problems = validate_dataset(
                self.root,
                check_images=self.check_images,
                require_k=self.require_k,
                require_masks=self.require_masks,
                cv_days=self.cv_days and self.fold is not None,
            )
            if problems:
                raise DatasetError(self.root, problems)
            self._validated = True
        splits = self.split_records()
        size = self.image_size
        self.train_set = FrameDataset(self.data, splits["train"], size)
        if self.augment is not None:  # the train split only
            self.train_set = AugmentedFrames(self.train_set, self.augment, self.seed)
        self.val_set = FrameDataset(self.data, splits["val"], size)
        self.test_set = FrameDataset(self.data, splits["test"], size)

    def check_split(self, stage: str) -> None:
        """Refuse, before training or testing, a split that the run needs and that is empty:
        ``fit`` validates (checkpoints choose by a validation metric), ``test`` tests."""
        self.setup(stage)
        name, ds = ("validation", self.val_set) if stage == "fit" else ("test", self.test_set)
        if len(ds) == 0:
            where = f" with fold={self.fold!r}" if self.fold is not None else ""
            fix = "give frames split 'val' or set data.val_fraction=0.1" if stage == "fit" else "give frames split 'test'"
            need = " with masks" if stage != "fit" and self.require_masks else ""
            raise DatasetError(self.root, f"no {name} frame{need}{where}: {fix}")

    # --- loaders --------------------------------------------------------------------------
    def _loader(self, ds: FrameDataset | AugmentedFrames, train: bool) -> DataLoader:
        if ds is None:
            raise RuntimeError("call setup() before asking for a dataloader")
        # The order of every training epoch is a function of (seed, epoch): a resumed fit
        # replays it (strasnet.data.order). Augmented frames take (index, epoch) keys.
        sampler = None
        if train and isinstance(ds, AugmentedFrames):
            sampler = EpochKeys(len(ds), self.seed, shuffle=self.shuffle)
        elif train and self.shuffle:
            sampler = EpochSampler(len(ds), self.seed)
        return DataLoader(
            ds,
            batch_size=self.batch_size,
            sampler=sampler,
            generator=sampler.loader_generator if sampler is not None else None,
            drop_last=train and self.drop_last,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            persistent_workers=self.num_workers > 0,
            collate_fn=collate_frames,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_set, train=True)

    def val_dataloader(self):
        # An empty val split means "no validation": Lightning skips an empty list.
        return self._loader(self.val_set, train=False) if len(self.val_set or []) else []

    def test_dataloader(self) -> DataLoader:
        return self._loader(self.test_set, train=False)

    def predict_dataloader(self) -> DataLoader:
        """The test frames, in order (for exporting predictions)."""
        return self._loader(self.test_set, train=False)


class SemiSyntheticDataModule(StrasDataModule):
    """Rendered instruments on real backgrounds: every frame has ground truth k (and masks)."""

    kind = "semisynthetic"


class PhantomDataModule(StrasDataModule):
    """Phantom recordings: measured k_s only; the test frames have masks (IoU)."""

    kind = "phantom"


class InVivoDataModule(StrasDataModule):
    """In-vivo recordings over several days: k_s only, masks on test frames; ``fold=<day>`` for
    leave-one-day-out (every day must then have test frames with masks)."""

    kind = "invivo"
