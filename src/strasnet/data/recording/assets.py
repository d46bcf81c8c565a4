"""What an import reads besides the log: the masks of annotated frames, the background clip or
folder, image resizing, and the sha256 of every source file for ``meta.yaml``.

Masks: ``MASKS_DIR/<frame:06d>_<instrument>.png`` (frame = 0-based index in the video, one binary
PNG per instrument of the robot, at the video's size; any non-zero pixel is instrument).
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from strasnet.data.backgrounds.files import list_background_images, read_rgb
from strasnet.data.recording.sync import iter_frames, open_recording
from strasnet.errors import InputError
from strasnet.robot.config import Robot

MASK_RE = re.compile(r"^(\d+)_(.+)\.png$", re.IGNORECASE)


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def sha256_files(files: list[Path], root: Path) -> str:
    """One digest of several files: the sha256 of the ``sha256sum`` listing ("<hex>  <name>\\n"
    per file, names relative to ``root``, in the order given)."""
    listing = "".join(f"{sha256_file(f)}  {f.relative_to(root).as_posix()}\n" for f in files)
    return hashlib.sha256(listing.encode()).hexdigest()


def describe(path: Path | None, files: list[Path] | None = None) -> dict | None:
    """``{file, sha256}`` of a file, or ``{folder, files, sha256}`` of a folder's ``files``."""
    if path is None:
        return None
    if files is None:
        return {"file": str(path), "sha256": sha256_file(path)}
    return {"folder": str(path), "files": len(files), "sha256": sha256_files(files, path)}


def resize(image: np.ndarray, size: tuple[int, int], nearest: bool = False) -> np.ndarray:
    """``image`` at ``size`` (H, W): area averaging down, linear up, nearest for masks."""
    h, w = size
    if image.shape[:2] == (h, w):
        return image
    small = h * w < image.shape[0] * image.shape[1]
    interp = cv2.INTER_NEAREST if nearest else (cv2.INTER_AREA if small else cv2.INTER_LINEAR)
    return cv2.resize(image, (w, h), interpolation=interp)


def index_masks(folder: Path, robot: Robot, frames: int) -> dict[int, list[Path]]:
    """Frame index -> its mask files (the robot's instrument order); every frame named has all."""
    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder of masks")
    names = robot.instrument_names
    found: dict[int, dict[str, Path]] = {}
    for f in sorted(folder.iterdir()):
        if f.suffix.lower() != ".png":
            continue
        m = MASK_RE.match(f.name)
        if not m or m.group(2) not in names:
            raise InputError(f"{f}: a mask must be named <frame:06d>_<instrument>.png with an instrument of "
                             f"the robot ({', '.join(names)})")
        frame = int(m.group(1))
        if frame >= frames:
            raise InputError(f"{f}: frame {frame} is not in the recording (frames 0..{frames - 1})")
        found.setdefault(frame, {})[m.group(2)] = f
    if not found:
        raise InputError(f"{folder}: holds no mask (<frame:06d>_<instrument>.png)")
    out = {}
    for frame, files in sorted(found.items()):
        missing = [n for n in names if n not in files]
        if missing:
            raise InputError(f"{folder}: frame {frame} has no mask {frame:06d}_{missing[0]}.png "
                             "(give every instrument's mask of an annotated frame)")
        out[frame] = [files[n] for n in names]
    return out


def read_masks(files: list[Path], video_size: tuple[int, int], size: tuple[int, int]) -> np.ndarray:
    """(I, H, W) bool masks at ``size`` (nearest), each checked to be at the video's size."""
    out = []
    for f in files:
        m = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        if m is None:
            raise InputError(f"{f}: cannot be read as a PNG mask")
        if m.shape != tuple(video_size):
            raise InputError(f"{f}: {m.shape[0]}x{m.shape[1]}, the recording's frames are "
                             f"{video_size[0]}x{video_size[1]}")
        out.append(resize((m > 0).astype(np.uint8), size, nearest=True) > 0)
    return np.stack(out)


def background_images(path: Path) -> tuple[Iterator[np.ndarray], list[Path] | None]:
    """The RGB images of a background clip or folder, and the folder's files (None for a clip)."""
    if path.is_dir():
        files = list_background_images(path)
        return (read_rgb(f) for f in files), files
    source = open_recording(path)
    return (rgb for _, rgb in iter_frames(source)), None
