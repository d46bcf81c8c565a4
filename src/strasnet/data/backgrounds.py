"""Instrument-free endoscope backgrounds: procedural mucosa, or the images of a folder.

The semi-synthetic generator composites rendered instruments onto these, and the inpainting
stage (backgroundizer beta) trains on them. Real STRAS frames show a pink, vascularised,
specular mucosa behind a dark vignetted border; :func:`procedural_background` imitates that
from a seeded ``numpy.random.Generator`` alone (no files, no network), so a dataset is
reproducible from its seed. :class:`BackgroundSource` serves either procedural images or the
images of a user's folder (real background frames), optionally augmented, which is the
phantom case of the paper: one background image, strongly augmented.

Every image is numpy uint8 RGB (H, W, 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")

# Procedural images are drawn at this height or more, then area-resampled down, so that thin
# vessels and small highlights keep their look (as partial coverage) at 64 x 80 or 96 x 128.
_MIN_WORK_HEIGHT = 190
# Decoded folder images kept in memory (a folder of real frames may hold thousands).
_CACHE_SIZE = 64

# Mucosa colour ramp in linear-ish RGB [0, 1], from deep red to pale pink.
_MUCOSA_RAMP = np.array(
    [
        [0.62, 0.20, 0.17],
        [0.82, 0.38, 0.32],
        [0.93, 0.55, 0.47],
        [0.98, 0.72, 0.64],
    ],
    dtype=np.float32,
)
_YELLOW_TINT = np.array([0.92, 0.66, 0.45], dtype=np.float32)
_DEEP_VESSEL = np.array([0.40, 0.10, 0.20], dtype=np.float32)
_SURFACE_VESSEL = np.array([0.55, 0.06, 0.07], dtype=np.float32)
_SPECULAR = np.array([1.0, 0.98, 0.96], dtype=np.float32)


class BackgroundError(ValueError):
    """A backgrounds folder or image that cannot be used; the message names it."""


# --------------------------------------------------------------------------------------------
# Building blocks of the procedural image
# --------------------------------------------------------------------------------------------


def _smooth_noise(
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


def _ramp(t: np.ndarray, colours: np.ndarray, levels: int = 1024) -> np.ndarray:
    """Piecewise-linear colour ramp: t (h, w) in [0, 1] -> (h, w, 3), through a lookup table."""
    x = np.linspace(0.0, 1.0, levels)
    knots = np.linspace(0.0, 1.0, len(colours))
    table = np.stack([np.interp(x, knots, colours[:, c]) for c in range(3)], axis=1).astype(np.float32)
    idx = np.clip(np.rint(t * (levels - 1)), 0, levels - 1).astype(np.intp)
    return table[idx]


def _surface(rng: np.random.Generator, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Height field of the mucosa (h, w) and its Lambertian shading under the endoscope light.

    Folds are soft ridges along the zero lines of a smooth noise (a Gaussian of its value):
    long, curved, rounded crests, as mucosal folds; small bumps add a fine texture.
    """
    base = _smooth_noise(rng, h, w, cells=2.0, octaves=3)
    fold_field = _smooth_noise(rng, h, w, cells=2.0, octaves=2, gain=0.35)
    folds = np.exp(-((fold_field / rng.uniform(0.25, 0.45)) ** 2))
    fine = _smooth_noise(rng, h, w, cells=20.0, octaves=2)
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


def _illumination(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Light fall-off: a wall nearer on one side, and (often) a dark lumen further away."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    xn, yn = (xx - w / 2) / (w / 2), (yy - h / 2) / (h / 2)
    a = rng.uniform(0, 2 * math.pi)
    illum = 1.0 + rng.uniform(0.05, 0.25) * (xn * math.cos(a) + yn * math.sin(a))
    if rng.random() < 0.7:
        cx, cy = rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.3)
        s = rng.uniform(0.18, 0.4)
        # An irregular lumen: its radius wobbles with a smooth angular noise.
        warp = 1.0 + 0.35 * _smooth_noise(rng, h, w, cells=3.0, octaves=1)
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


