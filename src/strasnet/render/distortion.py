"""Where OpenCV's lens-distortion polynomial can be inverted, and its inverse on a pixel grid.

The STRAS coefficients (k1 = -0.392, k2 = 0.171, k3 = -0.038) make the radial map
``r -> r (1 + k1 r^2 + k2 r^4 + k3 r^6)`` increase only up to r ~ 1.39 (normalised units, about
55 deg off axis), where it reaches r_d ~ 0.84, and fold back beyond. Points further out than the
fold are not seen by the modelled lens (the polynomial is a fit to the visible disc), and the
distorted image has no preimage beyond r_d ~ 0.84: its far left/right borders and corners stay
black, like the vignetted border of real frames. Both renderers use the fold radius to stay on
the monotone part; :func:`distortion_canvas` pads the undistorted canvas the reference renderer
draws a distorted image on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from strasnet.robot.camera import distort_normalised
from strasnet.robot.config import Camera


def radial_map(r: np.ndarray, dist) -> np.ndarray:
    """Distorted radius of undistorted normalised radius r, tangential terms left out."""
    radial_only = [float(c) for c in dist]
    radial_only[2:4] = [0.0, 0.0]
    rd, _ = distort_normalised(np.asarray(r, dtype=np.float64), np.zeros_like(r, dtype=np.float64), radial_only)
    return rd


def fold_radius(dist, r_max: float = 10.0) -> float:
    """Smallest normalised radius where the radial map stops increasing (``inf`` if it never does)."""
    r = np.linspace(0.0, r_max, 100001)
    rd = radial_map(r, dist)
    bad = np.flatnonzero(np.diff(rd) <= 0)
    return float(r[bad[0]]) if len(bad) else math.inf


def undistort_normalised(
    xd: np.ndarray, yd: np.ndarray, dist, iterations: int = 8, tol: float = 1e-9
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Invert ``distort_normalised`` point-wise by Newton's method on the monotone part.

    Returns undistorted (x, y) and ``valid``: False where no preimage inside the fold radius
    exists (the solution is then meaningless).
    """
    r_fold = fold_radius(dist)
    # Radial part first, by bisection on [0, r_fold] where it is monotone: a start point from
    # which Newton (with the tangential terms) cannot jump across the fold.
    rd = np.hypot(xd, yd).astype(np.float64)
    lo, hi = np.zeros_like(rd), np.full_like(rd, min(r_fold, 10.0))
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        g = radial_map(mid, dist)
        lo, hi = np.where(g < rd, mid, lo), np.where(g < rd, hi, mid)
    r0 = 0.5 * (lo + hi)
    s0 = np.where(rd > 1e-12, r0 / np.maximum(rd, 1e-12), 1.0)
    x, y = xd * s0, yd * s0
    h = 1e-7
    for _ in range(iterations):
        fx, fy = distort_normalised(x, y, dist)
        ex, ey = fx - xd, fy - yd
        ax, ay = distort_normalised(x + h, y, dist)
        bx, by = distort_normalised(x, y + h, dist)
        j11, j21 = (ax - fx) / h, (ay - fy) / h
        j12, j22 = (bx - fx) / h, (by - fy) / h
        det = j11 * j22 - j12 * j21
        det = np.where(np.abs(det) < 1e-12, 1e-12, det)
        dx = (j22 * ex - j12 * ey) / det
        dy = (-j21 * ex + j11 * ey) / det
        # Damped near the fold: never more than a tenth of the radius per step.
        step = np.hypot(dx, dy)
        cap = np.minimum(1.0, 0.1 * np.maximum(np.hypot(x, y), 0.1) / np.maximum(step, 1e-15))
        x, y = x - cap * dx, y - cap * dy
    fx, fy = distort_normalised(x, y, dist)
    valid = (np.hypot(fx - xd, fy - yd) < max(tol, 1e-7)) & (np.hypot(x, y) < r_fold)
    return x, y, valid


def undistortion_grid(camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every pixel of the distorted (H, W) image: its undistorted normalised (x, y), valid."""
    v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
    xd, yd = (u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy
    return undistort_normalised(xd, yd, camera.dist)


@dataclass(frozen=True)
class Canvas:
    """An undistorted camera padded to hold the preimage of every pixel of a distorted image.

    camera:     the padded, undistorted camera the scene is rendered with
    mask_scale: how many times finer than ``camera`` masks are drawn (at least 512 rows, at most 4)
    maps:       scale (1 and ``mask_scale``) -> (mu, mv), float32 (H, W): for every output pixel,
                its preimage in the canvas rendered that many times finer (u_s = s (u + .5) - .5,
                for ``cv2.remap``); pixels with no preimage read far outside (black, no mask)
    """

    camera: Camera
    mask_scale: int
    maps: dict[int, tuple[np.ndarray, np.ndarray]]


def distortion_canvas(camera: Camera) -> Canvas:
    """The :class:`Canvas` of the distorted images of ``camera``."""
    cam = camera
    x, y, valid = undistortion_grid(cam)
    us, vs = cam.fx * x + cam.cx, cam.fy * y + cam.cy
    if not valid.any():
        raise ValueError("ReferenceRenderer: no output pixel has a preimage under robot.camera.dist")
    left = max(0, math.ceil(-us[valid].min() + 1.5))
    right = max(0, math.ceil(us[valid].max() - (cam.width - 1) + 1.5))
    top = max(0, math.ceil(-vs[valid].min() + 1.5))
    bottom = max(0, math.ceil(vs[valid].max() - (cam.height - 1) + 1.5))
    canvas = Camera(
        width=cam.width + left + right,
        height=cam.height + top + bottom,
        fx=cam.fx,
        fy=cam.fy,
        cx=cam.cx + left,
        cy=cam.cy + top,
        dist=cam.dist,
        near=cam.near,
    )
    mask_scale = max(1, min(4, math.ceil(512 / canvas.height)))
    maps = {}
    for scale in {1, mask_scale}:
        mu = np.where(valid, scale * (us + left + 0.5) - 0.5, -1e4).astype(np.float32)
        mv = np.where(valid, scale * (vs + top + 0.5) - 0.5, -1e4).astype(np.float32)
        maps[scale] = (mu, mv)
    return Canvas(canvas, mask_scale, maps)
