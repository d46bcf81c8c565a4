"""The delay between a video and its joint log, found without labels (``--find-offset``).

The offset S (the recording contract, ``docs/recordings.md``): the frame at log-clock time t
shows the joints the log holds at t + S. :func:`find_offset` scores every candidate S on how
well the instruments projected from ``joints_at(t + S)`` agree with the frames' edges:

- **Edges, once per frame**: the grey image (shrunk to at most ``WORK_HEIGHT`` rows with
  ``INTER_AREA``, the camera resized to match, as the overlays do), blurred by a Gaussian of
  ``BLUR_PX``, and its Sobel gradient g. The frame's scale is its mean |g|; a frame with none
  (uniform colour) scores nothing.
- **Outline**: the silhouette of the capsules of :mod:`strasnet.render.outline` without lens
  distortion: both silhouette generators of every centre-line segment (the exact tangent lines
  of the cylinder seen from the camera centre), sampled at ``SAMPLES`` points each, and the
  distal half of the rim of each instrument's last sphere (its tool tip). Parts thinner than
  ``THIN_MM`` (the jaws) are left out: their two edges merge under the blur. A point counts
  when its axis point lies beyond near + r and it falls inside the image; each weighs the
  length of outline it stands for, in pixels.
- **Score of frame f at S**: the weighted mean over its outline points of |g . n| (g bilinear at
  the point, n the outline's image normal), divided by the frame's mean |g|: 1 for an outline
  laid at random over the frame, more where it follows the frame's edges (either polarity). A
  frame whose joints are NaN at t + S, or with less than ``MIN_OUTLINE_PX`` of outline in view,
  has no score at S.
- **The log's joints** at t + S are the mean of ``LOG_TAPS`` readings of ``joints_at`` spread
  over ``LOG_WINDOW_S`` around it: a box filter that keeps the instruments' motion (slow against
  the window) and averages out the measurement noise of the log's samples, which at the robot's
  own noise level would otherwise bury the delay.
- **Curve**: each frame's scores smoothed along the candidates by a Gaussian of ``SMOOTH_S``
  (a noisy log gives every candidate its own noise draw), minus their mean over its scored
  candidates (so that frames entering or leaving the log's span do not step the curve),
  averaged over the frames scored at S. A candidate scored on fewer than ``MIN_FRAME_SHARE`` of the best-covered candidate's frames
  (or fewer than ``MIN_FRAMES``) gets NaN and is not chosen.
- **Choice**: the highest finite point, refined by the parabola through it and its neighbours
  (moved at most half a step towards either neighbour).
- **No signal** (:class:`InputError` naming ``--find-offset``): no frame scored, or the peak is
  the first or last scored candidate (the best delay may lie outside the range), or the peak's
  prominence (its height above the curve's median) is less than ``Z_MIN`` standard errors of
  the peak (the standard deviation of the frames' centred scores at the peak over the square
  root of their number). A flat curve (blank frames, joints that never move) has no prominence.

Cost: one forward kinematics, projection and gather per (frame, candidate), batched over
``CHUNK_FRAMES`` frames at a time, so the memory is bounded whatever the number of frames.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import cv2
import numpy as np
import torch

from strasnet.errors import InputError, UsageError
from strasnet.paths import write_atomically
from strasnet.render.outline import project_pixels
from strasnet.robot.config import Camera, Robot
from strasnet.robot.kinematics import forward_kinematics

DEFAULT_CANDIDATES = np.round(np.arange(-50, 51) * 0.01, 2)  # s: -0.5 .. 0.5 by 0.01
WORK_HEIGHT = 240  # rows: larger frames are shrunk before their edges are taken
BLUR_PX = 1.0  # std of the Gaussian before the gradient, in working pixels
BEND_SAMPLES = 6  # chords of a bending section (sag under 0.1 mm at the joint ranges' bends)
SAMPLES = 12  # points per silhouette generator of a segment
RIM_SAMPLES = 16  # points on a tip sphere's rim (the distal half of them count)
THIN_MM = 1.0  # parts of smaller diameter are left out
MIN_OUTLINE_PX = 10.0  # outline in view a frame needs to be scored
MIN_FRAMES = 3
MIN_FRAME_SHARE = 0.5
Z_MIN = 5.0  # prominence of the peak, in standard errors, for a delay to stand out
CHUNK_FRAMES = 16
SMOOTH_S = 0.02  # s: std of the Gaussian the frames' scores are smoothed by along the candidates
# The log is read through a box filter of LOG_WINDOW_S (LOG_TAPS samples of joints_at): the
# instruments move slowly against it, while the robot's per-sample measurement noise averages out
LOG_WINDOW_S = 0.24
LOG_TAPS = 25
_EPS = 1e-9


@dataclass(frozen=True)
class OffsetSearch:
    """The outcome of :func:`find_offset`."""

    offset_s: float  # the chosen S
    candidates: np.ndarray  # (D,) seconds
    scores: np.ndarray  # (D,) higher = the projected instruments agree better with the frames
    frames_used: int  # frames scored at the chosen candidate


def _edges(frame: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, float]:
    """Sobel gradient (h, w, 2) float32 of the blurred grey frame at ``size``, and its mean |g|."""
    img = np.asarray(frame)
    grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
    grey = grey.astype(np.float32)
    if grey.shape != size:
        grey = cv2.resize(grey, (size[1], size[0]), interpolation=cv2.INTER_AREA)
    grey = cv2.GaussianBlur(grey, (0, 0), BLUR_PX)
    g = np.stack([cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)], -1) / 8
    return g, float(np.hypot(g[..., 0], g[..., 1]).mean())


def _image_direction(p: np.ndarray, d: np.ndarray, camera: Camera) -> np.ndarray:
    """d(u, v) along the 3-D direction d (..., 3) at points p (..., 3): the projection's derivative."""
    z = np.where(p[..., 2] > _EPS, p[..., 2], 1.0)
    du = camera.fx * (d[..., 0] * z - p[..., 0] * d[..., 2]) / z**2
    dv = camera.fy * (d[..., 1] * z - p[..., 1] * d[..., 2]) / z**2
    return np.stack([du, dv], -1)


