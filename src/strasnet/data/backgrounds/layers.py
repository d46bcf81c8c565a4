"""Building blocks of the procedural background: noise, folds and shading, light, vessels, highlights.

Every function draws from the ``numpy.random.Generator`` it is given, in a fixed order, so the
same generator state always gives the same layer. Sizes are in pixels of the working image.
"""

from __future__ import annotations

import math

import cv2
import numpy as np


def smooth_noise(
    rng: np.random.Generator, h: int, w: int, cells: float, octaves: int, gain: float = 0.5
) -> np.ndarray:
    """Multi-octave value noise, zero mean and unit std, (h, w) float32.

    Each octave is white noise on a quarter-resolution grid, Gaussian-blurred to the octave's
    feature size (``cells`` features along the longer side, doubling per octave), then
    bicubically upsampled. Blurring at a quarter of the size keeps it cheap; upsampling by
    only 4 keeps the interpolation kinks invisible even in the shading, which differentiates
    the field.
    """
    ch, cw = max(4, int(math.ceil(h / 4))), max(4, int(math.ceil(w / 4)))
    out = np.zeros((h, w), np.float32)
    amp = 1.0
    for o in range(octaves):
        n = cells * 2**o
        field = rng.standard_normal((ch, cw)).astype(np.float32)
        sigma = max(0.6, 0.35 * max(ch, cw) / n)
        field = cv2.GaussianBlur(field, (0, 0), sigma, borderType=cv2.BORDER_REFLECT_101)
        layer = cv2.resize(field, (w, h), interpolation=cv2.INTER_CUBIC)
        std = float(layer.std())
        out += amp * (layer - layer.mean()) / (std if std > 0 else 1.0)
        amp *= gain
    std = float(out.std())
    return (out - out.mean()) / (std if std > 0 else 1.0)


def ramp(t: np.ndarray, colours: np.ndarray, levels: int = 1024) -> np.ndarray:
    """Piecewise-linear colour ramp: t (h, w) in [0, 1] -> (h, w, 3), through a lookup table."""
    x = np.linspace(0.0, 1.0, levels)
    knots = np.linspace(0.0, 1.0, len(colours))
    table = np.stack([np.interp(x, knots, colours[:, c]) for c in range(3)], axis=1).astype(np.float32)
    idx = np.clip(np.rint(t * (levels - 1)), 0, levels - 1).astype(np.intp)
    return table[idx]


