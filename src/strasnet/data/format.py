"""The on-disk dataset format: column names, one frame's record, the writer and the reader.

A dataset is a folder (specified for users in ``docs/dataset-format.md``)::

    meta.yaml      name, source, image_size [H, W], robot (inline), joints {order, units},
                   format_version
    frames.csv     one row per frame: frame, image, day, split, ks_<joint>..., [k_<joint>...],
                   [mask_<instrument>...]
    images/*.png   RGB
    masks/*.png    single channel, 0 / 255

Parsing is lenient here: :func:`load_meta` and :func:`load_frames` collect every
:class:`Problem` they meet instead of stopping at the first, so that ``validate`` (which adds
the image checks) and :func:`read_dataset` (which refuses a dataset with any problem) share one
reading of the files. Every path in ``frames.csv`` is relative to the root and must stay inside
it; :func:`resolve_inside` is the single gate.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import shutil
import uuid
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any, Iterable, Mapping, NamedTuple, Sequence

import cv2
import numpy as np
import yaml

from strasnet.robot.config import Robot, RobotConfigError, robot_from_dict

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
_INT_RE = re.compile(r"^[+-]?\d+$")


class DatasetError(ValueError):
    """A dataset that cannot be used; ``problems`` holds every problem found, each naming where."""

    MAX_LISTED = 100

    def __init__(self, root: str | Path, problems: Sequence["Problem"] | str):
        if isinstance(problems, str):
            problems = [Problem(str(root), problems)]
        self.root = Path(root)
        self.problems = list(problems)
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


# --------------------------------------------------------------------------- column names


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
    """Instrument names from joint names ``<instrument>_<t|r|b>``, in first-seen order."""
    seen: list[str] = []
    for n in joint_names:
        inst = n.rsplit("_", 1)[0]
        if inst not in seen:
            seen.append(inst)
    return tuple(seen)


# --------------------------------------------------------------------------- records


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


# --------------------------------------------------------------------------- paths and PNG IO


class UnsafePathError(ValueError):
    """A path in frames.csv that is not a plain relative path inside the dataset root."""


def resolve_inside(root: str | Path, rel: str) -> Path:
    """``root / rel`` with symlinks resolved, refusing anything that escapes ``root``.

    Refused: empty paths, absolute paths (POSIX or Windows), backslashes, ``..`` components, and
    paths whose resolved location (symlinks followed) lies outside the resolved root.
    """
    if not rel:
        raise UnsafePathError("empty path")
    if "\\" in rel:
        raise UnsafePathError(f"path '{rel}' contains '\\'; use '/' as separator")
    posix, win = PurePosixPath(rel), PureWindowsPath(rel)
    if posix.is_absolute() or win.is_absolute() or win.drive:
        raise UnsafePathError(f"path '{rel}' is absolute; paths must be relative to the root")
    if ".." in posix.parts:
        raise UnsafePathError(f"path '{rel}' contains '..' and leaves the dataset root")
    base = Path(root).resolve()
    full = (base / posix).resolve()
    if full != base and base not in full.parents:
        raise UnsafePathError(f"path '{rel}' resolves to {full}, outside the dataset root")
    return full


def encode_png(array: np.ndarray) -> bytes:
    """PNG bytes of a uint8 (H, W) or BGR (H, W, 3) array, at the fixed compression level."""
    ok, buf = cv2.imencode(".png", array, [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION])
    if not ok:  # pragma: no cover - cv2 only fails on unsupported dtypes, checked by callers
        raise ValueError("cv2 could not encode the array as PNG")
    return buf.tobytes()


def decode_png(data: bytes, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray | None:
    """Decoded array, or None when ``data`` is not a decodable PNG."""
    if not data.startswith(PNG_MAGIC):
        return None
    return cv2.imdecode(np.frombuffer(data, dtype=np.uint8), flags)


def read_image(path: str | Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB from a PNG (cv2 decodes BGR; converted here)."""
    img = decode_png(Path(path).read_bytes(), cv2.IMREAD_COLOR)
    if img is None:
        raise DatasetError(Path(path).parent, [Problem(str(path), "not a readable PNG image")])
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_mask(path: str | Path) -> np.ndarray:
    """(H, W) uint8 mask as stored (0 / 255)."""
    m = decode_png(Path(path).read_bytes(), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise DatasetError(Path(path).parent, [Problem(str(path), "not a readable PNG mask")])
    return m


# --------------------------------------------------------------------------- meta


def make_meta(
    name: str,
    robot: Robot | Mapping[str, Any],
    image_size: Sequence[int] | None = None,
    source: Any = "",
    **extra: Any,
) -> dict[str, Any]:
    """A complete ``meta.yaml`` mapping; joints order and units are derived from the robot."""
    rob = robot if isinstance(robot, Robot) else robot_from_dict(robot)
    meta: dict[str, Any] = {"name": str(name), "source": source}
    if image_size is not None:
        meta["image_size"] = [int(image_size[0]), int(image_size[1])]
    meta["robot"] = rob.to_dict()
    meta["joints"] = {"order": list(rob.joints.names), "units": list(rob.joints.units)}
    meta["format_version"] = FORMAT_VERSION
    meta.update(extra)
    return meta


def load_meta(root: Path, problems: list[Problem]) -> tuple[dict | None, Robot | None]:
    """Read and check ``meta.yaml``; appends a :class:`Problem` for everything wrong."""
    path = root / META_FILE
    if not path.is_file():
        problems.append(Problem(META_FILE, "missing (every dataset needs a meta.yaml)"))
        return None, None
    try:
        meta = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        problems.append(Problem(META_FILE, f"cannot be parsed as YAML ({e})"))
        return None, None
    if not isinstance(meta, dict):
        problems.append(Problem(META_FILE, "must be a YAML mapping of keys to values"))
        return None, None
    for key in META_KEYS:
        if key not in meta:
            problems.append(Problem(META_FILE, f"missing key '{key}'"))
    if "format_version" in meta and meta["format_version"] != FORMAT_VERSION:
        problems.append(
            Problem(
                META_FILE,
                f"format_version {meta['format_version']!r} is not supported "
                f"(this strasnet reads version {FORMAT_VERSION})",
            )
        )
    if "image_size" in meta and _image_size(meta["image_size"]) is None:
        problems.append(
            Problem(META_FILE, f"image_size {meta['image_size']!r} must be [height, width] > 0")
        )
    robot = None
    if "robot" in meta:
        if not isinstance(meta["robot"], dict):
            problems.append(Problem(META_FILE, "robot must be a mapping (a conf/robot/*.yaml)"))
        else:
            try:
                robot = robot_from_dict(meta["robot"])
            except (RobotConfigError, TypeError, ValueError, KeyError, AttributeError) as e:
                problems.append(Problem(META_FILE, f"invalid robot config: {e}"))
    joints = meta.get("joints")
    if "joints" in meta:
        if not isinstance(joints, dict) or "order" not in joints or "units" not in joints:
            problems.append(Problem(META_FILE, "joints must be a mapping with 'order' and 'units'"))
        elif robot is not None:
            if list(joints["order"] or []) != list(robot.joints.names):
                problems.append(
                    Problem(
                        META_FILE,
                        f"joints.order {joints['order']} differs from the robot's joints "
                        f"{list(robot.joints.names)}",
                    )
                )
            if list(joints["units"] or []) != list(robot.joints.units):
                problems.append(
                    Problem(
                        META_FILE,
                        f"joints.units {joints['units']} differ from the robot's units "
                        f"{list(robot.joints.units)}",
                    )
                )
    return meta, robot


def _image_size(value: Any) -> tuple[int, int] | None:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        return None
    if not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value):
        return None
    return int(value[0]), int(value[1])