def _outline_points(k: np.ndarray, robot: Robot, camera: Camera):
    """Outline samples of joints k (B, J): pixels (B, Q, 2), unit image normals (B, Q, 2) and
    weights (B, Q) [px of outline], 0 where a point does not count (module docstring)."""
    cl = forward_kinematics(torch.from_numpy(k), robot, bend_samples=BEND_SAMPLES)
    seg, radius, valid = (t.numpy() for t in cl.segments())  # (B, I, M, 2, 3), (I, M), (B, I, M)
    valid = valid & (radius >= THIN_MM / 2)
    a, b, r = seg[..., 0, :], seg[..., 1, :], np.broadcast_to(radius, valid.shape)
    d = b - a
    length = np.linalg.norm(d, axis=-1)
    dhat = d / np.maximum(length, _EPS)[..., None]
    foot = a - (a * dhat).sum(-1, keepdims=True) * dhat  # perpendicular from the camera centre
    dist = np.linalg.norm(foot, axis=-1)
    ok = valid & (length > _EPS) & (dist > r * (1 + 1e-6))
    u = -foot / np.maximum(dist, _EPS)[..., None]
    v = np.cross(dhat, u)
    cos_a = np.where(ok, r / np.maximum(dist, _EPS), 0.0)[..., None]
    sin_a = np.sqrt(np.clip(1 - cos_a**2, 0.0, 1.0))
    e = r[..., None, None] * np.stack([cos_a * u + sin_a * v, cos_a * u - sin_a * v], -2)  # (B, I, M, 2, 3)
    f = (np.arange(SAMPLES) + 0.5) / SAMPLES
    axis = a[..., None, :] + f[:, None] * d[..., None, :]  # (B, I, M, F, 3)
    pts = axis[..., None, :, :] + e[..., :, None, :]  # (B, I, M, 2, F, 3)
    uv, seen = project_pixels(pts, camera)
    duv = _image_direction(pts, np.broadcast_to(d[..., None, None, :], pts.shape), camera)
    step = np.linalg.norm(duv, axis=-1)
    normal = np.stack([-duv[..., 1], duv[..., 0]], -1) / np.maximum(step, _EPS)[..., None]
    keep = ok[..., None, None] & seen & (axis[..., None, :, 2] >= camera.near + r[..., None, None])
    weight = np.where(keep, step / SAMPLES, 0.0)
    batch = len(k)
    parts = [(uv.reshape(batch, -1, 2), normal.reshape(batch, -1, 2), weight.reshape(batch, -1))]
    parts.append(_tip_rims(b, d, r, ok, camera))
    return tuple(np.concatenate(p, axis=1) for p in zip(*parts))


