"""Overlays: the instruments of joints k drawn over a frame with OpenCV, and their masks.

Fast (at 570 x 760 about 6 ms of one core for a whole overlay frame; no OpenGL): the exact images of the capsules of
``outline.py`` are rasterised by :func:`rasterise` (a pixel is in when its centre is), so the
masks are the soft renderer's without distortion and within a pixel's sliver of it with
(tests/test_overlay.py: IoU 1.000 / 0.996 at 96 x 128 and 192 x 256; the VTK reference is
about 0.998 from both), and lens distortion is the project's OpenCV model when asked for. On top of a
frame: the silhouette blended with ``alpha``, its outline, the centre line and a tip marker, one
colour per call (e.g. predicted joints in one colour, measured k_s in another, see
:func:`draw_legend`). Colours are RGB, images RGB uint8 (H, W, 3).

Drawing is two steps: :func:`instrument_drawing` (the geometry of k at a camera: masks rasterised
inside the silhouettes' bounding box only, their contours, centre lines, tip), which a caller may
keep for joints that repeat, and :func:`paint_instruments` (blending inside that box, lines and
discs, in place on a frame); :func:`draw_instruments` is both on a copy. The pixels are those of
whole-frame masks and contours (tests/test_overlay_frames.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import cv2
import numpy as np

from strasnet.render.distortion import undistortion_grid
from strasnet.render.outline import InstrumentOutline, instrument_outlines
from strasnet.robot.config import Camera, Robot

PREDICTED_COLOR = (40, 230, 90)  # green: joints predicted from the image
MEASURED_COLOR = (255, 150, 20)  # orange: the robot's measured k_s
MASK_COLOR = (60, 170, 255)  # light blue: a reference mask's edges (check-calibration)
SHIFT = 4  # fractional bits of the polygon coordinates handed to OpenCV (1/16 px)
_LIMIT = 1 << 26  # |pixel| beyond which a polygon is not handed to OpenCV (int32 with SHIFT)


@lru_cache(maxsize=8)
def _has_preimage(camera: Camera) -> np.ndarray:
    """(H, W) bool: pixels of the distorted image with a preimage inside the lens model's fold."""
    return undistortion_grid(camera)[2]