# --------------------------------------------------------------------------- frames.csv


class RowFacts(NamedTuple):
    """What dataset-wide checks need of a row, known even when other cells of it are bad."""

    row: int
    split: str
    day: int | str
    has_k: bool
    has_masks: bool


class ParsedRow(NamedTuple):
    """A data row of frames.csv: its record when every cell was valid, the files it names
    (kind, relative path, absolute path) whose paths passed :func:`resolve_inside`, and its
    facts when its split and day are valid."""

    row: int
    record: FrameRecord | None
    files: list[tuple[str, str, Path]]
    facts: RowFacts | None = None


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


def _float_cells(cells: Sequence[str], cols: Sequence[str], where: str, problems: list[Problem]):
    """Floats of ``cells``; None (with a problem per bad cell) when any is empty or not finite."""
    values, ok = [], True
    for c, col in zip(cells, cols):
        if c == "":
            problems.append(Problem(where, f"column {col} is empty"))
            ok = False
            continue
        try:
            v = float(c)
        except ValueError:
            problems.append(Problem(where, f"column {col}: '{c}' is not a number"))
            ok = False
            continue
        if not math.isfinite(v):
            problems.append(Problem(where, f"column {col}: {c} is not finite"))
            ok = False
        values.append(v)
    return np.array(values, dtype=np.float64) if ok else None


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


