"""A preview sheet of a dataset: image | ground-truth mask | k_s mask, one frame per row.

It answers at a glance the questions a dataset raises: do the images look like endoscope
frames, do the masks sit on the instruments, and how far off are the measured joints k_s (the
k_s mask is rendered from k_s with the reference renderer; its overlap with the true mask is the
"raw k_s" IoU of the paper's tables, printed on each row).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from strasnet.data.format.reader import Dataset, read_dataset
from strasnet.data.format.schema import FrameRecord
from strasnet.errors import InputError
from strasnet.render.reference import ReferenceRenderer

# Overlay colours (RGB), one per instrument in the robot's order (cycling beyond four).
INSTRUMENT_COLOURS = ((60, 230, 60), (40, 200, 255), (255, 220, 40), (230, 80, 230))
_TITLE_H = 22
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _display_scale(height: int) -> float:
    """Integer upscale for small images (pixels stay visible), downscale for large ones."""
    if height < 192:
        return float(-(-192 // height))
    if height > 300:
        return 285.0 / height
    return 1.0


def _resize(img: np.ndarray, scale: float, nearest: bool) -> np.ndarray:
    if scale == 1.0:
        return img
    h, w = img.shape[:2]
    size = (int(round(w * scale)), int(round(h * scale)))
    interp = cv2.INTER_NEAREST if nearest or scale > 1 else cv2.INTER_AREA
    return cv2.resize(img, size, interpolation=interp)


def _resize_masks(masks: np.ndarray | None, scale: float) -> np.ndarray | None:
    """(I, H, W) bool masks resized like the images (nearest neighbour)."""
    if masks is None:
        return None
    return np.stack([_resize(m.astype(np.uint8), scale, nearest=True) > 0 for m in masks])


def overlay_masks(image: np.ndarray, masks: np.ndarray | None, alpha: float = 0.35) -> np.ndarray:
    """``image`` (H, W, 3) uint8 RGB with each mask (I, H, W) tinted and outlined in its colour."""
    out = image.copy()
    if masks is None:
        return out
    for i, m in enumerate(masks):
        colour = np.array(INSTRUMENT_COLOURS[i % len(INSTRUMENT_COLOURS)], np.float32)
        m = np.asarray(m, bool)
        out[m] = np.round(out[m] * (1 - alpha) + colour * alpha).astype(np.uint8)
        contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, contours, -1, tuple(int(c) for c in colour), 1, cv2.LINE_8)
    return out


def short_names(names) -> list[str]:
    """The shortest upper-case prefixes that tell the instruments apart (one letter if it can)."""
    for n in range(1, max(map(len, names), default=1) + 1):
        short = [nm[:n].upper() for nm in names]
        if len(set(short)) == len(short):
            return short
    return [nm.upper() for nm in names]


def _iou(a: np.ndarray, b: np.ndarray) -> float | None:
    union = np.logical_or(a, b).sum()
    return None if union == 0 else float(np.logical_and(a, b).sum() / union)


def _label(img: np.ndarray, text: str, org: tuple[int, int], colour=(255, 255, 255), scale=0.4) -> None:
    """Text on a darkened box, readable on any background (``org`` is the baseline start)."""
    (tw, th), base = cv2.getTextSize(text, _FONT, scale, 1)
    x, y = org
    y0, y1 = max(0, y - th - 2), min(img.shape[0], y + base)
    x0, x1 = max(0, x - 2), min(img.shape[1], x + tw + 2)
    img[y0:y1, x0:x1] = (img[y0:y1, x0:x1] * 0.35).astype(np.uint8)
    cv2.putText(img, text, org, _FONT, scale, colour, 1, cv2.LINE_AA)


def _pick(ds: Dataset, n: int, seed: int) -> list[FrameRecord]:
    """``n`` frames drawn without replacement (seeded), shown in frame order."""
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(ds.records), size=min(n, len(ds.records)), replace=False)
    return sorted((ds.records[int(i)] for i in idx), key=lambda r: r.frame)


def _row(ds: Dataset, rec: FrameRecord, renderer, scale: float, names) -> np.ndarray:
    """One row of the sheet: image | ground truth | k_s, labelled."""
    image = ds.read_image(rec)
    gt = ds.read_masks(rec)
    gt_title = "GT mask"
    if gt is None and rec.k is not None:
        gt, gt_title = np.asarray(renderer.render(rec.k).masks, bool), "k mask"
    ks_masks = np.asarray(renderer.render(rec.ks).masks, bool)

    big = _resize(image, scale, nearest=False)
    cells = [
        big.copy(),
        overlay_masks(big, _resize_masks(gt, scale)),
        overlay_masks(big, _resize_masks(ks_masks, scale)),
    ]
    _label(cells[0], f"#{rec.frame} {rec.split} day {rec.day}", (4, 14))
    if gt is None:
        _label(cells[1], "no ground truth", (4, 14))
    else:
        _label(cells[1], gt_title, (4, 14))
        ious = [_iou(a, b) for a, b in zip(ks_masks, gt)]
        shown = ["-" if v is None else f"{v:.2f}" for v in ious]
        text = " ".join(f"{nm} {v}" for nm, v in zip(short_names(names), shown))
        _label(cells[2], f"IoU {text}", (4, 14))
    return np.hstack(cells)


def write_preview(root: str | Path, out_png: str | Path, n: int = 8, seed: int = 0) -> Path:
    """Write the preview sheet of the dataset at ``root`` to ``out_png``; returns its path.

    Columns: the image; the ground-truth masks (the stored masks, else rendered from k when
    the dataset has k, else left blank); the masks rendered from k_s. Masks are tinted and
    outlined, one colour per instrument (green, cyan, yellow, magenta); each row is labelled with its
    frame, split and day, and the k_s column with the IoU of k_s mask vs ground truth.
    """
    ds = read_dataset(root)
    if len(ds) == 0:
        raise InputError(f"{root}: the dataset has no frame to preview")
    height, width = ds.image_size
    scale = _display_scale(height)
    names = ds.robot.instrument_names
    # Only masks are needed from it: no anti-aliasing (masks are sampled at pixel centres).
    with ReferenceRenderer(ds.robot, height, width, supersample=1) as renderer:
        rows = [_row(ds, rec, renderer, scale, names) for rec in _pick(ds, n, seed)]

    sheet = np.vstack(rows)
    cell_w = sheet.shape[1] // 3
    title = np.full((_TITLE_H, sheet.shape[1], 3), 24, np.uint8)
    for c, text in enumerate(("image", "GT mask", "k_s mask")):
        _label(title, text, (c * cell_w + 6, 15), scale=0.45)
    x = sheet.shape[1] - 8
    for i in reversed(range(len(names))):
        colour = INSTRUMENT_COLOURS[i % len(INSTRUMENT_COLOURS)]
        x -= 8 + cv2.getTextSize(names[i], _FONT, 0.45, 1)[0][0]
        _label(title, names[i], (x, 15), colour=colour, scale=0.45)
    sheet = np.vstack([title, sheet])

    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out_png), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
        raise OSError(f"{out_png}: could not write the preview PNG")
    return out_png