def _spans(polys: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows, first and last columns (int arrays) of the pixel centres inside convex polygons
    (N, V, 2) [px], clipped to the image: on row i, the columns ceil(x_left) .. floor(x_right)
    between the polygon's crossings of the line v = i."""
    polys = polys[np.isfinite(polys).all((1, 2))]
    y = polys[..., 1]
    top = np.maximum(np.ceil(y.min(1)), 0)
    bottom = np.minimum(np.floor(y.max(1)), height - 1)
    count = np.maximum(bottom - top + 1, 0).astype(np.int64)  # rows of each polygon
    poly = np.repeat(np.arange(len(polys)), count)
    row = top[poly].astype(np.int64) + np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    p = polys[poly]  # (R, V, 2): the polygon of every row
    q = np.roll(p, -1, axis=1)  # edge ends
    v = row[:, None].astype(np.float64)
    crosses = (p[..., 1] <= v) != (q[..., 1] <= v)  # half-open: a vertex on the row counts once
    dy = np.where(crosses, q[..., 1] - p[..., 1], 1.0)
    x = p[..., 0] + (v - p[..., 1]) * (q[..., 0] - p[..., 0]) / dy
    first = np.ceil(np.where(crosses, x, np.inf).min(1))
    last = np.floor(np.where(crosses, x, -np.inf).max(1))
    keep = (first <= last) & (last >= 0) & (first <= width - 1)
    first, last = np.clip(first[keep], 0, width - 1), np.clip(last[keep], 0, width - 1)
    return row[keep], first.astype(np.int64), last.astype(np.int64)


def rasterise(polygons: Sequence[np.ndarray], height: int, width: int) -> np.ndarray:
    """(H, W) bool: the pixels whose centres lie inside any of the convex polygons, each array of
    ``polygons`` (N, V, 2) in pixels (u, v) with pixel centres at integers.

    Exact, unlike ``cv2.fillConvexPoly`` (which fills every pixel a span touches: half a pixel
    too wide all round), and vectorised: the spans of all rows of all polygons at once, summed
    into one run-length array (+1 where a span starts, -1 after it ends).
    """
    spans = [_spans(np.asarray(p, dtype=np.float64), height, width) for p in polygons if len(p)]
    out = np.zeros((height, width), dtype=bool)
    if not spans or not any(len(s[0]) for s in spans):
        return out
    row, first, last = (np.concatenate(parts) for parts in zip(*spans))
    r0, r1 = int(row.min()), int(row.max()) + 1  # only the rows the polygons touch
    runs = np.zeros((r1 - r0, width + 1), dtype=np.int16)
    np.add.at(runs, (row - r0, first), 1)
    np.add.at(runs, (row - r0, last + 1), -1)
    out[r0:r1] = np.cumsum(runs, axis=1, dtype=np.int16)[:, :width] > 0
    return out


def _check_camera(camera: Camera | None, robot: Robot, height: int, width: int) -> Camera:
    if camera is None:
        return robot.camera.resized(height, width)
    if (camera.height, camera.width) != (height, width):
        raise ValueError(f"camera is {camera.height} x {camera.width}, the image {height} x {width}: "
                         "give the camera at the image's size (camera.resized(H, W))")
    return camera


def masks_of_outlines(outlines: Sequence[InstrumentOutline], camera: Camera, distortion: bool = False,
                      clip_to_lens: bool = True) -> np.ndarray:
    """(I, H, W) bool masks of outlines drawn for ``camera`` (pixel centres inside the silhouette).

    ``clip_to_lens`` (with distortion): pixels without a preimage under the lens model are in no
    mask, as in both renderers.
    """
    h, w = camera.height, camera.width
    out = np.stack([rasterise([o.polygons, o.caps], h, w) for o in outlines]) if outlines else np.zeros((0, h, w), bool)
    if distortion and clip_to_lens:
        out &= _has_preimage(camera)
    return out


def instrument_masks(k, robot: Robot, camera: Camera | None = None, distortion: bool = False) -> np.ndarray:
    """(I, H, W) bool: each instrument's silhouette for physical joints k (n,) [mm, deg, mm],
    alone (masks overlap where instruments cross), at ``camera`` (default: the robot's native)."""
    camera = camera if camera is not None else robot.camera
    return masks_of_outlines(instrument_outlines(k, robot, camera, distortion), camera, distortion)


def default_thickness(height: int, width: int) -> int:
    """Line width [px] for an image: 2 at 570 x 760, 1 below about 430 px."""
    return max(1, round(min(height, width) / 285))


@dataclass
class InstrumentDrawing:
    """Everything :func:`paint_instruments` draws for one k at one camera, without the frame.

    box:      (rows, cols) slices of the silhouettes' bounding box, or None when no pixel is in
    union:    (box rows, box cols) uint8: 1 at the pixels of any silhouette inside ``box``
    contours: per instrument, ``cv2.findContours``' external contours of its mask (image pixels)
    lines:    per instrument, the centre line's polylines in 1 / 2**SHIFT px (int32)
    tips:     per instrument, the tip in 1 / 2**SHIFT px, or None when it is not seen
    """

    box: tuple[slice, slice] | None
    union: np.ndarray | None
    contours: list[tuple]
    lines: list[list[np.ndarray]]
    tips: list[tuple[int, int] | None]


def _instrument_spans(outline: InstrumentOutline, height: int, width: int):
    spans = [_spans(np.asarray(p, dtype=np.float64), height, width) for p in (outline.polygons, outline.caps) if len(p)]
    spans = [s for s in spans if len(s[0])]
    return tuple(np.concatenate(parts) for parts in zip(*spans)) if spans else None


def instrument_drawing(k, robot: Robot, camera: Camera, distortion: bool = False) -> InstrumentDrawing:
    """The geometry :func:`draw_instruments` draws for joints k (n,) at ``camera``: the masks of
    :func:`masks_of_outlines` rasterised only inside their bounding box (2 px of margin, so that
    ``cv2.findContours`` there finds the contours it finds on the whole frame), their union, the
    contours, centre lines and tips. Depends on k, the camera and the lens model only: a drawing
    made once serves every frame with the same k."""
    h, w = camera.height, camera.width
    outlines = instrument_outlines(k, robot, camera, distortion)
    spans = [_instrument_spans(o, h, w) for o in outlines]
    box, union, contours = None, None, [((), None) for _ in outlines]
    if any(s is not None for s in spans):
        rows = np.concatenate([s[0] for s in spans if s is not None])
        firsts = np.concatenate([s[1] for s in spans if s is not None])
        lasts = np.concatenate([s[2] for s in spans if s is not None])
        r0, r1 = max(int(rows.min()) - 2, 0), min(int(rows.max()) + 3, h)
        c0, c1 = max(int(firsts.min()) - 2, 0), min(int(lasts.max()) + 3, w)
        masks = np.zeros((len(outlines), r1 - r0, c1 - c0), dtype=bool)
        for m, s in zip(masks, spans):
            if s is not None:  # the run-length fill of rasterise, inside the box
                runs = np.zeros((r1 - r0, c1 - c0 + 1), dtype=np.int16)
                np.add.at(runs, (s[0] - r0, s[1] - c0), 1)
                np.add.at(runs, (s[0] - r0, s[2] + 1 - c0), -1)
                m[:] = np.cumsum(runs, axis=1, dtype=np.int16)[:, : c1 - c0] > 0
        if distortion:
            masks &= _has_preimage(camera)[r0:r1, c0:c1]
        any_union = masks.any(0)
        if any_union.any():
            rr, cc = np.flatnonzero(any_union.any(1)), np.flatnonzero(any_union.any(0))
            box = (slice(r0 + rr[0], r0 + rr[-1] + 1), slice(c0 + cc[0], c0 + cc[-1] + 1))
            union = np.ascontiguousarray(any_union[rr[0]: rr[-1] + 1, cc[0]: cc[-1] + 1]).view(np.uint8)
        contours = [cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE, offset=(c0, r0))
                    for m in masks]
    lines = [[np.round(p * (1 << SHIFT)).astype(np.int32) for p in o.centreline if np.abs(p).max() < _LIMIT]
             for o in outlines]
    tips = [tuple(int(v) for v in np.round(o.tip * (1 << SHIFT))) if o.tip is not None and np.abs(o.tip).max() < _LIMIT
            else None for o in outlines]
    return InstrumentDrawing(box, union, [c[0] for c in contours], lines, tips)


