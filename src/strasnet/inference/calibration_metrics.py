"""The numbers of ``strasnet check-calibration``: how far projected instruments are from where the
frames show them, and how much of them falls outside the image.

- :func:`edge_offset`: the mean distance [px] between the *visible* edges of two masks (edge
  pixels inside the image, not on its border nor on the rim of the lens' image), symmetric: the
  mean of (each projected edge pixel -> nearest mask edge) and (each mask edge pixel -> nearest
  projected edge), by ``cv2.distanceTransform``. 0 for identical masks, about |d| / 2 .. |d|
  for a mask moved by d (edges along d do not move).
- :func:`edge_shift`: the mean vector (du, dv) [px] from the projected visible edges to the
  mask's: a systematic shift over many frames points at cx / cy or an exit's translation
  (unlike centroids, not biased where the image border cuts an instrument).
- :func:`outside_fraction`: of an instrument's centre line, from where it first comes into
  the image to its tip, the share of its length (3-D, mm) that projects outside the image;
  1 when it never comes in. The stretch before it comes in is left out: on a robot whose
  channel exits lie beside the lens (STRAS) the first millimetres are always outside the
  field of view, whatever the calibration.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch

from strasnet.render.outline import project_pixels
from strasnet.robot.config import Camera, Robot
from strasnet.robot.kinematics import forward_kinematics

STEP_MM = 0.5  # centre-line sampling of outside_fraction


def visible_edges(mask: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool: pixels of ``mask`` with a 4-neighbour outside it, except on the image's
    border and next to pixels that are not ``valid`` (where the mask is cut, not an edge)."""
    m = mask.astype(np.uint8)
    inner = cv2.erode(m, np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8), borderType=cv2.BORDER_REPLICATE)
    edges = m.astype(bool) & ~inner.astype(bool)
    edges[0, :] = edges[-1, :] = edges[:, 0] = edges[:, -1] = False
    if valid is not None:
        cut = cv2.erode(valid.astype(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
        edges &= cut.astype(bool)
    return edges


def _distance_to(edges: np.ndarray) -> np.ndarray:
    """(H, W) float32: each pixel's Euclidean distance [px] to the nearest pixel of ``edges``."""
    return cv2.distanceTransform((~edges).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def edge_offset(projected: np.ndarray, mask: np.ndarray, valid: np.ndarray | None = None) -> float:
    """Symmetric mean distance [px] between the visible edges of two (H, W) bool masks.

    nan when either has no visible edge (see :func:`unmatched`: an instrument one of them shows
    and the other does not has no offset inside the image).
    """
    a, b = visible_edges(projected, valid), visible_edges(mask, valid)
    if not a.any() or not b.any():
        return math.nan
    return 0.5 * float(_distance_to(b)[a].mean() + _distance_to(a)[b].mean())


def unmatched(projected: np.ndarray, mask: np.ndarray, valid: np.ndarray | None = None) -> bool:
    """Whether exactly one of the two masks has visible edges (an instrument projected out of
    the image that the frame shows, or the reverse)."""
    return bool(visible_edges(projected, valid).any()) != bool(visible_edges(mask, valid).any())


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two bool masks; nan when both are empty."""
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else math.nan


def _nearest(edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel: (u, v) of the nearest pixel of ``edges`` (H, W, 2) and its distance (H, W)."""
    dist, labels = cv2.distanceTransformWithLabels((~edges).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_5,
                                                   labelType=cv2.DIST_LABEL_PIXEL)
    vv, uu = np.nonzero(edges)  # labels number the zero pixels in row-major order, from 1
    order = np.zeros(labels.max() + 1, dtype=np.int64)
    order[1:] = np.arange(len(uu))
    idx = order[labels]
    return np.stack([uu[idx], vv[idx]], -1), dist


def edge_shift(projected: np.ndarray, mask: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """(2,) how far the mask's visible edges sit from the projected ones, as a mean vector (du, dv)
    [px]: each projected edge pixel to its nearest mask edge pixel, and the reverse negated,
    averaged (one step of ICP's translation). A mask moved by d gives d's component normal to
    the edges (d itself over edges of every direction), as long as |d| is under half the width
    of a tube (else an edge meets the other side's); nan when either has no visible edge."""
    a, b = visible_edges(projected, valid), visible_edges(mask, valid)
    if not a.any() or not b.any():
        return np.full(2, math.nan)
    va, ua = np.nonzero(a)
    vb, ub = np.nonzero(b)
    to_b, _ = _nearest(b)
    to_a, _ = _nearest(a)
    forward = (to_b[va, ua] - np.stack([ua, va], -1)).mean(0)
    backward = (np.stack([ub, vb], -1) - to_a[vb, ub]).mean(0)
    return 0.5 * (forward + backward)


def outside_fraction(k, robot: Robot, camera: Camera, distortion: bool = False) -> np.ndarray:
    """(I,) per instrument: the share of its centre line from where it first projects inside the
    image to its tip that projects outside (1: it never does; nan: nothing of it is out of the
    channel and in front of the camera)."""
    cl = forward_kinematics(torch.from_numpy(np.asarray(k, dtype=np.float64)), robot)
    seg, _, valid = (t.numpy() for t in cl.segments())  # (I, M, 2, 3), (I, M)
    out = np.full(len(robot.instruments), math.nan)
    for i in range(len(robot.instruments)):
        a, b = seg[i, valid[i], 0], seg[i, valid[i], 1]
        if not len(a):
            continue
        n = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=-1) / STEP_MM)).astype(np.int64)
        f = np.concatenate([(np.arange(c) + 0.5) / c for c in n])  # piece centres, equal lengths per segment
        s = np.repeat(np.arange(len(a)), n)
        pts = a[s] + f[:, None] * (b[s] - a[s])
        length = np.repeat(np.linalg.norm(b - a, axis=-1) / n, n)  # (Q,) mm each piece stands for
        uv, seen = project_pixels(pts, camera, distortion)
        if not seen.any():
            continue
        inside = seen & (uv[:, 0] >= -0.5) & (uv[:, 0] < camera.width - 0.5)
        inside &= (uv[:, 1] >= -0.5) & (uv[:, 1] < camera.height - 0.5)
        if not inside.any():
            out[i] = 1.0
            continue
        first = int(np.argmax(inside))
        out[i] = float(length[first:][~inside[first:]].sum() / length[first:].sum())
    return out
