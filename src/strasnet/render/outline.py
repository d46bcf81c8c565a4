"""The instruments' images as polygons and polylines in pixels: what ``overlay.py`` draws.

The solids are those of both renderers (``soft.py``, ``reference.py``): every centre-line
segment of ``forward_kinematics`` swept by a ball of radius d / 2 of its section, i.e. a
cylinder closed by two spheres. Their images are built exactly, then handed to OpenCV's
polygon filling:

- a cylinder piece A -> B (axis direction D, radius r) seen from the camera centre O has two
  silhouette generators, the lines A + e -> B + e where the plane through O and the axis'
  parallel is tangent: with F the foot of the perpendicular from O on the axis (d = |F|),
  u = -F / d, v = D x u and cos(alpha) = r / d, e = r (cos(alpha) u +- sin(alpha) v). Their
  four end points projected give the piece's silhouette (a convex quadrilateral without lens
  distortion);
- a sphere (centre X, radius r) images to the cone of rays tangent to it: the circle of centre
  X (1 - r^2 / |X|^2) and radius r sqrt(1 - r^2 / |X|^2) in the plane normal to X, sampled at
  ``cap_sides`` points (its polygon scaled to the circle's area).

Clipping: the axis is cut at depth z = near + r, so every drawn surface point has z >= near
(the slice of the capsule between near and near + r, which images far outside the frame of any
robot whose exits lie in the lens plane, is left out). With distortion
(``project_pixels(..., distortion=True)``: the project's ``distort_normalised``, the OpenCV
model) a straight piece images to a curve, so segments are cut into pieces of at most
``piece_mm`` and each piece is drawn as its own quadrilateral; points beyond the lens model's
fold radius are not seen (as in both renderers) and a polygon with such a vertex is dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from strasnet.render.distortion import fold_radius
from strasnet.robot.camera import distort_normalised
from strasnet.robot.config import Camera, Robot
from strasnet.robot.kinematics import forward_kinematics

CAP_SIDES = 32  # vertices of a sphere's image
PIECE_MM = 1.5  # longest straight piece drawn as one polygon under lens distortion
_EPS = 1e-9


@dataclass
class InstrumentOutline:
    """One instrument's image at one camera, in pixels (u, v), pixel centres at integers.

    polygons:   (Q, V, 2) float64: quadrilaterals of the cylinder pieces (V = 4) ...
    caps:       (S, CAP_SIDES, 2) float64: ... and polygons of the spheres at the segment ends
    centreline: list of (L, 2) float64 polylines of the centre line (z >= near, seen)
    tip:        (2,) float64 the distal tip, or None when it is not seen
    """

    polygons: np.ndarray
    caps: np.ndarray
    centreline: list[np.ndarray]
    tip: np.ndarray | None


@lru_cache(maxsize=16)
def _fold(dist: tuple[float, ...]) -> float:
    return fold_radius(dist)


def project_pixels(points: np.ndarray, camera: Camera, distortion: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points (..., 3) [mm] -> pixels (..., 2) as (u, v) and ``seen`` (...,) bool.

    ``seen``: in front of the near plane and, with distortion, inside the fold radius of the
    lens model (beyond it ``distort_normalised`` folds back into the image). Points behind the
    near plane get meaningless pixels; points beyond the fold are moved radially onto it first,
    so they land on the rim of the lens' image (a polygon across the rim is cut there).
    """
    p = np.asarray(points, dtype=np.float64)
    z = p[..., 2]
    seen = z >= camera.near * (1 - 1e-9)
    zs = np.where(seen, z, 1.0)
    xn, yn = p[..., 0] / zs, p[..., 1] / zs
    if distortion:
        fold, rn = _fold(tuple(camera.dist)), np.hypot(xn, yn)
        seen &= rn < fold
        shrink = np.where(rn < fold, 1.0, fold * (1 - 1e-9) / np.maximum(rn, _EPS))
        xn, yn = distort_normalised(xn * shrink, yn * shrink, camera.dist)
    uv = np.stack([camera.fx * xn + camera.cx, camera.fy * yn + camera.cy], axis=-1)
    return uv, seen


def _clip_at_depth(a: np.ndarray, b: np.ndarray, zmin: np.ndarray):
    """Segments a -> b (M, 3) cut to z >= zmin (M,); returns a', b' and ``keep`` (M,)."""
    za, zb = a[:, 2], b[:, 2]
    keep = (za >= zmin) | (zb >= zmin)
    dz = np.where(np.abs(zb - za) < _EPS, _EPS, zb - za)
    s = np.clip((zmin - za) / dz, 0.0, 1.0)[:, None]  # where the segment crosses zmin
    cut = a + s * (b - a)
    a2 = np.where((za < zmin)[:, None], cut, a)
    b2 = np.where((zb < zmin)[:, None], cut, b)
    return a2, b2, keep


