"""Sequences: clips of smooth joint motion, written as a dataset in frame order and as mp4 videos.

``strasnet generate OUT --sequence`` calls :func:`generate_sequence`. It differs from the
semi-synthetic generator (:mod:`strasnet.data.generate`, whose rendering and compositing it
reuses) in what is drawn, not in how a frame is made:

- k follows a smooth trajectory per clip and joint (:func:`smooth_trajectories`): a sum of three
  sinusoids of random frequency (0.05 .. ``max_hz`` Hz), phase and weight, which stays inside the
  robot's ``joints.ranges`` by construction (the weights sum to one, scaled to 90 % of the
  half-range around the range's centre).
- k_s = k + e with e of the robot's ``noise_sigma`` per joint, independent per frame
  (``noise_tau = 0``) or an Ornstein-Uhlenbeck process of time constant ``noise_tau`` seconds
  sampled exactly at the frames (:func:`correlated_noise`: AR(1), lag-1 correlation
  exp(-dt / tau), the same stationary std): a measurement that is off stays off for a while.
- The background is one draw of the background source per clip (procedural tissue or a
  folder's image), the same in every frame of the clip, with a slow light change (gain
  1 +- 3 %, one sinusoid of 0.1 .. 0.5 Hz) and fresh sensor noise (std 1.5 / 255) per frame.
- Clip c is day c + 1; inside a clip the split of each frame is drawn as the generator does
  (80 / 10 / 10 %, :func:`~strasnet.data.generate.assign_days_and_splits`), so the dataset passes
  ``check-data``; frame ids run in time order, clip after clip. ``frames.csv`` gets two more
  columns: ``time`` (s from the clip's first frame, index / fps) and ``clip`` (0-based).
  No ``backgrounds/`` folder: a clip's background is in all its frames, test frames included.
- ``clips/clip_<c:03d>.mp4`` holds the same frames as a video (:class:`VideoWriter`, H.264),
  checked after writing to decode to the clip's frame count and size.

Random streams, children of ``SeedSequence(seed)``: trajectories, noise, splits, images (one
child per clip, then per frame). The same arguments give the same frames.csv and PNGs.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import NamedTuple

import numpy as np
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from strasnet import __version__
from strasnet.data.backgrounds.procedural import endoscope_border
from strasnet.data.format.meta import make_meta
from strasnet.data.format.schema import FRAMES_FILE
from strasnet.data.format.writer import DatasetWriter
from strasnet.data.generate import (
    _background_source,
    assign_days_and_splits,
    check_generate_options,
    default_supersample,
    render_frame,
)
from strasnet.data.video import VideoWriter, check_video
from strasnet.errors import UsageError, UserError
from strasnet.render.reference import ReferenceRenderer
from strasnet.robot.config import Robot, default_robot

GENERATOR_NAME = "strasnet.data.sequence"
CLIPS_DIR = "clips"
TIME_COLUMN, CLIP_COLUMN = "time", "clip"
_COMPONENTS = 3  # sinusoids per joint trajectory
_MIN_HZ = 0.05
_FILL = 0.9  # share of the half-range a trajectory may use


class SmoothTrajectory(NamedTuple):
    """One draw of :func:`smooth_trajectories`' parameters; called with times (T,) s it gives k
    (T, J) at those times, so one motion can be sampled on several time grids."""

    lower: np.ndarray  # (J,)
    upper: np.ndarray  # (J,)
    freq: np.ndarray  # (C, J) Hz
    phase: np.ndarray  # (C, J)
    weight: np.ndarray  # (C, J), columns sum to 1

    def __call__(self, times: np.ndarray) -> np.ndarray:
        lo, hi, a = self.lower, self.upper, self.weight
        times = np.asarray(times, float)
        s = np.einsum("cj,tcj->tj", a, np.sin(2 * np.pi * self.freq[None] * times[:, None, None] + self.phase[None]))
        return (hi + lo) / 2 + _FILL * (hi - lo) / 2 * s  # (T, J)


def draw_trajectory(rng: np.random.Generator, robot: Robot, max_hz: float = 0.4) -> SmoothTrajectory:
    """The parameters of one smooth trajectory per joint (see :func:`smooth_trajectories`)."""
    lo, hi = np.asarray(robot.joints.lower, float), np.asarray(robot.joints.upper, float)
    n = len(lo)
    f = rng.uniform(_MIN_HZ, max(max_hz, _MIN_HZ), size=(_COMPONENTS, n))  # (C, J) Hz
    phase = rng.uniform(0.0, 2 * np.pi, size=(_COMPONENTS, n))
    w = rng.uniform(0.2, 1.0, size=(_COMPONENTS, n))
    return SmoothTrajectory(lo, hi, f, phase, w / w.sum(axis=0))  # |s| <= 1


def smooth_trajectories(rng: np.random.Generator, robot: Robot, times: np.ndarray, max_hz: float = 0.4) -> np.ndarray:
    """k (T, J) at ``times`` (T,) s: per joint ``centre + 0.9 * half_range * sum_i a_i sin(2 pi f_i t
    + phi_i)`` with sum a_i = 1, f_i ~ U(0.05, max_hz) Hz; inside the joint ranges, physical units."""
    return draw_trajectory(rng, robot, max_hz)(times)


def correlated_noise(rng: np.random.Generator, frames: int, sigma: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """Noise (frames, J) of stationary std ``sigma`` (J,): white for ``tau == 0``, else the
    Ornstein-Uhlenbeck process of time constant ``tau`` s sampled every ``dt`` s, i.e. AR(1)
    ``e_t = rho e_(t-1) + sqrt(1 - rho^2) sigma w_t`` with ``rho = exp(-dt / tau)``, started in
    its stationary law (so every frame, the first included, has std ``sigma``)."""
    sigma = np.asarray(sigma, float)
    w = rng.standard_normal(size=(frames, len(sigma)))  # (T, J)
    if tau <= 0:
        return w * sigma
    rho = float(np.exp(-dt / tau))
    e = np.empty_like(w)
    e[0] = w[0]
    c = np.sqrt(1.0 - rho * rho)
    for t in range(1, frames):
        e[t] = rho * e[t - 1] + c * w[t]
    return e * sigma


class ClipBackground(NamedTuple):
    """A clip's background: one image of the background source, a slow light change (gain
    1 +- 3 %, one sinusoid of 0.1 .. 0.5 Hz) and fresh sensor noise (std 1.5 / 255) per frame."""

    base: np.ndarray  # (H, W, 3) float32 0..255
    light_hz: float
    light_phase: float

    @classmethod
    def draw(cls, source, rng: np.random.Generator) -> "ClipBackground":
        base = source.sample(rng).astype(np.float32)
        return cls(base, rng.uniform(0.1, 0.5), rng.uniform(0, 2 * np.pi))

    def frame(self, t: float, rng: np.random.Generator) -> np.ndarray:
        """The background at ``t`` s from the clip's start, uint8 RGB (H, W, 3); ``rng`` draws its noise."""
        gain = 1.0 + 0.03 * np.sin(2 * np.pi * self.light_hz * t + self.light_phase)
        noisy = self.base * gain + rng.normal(0.0, 1.5, self.base.shape)
        return np.clip(np.round(noisy), 0, 255).astype(np.uint8)