def _tip_rims(b: np.ndarray, d: np.ndarray, r: np.ndarray, ok: np.ndarray, camera: Camera):
    """The distal half of the rim of each instrument's last thick sphere (B, I * RIM_SAMPLES)."""
    last = np.array([np.flatnonzero(row)[-1] if row.any() else 0 for row in ok.any(0)])  # (I,)
    inst = np.arange(ok.shape[1])
    x, rr, ok_t, dt = b[:, inst, last], r[:, inst, last], ok[:, inst, last], d[:, inst, last]  # (B, I, ...)
    n2 = (x * x).sum(-1)
    q = np.clip(rr * rr / np.maximum(n2, _EPS), 0.0, 1.0)
    centre, rho = x * (1 - q)[..., None], rr * np.sqrt(1 - q)
    nhat = x / np.sqrt(np.maximum(n2, _EPS))[..., None]
    helper = np.where(np.abs(nhat[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    e1 = np.cross(nhat, helper)
    e1 /= np.maximum(np.linalg.norm(e1, axis=-1, keepdims=True), _EPS)
    e2 = np.cross(nhat, e1)
    th = np.linspace(0.0, 2 * np.pi, RIM_SAMPLES, endpoint=False)[:, None]
    ring = centre[..., None, :] + rho[..., None, None] * (np.cos(th) * e1[..., None, :] + np.sin(th) * e2[..., None, :])
    uv, seen = project_pixels(ring, camera)  # (B, I, R, 2)
    uc, seen_c = project_pixels(x, camera)
    out = uv - uc[..., None, :]
    arm = np.linalg.norm(out, axis=-1)
    normal = out / np.maximum(arm, _EPS)[..., None]
    ahead = (normal * _image_direction(x, dt, camera)[..., None, :]).sum(-1) > 0
    keep = (ok_t & seen_c & (x[..., 2] >= camera.near + rr))[..., None] & seen & ahead
    weight = np.where(keep, arm * 2 * np.pi / RIM_SAMPLES, 0.0)
    batch = len(b)
    return uv.reshape(batch, -1, 2), normal.reshape(batch, -1, 2), weight.reshape(batch, -1)


def _outline_scores(grad: np.ndarray, scale: np.ndarray, which: np.ndarray, uv, normal, weight) -> np.ndarray:
    """Score (B,) of outlines (B, Q) on frames ``which`` (B,) of ``grad`` (n, h, w, 2), ``scale`` (n,)."""
    h, w = grad.shape[1:3]
    inside = (uv[..., 0] >= 0) & (uv[..., 0] <= w - 1) & (uv[..., 1] >= 0) & (uv[..., 1] <= h - 1)
    weight = np.where(inside & np.isfinite(uv).all(-1), weight, 0.0)
    x = np.clip(np.nan_to_num(uv[..., 0]), 0, w - 1)
    y = np.clip(np.nan_to_num(uv[..., 1]), 0, h - 1)
    x0 = np.minimum(np.floor(x).astype(np.int64), w - 2)
    y0 = np.minimum(np.floor(y).astype(np.int64), h - 2)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    flat = grad.reshape(-1, 2)
    base = which[:, None] * (h * w) + y0 * w + x0  # (B, Q)
    g = ((1 - fy) * ((1 - fx) * flat[base] + fx * flat[base + 1])
         + fy * ((1 - fx) * flat[base + w] + fx * flat[base + w + 1]))
    along = np.abs((g * normal).sum(-1))  # (B, Q)
    total = weight.sum(-1)
    score = (weight * along).sum(-1) / np.maximum(total, _EPS) / np.maximum(scale[which], _EPS)
    return np.where((total >= MIN_OUTLINE_PX) & (scale[which] > _EPS), score, np.nan)


def _check(frames, times, candidates) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    times = np.asarray(times, dtype=np.float64)
    if times.shape != (len(frames),) or not np.isfinite(times).all():
        raise ValueError(f"times: expected {len(frames)} finite values (one per frame), got shape {times.shape}")
    cand = DEFAULT_CANDIDATES if candidates is None else np.asarray(candidates, dtype=np.float64)
    if cand.ndim != 1 or len(cand) < 3 or not np.isfinite(cand).all() or (np.diff(cand) <= 0).any():
        raise UsageError("--find-offset: the candidate delays must be 3 or more finite values, increasing")
    if not len(frames):
        raise InputError("--find-offset: no frames to score")
    height, width = np.asarray(frames[0]).shape[:2]
    scale = min(1.0, WORK_HEIGHT / height)
    return times, cand, (max(2, round(height * scale)), max(2, round(width * scale)))


def _log_at(joints_at: Callable[[np.ndarray], np.ndarray], t: np.ndarray, n_joints: int) -> np.ndarray:
    """The log's joints at times ``t`` (T,) through a box filter of ``LOG_WINDOW_S``: the mean of
    ``LOG_TAPS`` evenly spaced readings around each time (NaN where any of them is)."""
    taps = np.linspace(-LOG_WINDOW_S / 2, LOG_WINDOW_S / 2, LOG_TAPS) if LOG_TAPS > 1 else np.zeros(1)
    k = np.asarray(joints_at((t[:, None] + taps[None, :]).ravel()), dtype=np.float64)
    if k.shape != (len(t) * len(taps), n_joints):
        raise ValueError(f"joints_at: expected shape ({len(t) * len(taps)}, {n_joints}), got {k.shape}")
    return k.reshape(len(t), len(taps), n_joints).mean(axis=1)


def frame_scores(frames: Sequence[np.ndarray], times: np.ndarray, joints_at: Callable[[np.ndarray], np.ndarray],
                 robot: Robot, candidates: np.ndarray) -> np.ndarray:
    """Scores (N, D) of every frame at every candidate delay (NaN where not scored)."""
    size = _check(frames, times, candidates)[2]
    camera = robot.camera.resized(*size)
    n, cand = len(frames), np.asarray(candidates, dtype=np.float64)
    out = np.full((n, len(cand)), np.nan)
    for start in range(0, n, CHUNK_FRAMES):
        idx = np.arange(start, min(n, start + CHUNK_FRAMES))
        if any(np.asarray(frames[i]).shape[:2] != np.asarray(frames[0]).shape[:2] for i in idx):
            raise ValueError("frames: every frame must have the size of the first")
        grad, scale = zip(*(_edges(frames[i], size) for i in idx))
        grad, scale = np.stack(grad), np.array(scale)
        t = (np.asarray(times, dtype=np.float64)[idx, None] + cand[None, :]).ravel()
        k = _log_at(joints_at, t, robot.n_joints)
        rows = np.isfinite(k).all(-1)
        which = np.repeat(np.arange(len(idx)), len(cand))[rows]
        part = np.full(len(t), np.nan)
        if rows.any():
            part[rows] = _outline_scores(grad, scale, which, *_outline_points(k[rows], robot, camera))
        out[idx] = part.reshape(len(idx), len(cand))
    return out


def _smooth(scores: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """Each frame's scores (N, D) smoothed along the candidates by a Gaussian of ``SMOOTH_S``,
    NaN-aware (a weighted mean of the scored neighbours; NaN stays NaN)."""
    if SMOOTH_S <= 0:
        return scores
    w = np.exp(-0.5 * ((candidates[:, None] - candidates[None, :]) / SMOOTH_S) ** 2)  # (D, D)
    scored = np.isfinite(scores)
    num = np.where(scored, scores, 0.0) @ w
    den = scored.astype(np.float64) @ w
    return np.where(scored, num / np.maximum(den, _EPS), np.nan)


def score_curve(scores: np.ndarray, candidates: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Curve (D,), frames scored per candidate (D,), and the frames' centred smoothed scores (N, D)."""
    scored = np.isfinite(scores)
    rows = scored.any(1)
    centred = np.full_like(scores, np.nan)
    smooth = _smooth(scores[rows], np.asarray(candidates, dtype=np.float64))
    centred[rows] = smooth - np.nanmean(smooth, axis=1, keepdims=True)
    count = scored.sum(0)
    curve = np.full(scores.shape[1], np.nan)
    enough = (count >= max(MIN_FRAMES, MIN_FRAME_SHARE * count.max(initial=0))) & (count > 0)
    curve[enough] = np.nanmean(centred[:, enough], axis=0)
    return curve, count, centred


def _refine(cand: np.ndarray, curve: np.ndarray, p: int) -> float:
    """The vertex of the parabola through the peak p and its neighbours, within half a step of p."""
    x, y = cand[p - 1:p + 2], curve[p - 1:p + 2]
    den = (x[0] - x[1]) * (x[0] - x[2]) * (x[1] - x[2])
    a = (x[2] * (y[1] - y[0]) + x[1] * (y[0] - y[2]) + x[0] * (y[2] - y[1])) / den
    b = (x[2] ** 2 * (y[0] - y[1]) + x[1] ** 2 * (y[2] - y[0]) + x[0] ** 2 * (y[1] - y[2])) / den
    if not a < 0:
        return float(cand[p])
    return float(np.clip(-b / (2 * a), (x[0] + x[1]) / 2, (x[1] + x[2]) / 2))


def find_offset(frames: Sequence[np.ndarray], times: np.ndarray, joints_at: Callable[[np.ndarray], np.ndarray],
                robot: Robot, candidates: np.ndarray | None = None) -> OffsetSearch:
    """The delay S whose projected instruments agree best with the frames (module docstring).

    ``frames``: RGB uint8 (H, W, 3) at their native size; ``times`` (N,): each frame's log-clock
    time; ``joints_at(t)`` -> (len(t), n_joints) physical joints at log-clock times t, NaN rows
    where the log does not cover t; ``candidates`` (D,) s, increasing (default -0.5 .. 0.5 s by
    0.01). Raises :class:`InputError` naming ``--find-offset`` when no delay stands out.
    """
    times, cand, _ = _check(frames, times, candidates)
    curve, count, centred = score_curve(frame_scores(frames, times, joints_at, robot, cand), cand)
    finite = np.flatnonzero(np.isfinite(curve))
    if not len(finite):
        raise InputError("--find-offset: no frame could be scored (frames without edges, or a joint log that "
                         "covers none of the frame times + candidate delays)")
    p = int(finite[np.argmax(curve[finite])])
    at_peak = centred[:, p][np.isfinite(centred[:, p])]
    prominence = float(curve[p] - np.median(curve[finite]))
    spread = float(at_peak.std(ddof=1) / np.sqrt(len(at_peak))) if len(at_peak) > 1 else float("inf")
    if not prominence > Z_MIN * spread or not prominence > _EPS:
        raise InputError(f"--find-offset: no delay stands out of the score curve (peak {prominence:.3g} above "
                         f"its median, spread {spread:.3g} over {len(at_peak)} frames; needs {Z_MIN:g} x): "
                         "are the instruments in view and the joints moving? Give --offset instead")
    if p in (finite[0], finite[-1]) or not np.isfinite(curve[p - 1:p + 2]).all():
        raise InputError(f"--find-offset: the best delay {cand[p]:+.3f} s is at the edge of the candidates "
                         f"{cand[finite[0]]:+.3f} .. {cand[finite[-1]]:+.3f} s; the delay may lie outside them")
    return OffsetSearch(offset_s=_refine(cand, curve, p), candidates=cand, scores=curve, frames_used=int(count[p]))


def write_offset_curve(path: Path, search: OffsetSearch) -> Path:
    """The score curve as a CSV ``offset_s,score`` (one row per candidate; NaN left empty), atomically."""
    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            out = csv.writer(f)
            out.writerow(["offset_s", "score"])
            for s, v in zip(search.candidates, search.scores):
                out.writerow([repr(float(s)), repr(float(v)) if np.isfinite(v) else ""])

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return write_atomically(path, write)
