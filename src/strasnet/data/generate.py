"""The semi-synthetic dataset generator: sample k, render, composite onto a background, add k_s noise.

This is the paper's semi-synthetic set made reproducible: everything is drawn from one seed, so
the same arguments always give byte-identical files (on one machine: another OpenGL driver may
rasterise a few edge pixels differently). The random streams, all children of
``numpy.random.SeedSequence(seed)``:

- kinematics (``np.random.default_rng`` of child 0): :func:`sample_kinematics` draws every k
  uniformly and independently per joint in the robot's ``joints.ranges``, then the simulated
  measurement ``k_s = k + N(0, diag(sigma^2))`` with ``sigma = robot.joints.noise_sigma``. k_s is
  not clipped to the ranges: a measurement can be off by more than the range allows, and
  clipping would bias the noise and lower the raw-k_s error the noise was tuned to
  (``sigma = MAE * sqrt(pi / 2)`` of the paper's raw row, see conf/robot/stras.yaml).
- splits (child 1): a shuffle of each day's frames (:func:`assign_days_and_splits`).
- images (child 2, spawned once per frame): background and pixel noise of frame i, so a frame
  does not depend on how many frames come before or after it.

Days: the frames are cut into ``days`` contiguous, equal (to one frame) blocks, day 1 first, as
recordings of consecutive days; every day has train, val and test frames, so leave-one-day-out
cross-validation has something to hold out and something to validate on.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from strasnet import __version__
from strasnet.data.backgrounds.procedural import endoscope_border
from strasnet.data.backgrounds.source import BackgroundSource
from strasnet.data.format.files import encode_png
from strasnet.data.format.meta import make_meta
from strasnet.data.format.schema import BACKGROUNDS_DIR, SPLITS
from strasnet.data.format.writer import DatasetWriter
from strasnet.errors import UsageError
from strasnet.render.reference import ReferenceRenderer
from strasnet.robot.config import Robot, default_robot

GENERATOR_NAME = "strasnet.data.generate"
# Limits of `strasnet generate` (docs/reliability.md): the sampled joints of every frame stay in
# memory (10^7 frames: about 1 GB), and one frame's supersampled render buffers (2^26 pixels,
# e.g. 4096 x 4096 at supersample 2: a few GB in VTK).
# Default shares of the splits (train, val, test) of a generated dataset.
SPLIT_SHARES = (0.8, 0.1, 0.1)
MAX_FRAMES = 10_000_000
MAX_SIDE = 4096
MAX_RENDER_PIXELS = 2**26


def sample_kinematics(rng: np.random.Generator, robot: Robot, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Ground truth k (n, J) uniform in the joint ranges, and k_s = k + N(0, sigma) (n, J).

    Units are physical (mm, deg, mm), joints in the robot's order. The draws are in a fixed
    order (all of k, then all of the noise), so one generator state gives one result.
    """
    lo, hi = robot.joints.lower, robot.joints.upper
    k = rng.uniform(lo, hi, size=(n, len(lo)))  # (n, J)
    ks = k + rng.standard_normal(size=k.shape) * robot.joints.noise_sigma
    return k, ks


def _split_counts(n: int, fractions: Sequence[float]) -> list[int]:
    """Frames per split for ``n`` frames: largest remainders, at least one per non-zero split."""
    exact = [n * f for f in fractions]
    counts = [math.floor(e) for e in exact]
    order = sorted(range(len(exact)), key=lambda i: (-(exact[i] - counts[i]), i))
    for i in order[: n - sum(counts)]:
        counts[i] += 1
    for i, f in enumerate(fractions):
        if f > 0 and counts[i] == 0:
            counts[i] = 1
            counts[max(range(len(counts)), key=lambda j: counts[j])] -= 1
    return counts


def assign_days_and_splits(
    rng: np.random.Generator, frames: int, days: int, splits: Sequence[float] = SPLIT_SHARES
) -> tuple[np.ndarray, list[str]]:
    """Day (1-based, int) and split name of every frame.

    Day d holds a contiguous block of frames (block sizes differ by at most one); inside a
    day, a shuffle picks which frames are train, val and test, in the ``splits`` proportions
    (train, val, test), with at least one frame in every split of non-zero share.
    """
    if len(splits) != len(SPLITS) or any(f < 0 for f in splits) or not sum(splits) > 0:
        raise ValueError(f"splits {tuple(splits)}: need three shares (train, val, test) >= 0")
    if days < 1:
        raise ValueError(f"days={days}: need at least one day")
    fractions = [f / sum(splits) for f in splits]
    needed = sum(f > 0 for f in fractions)
    if frames < days * needed:
        raise ValueError(
            f"frames={frames} for days={days}: every day needs at least {needed} frames "
            f"(one per split), so at least {days * needed} frames"
        )
    day = np.repeat(np.arange(1, days + 1), [len(b) for b in np.array_split(np.arange(frames), days)])
    split = [""] * frames
    for d in range(1, days + 1):
        idx = np.flatnonzero(day == d)
        idx = idx[rng.permutation(len(idx))]
        start = 0
        for name, count in zip(SPLITS, _split_counts(len(idx), fractions)):
            for i in idx[start : start + count]:
                split[int(i)] = name
            start += count
    return day, split


