"""Writing a dataset: :class:`DatasetWriter`, atomic (a hidden folder renamed into place)."""

from __future__ import annotations

import csv
import io
import os
import shutil
import uuid
from pathlib import Path
from typing import Any, Mapping, Sequence

import cv2
import numpy as np
import yaml

from strasnet.data.format.files import encode_png, resolve_inside
from strasnet.data.format.meta import make_meta, parse_image_size
from strasnet.data.format.schema import (
    FORMAT_VERSION,
    FRAMES_FILE,
    IMAGES_DIR,
    INT_RE,
    MASKS_DIR,
    META_FILE,
    META_KEYS,
    SPLITS,
    FrameRecord,
    frame_columns,
)
from strasnet.paths import TMP_MARK, temporary_sibling
from strasnet.robot.config import Robot, robot_from_dict


def _fmt(v: float) -> str:
    return repr(float(v))  # shortest text that reads back to the same double


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def remove_stale_temporaries(root: Path) -> None:
    """Remove the hidden ``.<name>.tmp-<pid>-*`` folders of writers of ``root`` whose process is
    gone (killed with SIGKILL, or a machine that went down)."""
    for tmp in root.parent.glob(f".{root.name}{TMP_MARK}*"):
        pid = tmp.name[len(f".{root.name}{TMP_MARK}"):].split("-", 1)[0]
        if pid.isdigit() and not _alive(int(pid)) and tmp.is_dir() and not tmp.is_symlink():
            shutil.rmtree(tmp, ignore_errors=True)


def move_into_place(tmp: Path, root: Path) -> None:
    """Rename the finished folder ``tmp`` to ``root``; an existing ``root`` is kept aside until the
    new one is in place, then removed (put back if the rename fails)."""
    old = None
    if root.exists():
        if root.is_dir() and not any(root.iterdir()):
            root.rmdir()
        else:  # overwrite: keep the old one aside until the new one is in place
            old = root.parent / f".{root.name}.old-{uuid.uuid4().hex[:8]}"
            os.replace(root, old)
    try:
        os.replace(tmp, root)
    except BaseException:
        if old is not None:
            os.replace(old, root)
        raise
    if old is not None:
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old, ignore_errors=True)
        else:
            old.unlink()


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
        self.image_size: tuple[int, int] | None = parse_image_size(self.meta.get("image_size"))
        if size is not None and self.image_size is None:
            raise ValueError(f"meta image_size {size!r} must be [height, width] > 0")
        self.records: list[FrameRecord] = []
        self._frames: set[int] = set()
        self._day_type: type | None = None
        self._tmp: Path | None = None
        self._extra: list[dict[str, str]] = []  # extra frames.csv columns of each record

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
        remove_stale_temporaries(self.root)
        self._tmp = temporary_sibling(self.root)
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

    def file_path(self, rel: str) -> Path:
        """Where an extra file ``rel`` (e.g. ``clips/clip_000.mp4``) goes, for a writer that
        streams into it; it becomes part of the dataset on commit (and goes on abort)."""
        if self._tmp is None:
            raise RuntimeError("DatasetWriter.file_path outside its `with` block (or after commit)")
        target = resolve_inside(self._tmp, rel)
        target.parent.mkdir(parents=True, exist_ok=True)
        return target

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
        extra: Mapping[str, Any] | None = None,
    ) -> int:
        """Write one frame; returns its frame id (the next integer unless ``frame`` is given).

        ``image`` (H, W, 3) uint8 RGB; ``ks``/``k`` (n,) physical joints in the robot's order;
        ``masks`` (I, H, W) bool, one per instrument in the robot's order. ``extra``: more
        ``frames.csv`` columns of this frame (e.g. a sequence's ``time`` and ``clip``), written
        after the standard ones; a row without one of them gets an empty cell.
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
        extra_cells = self._extra_cells(extra)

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
        self._extra.append(extra_cells)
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

    def _extra_cells(self, extra) -> dict[str, str]:
        cells = {}
        for name, value in (extra or {}).items():
            if name in frame_columns(self.robot) or not isinstance(name, str) or not name or "," in name:
                raise ValueError(f"extra column {name!r} is a standard column or not a plain name")
            cells[name] = _fmt(value) if isinstance(value, (float, np.floating)) else str(value)
        return cells

    def _day(self, day):
        if isinstance(day, (bool, np.bool_)) or not isinstance(day, (int, np.integer, str)):
            raise TypeError(f"day must be an int or a str, got {type(day).__name__}")
        day = int(day) if isinstance(day, (int, np.integer)) else day
        if isinstance(day, str) and (day.strip() != day or not day or INT_RE.match(day)):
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
        extra_cols = list(dict.fromkeys(c for cells in self._extra for c in cells))
        header = frame_columns(self.robot, with_k, with_masks) + extra_cols
        buf = io.StringIO()
        out = csv.writer(buf, lineterminator="\n")
        out.writerow(header)
        n, n_inst = self.robot.n_joints, len(self.robot.instruments)
        for r, cells in zip(self.records, self._extra):
            row = [str(r.frame), r.image, str(r.day), r.split] + [_fmt(v) for v in r.ks]
            if with_k:
                row += [_fmt(v) for v in r.k] if r.k is not None else [""] * n
            if with_masks:
                row += list(r.masks) if r.masks is not None else [""] * n_inst
            row += [cells.get(c, "") for c in extra_cols]
            out.writerow(row)
        (self._tmp / FRAMES_FILE).write_text(buf.getvalue(), encoding="utf-8")
        self._move_into_place()
        self._tmp = None
        return self.root

    def _move_into_place(self) -> None:
        self._check_target()
        move_into_place(self._tmp, self.root)