def paint_instruments(out: np.ndarray, drawing: InstrumentDrawing, color: tuple[int, int, int], alpha: float,
                      thickness: int, silhouette: bool = True, outline: bool = True, centreline: bool = True,
                      tip: bool = True) -> np.ndarray:
    """Draw ``drawing`` on ``out`` (H, W, 3) uint8 RGB in place (see :func:`draw_instruments`)."""
    color = tuple(int(c) for c in color)
    if silhouette and alpha > 0 and drawing.box is not None:
        sub = out[drawing.box]
        paint = np.empty_like(sub)
        paint[:] = color
        cv2.copyTo(cv2.addWeighted(sub, 1 - alpha, paint, alpha, 0.0), drawing.union, sub)  # into sub, a view
    if outline:
        for contours in (c for c in drawing.contours if len(c)):
            cv2.drawContours(out, contours, -1, color, thickness, lineType=cv2.LINE_AA)
    for lines, c in zip(drawing.lines, drawing.tips):
        if centreline and lines:
            cv2.polylines(out, lines, False, color, thickness, lineType=cv2.LINE_AA, shift=SHIFT)
        if tip and c is not None:
            cv2.circle(out, c, (2 * thickness + 2) << SHIFT, (0, 0, 0), -1, lineType=cv2.LINE_AA, shift=SHIFT)
            cv2.circle(out, c, (2 * thickness + 1) << SHIFT, color, -1, lineType=cv2.LINE_AA, shift=SHIFT)
    return out


