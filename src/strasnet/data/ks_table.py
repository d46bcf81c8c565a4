"""A user's recorded joints for frames that are not a dataset yet: the k_s table of a CSV file.

Columns (a header row; other columns are ignored, so a dataset's frames.csv serves as it is):

- ``frame``: the 0-based index of the frame in the input's order (a folder's file names sorted
  with digits as numbers, the frames of a video), and/or ``image``: the frame's file name (or its path relative to a
  dataset's root, as in frames.csv; the file name alone also matches);
- ``ks_<joint>`` for every joint of the robot (``<instrument>_<t|r|b>``, mm / deg / mm), or
  another prefix (``prefix="k_"`` reads a semi-synthetic dataset's ground truth).

Values must be finite and within the robot's joint ranges widened by 10 times their width (the
bound of frames.csv, ``docs/dataset-format.md``). Every problem is a one-line
:class:`KsTableError` naming the file, the row (1 = the first row after the header; blank lines
are not counted) and the column.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np

from strasnet.data.format.rows import joint_bounds
from strasnet.errors import UserError
from strasnet.robot.config import Robot


class KsTableError(UserError, ValueError):
    """A k_s table that cannot be read; the message names the file, row and column."""


@dataclass
class KsTable:
    """Recorded joints (N, n) [mm, deg, mm] in the robot's order, keyed by frame index and/or name.

    path:    the CSV file
    columns: the joint columns read, in the robot's order
    values:  (N, n) float64, one row per table row
    frames:  frame index of each row (None when the table has no ``frame`` column)
    images:  file name of each row (None when the table has no ``image`` column)
    """

    path: Path
    columns: tuple[str, ...]
    values: np.ndarray
    frames: list[int] | None = None
    images: list[str] | None = None
    _by_frame: dict[int, int] = field(default_factory=dict, init=False, repr=False)
    _by_name: dict[str, int] = field(default_factory=dict, init=False, repr=False)
    _by_base: dict[str, int | None] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.frames is not None:
            self._by_frame = {f: i for i, f in enumerate(self.frames)}
        if self.images is not None:
            self._by_name = {name: i for i, name in enumerate(self.images)}
            for i, name in enumerate(self.images):  # a base name shared by two rows matches neither
                base = PurePosixPath(name).name
                self._by_base[base] = None if base in self._by_base else i

    def __len__(self) -> int:
        return len(self.values)

    def row_of(self, index: int | None = None, name: str | None = None) -> int | None:
        """The table row of a frame: by ``name`` when the table has an ``image`` column and a name
        is given (the exact path, else the file name alone when no two rows share it), else by
        ``index`` through the ``frame`` column; None when the table has no row for it."""
        if self.images is not None and name is not None:
            name = str(name).replace("\\", "/")
            if name in self._by_name:
                return self._by_name[name]
            return self._by_base.get(PurePosixPath(name).name)
        if self.frames is not None and index is not None:
            return self._by_frame.get(int(index))
        return None

    def lookup(self, index: int | None = None, name: str | None = None) -> np.ndarray | None:
        """Joints (n,) of the frame at ``index`` in the input's order / with file ``name``, or None."""
        row = self.row_of(index, name)
        return None if row is None else self.values[row].copy()


def _table(path: Path) -> list[list[str]]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise KsTableError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise KsTableError(f"{path}: is a folder, not a CSV file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise KsTableError(f"{path}: cannot be read as UTF-8 text ({e})") from None
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as e:
        raise KsTableError(f"{path}: cannot be parsed as CSV ({e})") from None
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    if not rows:
        raise KsTableError(f"{path}: is empty (a header row and one row per frame are needed)")
    if len(rows) == 1:
        raise KsTableError(f"{path}: has a header but no rows")
    return rows


def read_ks_table(path: str | Path, robot: Robot, prefix: str = "ks_") -> KsTable:
    """Read the recorded joints of ``robot`` from a CSV file (layout in the module docstring)."""
    path = Path(path)
    rows = _table(path)
    header = [c.strip() for c in rows[0]]
    repeated = sorted({c for c in header if header.count(c) > 1})
    if repeated:
        raise KsTableError(f"{path}: the header repeats column(s) {', '.join(repeated)}")
    names = list(robot.joints.names)
    columns = [f"{prefix}{n}" for n in names]
    missing = [c for c in columns if c not in header]
    if missing:
        raise KsTableError(f"{path}: missing column(s) {', '.join(missing)} (robot '{robot.name}' has joints "
                           f"{', '.join(names)}; one column {prefix}<joint> each)")
    if "frame" not in header and "image" not in header:
        raise KsTableError(f"{path}: needs a 'frame' column (0-based index of the frame in the input's order) "
                           "or an 'image' column (the frame's file name)")
    col_j = [header.index(c) for c in columns]
    frame_j = header.index("frame") if "frame" in header else None
    image_j = header.index("image") if "image" in header else None
    lo, hi, units = joint_bounds(robot)
    values = np.zeros((len(rows) - 1, len(names)))
    frames: list[int] = []
    images: list[str] = []
    seen_frames: dict[int, int] = {}
    seen_images: dict[str, int] = {}
    for r, cells in enumerate(rows[1:], start=1):
        where = f"{path} row {r}"
        if len(cells) != len(header):
            raise KsTableError(f"{where}: has {len(cells)} field(s), the header has {len(header)}")
        if frame_j is not None:
            cell = cells[frame_j].strip()
            try:
                frame = int(cell)
            except ValueError:
                raise KsTableError(f"{where}, column frame: '{cell}' is not an integer frame index") from None
            if frame < 0:
                raise KsTableError(f"{where}, column frame: {frame} is negative (frames count from 0)")
            if frame in seen_frames:
                raise KsTableError(f"{where}, column frame: frame {frame} is already in row {seen_frames[frame]}")
            seen_frames[frame] = r
            frames.append(frame)
        if image_j is not None:
            name = cells[image_j].strip().replace("\\", "/")
            if not name:
                raise KsTableError(f"{where}, column image: empty file name")
            if name in seen_images:
                raise KsTableError(f"{where}, column image: '{name}' is already in row {seen_images[name]}")
            seen_images[name] = r
            images.append(name)
        for j, (col, c) in enumerate(zip(columns, col_j)):
            cell = cells[c].strip()
            try:
                v = float(cell)
            except ValueError:
                what = "empty" if not cell else f"'{cell}' is not a number"
                raise KsTableError(f"{where}, column {col}: {what} ({units[j]})") from None
            if not math.isfinite(v):
                raise KsTableError(f"{where}, column {col}: {cell} is not a finite number")
            if not lo[j] <= v <= hi[j]:
                raise KsTableError(f"{where}, column {col}: {v:g} {units[j]} is far outside the joint's range "
                                   f"[{robot.joints.lower[j]:g}, {robot.joints.upper[j]:g}] (a wrong unit or column?)")
            values[r - 1, j] = v
    return KsTable(path, tuple(columns), values, frames if frame_j is not None else None,
                   images if image_j is not None else None)
