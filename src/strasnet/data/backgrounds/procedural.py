"""Procedural endoscope backgrounds: tissue-like images drawn from a seeded generator alone.

Real STRAS frames show a pink, vascularised, specular mucosa behind a dark vignetted border;
:func:`procedural_background` imitates that from a ``numpy.random.Generator`` (no files, no
network), so a dataset is reproducible from its seed. Its layers are in ``layers.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from strasnet.data.backgrounds.files import BackgroundError
from strasnet.data.backgrounds.layers import (
    draw_vessels,
    fold_surface,
    illumination,
    ramp,
    smooth_noise,
    speculars,
)

# Procedural images are drawn at this height or more, then area-resampled down, so that thin
# vessels and small highlights keep their look (as partial coverage) at 64 x 80 or 96 x 128.
_MIN_WORK_HEIGHT = 190



@dataclass(frozen=True)
class Tissue:
    """The colours and amounts of one family of procedural backgrounds (:data:`TISSUES`).

    ``ramp``: the tissue's colour from dark to pale (linear-ish RGB in [0, 1]), indexed by smooth
    noise around ``tone``; ``tint`` covers the image where a second noise exceeds ``tint_cut``,
    at most ``tint_amount`` of the way (fat); ``deep`` / ``surface`` the vessels' colours, drawn
    ``deep_count`` / ``surface_count`` / ``capillary_count`` times (ranges [lo, hi)) with
    opacities ``vessel_opacity`` (deep, surface, capillaries); ``specular``: the highlights'
    colour; ``noise``: the sensor noise's std.
    """

    ramp: tuple[tuple[float, float, float], ...]
    tone: float
    tint: tuple[float, float, float]
    tint_cut: float
    tint_amount: float
    deep: tuple[float, float, float]
    surface: tuple[float, float, float]
    deep_count: tuple[int, int]
    surface_count: tuple[int, int]
    capillary_count: tuple[int, int]
    vessel_opacity: tuple[float, float, float]
    specular: tuple[float, float, float] = (1.0, 0.98, 0.96)
    noise: float = 0.008


DEFAULT_TISSUE = "mucosa"  # what datasets were drawn from before there were families
TISSUES = {
    # The generator's default: the pink, vascularised mucosa of STRAS frames, from deep red to
    # pale pink, with a little yellow and many vessels.
    "mucosa": Tissue(ramp=((0.62, 0.20, 0.17), (0.82, 0.38, 0.32), (0.93, 0.55, 0.47), (0.98, 0.72, 0.64)),
                     tone=0.55, tint=(0.92, 0.66, 0.45), tint_cut=0.8, tint_amount=0.35,
                     deep=(0.40, 0.10, 0.20), surface=(0.55, 0.06, 0.07),
                     deep_count=(3, 7), surface_count=(2, 6), capillary_count=(3, 8),
                     vessel_opacity=(0.45, 0.75, 0.3)),
    # A family the default never makes, for generalisation checks: serosa and fat as a
    # laparoscope sees the abdominal wall, pale beige to cream, largely covered by yellow fat,
    # with few, bluish veins.
    "serosa": Tissue(ramp=((0.55, 0.33, 0.22), (0.78, 0.58, 0.44), (0.90, 0.78, 0.62), (0.97, 0.92, 0.80)),
                     tone=0.6, tint=(0.95, 0.80, 0.35), tint_cut=0.4, tint_amount=0.7,
                     deep=(0.30, 0.22, 0.42), surface=(0.45, 0.18, 0.30),
                     deep_count=(1, 4), surface_count=(0, 3), capillary_count=(0, 3),
                     vessel_opacity=(0.5, 0.6, 0.25), noise=0.012),
}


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


def procedural_background(rng: np.random.Generator, height: int, width: int,
                          tissue: str = DEFAULT_TISSUE) -> np.ndarray:
    """A tissue-like endoscope image with no instrument, uint8 RGB (height, width, 3), of the
    family ``tissue`` (:data:`TISSUES`; the default ``mucosa`` imitates STRAS frames).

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
    if tissue not in TISSUES:
        raise BackgroundError(f"tissue {tissue!r}: choose one of {', '.join(TISSUES)}")
    style = TISSUES[tissue]
    h, w = _work_size(height, width)
    unit = h / 570.0  # feature sizes are tuned on the native 570 x 760 frame

    tone = smooth_noise(rng, h, w, cells=3.0, octaves=4)
    t = np.clip(style.tone + 0.18 * tone + rng.uniform(-0.08, 0.08), 0.0, 1.0)
    rgb = ramp(t, np.array(style.ramp, dtype=np.float32))  # (h, w, 3)
    tint = np.clip(smooth_noise(rng, h, w, cells=2.0, octaves=2) - style.tint_cut, 0.0, 1.0)
    rgb = rgb + (np.array(style.tint, dtype=np.float32) - rgb) * (style.tint_amount * tint)[..., None]

    height_field, shade = fold_surface(rng, h, w)

    deep = draw_vessels(rng, h, w, int(rng.integers(*style.deep_count)), 9.0 * unit, blur=4.0 * unit)
    surface = draw_vessels(rng, h, w, int(rng.integers(*style.surface_count)), 4.0 * unit, blur=0.8 * unit)
    capillaries = draw_vessels(rng, h, w, int(rng.integers(*style.capillary_count)), 1.5 * unit, blur=1.0 * unit)
    # Vessels fade in and out under thicker or thinner mucosa.
    vis = np.clip(0.6 + 0.5 * smooth_noise(rng, h, w, cells=3.0, octaves=2), 0.0, 1.0)
    deep_rgb, surface_rgb = (np.array(c, dtype=np.float32) for c in (style.deep, style.surface))
    a_deep, a_surface, a_capillaries = style.vessel_opacity
    rgb = rgb + (deep_rgb - rgb) * (a_deep * deep * vis)[..., None]
    rgb = rgb + (surface_rgb - rgb) * (a_surface * surface * vis)[..., None]
    rgb = rgb + (surface_rgb - rgb) * (a_capillaries * capillaries * vis)[..., None]

    border = _vignette(rng, h, w)
    light = (0.45 + 0.7 * shade) * illumination(rng, h, w) * border
    light = np.clip(light, 0.0, 1.4).astype(np.float32)
    # Shadows turn deep red rather than grey: green and blue fall off faster than red
    # (gains light^1, ^1.5, ^1.75, by square roots, which are much cheaper than powers).
    root = np.sqrt(light)
    g15 = light * root
    rgb = rgb * np.stack([light, g15, g15 * np.sqrt(root)], axis=-1)

    # No highlight in the dark border, where the endoscope light does not reach.
    spec = speculars(rng, shade * border, height_field, unit)
    spec = spec * np.clip((border - 0.4) / 0.4, 0.0, 1.0)
    rgb = rgb + (np.array(style.specular, dtype=np.float32) - rgb) * spec[..., None]

    rgb = rgb + style.noise * rng.standard_normal(rgb.shape, dtype=np.float32)
    rgb = cv2.GaussianBlur(rgb, (0, 0), 0.5 * max(unit, 1.0))
    if (h, w) != (height, width):
        rgb = cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA)
    return np.clip(np.round(rgb * 255.0), 0, 255).astype(np.uint8)
