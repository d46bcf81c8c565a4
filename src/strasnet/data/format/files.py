"""The files of a dataset: the one gate for paths read from frames.csv, and PNG encoding and decoding."""

from __future__ import annotations

from pathlib import Path, PurePosixPath, PureWindowsPath

import cv2
import numpy as np

from strasnet.data.format.schema import PNG_COMPRESSION, PNG_MAGIC, DatasetError, Problem
from strasnet.errors import UserError


class UnsafePathError(UserError, ValueError):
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
