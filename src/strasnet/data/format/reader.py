"""Reading a dataset: the :class:`Dataset` of a folder, and the lenient readers of its two files.

:func:`load_meta` and :func:`load_frames` collect every :class:`Problem` they meet instead of
stopping at the first, so that ``validate`` (which adds the image checks) and
:func:`read_dataset` (which refuses a dataset with any problem) share one reading of the files.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from strasnet.data.format.files import read_image, read_mask, resolve_inside
from strasnet.data.format.meta import load_meta
from strasnet.data.format.rows import ParsedRow, RowParser, days_are_int, joint_bounds
from strasnet.data.format.schema import (
    BASE_COLUMNS,
    FRAMES_FILE,
    DatasetError,
    FrameRecord,
    Problem,
    instruments_of_joints,
    ks_columns,
)
from strasnet.robot.config import Robot


@dataclass
class Dataset:
    """A dataset read from disk: its metadata, robot and frame records."""

    root: Path
    meta: dict[str, Any]
    robot: Robot
    records: list[FrameRecord]

    def __len__(self) -> int:
        return len(self.records)

    @property
    def image_size(self) -> tuple[int, int]:
        """(height, width) of every image and mask on disk."""
        h, w = self.meta["image_size"]
        return int(h), int(w)

    @property
    def days(self) -> list[int | str]:
        return sorted({r.day for r in self.records})

    def select(
        self,
        split: str | Iterable[str] | None = None,
        day: Any = None,
        exclude_day: Any = None,
        has_k: bool | None = None,
        has_masks: bool | None = None,
    ) -> list[FrameRecord]:
        """The records matching every given filter (``None`` = no filter)."""
        splits = {split} if isinstance(split, str) else (set(split) if split is not None else None)
        out = []
        for r in self.records:
            if splits is not None and r.split not in splits:
                continue
            if day is not None and r.day != day:
                continue
            if exclude_day is not None and r.day == exclude_day:
                continue
            if has_k is not None and r.has_k != has_k:
                continue
            if has_masks is not None and r.has_masks != has_masks:
                continue
            out.append(r)
        return out

    def path(self, rel: str) -> Path:
        return resolve_inside(self.root, rel)

    def read_image(self, record: FrameRecord) -> np.ndarray:
        """(H, W, 3) uint8 RGB."""
        return read_image(self.path(record.image))

    def read_masks(self, record: FrameRecord) -> np.ndarray | None:
        """(I, H, W) bool, or None when the frame has no masks."""
        if record.masks is None:
            return None
        return np.stack([read_mask(self.path(m)) > 0 for m in record.masks])


def _columns_for(
    meta: dict | None, robot: Robot | None
) -> tuple[tuple[str, ...], tuple[str, ...]] | None:
    """Joint and instrument names that name the columns: the robot's, else meta's joints.order."""
    if robot is not None:
        return tuple(robot.joints.names), tuple(robot.instrument_names)
    joints = (meta or {}).get("joints")
    order = joints.get("order") if isinstance(joints, dict) else None
    if isinstance(order, list) and order and all(isinstance(o, str) for o in order):
        return tuple(order), instruments_of_joints(order)
    return None


def _read_table(root: Path, problems: list[Problem]) -> tuple[str, list[list[str]]] | None:
    """frames.csv as text and non-blank CSV rows (header first), or None with a problem."""
    path = root / FRAMES_FILE
    if not path.is_file():
        problems.append(Problem(FRAMES_FILE, "missing (every dataset needs a frames.csv)"))
        return None
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        problems.append(Problem(FRAMES_FILE, f"cannot be read as UTF-8 text ({e})"))
        return None
    try:
        table = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as e:
        problems.append(Problem(FRAMES_FILE, f"cannot be parsed as CSV ({e})"))
        return None
    table = [r for r in table if r and any(c.strip() for c in r)]  # blank lines carry nothing
    if not table:
        problems.append(Problem(FRAMES_FILE, "is empty (no header row)"))
        return None
    return text, table


def load_frames(
    root: Path, meta: dict | None, robot: Robot | None, problems: list[Problem]
) -> list[ParsedRow]:
    """Read and check ``frames.csv`` (everything except image contents), row by row."""
    read = _read_table(root, problems)
    if read is None:
        return []
    text, table = read
    header = [c.strip() for c in table[0]]
    dupes = sorted({c for c in header if header.count(c) > 1})
    if dupes:
        problems.append(Problem(FRAMES_FILE, f"header repeats column(s) {dupes}"))
    names = _columns_for(meta, robot)
    required = list(BASE_COLUMNS) + (ks_columns(names[0]) if names else [])
    missing = [c for c in required if c not in header]
    if missing:
        problems.append(Problem(FRAMES_FILE, f"missing required column(s) {missing}"))
    if names is None:
        problems.append(
            Problem(FRAMES_FILE, "joint columns not checked: meta.yaml gives no usable robot")
        )
    data = table[1:]
    day_j = header.index("day") if "day" in header else None
    day_cells = [] if day_j is None else [r[day_j].strip() for r in data if len(r) == len(header)]
    parser = RowParser(
        root, header, names, days_are_int(day_cells, problems),
        complete=not missing and names is not None, problems=problems,
        bounds=joint_bounds(robot) if robot is not None and names and len(names[0]) == len(robot.joints.names) else None,
    )
    truncated_tail = not text.endswith(("\n", "\r"))
    rows: list[ParsedRow] = []
    for i, cells in enumerate(data, start=1):
        if len(cells) != len(header):
            hint = " (file truncated?)" if i == len(data) and truncated_tail else ""
            problems.append(
                Problem(
                    f"{FRAMES_FILE} row {i}",
                    f"has {len(cells)} field(s), the header has {len(header)}{hint}",
                )
            )
            rows.append(ParsedRow(i, None, []))
        else:
            rows.append(parser.parse(i, cells))
    return rows


def read_dataset(root: str | Path) -> Dataset:
    """Read a dataset (meta.yaml and frames.csv; images are read on demand).

    Raises :class:`DatasetError` listing every problem found in the two files. Image contents
    are not checked here; ``strasnet.data.validate.validate_dataset`` does that.
    """
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(root, "is not a folder")
    problems: list[Problem] = []
    meta, robot = load_meta(root, problems)
    rows = load_frames(root, meta, robot, problems)
    if problems:
        raise DatasetError(root, problems)
    assert meta is not None and robot is not None
    return Dataset(root, meta, robot, [r.record for r in rows if r.record is not None])
