"""Folders of background images: which files count, reading one, fitting it to a size."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from strasnet.errors import UserError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


class BackgroundError(UserError, ValueError):
    """A backgrounds folder or image that cannot be used; the message names it."""


def list_background_images(folder: str | Path) -> list[Path]:
    """Every image file directly in ``folder``, sorted by name; errors name the folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise BackgroundError(f"backgrounds folder {folder}: not a directory")
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise BackgroundError(
            f"backgrounds folder {folder}: holds no image file ({', '.join(IMAGE_SUFFIXES)})"
        )
    return files


def read_rgb(path: str | Path) -> np.ndarray:
    """Read an image file as uint8 RGB; errors name the file."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None or img.size == 0:
        raise BackgroundError(f"background image {path}: cannot be read as an image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def fit_to_size(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """Scale ``image`` to cover ``height x width`` (aspect kept), then crop the centre."""
    ih, iw = image.shape[:2]
    if (ih, iw) == (height, width):
        return image
    s = max(height / ih, width / iw)
    nh, nw = max(height, int(round(ih * s))), max(width, int(round(iw * s)))
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    big = cv2.resize(image, (nw, nh), interpolation=interp)
    oy, ox = (nh - height) // 2, (nw - width) // 2
    return np.ascontiguousarray(big[oy : oy + height, ox : ox + width])