def draw_instruments(
    image: np.ndarray,
    k,
    robot: Robot,
    camera: Camera | None = None,
    color: tuple[int, int, int] = PREDICTED_COLOR,
    silhouette: bool = True,
    outline: bool = True,
    centreline: bool = True,
    tip: bool = True,
    alpha: float = 0.35,
    thickness: int | None = None,
    distortion: bool = False,
) -> np.ndarray:
    """A copy of ``image`` (H, W, 3) uint8 RGB with the instruments of joints k (n,) drawn on it.

    camera:     at the image's size (default ``robot.camera.resized(H, W)``)
    silhouette: blend ``color`` over the silhouettes, ``alpha`` of it (0: none, 1: opaque)
    outline:    each instrument's contour, ``thickness`` px wide
    centreline: the centre line; ``tip`` a filled disc at the distal tip, with a dark ring
    distortion: draw through the camera's lens model (OpenCV), as the frames were taken
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"expected an RGB uint8 image (H, W, 3), got {image.dtype} {image.shape}")
    h, w = image.shape[:2]
    camera = _check_camera(camera, robot, h, w)
    th = default_thickness(h, w) if thickness is None else int(thickness)
    return paint_instruments(image.copy(), instrument_drawing(k, robot, camera, distortion), color, alpha, th,
                             silhouette, outline, centreline, tip)


@lru_cache(maxsize=32)
def _legend_layout(h: int, w: int, texts: tuple[str, ...], corner: str):
    scale = max(0.3, min(h, w) / 950)
    font, th = cv2.FONT_HERSHEY_SIMPLEX, max(1, round(scale * 1.5))
    sizes = [cv2.getTextSize(text, font, scale, th)[0] for text in texts]
    line = max([s[1] for s in sizes] + [1]) + max(4, round(10 * scale))
    swatch, pad = line // 2 + 2, max(3, round(8 * scale))
    box_w = pad * 3 + swatch + max([s[0] for s in sizes] + [0])
    box_h = pad * 2 + line * len(texts)
    x0 = pad if "left" in corner else w - box_w - pad
    y0 = pad if "top" in corner else h - box_h - pad
    x1, y1 = min(w, x0 + box_w), min(h, y0 + box_h)
    return scale, font, th, sizes, line, swatch, pad, max(0, x0), max(0, y0), x1, y1


def draw_legend(
    image: np.ndarray,
    entries: Sequence[tuple[str, tuple[int, int, int]]] = (("predicted", PREDICTED_COLOR),
                                                           ("measured k_s", MEASURED_COLOR)),
    corner: str = "top-left",
    inplace: bool = False,
) -> np.ndarray:
    """``image`` (a copy, or itself with ``inplace``) with a small key: a colour swatch and a label
    per entry, on a dark box in ``corner`` (``top-left``, ``top-right``, ``bottom-left``,
    ``bottom-right``). The layout is computed once per size, labels and corner."""
    out = np.asarray(image) if inplace else np.asarray(image).copy()
    h, w = out.shape[:2]
    scale, font, th, sizes, line, swatch, pad, x0, y0, x1, y1 = _legend_layout(h, w, tuple(t for t, _ in entries),
                                                                              corner)
    out[y0:y1, x0:x1] = (out[y0:y1, x0:x1].astype(np.float32) * 0.35).astype(np.uint8)
    for j, (text, color) in enumerate(entries):
        cy = y0 + pad + j * line + line // 2
        cv2.rectangle(out, (x0 + pad, cy - swatch // 2), (x0 + pad + swatch, cy + swatch // 2),
                      tuple(int(c) for c in color), -1)
        cv2.putText(out, text, (x0 + 2 * pad + swatch, cy + sizes[j][1] // 2), font, scale, (255, 255, 255), th,
                    cv2.LINE_AA)
    return out