def _optional_group(header: list[str], cols: list[str], what: str, problems: list[Problem]) -> bool:
    """Whether an all-or-nothing column group is in the header (a partial group is a problem)."""
    present = [c for c in cols if c in header]
    if present and len(present) != len(cols):
        missing = [c for c in cols if c not in header]
        problems.append(Problem(FRAMES_FILE, f"{what} columns incomplete: missing {missing}"))
        return False
    return bool(cols) and len(present) == len(cols)


def _days_are_int(day_cells: list[str], problems: list[Problem]) -> bool:
    """Day type, decided over every row so that a dataset reads one way: all int or all str."""
    int_days = [bool(_INT_RE.match(d)) for d in day_cells if d]
    if any(int_days) and not all(int_days):
        examples = sorted({d for d in day_cells if d}, key=lambda d: (not _INT_RE.match(d), d))
        problems.append(
            Problem(
                FRAMES_FILE,
                f"column day mixes integers and strings (e.g. '{examples[0]}' and "
                f"'{examples[-1]}'); use one type",
            )
        )
    return bool(int_days) and all(int_days)


class _RowParser:
    """Checks the cells of one row after another; knows the header and the frame ids seen.

    A column missing from the header was reported once; rows are still checked on the columns
    they have (their records are dropped), so that one run lists every problem.
    """

    def __init__(self, root, header, names, days_are_int, complete, problems):
        self.root, self.problems, self.days_are_int = root, problems, days_are_int
        self.index = {c: header.index(c) for c in header}
        self.complete = complete
        self.ks_cols = ks_columns(names[0]) if names else []
        self.k_cols = k_columns(names[0]) if names else []
        self.m_cols = mask_columns(names[1]) if names else []
        self.has_k_cols = _optional_group(header, self.k_cols, "ground-truth", problems)
        self.has_m_cols = _optional_group(header, self.m_cols, "mask", problems)
        self.seen_frames: dict[int, int] = {}

    def _problem(self, where: str, message: str) -> bool:
        self.problems.append(Problem(where, message))
        return False

    def parse(self, i: int, cells: list[str]) -> ParsedRow:
        where = f"{FRAMES_FILE} row {i}"
        cell = {c: cells[j].strip() for c, j in self.index.items()}
        ok = self.complete
        frame = self._frame(cell.get("frame"), i, where)
        ok &= frame is not None or "frame" not in cell
        split = cell.get("split")
        split_ok = split in SPLITS
        if split is not None and not split_ok:
            ok = self._problem(where, f"split '{split}' is not one of {list(SPLITS)}")
        day: int | str | None = cell.get("day")
        day_ok = bool(day)
        if day == "":
            ok = self._problem(where, "column day is empty")
        elif day is not None and self.days_are_int:
            day = int(day)
        files: list[tuple[str, str, Path]] = []
        if "image" in cell:
            ok &= _check_path(self.root, cell["image"], "image", where, files, self.problems)
        present_ks = [c for c in self.ks_cols if c in cell]
        ks = _float_cells([cell[c] for c in present_ks], present_ks, where, self.problems)
        ok &= ks is not None
        k_ok, k = self._k(cell, where)
        m_ok, masks = self._masks(cell, where, files)
        ok &= k_ok and m_ok
        record = None
        if ok:
            record = FrameRecord(frame, cell["image"], day, split, ks, k, masks, row=i)
        facts = None
        if split_ok and day_ok:
            # A partly given k or mask set counts as given: it was reported once already.
            any_k = self.has_k_cols and any(cell[c] for c in self.k_cols)
            any_m = self.has_m_cols and any(cell[c] for c in self.m_cols)
            facts = RowFacts(i, split, day, bool(any_k), bool(any_m))
        return ParsedRow(i, record, files, facts)

    def _frame(self, value: str | None, i: int, where: str) -> int | None:
        if value is None:
            return None
        if not _INT_RE.match(value) or int(value) < 0:
            return self._problem(where, f"frame '{value}' is not an integer >= 0") or None
        frame = int(value)
        if frame in self.seen_frames:
            msg = f"frame id {frame} already used in row {self.seen_frames[frame]}"
            return self._problem(where, msg) or None
        self.seen_frames[frame] = i
        return frame

    def _k(self, cell: dict[str, str], where: str) -> tuple[bool, np.ndarray | None]:
        if not self.has_k_cols:
            return True, None
        k_cells = [cell[c] for c in self.k_cols]
        if all(c == "" for c in k_cells):
            return True, None
        if any(c == "" for c in k_cells):
            empty = [c for c, v in zip(self.k_cols, k_cells) if v == ""]
            msg = f"ground truth k is partly empty ({empty}); give all or none"
            return self._problem(where, msg), None
        k = _float_cells(k_cells, self.k_cols, where, self.problems)
        return k is not None, k

    def _masks(self, cell, where, files) -> tuple[bool, tuple[str, ...] | None]:
        if not self.has_m_cols:
            return True, None
        m_cells = [cell[c] for c in self.m_cols]
        if not any(m_cells):
            return True, None
        if not all(m_cells):
            empty = [c for c, v in zip(self.m_cols, m_cells) if v == ""]
            return self._problem(where, f"masks are partly empty ({empty}); give all or none"), None
        ok = True
        for col, m in zip(self.m_cols, m_cells):
            ok &= _check_path(self.root, m, col, where, files, self.problems)
        return ok, tuple(m_cells)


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
    parser = _RowParser(
        root, header, names, _days_are_int(day_cells, problems),
        complete=not missing and names is not None, problems=problems,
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


def _check_path(root, rel, col, where, files, problems) -> bool:
    if rel == "":
        problems.append(Problem(where, f"column {col} is empty"))
        return False
    try:
        full = resolve_inside(root, rel)
    except UnsafePathError as e:
        problems.append(Problem(where, f"column {col}: {e}"))
        return False
    files.append((col, rel, full))
    return True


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


# --------------------------------------------------------------------------- writer


def _fmt(v: float) -> str:
    return repr(float(v))  # shortest text that reads back to the same double


class DatasetWriter:
    """Writes a dataset atomically: into a hidden sibling folder, renamed to ``root`` on success.

    Use it as a context manager; on an exception nothing is left behind and an existing ``root``
    is untouched. An existing non-empty ``root`` is refused unless ``overwrite=True``::

        with DatasetWriter("data/mine", make_meta("mine", robot, source="recorded 2024")) as w:
            w.add(image, ks, day=1, split="train", masks=masks)

    ``meta`` needs ``name`` and ``robot`` (a :class:`Robot` or its mapping); ``source``
    defaults to empty, ``image_size`` to the size of the first image, ``joints`` and
    ``format_version`` are derived. Other keys are kept as given.
    """

    def __init__(self, root: str | Path, meta: Mapping[str, Any], *, overwrite: bool = False):
        self.root = Path(root)
        self.overwrite = overwrite
        self._check_target()
        meta = dict(meta)
        if "name" not in meta or "robot" not in meta:
            raise ValueError("DatasetWriter meta needs at least 'name' and 'robot'")
        if meta.get("format_version", FORMAT_VERSION) != FORMAT_VERSION:
            raise ValueError(f"meta format_version must be {FORMAT_VERSION}")
        robot = meta.pop("robot")
        self.robot = robot if isinstance(robot, Robot) else robot_from_dict(robot)
        given_joints = meta.pop("joints", None)
        size = meta.pop("image_size", None)
        self.meta = make_meta(meta.pop("name"), self.robot, size, meta.pop("source", ""), **meta)
        if given_joints is not None and given_joints != self.meta["joints"]:
            raise ValueError(
                f"meta joints {given_joints} disagree with the robot's {self.meta['joints']}"
            )
        self.image_size: tuple[int, int] | None = _image_size(self.meta.get("image_size"))
        if size is not None and self.image_size is None:
            raise ValueError(f"meta image_size {size!r} must be [height, width] > 0")
        self.records: list[FrameRecord] = []
        self._frames: set[int] = set()
        self._day_type: type | None = None
        self._tmp: Path | None = None

    # context manager ---------------------------------------------------------------
    def __enter__(self) -> "DatasetWriter":
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            try:
                self.commit()
            except BaseException:
                self.abort()
                raise
        else:
            self.abort()

    def open(self) -> None:
        self.root.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.root.parent / f".{self.root.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        (self._tmp / IMAGES_DIR).mkdir(parents=True)
        (self._tmp / MASKS_DIR).mkdir()

    def abort(self) -> None:
        """Remove everything written so far."""
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def _check_target(self) -> None:
        if self.root.exists() and not self.overwrite:
            if not self.root.is_dir() or any(self.root.iterdir()):
                raise FileExistsError(
                    f"{self.root} exists and is not empty; pass overwrite=True (strasnet generate --overwrite) to replace it"
                )

    def add_file(self, rel: str, data: bytes) -> str:
        """Write an extra file (e.g. ``backgrounds/000001.png``) inside the dataset root."""
        if self._tmp is None:
            raise RuntimeError("DatasetWriter.add_file outside its `with` block (or after commit)")
        target = resolve_inside(self._tmp, rel)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
        return rel

    # frames ------------------------------------------------------------------------
    def add(
        self,
        image: np.ndarray,
        ks: Sequence[float] | np.ndarray,
        day: int | str,
        split: str,
        k: Sequence[float] | np.ndarray | None = None,
        masks: np.ndarray | None = None,
        frame: int | None = None,
    ) -> int:
        """Write one frame; returns its frame id (the next integer unless ``frame`` is given).

        ``image`` (H, W, 3) uint8 RGB; ``ks``/``k`` (n,) physical joints in the robot's order;
        ``masks`` (I, H, W) bool, one per instrument in the robot's order.
        """
        if self._tmp is None:
            raise RuntimeError("DatasetWriter.add outside its `with` block (or after commit)")
        image = np.asarray(image)
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(
                f"image must be uint8 RGB (H, W, 3), got {image.dtype} {tuple(image.shape)}"
            )
        hw = (int(image.shape[0]), int(image.shape[1]))
        if self.image_size is None:
            self.image_size = hw
        elif hw != self.image_size:
            raise ValueError(f"image size {hw} differs from the dataset's {self.image_size}")
        n = self.robot.n_joints
        ks_arr = self._joints(ks, "ks", n)
        k_arr = None if k is None else self._joints(k, "k", n)
        if split not in SPLITS:
            raise ValueError(f"split {split!r} must be one of {list(SPLITS)}")
        day = self._day(day)
        if frame is None:
            frame = max(self._frames, default=-1) + 1
        frame = int(frame)
        if frame < 0 or frame in self._frames:
            raise ValueError(f"frame id {frame} is negative or already used")
        mask_arr = None if masks is None else self._masks(masks)

        image_rel = f"{IMAGES_DIR}/{frame:06d}.png"
        (self._tmp / image_rel).write_bytes(encode_png(cv2.cvtColor(image, cv2.COLOR_RGB2BGR)))
        mask_rels = None
        if mask_arr is not None:
            mask_rels = []
            for name, m in zip(self.robot.instrument_names, mask_arr):
                rel = f"{MASKS_DIR}/{frame:06d}_{name}.png"
                (self._tmp / rel).write_bytes(encode_png(m.astype(np.uint8) * 255))
                mask_rels.append(rel)
            mask_rels = tuple(mask_rels)
        self._frames.add(frame)
        self.records.append(
            FrameRecord(
                frame, image_rel, day, split, ks_arr, k_arr, mask_rels, row=len(self.records) + 1
            )
        )
        return frame

    def _joints(self, values, what: str, n: int) -> np.ndarray:
        arr = np.asarray(values, dtype=np.float64).reshape(-1)
        if arr.shape != (n,):
            raise ValueError(
                f"{what} must have {n} joints {list(self.robot.joints.names)}, got {arr.size}"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{what} must be finite, got {arr.tolist()}")
        return arr

    def _day(self, day):
        if isinstance(day, (bool, np.bool_)) or not isinstance(day, (int, np.integer, str)):
            raise TypeError(f"day must be an int or a str, got {type(day).__name__}")
        day = int(day) if isinstance(day, (int, np.integer)) else day
        if isinstance(day, str) and (day.strip() != day or not day or _INT_RE.match(day)):
            raise ValueError(
                f"day {day!r}: string days must be non-empty, unpadded and not integers "
                "(give integer days as int)"
            )
        if self._day_type is None:
            self._day_type = type(day)
        elif type(day) is not self._day_type:
            raise TypeError(f"day {day!r}: all days must be {self._day_type.__name__}")
        return day

    def _masks(self, masks) -> np.ndarray:
        m = np.asarray(masks)
        shape = (len(self.robot.instruments), *self.image_size)
        if m.shape != shape:
            raise ValueError(f"masks must have shape (I, H, W) = {shape}, got {tuple(m.shape)}")
        if m.dtype != np.bool_:
            values = np.unique(m)
            if set(values.tolist()) <= {0, 1}:
                m = m.astype(bool)
            elif set(values.tolist()) <= {0, 255}:
                m = m > 0
            else:
                raise ValueError("masks must be bool (or 0/1, 0/255 integers)")
        return m

    # finish ------------------------------------------------------------------------
    def commit(self) -> Path:
        """Write meta.yaml and frames.csv, then move the folder into place."""
        if self._tmp is None:
            raise RuntimeError("DatasetWriter.commit without open()")
        if not self.records:
            raise ValueError(f"{self.root}: no frame was added; nothing to write")
        self.meta["image_size"] = list(self.image_size)
        meta = {k: self.meta[k] for k in META_KEYS} | {
            k: v for k, v in self.meta.items() if k not in META_KEYS
        }
        (self._tmp / META_FILE).write_text(
            yaml.safe_dump(meta, sort_keys=False, default_flow_style=None), encoding="utf-8"
        )
        with_k = any(r.has_k for r in self.records)
        with_masks = any(r.has_masks for r in self.records)
        header = frame_columns(self.robot, with_k, with_masks)
        buf = io.StringIO()
        out = csv.writer(buf, lineterminator="\n")
        out.writerow(header)
        n, n_inst = self.robot.n_joints, len(self.robot.instruments)
        for r in self.records:
            row = [str(r.frame), r.image, str(r.day), r.split] + [_fmt(v) for v in r.ks]
            if with_k:
                row += [_fmt(v) for v in r.k] if r.k is not None else [""] * n
            if with_masks:
                row += list(r.masks) if r.masks is not None else [""] * n_inst
            out.writerow(row)
        (self._tmp / FRAMES_FILE).write_text(buf.getvalue(), encoding="utf-8")
        self._move_into_place()
        self._tmp = None
        return self.root

    def _move_into_place(self) -> None:
        self._check_target()
        old = None
        if self.root.exists():
            if self.root.is_dir() and not any(self.root.iterdir()):
                self.root.rmdir()
            else:  # overwrite=True: keep the old one aside until the new one is in place
                old = self.root.parent / f".{self.root.name}.old-{uuid.uuid4().hex[:8]}"
                os.replace(self.root, old)
        try:
            os.replace(self._tmp, self.root)
        except BaseException:
            if old is not None:
                os.replace(old, self.root)
            raise
        if old is not None:
            if old.is_dir() and not old.is_symlink():
                shutil.rmtree(old, ignore_errors=True)
            else:
                old.unlink()
