"""What `strasnet predict` reads: an image, a folder of images, a video file or a strasnet dataset.

:func:`open_source` looks at the path and returns a :class:`FrameSource`; iterating it gives
:class:`Frame` s in order (RGB uint8, the time in seconds, and the dataset's k_s / k when it has
them). The kinds:

- ``image``: one PNG / JPEG / BMP / TIFF file (time 0);
- ``folder``: the image files directly inside a folder, sorted by name (a name's digits compare
  as numbers, so ``frame_2.png`` comes before ``frame_10.png``), timed at ``fps`` (25 unless given);
- ``video``: mp4 / avi / mov / mkv / m4v, decoded with PyAV, timed by the video's own timestamps;
- ``dataset``: a folder with meta.yaml and frames.csv; every frame (or one split) in frame
  order, timed by its ``time`` column (sequences of ``strasnet generate --sequence``) or at
  ``fps``; its ``clip`` column (when there) tells where a new clip starts.

Problems are one-line :class:`~strasnet.errors.InputError` s naming the file: an unreadable image, an empty
folder or video, a frame that is not 3-channel 8-bit. Live sources (a camera, a stream URL,
standard input) are :mod:`strasnet.inference.live`'s.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from strasnet.data.format import read_dataset
from strasnet.data.sequence import read_sequence_columns
from strasnet.data.video import read_video, video_info
from strasnet.errors import InputError, UserError
from strasnet.robot.config import Robot

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v")
DEFAULT_FPS = 25.0


@dataclass
class Frame:
    """One input frame: ``rgb`` (H, W, 3) uint8; joints (n,) physical units when known."""

    index: int  # 0-based position in the input
    time_s: float
    name: str  # file name, "<video>#<index>", or the dataset's frame id
    rgb: np.ndarray
    ks: np.ndarray | None = None
    k: np.ndarray | None = None
    clip: str | None = None  # a new value starts a new clip (the temporal filter resets)


@dataclass
class FrameSource:
    """Frames of one input, read lazily in order."""

    path: Path
    kind: str  # image | folder | video | dataset
    count: int
    fps: float | None  # frames per second the times are based on (None: one image)
    size: tuple[int, int] | None  # (H, W) when known before reading (video, dataset)
    time_note: str
    robot: Robot | None = None  # the dataset's robot
    _frames: object = field(default=None, repr=False)

    def __iter__(self) -> Iterator[Frame]:
        return iter(self._frames())

    def describe(self) -> dict:
        return {"path": str(self.path), "kind": self.kind, "frames": self.count, "fps": self.fps,
                "time": self.time_note}


def _natural_key(name: str):
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", name)]


def read_rgb(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an image file; one-line error when it is not one."""
    data = np.fromfile(str(path), dtype=np.uint8) if path.is_file() else None
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data is not None and data.size else None
    if img is None:
        raise InputError(f"{path}: not a readable image")
    return check_rgb(img, str(path), bgr=True)


def check_rgb(img: np.ndarray, where: str, bgr: bool = False) -> np.ndarray:
    """``img`` as (H, W, 3) uint8 RGB, or a one-line error naming ``where``."""
    channels = 1 if img.ndim == 2 else img.shape[2]
    if channels != 3:
        raise InputError(f"{where}: has {channels} channel{'s' if channels != 1 else ''}; "
                                "predict reads 3-channel colour frames (RGB)")
    if img.dtype != np.uint8:
        raise InputError(f"{where}: is {img.dtype}; predict reads 8-bit frames")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if bgr else img


def _image_source(path: Path) -> FrameSource:
    def frames():
        yield Frame(0, 0.0, path.name, read_rgb(path))

    return FrameSource(path, "image", 1, None, None, "one image: time 0", _frames=frames)


def list_images(folder: str | Path) -> list[Path]:
    """The image files directly in ``folder`` in the input's order: by name, digits compared as
    numbers (the order a ``frame`` column of a k_s table counts in, for `predict` and
    `check-calibration` alike)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder of frames")
    files = sorted((p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
                   key=lambda p: _natural_key(p.name))
    if not files:
        raise InputError(f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
    return files


def _folder_source(path: Path, fps: float) -> FrameSource:
    files = list_images(path)

    def frames():
        for i, f in enumerate(files):
            yield Frame(i, i / fps, f.name, read_rgb(f))

    return FrameSource(path, "folder", len(files), fps, None,
                       f"frames in name order at {fps:g} frames/s (--fps)", _frames=frames)


def _video_source(path: Path) -> FrameSource:
    count, fps, size = video_info(path)
    if count == 0:
        raise InputError(f"{path}: the video has no frames")

    def frames():
        for i, t, rgb in read_video(path):
            yield Frame(i, float(t), f"{path.name}#{i}", check_rgb(rgb, f"{path} frame {i}"))

    return FrameSource(path, "video", count, fps, size, "the video's timestamps", _frames=frames)


def _sequence_columns(root: Path) -> dict[int, tuple[float, str]]:
    """``frame -> (time s, clip)`` of a sequence dataset (``strasnet generate --sequence``); empty
    for a dataset without these columns."""
    try:
        seq = read_sequence_columns(root)
    except UserError:
        return {}
    return {int(f): (float(t), str(c)) for f, c, t in zip(seq.frame, seq.clip, seq.time)}


def _dataset_source(path: Path, fps: float, split: str | None) -> FrameSource:
    ds = read_dataset(path)
    records = sorted(ds.select(split=split) if split else ds.records, key=lambda r: r.frame)
    if not records:
        raise InputError(f"{path}: no frames{f' in split {split!r}' if split else ''}")
    seq = _sequence_columns(path)
    timed = bool(seq) and all(r.frame in seq for r in records)
    note = "the dataset's time column" if timed else f"frames in frame order at {fps:g} frames/s (--fps)"

    def frames():
        for i, r in enumerate(records):
            t, clip = seq[r.frame] if timed else (i / fps, str(r.day))
            yield Frame(i, t, str(r.frame), ds.read_image(r), ks=r.ks, k=r.k, clip=clip)

    h, w = ds.image_size
    return FrameSource(path, "dataset", len(records), None if timed else fps, (h, w), note, robot=ds.robot,
                       _frames=frames)


def open_source(path: str | Path, fps: float | None = None, split: str | None = None) -> FrameSource:
    """The frames of ``path`` (kind chosen from what it is; see the module's docstring)."""
    path = Path(path)
    fps = float(fps) if fps else DEFAULT_FPS
    if fps <= 0:
        raise InputError(f"--fps must be > 0, got {fps}")
    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    if path.is_dir():
        if (path / "meta.yaml").is_file() and (path / "frames.csv").is_file():
            return _dataset_source(path, fps, split)
        return _folder_source(path, fps)
    suffix = path.suffix.lower()
    if suffix in IMAGE_SUFFIXES:
        return _image_source(path)
    if suffix in VIDEO_SUFFIXES:
        return _video_source(path)
    raise InputError(f"{path}: not an image ({', '.join(IMAGE_SUFFIXES)}), a video "
                            f"({', '.join(VIDEO_SUFFIXES)}), a folder of images or a dataset folder")