def composite(
    background: np.ndarray, rgb: np.ndarray, alpha: np.ndarray, border: np.ndarray | None = None
) -> np.ndarray:
    """Instruments over a background, float32 (H, W, 3) in [0, 1].

    ``rgb`` is the renderer's image of the instruments on black, i.e. already multiplied by
    their coverage ``alpha`` at anti-aliased edges (premultiplied), so ``out = rgb + (1 - alpha)
    bg``. ``border`` (H, W), the endoscope's fall-off to black, darkens the instruments the way
    the optics darken the tissue behind them (the background has it already).
    """
    bg = background.astype(np.float32) / 255.0
    fg = rgb.astype(np.float32) / 255.0
    a = alpha.astype(np.float32)[..., None]
    if border is not None:
        fg = fg * border[..., None]
    return fg + (1.0 - a) * bg


def _background_source(backgrounds, height: int, width: int) -> BackgroundSource:
    """The source of the ``backgrounds`` argument, checked to make ``height x width`` images."""
    if backgrounds is None:
        return BackgroundSource(height, width)
    if isinstance(backgrounds, BackgroundSource):
        if (backgrounds.height, backgrounds.width) != (height, width):
            raise UsageError(
                f"backgrounds make {backgrounds.height}x{backgrounds.width} images, "
                f"the dataset is {height}x{width}"
            )
        return backgrounds
    return BackgroundSource(height, width, folder=backgrounds)


def check_generate_options(out, frames: int, seed: int, height: int, width: int, days: int, ss: int,
                           splits: Sequence[float] = SPLIT_SHARES) -> None:
    """Refuse, before anything is written, options that cannot work (:class:`UsageError`, with
    the limit): the limits keep one frame's render buffers and the run's arrays in memory."""
    if not 1 <= frames <= MAX_FRAMES:
        raise UsageError(f"--frames {frames}: must be between 1 and {MAX_FRAMES}")
    if not 0 <= seed < 2**63:
        raise UsageError(f"--seed {seed}: must be an integer in [0, 2^63)")
    if min(height, width) < 4 or max(height, width) > MAX_SIDE:
        raise UsageError(f"--size {height}x{width}: each side must be between 4 and {MAX_SIDE} pixels")
    if ss < 1 or height * width * ss * ss > MAX_RENDER_PIXELS:
        raise UsageError(f"supersample={ss} at {height}x{width}: at least 1 and at most "
                         f"{MAX_RENDER_PIXELS} rendered pixels per frame")
    needed = max(1, sum(float(f) > 0 for f in splits))
    if days < 1 or frames < days * needed:
        raise UsageError(f"--days {days} for {frames} frames: every day needs one frame of each split "
                         f"({', '.join(SPLITS)}), so days must be between 1 and {max(1, frames // needed)}")
    parent = Path(out).absolute().parent
    while not parent.exists() and parent != parent.parent:  # the writer creates missing folders
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"{out}: cannot create it, {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{out}: cannot create it, {parent} is not writable")