def fold_surface(rng: np.random.Generator, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Height field of the mucosa (h, w) and its Lambertian shading under the endoscope light.

    Folds are soft ridges along the zero lines of a smooth noise (a Gaussian of its value):
    long, curved, rounded crests, as mucosal folds; small bumps add a fine texture.
    """
    base = smooth_noise(rng, h, w, cells=2.0, octaves=3)
    fold_field = smooth_noise(rng, h, w, cells=2.0, octaves=2, gain=0.35)
    folds = np.exp(-((fold_field / rng.uniform(0.25, 0.45)) ** 2))
    fine = smooth_noise(rng, h, w, cells=20.0, octaves=2)
    scale = max(h, w)
    height = scale * (0.05 * base + rng.uniform(0.015, 0.04) * folds + 0.0012 * fine)
    # The noise is upsampled by 4 with C1 bicubic kernels; the shading below differentiates it,
    # so smooth the kinks on the 4-pixel grid away before (else faint stripes show).
    height = cv2.GaussianBlur(height, (0, 0), 2.0)
    gx = cv2.Sobel(height, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(height, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    # The light sits next to the lens: mostly frontal, slightly from one random side.
    la = rng.uniform(0, 2 * math.pi)
    light = np.array([0.3 * math.cos(la), 0.3 * math.sin(la), 1.0], np.float32)
    light /= np.linalg.norm(light)
    norm = np.sqrt(gx**2 + gy**2 + 1.0)
    shade = (-gx * light[0] - gy * light[1] + light[2]) / norm
    return height, np.clip(shade, 0.0, 1.0).astype(np.float32)


def illumination(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Light fall-off: a wall nearer on one side, and (often) a dark lumen further away."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    xn, yn = (xx - w / 2) / (w / 2), (yy - h / 2) / (h / 2)
    a = rng.uniform(0, 2 * math.pi)
    illum = 1.0 + rng.uniform(0.05, 0.25) * (xn * math.cos(a) + yn * math.sin(a))
    if rng.random() < 0.7:
        cx, cy = rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.3)
        s = rng.uniform(0.18, 0.4)
        # An irregular lumen: its radius wobbles with a smooth angular noise.
        warp = 1.0 + 0.35 * smooth_noise(rng, h, w, cells=3.0, octaves=1)
        d2 = ((xn - cx) ** 2 + ((yn - cy) * h / w) ** 2) / (s * warp.clip(0.4)) ** 2
        illum = illum * (1.0 - rng.uniform(0.55, 0.85) * np.exp(-0.5 * d2))
    return np.clip(illum, 0.05, 1.3).astype(np.float32)


def _vessel_polylines(
    rng: np.random.Generator, h: int, w: int, n_trees: int, width0: float
) -> list[tuple[np.ndarray, float]]:
    """Branching random walks: a list of (points (P, 2) float xy, thickness px).

    A walk turns smoothly (its heading is itself a random walk), thins out as it goes, and
    forks with a small probability into a thinner branch that leaves at 25-70 degrees.
    """
    out: list[tuple[np.ndarray, float]] = []
    step = max(h, w) / 130.0
    stack = []
    for _ in range(n_trees):
        p = np.array([rng.uniform(-0.1, 1.1) * w, rng.uniform(-0.1, 1.1) * h])
        stack.append((p, rng.uniform(0, 2 * math.pi), width0 * rng.uniform(0.6, 1.0), 0))
    while stack and len(out) < 60 * n_trees:
        p, heading, width, depth = stack.pop()
        n_steps = int(rng.integers(30, 90)) // (depth + 1) + 6
        # The turn rate is an AR(1) process: the walk curves smoothly rather than zig-zags.
        kicks = rng.normal(0.0, 0.12, n_steps)
        turn, turns = float(rng.normal(0.0, 0.05)), np.empty(n_steps)
        for t in range(n_steps):
            turn = 0.7 * turn + kicks[t]
            turns[t] = turn
        headings = heading + np.cumsum(turns)  # (n_steps,)
        steps = step * np.stack([np.cos(headings), np.sin(headings)], axis=1)
        pts = np.vstack([p[None], p + np.cumsum(steps, axis=0)])  # (n_steps + 1, 2)
        if depth < 3 and width > 1.0:
            for t in np.flatnonzero(rng.random(n_steps) < 0.07):
                side = 1.0 if rng.random() < 0.5 else -1.0
                branch = headings[t] + side * rng.uniform(0.45, 1.2)
                stack.append((pts[t + 1].copy(), branch, width * rng.uniform(0.45, 0.7), depth + 1))
        # Taper: four chunks, each thinner than the last.
        bounds = np.linspace(0, len(pts) - 1, 5).round().astype(int)
        for c in range(4):
            out.append((pts[bounds[c] : bounds[c + 1] + 1], max(width * 0.75**c, 0.6)))
    return out


def draw_vessels(
    rng: np.random.Generator, h: int, w: int, n_trees: int, width0: float, blur: float
) -> np.ndarray:
    """Coverage (h, w) in [0, 1] of a set of vessel trees, anti-aliased and blurred."""
    canvas = np.zeros((h, w), np.float32)
    shift = 4  # sub-pixel drawing: coordinates in 1/16 px
    by_thickness: dict[int, list[np.ndarray]] = {}
    for pts, thickness in _vessel_polylines(rng, h, w, n_trees, width0):
        ipts = np.round(pts * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
        by_thickness.setdefault(max(1, int(round(thickness))), []).append(ipts)
    for thickness in sorted(by_thickness):  # one call per thickness: same pixels, less overhead
        cv2.polylines(canvas, by_thickness[thickness], False, 1.0, thickness, cv2.LINE_AA, shift)
    if blur > 0:
        canvas = cv2.GaussianBlur(canvas, (0, 0), blur)
    return np.clip(canvas, 0.0, 1.0)


def speculars(
    rng: np.random.Generator, shade: np.ndarray, height: np.ndarray, unit: float
) -> np.ndarray:
    """Specular highlight intensity (h, w) in [0, 1]: small elongated blobs on the crests.

    Positions are drawn with probability rising steeply with the shading (surfaces facing the
    light), each blob an ellipse stretched across the local slope (along the fold), with a
    saturated core and a soft halo.
    """
    h, w = shade.shape
    core = np.zeros((h, w), np.float32)
    prob = (shade.astype(np.float64) ** 16).ravel()
    prob /= prob.sum()
    # Highlights come in clusters (a wet crest catches the light in several places).
    seeds = rng.choice(h * w, size=int(rng.integers(5, 14)), p=prob)
    gy, gx = np.gradient(height)
    shift = 4
    for seed in seeds:
        sy, sx = divmod(int(seed), w)
        for _ in range(int(rng.integers(1, 6))):
            x = int(np.clip(sx + rng.normal(0, 12 * unit), 0, w - 1))
            y = int(np.clip(sy + rng.normal(0, 12 * unit), 0, h - 1))
            along = math.degrees(math.atan2(gy[y, x], gx[y, x])) + 90.0  # along the fold
            along += rng.normal(0, 15)
            a = unit * min(rng.lognormal(math.log(4.0), 0.6), 30.0)
            b = a * rng.uniform(0.2, 0.6)
            centre = (int(x * (1 << shift)), int(y * (1 << shift)))
            axes = (max(1, int(a * (1 << shift))), max(1, int(b * (1 << shift))))
            level = float(rng.uniform(0.6, 1.0))
            cv2.ellipse(core, centre, axes, along, 0, 360, level, -1, cv2.LINE_AA, shift)
    halo = cv2.GaussianBlur(core, (0, 0), 3.0 * unit)
    sheen = cv2.GaussianBlur(core, (0, 0), 12.0 * unit)
    core = cv2.GaussianBlur(core, (0, 0), 0.7 * unit)
    return np.clip(1.3 * core + 0.9 * halo + 2.0 * sheen, 0.0, 1.0)