def _draw_vessels(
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


def _speculars(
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


def endoscope_border(
    height: int,
    width: int,
    centre: tuple[float, float] = (0.0, 0.0),
    radii: tuple[float, float] = (1.04, 1.24),
    power: float = 2.5,
    inner: float = 0.83,
) -> np.ndarray:
    """The endoscope's field-of-view border (height, width) in [0, 1], 1 in the centre.

    A super-ellipse ``(|x| / rx)^p + (|y| / ry)^p = 1`` (``radii`` in half-widths and
    half-heights, ``centre`` offset in image fractions) beyond which the image is black, a
    smooth fall-off from ``inner`` of the way out, and the light's decrease towards the border.
    The field of view is a little wider than the image and taller than it, so the corners are
    black and the sides dark, as in STRAS frames. The defaults are the mean border of the
    procedural backgrounds; the generator darkens the rendered instruments with it too.
    """
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    cx = (width - 1) / 2 + centre[0] * width  # pixel centres at integers
    cy = (height - 1) / 2 + centre[1] * height
    rx, ry = 0.5 * width * radii[0], 0.5 * height * radii[1]
    d = ((np.abs(xx - cx) / rx) ** power + (np.abs(yy - cy) / ry) ** power) ** (1.0 / power)
    t = np.clip((d - inner) / (1.0 - inner), 0.0, 1.0)
    edge = 1.0 - t * t * (3 - 2 * t)  # smoothstep to black at d = 1
    falloff = 1.0 - 0.35 * np.clip(d, 0, 1) ** 2
    return (edge * falloff).astype(np.float32)


def _vignette(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """A randomly perturbed :func:`endoscope_border` (the scope is never quite centred)."""
    return endoscope_border(
        h,
        w,
        centre=(rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02)),
        radii=(rng.uniform(1.0, 1.08), rng.uniform(1.18, 1.3)),
        power=rng.uniform(2.2, 2.8),
        inner=rng.uniform(0.8, 0.86),
    )


def _work_size(height: int, width: int) -> tuple[int, int]:
    if height >= _MIN_WORK_HEIGHT:
        return height, width
    f = int(math.ceil(_MIN_WORK_HEIGHT / height))
    return height * f, width * f


def procedural_background(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """A tissue-like endoscope image with no instrument, uint8 RGB (height, width, 3).

    Layers, each drawn from ``rng`` in a fixed order (so the same generator state gives the
    same image): mucosa colour from smooth multi-octave noise; soft fold ridges, lit by a
    light beside the lens (red-shifted in the shadows, since tissue scatters red furthest);
    light fall-off with an optional dark lumen; deep (wide, blurred, purplish) and superficial
    (thin, sharp, red) branching vessels; anisotropic specular highlights on the crests; a
    little sensor noise; and the dark rounded endoscope border. Small images are drawn at an
    integer multiple of their size and area-downsampled.
    """
    if height < 4 or width < 4:
        raise BackgroundError(f"background size {height}x{width}: need at least 4x4 pixels")
    h, w = _work_size(height, width)
    unit = h / 570.0  # feature sizes are tuned on the native 570 x 760 frame

    tone = _smooth_noise(rng, h, w, cells=3.0, octaves=4)
    t = np.clip(0.55 + 0.18 * tone + rng.uniform(-0.08, 0.08), 0.0, 1.0)
    rgb = _ramp(t, _MUCOSA_RAMP)  # (h, w, 3)
    yellow = np.clip(_smooth_noise(rng, h, w, cells=2.0, octaves=2) - 0.8, 0.0, 1.0)
    rgb = rgb + (_YELLOW_TINT - rgb) * (0.35 * yellow)[..., None]

    height_field, shade = _surface(rng, h, w)

    deep = _draw_vessels(rng, h, w, int(rng.integers(3, 7)), 9.0 * unit, blur=4.0 * unit)
    surface = _draw_vessels(rng, h, w, int(rng.integers(2, 6)), 4.0 * unit, blur=0.8 * unit)
    capillaries = _draw_vessels(rng, h, w, int(rng.integers(3, 8)), 1.5 * unit, blur=1.0 * unit)
    # Vessels fade in and out under thicker or thinner mucosa.
    vis = np.clip(0.6 + 0.5 * _smooth_noise(rng, h, w, cells=3.0, octaves=2), 0.0, 1.0)
    rgb = rgb + (_DEEP_VESSEL - rgb) * (0.45 * deep * vis)[..., None]
    rgb = rgb + (_SURFACE_VESSEL - rgb) * (0.75 * surface * vis)[..., None]
    rgb = rgb + (_SURFACE_VESSEL - rgb) * (0.3 * capillaries * vis)[..., None]

    border = _vignette(rng, h, w)
    light = (0.45 + 0.7 * shade) * _illumination(rng, h, w) * border
    light = np.clip(light, 0.0, 1.4).astype(np.float32)
    # Shadows turn deep red rather than grey: green and blue fall off faster than red
    # (gains light^1, ^1.5, ^1.75, by square roots, which are much cheaper than powers).
    root = np.sqrt(light)
    g15 = light * root
    rgb = rgb * np.stack([light, g15, g15 * np.sqrt(root)], axis=-1)

    # No highlight in the dark border, where the endoscope light does not reach.
    spec = _speculars(rng, shade * border, height_field, unit)
    spec = spec * np.clip((border - 0.4) / 0.4, 0.0, 1.0)
    rgb = rgb + (_SPECULAR - rgb) * spec[..., None]

    rgb = rgb + 0.008 * rng.standard_normal(rgb.shape, dtype=np.float32)
    rgb = cv2.GaussianBlur(rgb, (0, 0), 0.5 * max(unit, 1.0))
    if (h, w) != (height, width):
        rgb = cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA)
    return np.clip(np.round(rgb * 255.0), 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------------------------
# Augmentation and the source of backgrounds
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Augmentation:
    """Random photometric and geometric changes of a background image.

    flip:        mirror left-right with probability 1/2 (and up-down with ``vflip``)
    rotation:    maximum rotation [deg] about the image centre (reflected border)
    zoom:        maximum zoom-in: a random crop of 1 / (1 + u * zoom) of each side, u in [0, 1]
    brightness:  gain drawn in [1 - b, 1 + b]
    contrast:    contrast about the mean drawn in [1 - c, 1 + c]
    saturation:  saturation change in [1 - s, 1 + s]
    hue:         maximum hue shift [deg]
    noise:       std of added Gaussian pixel noise (in [0, 1] units)
    """

    flip: bool = True
    vflip: bool = False
    rotation: float = 8.0
    zoom: float = 0.15
    brightness: float = 0.15
    contrast: float = 0.15
    saturation: float = 0.15
    hue: float = 4.0
    noise: float = 0.0

    @classmethod
    def heavy(cls) -> "Augmentation":
        """Strong augmentation for the phantom case (one background image for a whole set)."""
        return cls(
            flip=True, vflip=True, rotation=20.0, zoom=0.35, brightness=0.3,
            contrast=0.25, saturation=0.3, hue=6.0, noise=0.01,
        )

    def __call__(self, rng: np.random.Generator, image: np.ndarray, height: int, width: int) -> np.ndarray:
        """Augment ``image`` (any size, uint8 RGB) and return it at ``height x width``."""
        img = image.astype(np.float32) / 255.0
        ih, iw = img.shape[:2]
        # Geometry: one affine warp (crop + zoom + rotation + flips) straight to the output
        # size, so the image is resampled once.
        cover = max(height / ih, width / iw)
        scale = cover * (1.0 + rng.uniform(0.0, self.zoom))
        angle = rng.uniform(-self.rotation, self.rotation)
        # Room left for the crop centre to move inside the source, in source pixels.
        slack_x = max(0.0, (iw - width / scale) / 2)
        slack_y = max(0.0, (ih - height / scale) / 2)
        cx = iw / 2 + rng.uniform(-slack_x, slack_x) - 0.5
        cy = ih / 2 + rng.uniform(-slack_y, slack_y) - 0.5
        m = cv2.getRotationMatrix2D((cx, cy), angle, scale)
        m[:, 2] += np.array([(width - 1) / 2 - cx, (height - 1) / 2 - cy])
        fx = self.flip and rng.random() < 0.5
        fy = self.vflip and rng.random() < 0.5
        interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
        out = cv2.warpAffine(img, m, (width, height), flags=interp, borderMode=cv2.BORDER_REFLECT_101)
        if fx:
            out = out[:, ::-1]
        if fy:
            out = out[::-1]
        # Colour: hue / saturation in HSV, then contrast and brightness.
        hsv = cv2.cvtColor(np.ascontiguousarray(out), cv2.COLOR_RGB2HSV)
        hsv[..., 0] = (hsv[..., 0] + rng.uniform(-self.hue, self.hue)) % 360.0
        hsv[..., 1] = np.clip(hsv[..., 1] * rng.uniform(1 - self.saturation, 1 + self.saturation), 0, 1)
        out = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
        mean = out.mean()
        out = (out - mean) * rng.uniform(1 - self.contrast, 1 + self.contrast) + mean
        out = out * rng.uniform(1 - self.brightness, 1 + self.brightness)
        if self.noise > 0:
            out = out + rng.normal(0.0, self.noise, out.shape).astype(np.float32)
        return np.clip(np.round(out * 255.0), 0, 255).astype(np.uint8)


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


class BackgroundSource:
    """Backgrounds of one size: procedural ones, or the images of a folder.

    With ``folder=None`` every call of :meth:`sample` draws a new procedural image. With a
    folder, every image file in it (sorted by name) is a candidate; :meth:`sample` picks one
    uniformly with ``rng``, fits it to the size (cover and centre crop), and applies
    ``augmentation`` if given (``Augmentation.heavy()`` for the one-image phantom case). The
    folder is checked when the source is made: a folder with no image file, or a file that
    OpenCV cannot decode, raises :class:`BackgroundError` naming it.
    """

    def __init__(
        self,
        height: int,
        width: int,
        folder: str | Path | None = None,
        augmentation: Augmentation | None = None,
    ) -> None:
        self.height, self.width = int(height), int(width)
        self.folder = None if folder is None else Path(folder)
        self.augmentation = augmentation
        self.files: list[Path] = []
        self._cache: dict[int, np.ndarray] = {}
        if self.folder is not None:
            self.files = list_background_images(self.folder)
            for f in self.files:
                if not cv2.haveImageReader(str(f)):
                    raise BackgroundError(f"background image {f}: not a format OpenCV can read")
            # Decode the first one now, so a broken folder fails before any work is done.
            self._load(0)

    @property
    def procedural(self) -> bool:
        return self.folder is None

    def __len__(self) -> int:
        return len(self.files)

    def describe(self) -> str:
        """Provenance for a dataset's metadata."""
        what = "procedural" if self.folder is None else str(self.folder)
        if self.augmentation is not None:
            what += f", augmented {self.augmentation}"
        return what

    def _load(self, i: int) -> np.ndarray:
        """Image ``i`` decoded (and fitted, when not augmented), kept for the next draws."""
        if i not in self._cache:
            if len(self._cache) >= _CACHE_SIZE:
                self._cache.pop(next(iter(self._cache)))
            img = read_rgb(self.files[i])
            if self.augmentation is None:
                img = fit_to_size(img, self.height, self.width)
            img.setflags(write=False)
            self._cache[i] = img
        return self._cache[i]

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """One background, uint8 RGB (height, width, 3), drawn from ``rng``."""
        if self.folder is None:
            img = procedural_background(rng, self.height, self.width)
            if self.augmentation is not None:
                img = self.augmentation(rng, img, self.height, self.width)
            return img
        img = self._load(int(rng.integers(len(self.files))))
        if self.augmentation is not None:
            return self.augmentation(rng, img, self.height, self.width)
        return img.copy()