def generate_dataset(
    out: str | Path,
    frames: int,
    seed: int,
    size: tuple[int, int] = (96, 128),
    days: int = 1,
    backgrounds: str | Path | BackgroundSource | None = None,
    robot: Robot | None = None,
    splits: Sequence[float] = SPLIT_SHARES,
    supersample: int | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Write a semi-synthetic dataset of ``frames`` frames to ``out``; returns its root.

    size:        (height, width) of the images and masks on disk.
    backgrounds: None for procedural tissue, a folder of background-only images (each frame
                 draws one uniformly), or a ready :class:`BackgroundSource` (e.g. augmented).
    supersample: anti-aliasing of the shaded instruments and their coverage (the reference
                 renderer's sub-pixel grid, box-filtered); the masks are always exact at
                 pixel centres. None: 4 up to 300 px high, 2 above (see
                 :func:`default_supersample`).
    splits:      shares of (train, val, test) within every day.

    Each frame: k and k_s from :func:`sample_kinematics`; the reference renderer's shaded
    instruments, masks and coverage for k; the rendered layer blurred a little (sigma 0.5 px,
    the optics' point spread) and given sensor noise (std 1.5 / 255) so its edges are no
    sharper than the tissue's, darkened by the endoscope border, and composited over the
    background (pixels the instruments do not touch are the background's). Written through
    :class:`DatasetWriter`, so an error or Ctrl-C leaves no half-written dataset.
    """
    robot = robot if robot is not None else default_robot()
    height, width = (int(v) for v in size)
    ss = default_supersample(height) if supersample is None else int(supersample)
    check_generate_options(out, frames, seed, height, width, days, ss, splits)
    source = _background_source(backgrounds, height, width)

    root_seq = np.random.SeedSequence(seed)
    kin_seq, split_seq, image_seq = root_seq.spawn(3)
    k_all, ks_all = sample_kinematics(np.random.default_rng(kin_seq), robot, frames)
    day, split = assign_days_and_splits(np.random.default_rng(split_seq), frames, days, splits)
    frame_seqs = image_seq.spawn(frames)

    renderer = ReferenceRenderer(robot, height, width, supersample=ss)
    border = endoscope_border(height, width)
    source_meta = {
        "generator": GENERATOR_NAME,
        "version": __version__,
        "seed": int(seed),
        "size": [height, width],
        "supersample": ss,
        "frames": int(frames),
        "days": int(days),
        "backgrounds": source.describe(),
        "splits": [float(f) for f in splits],
        "sampling": "k ~ U(joints.ranges) per joint; k_s = k + N(0, joints.noise_sigma)",
    }
    meta = make_meta(Path(out).name, robot, (height, width), source=source_meta)
    in_view = np.zeros(len(robot.instruments), np.int64)
    columns = [
        TextColumn("[bold]generating"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeRemainingColumn(),
    ]
    with renderer, DatasetWriter(out, meta, overwrite=overwrite) as writer, Progress(
        *columns, disable=not progress, transient=False
    ) as bar:
        task = bar.add_task("frames", total=frames, rate="")
        for i in range(frames):
            rng = np.random.default_rng(frame_seqs[i])
            background = source.sample(rng)
            image, masks = render_frame(renderer, k_all[i], background, rng, border)
            in_view += masks.reshape(len(masks), -1).any(axis=1)
            frame = writer.add(image, ks_all[i], day=int(day[i]), split=split[i], k=k_all[i], masks=masks)
            if split[i] == "train":
                # The same frame without instruments: what the inpainting stage trains on. Only
                # training frames, so the backgroundizer never sees a test frame's tissue.
                bgr = cv2.cvtColor(background, cv2.COLOR_RGB2BGR)
                writer.add_file(f"{BACKGROUNDS_DIR}/{frame:06d}.png", encode_png(bgr))
            elapsed = bar.tasks[0].elapsed or 0.0
            bar.update(task, advance=1, rate=f"{(i + 1) / elapsed:.1f} frames/s" if elapsed else "")
        # Share of frames where each instrument shows at least one mask pixel: sampling ranges
        # can bend or retract an instrument out of the field of view.
        fractions = {n: round(float(c) / frames, 4) for n, c in zip(robot.instrument_names, in_view)}
        writer.meta["source"]["in_view"] = fractions
    if progress:
        shown = ", ".join(f"{n} {100 * f:.1f} %" for n, f in fractions.items())
        bar.console.print(f"instruments in view (share of frames): {shown}")
    return Path(out)


def render_frame(
    renderer,
    k: np.ndarray,
    background: np.ndarray,
    rng: np.random.Generator,
    border: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One frame for joints ``k``: (image uint8 RGB (H, W, 3), masks bool (I, H, W)).

    ``renderer`` is a :class:`~strasnet.render.reference.ReferenceRenderer` of the background's
    size; ``rng`` draws the sensor noise of the rendered layer.
    """
    r = renderer.render(np.asarray(k, dtype=np.float64))
    masks = np.asarray(r.masks, dtype=bool)  # (I, H, W)
    # The background already went through the camera (blur, noise); the rendered layer has
    # not: blur it like the optics (sigma 0.5 px) and give it sensor noise where it covers.
    rgb = cv2.GaussianBlur(r.rgb.astype(np.float32), (0, 0), 0.5)
    alpha = cv2.GaussianBlur(r.alpha.astype(np.float32), (0, 0), 0.5)
    outside = alpha < 1e-3  # the Gaussian's far tail would tint the whole image
    alpha[outside] = 0.0
    rgb[outside] = 0.0
    noise = rng.normal(0.0, 1.5, rgb.shape).astype(np.float32) * alpha[..., None]
    img = composite(background, rgb + noise, alpha, border)
    image = np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8)
    return image, masks


def default_supersample(height: int) -> int:
    """Sub-pixel grid of the renderer for an image ``height`` pixels high.

    Measured (96 x 128, edge pixels, against 8 x 8 supersampling): mean coverage error 0.22
    with 1 x 1, 0.07 with 2 x 2, 0.02 with 4 x 4, for 6.4 / 7.2 / 10.8 ms per frame (rendering
    at twice the size and area-downsampling is the same 0.02 for the same time, but its masks
    would no longer be exact). At 570 x 760, 4 x 4 costs 270 ms per frame against 80 ms for
    2 x 2, where a pixel edge is already a small fraction of an instrument's width.
    """
    return 4 if height <= 300 else 2
