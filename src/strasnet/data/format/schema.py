"""The vocabulary of the dataset format: file and folder names, columns, one frame's record, errors.

Everything here is shared by the reader, the writer and the checker (``strasnet.data.validate``);
the format itself is specified for users in ``docs/dataset-format.md``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from strasnet.errors import UserError
from strasnet.robot.config import Robot, split_joint_name

FORMAT_VERSION = 1
META_FILE = "meta.yaml"
FRAMES_FILE = "frames.csv"
IMAGES_DIR = "images"
MASKS_DIR = "masks"
# Optional: instrument-free images (the generator writes those of its training frames), read by
# the inpainting stage.
BACKGROUNDS_DIR = "backgrounds"
SPLITS = ("train", "val", "test")
BASE_COLUMNS = ("frame", "image", "day", "split")
META_KEYS = ("name", "source", "image_size", "robot", "joints", "format_version")
# Fixed zlib level: the same arrays always give the same PNG bytes (reproducible datasets).
PNG_COMPRESSION = 3
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
INT_RE = re.compile(r"^[+-]?\d+$")


class DatasetError(UserError, ValueError):
    """A dataset that cannot be used; ``problems`` holds every problem found, each naming where."""

    MAX_LISTED = 100

    def __init__(self, root: str | Path, problems: Sequence["Problem"] | str):
        if isinstance(problems, str):
            problems = [Problem(str(root), problems)]
        self.root = Path(root)
        self.problems = list(problems)
        if len(self.problems) == 1:  # one line: the folder, where and what
            only = self.problems[0]
            super().__init__(f"{self.root}: {only.message}" if only.where == str(self.root) else f"{self.root}: {only}")
            return
        lines = [f"{self.root}: {len(self.problems)} problem(s) in the dataset"]
        lines += [f"  - {p}" for p in self.problems[: self.MAX_LISTED]]
        if len(self.problems) > self.MAX_LISTED:
            lines.append(
                f"  ... and {len(self.problems) - self.MAX_LISTED} more "
                f"(all of them: `strasnet check-data {self.root}`)"
            )
        super().__init__("\n".join(lines))


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a dataset: ``where`` is a file (relative to the root) or
    ``frames.csv row N`` (N = 1 for the first row after the header)."""

    where: str
    message: str

    def __str__(self) -> str:
        return f"{self.where}: {self.message}"


def _joint_names(robot: Robot | Sequence[str]) -> tuple[str, ...]:
    return tuple(robot.joints.names) if isinstance(robot, Robot) else tuple(robot)


def ks_columns(robot: Robot | Sequence[str]) -> list[str]:
    """Measured-kinematics columns ``ks_<joint>`` (joint names of the robot, in order)."""
    return [f"ks_{n}" for n in _joint_names(robot)]


def k_columns(robot: Robot | Sequence[str]) -> list[str]:
    """Ground-truth kinematics columns ``k_<joint>``."""
    return [f"k_{n}" for n in _joint_names(robot)]


def mask_columns(robot: Robot | Sequence[str]) -> list[str]:
    """Mask path columns ``mask_<instrument>``; a sequence is taken as instrument names."""
    names = robot.instrument_names if isinstance(robot, Robot) else tuple(robot)
    return [f"mask_{n}" for n in names]


def frame_columns(robot: Robot, with_k: bool = True, with_masks: bool = True) -> list[str]:
    """The full ``frames.csv`` header, in the order the writer uses."""
    cols = list(BASE_COLUMNS) + ks_columns(robot)
    if with_k:
        cols += k_columns(robot)
    if with_masks:
        cols += mask_columns(robot)
    return cols


def instruments_of_joints(joint_names: Sequence[str]) -> tuple[str, ...]:
    """Instrument names from joint names ``<instrument>_<kind>``, in first-seen order."""
    seen: list[str] = []
    for n in joint_names:
        inst = split_joint_name(n)[0]
        if inst not in seen:
            seen.append(inst)
    return tuple(seen)


@dataclass(frozen=True, eq=False)
class FrameRecord:
    """One row of ``frames.csv``: paths relative to the dataset root, joints in physical units."""

    frame: int
    image: str
    day: int | str
    split: str
    ks: np.ndarray  # (n,) float64, measured joints
    k: np.ndarray | None = None  # (n,) ground truth, None when unknown
    masks: tuple[str, ...] | None = None  # one path per instrument, None when unknown
    row: int | None = field(default=None, compare=False)  # data row in frames.csv (1-based)

    @property
    def has_k(self) -> bool:
        return self.k is not None

    @property
    def has_masks(self) -> bool:
        return self.masks is not None
