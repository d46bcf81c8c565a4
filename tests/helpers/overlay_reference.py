"""The overlay drawn the plain way, the reference that ``strasnet.render.overlay``'s drawing (boxes
around the silhouettes, cached geometry, the legend drawn in place) must match pixel for pixel:
whole-frame masks (``masks_of_outlines``), ``cv2.findContours`` on the whole frame, a fresh copy
of the frame per call, the legend laid out from scratch every time. :func:`overlay_frame` is
``strasnet predict --overlay``'s composition of one frame (k_s at half the opacity, then k, then
the legend)."""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

from strasnet.render.outline import instrument_outlines
from strasnet.render.overlay import (_LIMIT, MEASURED_COLOR, PREDICTED_COLOR, SHIFT, _check_camera, default_thickness,
                                     masks_of_outlines)
from strasnet.robot.config import Camera, Robot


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
    color = tuple(int(c) for c in color)
    outlines = instrument_outlines(k, robot, camera, distortion)
    out = image.copy()
    if silhouette or outline:
        masks = masks_of_outlines(outlines, camera, distortion)
        union = masks.any(0)
        if silhouette and alpha > 0 and union.any():
            rows, cols = np.flatnonzero(union.any(1)), np.flatnonzero(union.any(0))
            box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))  # the silhouettes' bounding box
            sub = out[box]
            paint = np.empty_like(sub)
            paint[:] = color
            np.copyto(sub, cv2.addWeighted(sub, 1 - alpha, paint, alpha, 0.0), where=union[box][..., None])
        if outline:
            for m in masks:
                contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
                cv2.drawContours(out, contours, -1, color, th, lineType=cv2.LINE_AA)
    for o in outlines:
        if centreline:
            lines = [np.round(p * (1 << SHIFT)).astype(np.int32) for p in o.centreline if np.abs(p).max() < _LIMIT]
            if lines:
                cv2.polylines(out, lines, False, color, th, lineType=cv2.LINE_AA, shift=SHIFT)
        if tip and o.tip is not None and np.abs(o.tip).max() < _LIMIT:
            c = tuple(int(v) for v in np.round(o.tip * (1 << SHIFT)))
            cv2.circle(out, c, (2 * th + 2) << SHIFT, (0, 0, 0), -1, lineType=cv2.LINE_AA, shift=SHIFT)
            cv2.circle(out, c, (2 * th + 1) << SHIFT, color, -1, lineType=cv2.LINE_AA, shift=SHIFT)
    return out


def draw_legend(
    image: np.ndarray,
    entries: Sequence[tuple[str, tuple[int, int, int]]] = (("predicted", PREDICTED_COLOR),
                                                           ("measured k_s", MEASURED_COLOR)),
    corner: str = "top-left",
) -> np.ndarray:
    """A copy of ``image`` with a small key: a colour swatch and a label per entry, on a dark box
    in ``corner`` (``top-left``, ``top-right``, ``bottom-left``, ``bottom-right``)."""
    out = np.asarray(image).copy()
    h, w = out.shape[:2]
    scale = max(0.3, min(h, w) / 950)
    font, th = cv2.FONT_HERSHEY_SIMPLEX, max(1, round(scale * 1.5))
    sizes = [cv2.getTextSize(text, font, scale, th)[0] for text, _ in entries]
    line = max([s[1] for s in sizes] + [1]) + max(4, round(10 * scale))
    swatch, pad = line // 2 + 2, max(3, round(8 * scale))
    box_w = pad * 3 + swatch + max([s[0] for s in sizes] + [0])
    box_h = pad * 2 + line * len(entries)
    x0 = pad if "left" in corner else w - box_w - pad
    y0 = pad if "top" in corner else h - box_h - pad
    x1, y1 = min(w, x0 + box_w), min(h, y0 + box_h)
    x0, y0 = max(0, x0), max(0, y0)
    out[y0:y1, x0:x1] = (out[y0:y1, x0:x1].astype(np.float32) * 0.35).astype(np.uint8)
    for j, (text, color) in enumerate(entries):
        cy = y0 + pad + j * line + line // 2
        cv2.rectangle(out, (x0 + pad, cy - swatch // 2), (x0 + pad + swatch, cy + swatch // 2),
                      tuple(int(c) for c in color), -1)
        cv2.putText(out, text, (x0 + 2 * pad + swatch, cy + sizes[j][1] // 2), font, scale, (255, 255, 255), th,
                    cv2.LINE_AA)
    return out


def overlay_frame(rgb: np.ndarray, k, ks, robot: Robot, camera: Camera, alpha: float = 0.35,
                  distortion: bool = False, predicted=PREDICTED_COLOR, measured=MEASURED_COLOR) -> np.ndarray:
    """One frame of the predict overlay: k_s (when given) in ``measured`` at ``alpha / 2``, k in
    ``predicted`` at ``alpha``, the legend."""
    img = rgb.copy()
    if ks is not None:
        img = draw_instruments(img, ks, robot, camera, color=measured, alpha=alpha / 2, distortion=distortion)
    img = draw_instruments(img, k, robot, camera, color=predicted, alpha=alpha, distortion=distortion)
    labels = [("predicted", predicted)] + ([("measured k_s", measured)] if ks is not None else [])
    return draw_legend(img, labels)