def check_sequence_options(clips: int, seconds: float, fps: float, noise_tau: float) -> int:
    """Frames per clip, after refusing options that cannot work (:class:`UsageError`)."""
    if clips < 1:
        raise UsageError(f"--clips {clips}: need at least one clip")
    if not (np.isfinite(fps) and 0 < fps <= 1000):
        raise UsageError(f"--fps {fps}: must be in (0, 1000] frames per second")
    if not (np.isfinite(noise_tau) and noise_tau >= 0):
        raise UsageError(f"--noise-tau {noise_tau}: must be >= 0 s (0: independent noise per frame)")
    per_clip = int(round(seconds * fps)) if np.isfinite(seconds) else 0
    if per_clip < 3:
        raise UsageError(f"--seconds {seconds} at --fps {fps} gives {per_clip} frames per clip; a clip "
                         "needs at least 3 (one train, val and test frame)")
    return per_clip


def generate_sequence(
    out: str | Path,
    clips: int = 2,
    seconds: float = 4.0,
    fps: float = 25.0,
    noise_tau: float = 0.0,
    seed: int = 0,
    size: tuple[int, int] = (96, 128),
    backgrounds=None,
    robot: Robot | None = None,
    max_hz: float = 0.4,
    supersample: int | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Write ``clips`` clips of ``seconds`` s at ``fps`` as one dataset at ``out`` (module docstring);
    returns its root. ``noise_tau`` s: correlation time of the k_s noise (0: white); ``max_hz``:
    the highest frequency in the trajectories; other arguments as :func:`generate_dataset`."""
    robot = robot if robot is not None else default_robot()
    height, width = (int(v) for v in size)
    per_clip = check_sequence_options(clips, seconds, fps, noise_tau)
    total = clips * per_clip
    ss = default_supersample(height) if supersample is None else int(supersample)
    check_generate_options(out, total, seed, height, width, clips, ss)
    source = _background_source(backgrounds, height, width)

    traj_seq, noise_seq, split_seq, image_seq = np.random.SeedSequence(seed).spawn(4)
    dt = 1.0 / fps
    times = np.arange(per_clip) * dt  # (T,) s from the clip's start
    traj_rng, noise_rng = np.random.default_rng(traj_seq), np.random.default_rng(noise_seq)
    sigma = np.asarray(robot.joints.noise_sigma, float)
    k = np.stack([smooth_trajectories(traj_rng, robot, times, max_hz) for _ in range(clips)])  # (C, T, J)
    e = np.stack([correlated_noise(noise_rng, per_clip, sigma, dt, noise_tau) for _ in range(clips)])
    ks = k + e
    day, split = assign_days_and_splits(np.random.default_rng(split_seq), total, clips)

    source_meta = {
        "generator": GENERATOR_NAME, "version": __version__, "seed": int(seed), "size": [height, width],
        "supersample": ss, "clips": int(clips), "seconds": float(seconds), "fps": float(fps),
        "frames_per_clip": per_clip, "noise_tau_s": float(noise_tau), "max_hz": float(max_hz),
        "backgrounds": source.describe(),
        "sampling": "k: 3 sinusoids per joint inside joints.ranges; k_s = k + noise of joints.noise_sigma, "
                    "white (noise_tau_s 0) or Ornstein-Uhlenbeck of time constant noise_tau_s",
    }
    meta = make_meta(Path(out).name, robot, (height, width), source=source_meta)
    renderer = ReferenceRenderer(robot, height, width, supersample=ss)
    border = endoscope_border(height, width)
    columns = [TextColumn("[bold]sequence"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn()]
    with renderer, DatasetWriter(out, meta, overwrite=overwrite) as writer, Progress(
        *columns, disable=not progress
    ) as bar:
        task = bar.add_task("frames", total=total)
        for c, clip_seq in enumerate(image_seq.spawn(clips)):
            clip_rng = np.random.default_rng(clip_seq)
            scene = ClipBackground.draw(source, clip_rng)
            video_path = writer.file_path(f"{CLIPS_DIR}/clip_{c:03d}.mp4")
            with VideoWriter(video_path, fps, (height, width)) as video:
                for i, frame_seq in enumerate(clip_seq.spawn(per_clip)):
                    rng = np.random.default_rng(frame_seq)
                    background = scene.frame(times[i], rng)
                    image, masks = render_frame(renderer, k[c, i], background, rng, border)
                    g = c * per_clip + i
                    writer.add(image, ks[c, i], day=int(day[g]), split=split[g], k=k[c, i], masks=masks,
                               extra={TIME_COLUMN: float(times[i]), CLIP_COLUMN: c})
                    video.write(image)
                    bar.update(task, advance=1)
            check_video(video_path, per_clip, (height, width))
    return Path(out)


class SequenceColumns(NamedTuple):
    """The time order of a sequence dataset, one entry per frames.csv row (file order)."""

    frame: np.ndarray  # (N,) int frame ids
    clip: np.ndarray  # (N,) int
    time: np.ndarray  # (N,) float s from the clip's start


def read_sequence_columns(root: str | Path) -> SequenceColumns:
    """``frame``, ``clip`` and ``time`` of a sequence dataset's frames.csv; a :class:`UserError`
    naming the file (and row) when the columns are missing or not numbers."""
    path = Path(root) / FRAMES_FILE
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except OSError as e:
        raise UserError(f"{path}: cannot be read ({e.strerror or e})") from None
    if not rows or any(c not in rows[0] for c in ("frame", CLIP_COLUMN, TIME_COLUMN)):
        raise UserError(f"{path}: not a sequence (needs the columns frame, {CLIP_COLUMN} and {TIME_COLUMN})")
    try:
        frame = np.array([int(r["frame"]) for r in rows])
        clip = np.array([int(r[CLIP_COLUMN]) for r in rows])
        time = np.array([float(r[TIME_COLUMN]) for r in rows])
    except (TypeError, ValueError) as e:
        raise UserError(f"{path}: a frame, {CLIP_COLUMN} or {TIME_COLUMN} cell is not a number ({e})") from None
    return SequenceColumns(frame, clip, time)