def _pieces(a: np.ndarray, b: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cut segment m of a -> b (M, 3) into n[m] equal pieces: starts, ends (Q, 3), segment index (Q,)."""
    seg = np.repeat(np.arange(len(a)), n)
    j = np.arange(len(seg)) - np.repeat(np.cumsum(n) - n, n)
    f0, f1 = (j / n[seg])[:, None], ((j + 1) / n[seg])[:, None]
    d = b[seg] - a[seg]
    return a[seg] + f0 * d, a[seg] + f1 * d, seg


def _cylinder_quads(a: np.ndarray, b: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Silhouette generators of cylinders a -> b (Q, 3), radius r (Q,): corners (Q, 4, 3), ok (Q,)."""
    d = b - a
    length = np.linalg.norm(d, axis=-1)
    dhat = d / np.maximum(length, _EPS)[:, None]
    foot = a - (a * dhat).sum(-1, keepdims=True) * dhat  # perpendicular from the camera centre
    dist = np.linalg.norm(foot, axis=-1)
    ok = (length > _EPS) & (dist > r * (1 + 1e-6))
    u = -foot / np.maximum(dist, _EPS)[:, None]
    v = np.cross(dhat, u)
    cos_a = np.where(ok, r / np.maximum(dist, _EPS), 0.0)[:, None]
    sin_a = np.sqrt(np.clip(1 - cos_a**2, 0.0, 1.0))
    e1 = r[:, None] * (cos_a * u + sin_a * v)
    e2 = r[:, None] * (cos_a * u - sin_a * v)
    return np.stack([a + e1, b + e1, b + e2, a + e2], axis=1), ok


def _sphere_rims(x: np.ndarray, r: np.ndarray, sides: int) -> tuple[np.ndarray, np.ndarray]:
    """Rims of tangency of spheres (S, 3), radius r (S,) seen from the origin: (S, sides, 3), ok (S,)."""
    n2 = (x * x).sum(-1)
    ok = n2 > (r * (1 + 1e-6)) ** 2
    q = np.where(ok, r * r / np.maximum(n2, _EPS), 0.0)
    centre = x * (1 - q)[:, None]
    rho = r * np.sqrt(1 - q)
    rho = rho * math.sqrt(2 * math.pi / (sides * math.sin(2 * math.pi / sides)))  # the circle's area
    nhat = x / np.sqrt(np.maximum(n2, _EPS))[:, None]
    helper = np.where(np.abs(nhat[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(nhat, helper)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(nhat, e1)
    th = np.linspace(0.0, 2 * math.pi, sides, endpoint=False)
    ring = np.cos(th)[None, :, None] * e1[:, None] + np.sin(th)[None, :, None] * e2[:, None]
    return centre[:, None] + rho[:, None, None] * ring, ok


def _centreline(points: np.ndarray, valid: np.ndarray, camera: Camera, distortion: bool):
    """Polylines (list of (L, 2)) of knots (P, 3) where valid (P,), cut at near, split where unseen."""
    knots = points[valid]
    if len(knots) < 2:
        return []
    a, b, keep = _clip_at_depth(knots[:-1], knots[1:], np.full(len(knots) - 1, camera.near))
    a, b = a[keep], b[keep]
    if not len(a):
        return []
    n = np.ones(len(a), dtype=np.int64)
    if distortion:
        n = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=-1) / PIECE_MM)).astype(np.int64)
    p0, p1, _ = _pieces(a, b, n)
    uv0, s0 = project_pixels(p0, camera, distortion)
    uv1, s1 = project_pixels(p1, camera, distortion)
    lines, run = [], []
    for i in range(len(p0)):
        joined = bool(run) and np.abs(run[-1] - uv0[i]).max() < 1e-6  # not after a clipped stretch
        if not (s0[i] and s1[i]) or not joined:
            if len(run) > 1:
                lines.append(np.array(run))
            run = [uv0[i]] if s0[i] and s1[i] else []
        if run:
            run.append(uv1[i])
    if len(run) > 1:
        lines.append(np.array(run))
    return lines


def instrument_outlines(
    k, robot: Robot, camera: Camera, distortion: bool = False, cap_sides: int = CAP_SIDES
) -> list[InstrumentOutline]:
    """The image of every instrument (robot order) for physical joints ``k`` (n,) [mm, deg, mm]."""
    k = np.asarray(k, dtype=np.float64)
    if k.shape != (robot.n_joints,):
        raise ValueError(f"expected k of shape ({robot.n_joints},) ({', '.join(robot.joints.names)}), got {k.shape}")
    if not np.isfinite(k).all():
        raise ValueError("joint values must be finite")
    cl = forward_kinematics(torch.from_numpy(k), robot)
    seg, radius, valid = (t.numpy() for t in cl.segments())  # (I, M, 2, 3), (I, M), (I, M)
    points, knot_valid = cl.points.numpy(), cl.valid.numpy()  # (I, P, 3), (I, P)
    out = []
    for i in range(len(robot.instruments)):
        m = valid[i]
        r = radius[i][m]
        a, b, keep = _clip_at_depth(seg[i, m, 0], seg[i, m, 1], camera.near + r)
        a, b, r = a[keep], b[keep], r[keep]
        n = np.ones(len(a), dtype=np.int64)
        if distortion and len(a):
            n = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=-1) / PIECE_MM)).astype(np.int64)
        p0, p1, idx = _pieces(a, b, n)
        quads, ok_q = _cylinder_quads(p0, p1, r[idx])
        ends = np.concatenate([np.concatenate([a, r[:, None]], 1), np.concatenate([b, r[:, None]], 1)])
        ends = np.unique(ends, axis=0) if len(ends) else ends.reshape(0, 4)
        rims, ok_s = _sphere_rims(ends[:, :3], ends[:, 3], cap_sides)
        uq, sq = project_pixels(quads, camera, distortion)
        us, ss = project_pixels(rims, camera, distortion)
        tip_uv, tip_seen = None, False
        kv = np.flatnonzero(knot_valid[i])
        if len(kv):
            tip_uv, tip_seen = project_pixels(points[i, kv[-1]], camera, distortion)
        out.append(InstrumentOutline(
            polygons=uq[ok_q & sq.any(-1)],
            caps=us[ok_s & ss.any(-1)],
            centreline=_centreline(points[i], knot_valid[i], camera, distortion),
            tip=tip_uv if bool(tip_seen) else None,
        ))
    return out
