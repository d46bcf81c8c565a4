"""Generated recordings: one session written as a robot and its endoscope would record it.

``strasnet generate OUT --recording`` calls :func:`generate_recording`, which writes (docs/recordings.md)::

    video.mp4        H.264 at fps, container timestamps from 0
    frame_times.csv  frame,time: frame i at video_start + i / fps s on the log's clock
    joints.csv       the joint log: stamp (ms, log clock) and motor columns m0..m(J-1) at log_hz
    mapping.yaml     the log's mapping: joint = sign * scale * raw + offset per joint
    backgrounds.mp4  the same scene without instruments (a background clip)
    masks/           <frame:06d>_<instrument>.png of frames 0, mask_every, 2 mask_every, ...
    recording.yaml   the manifest of this session for `strasnet import --manifest` (no delay)
    truth.csv        frame, time, k_<joint>, ks_<joint> per frame (physical units)
    truth.yaml       delay_s (the offset S import must find), video_start_s, fps, log_hz, seed, ...

The motion is a sequence's (:mod:`strasnet.data.sequence`): one smooth trajectory k(T) per joint,
T the true time in s (T = 0 at the first frame), evaluable at any T, and one background per
session with its light changes and sensor noise. Frame i shows k(i / fps). The robot's reading
k_s(T) = k(T) + e(T), e of the robot's ``noise_sigma`` (times ``noise_scale``), white per log
sample or an Ornstein-Uhlenbeck process of time constant ``noise_tau`` s, is sampled on the log's
grid (:mod:`strasnet.data.recording.synth_log`) and stamped ``(video_start + T + delay) * 1000``
ms, so the frame at log-clock time t shows the state the log holds at t + delay. truth.csv's
``ks_*`` of frame i are computed from the written log, as an importer would: the log's joints
(the mapping applied to the written raw values) linearly interpolated at frame time + delay;
so they equal what import recovers up to float error, by construction. The masks follow k.

Random streams, children of ``SeedSequence(seed)``: trajectory, noise, mapping, scene, video
frames, background frames. The same arguments give the same bytes (the videos on one machine).
The folder is written into a hidden sibling and renamed at the end: an error leaves nothing.
"""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import numpy as np
import yaml
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from strasnet import __version__
from strasnet.data.backgrounds.procedural import endoscope_border
from strasnet.data.format.files import encode_png
from strasnet.data.format.writer import move_into_place, remove_stale_temporaries
from strasnet.data.generate import _background_source, check_generate_options, default_supersample, render_frame
from strasnet.data.recording.synth_log import (
    draw_mapping, log_at, log_grid, log_rows, stamps_ms,
)
from strasnet.data.sequence import ClipBackground, check_sequence_options, correlated_noise, draw_trajectory
from strasnet.data.video import VideoWriter, check_video
from strasnet.errors import UsageError
from strasnet.paths import temporary_sibling
from strasnet.render.reference import ReferenceRenderer
from strasnet.robot.config import Robot, default_robot

GENERATOR_NAME = "strasnet.data.recording.synth"
VIDEO_FILE, BACKGROUNDS_FILE, MASKS_DIR = "video.mp4", "backgrounds.mp4", "masks"
FRAME_TIMES_FILE, JOINTS_FILE, MAPPING_FILE = "frame_times.csv", "joints.csv", "mapping.yaml"
MANIFEST_FILE, ROBOT_FILE, TRUTH_FILE, TRUTH_META_FILE = "recording.yaml", "robot.yaml", "truth.csv", "truth.yaml"
MAX_LOG_HZ = 100_000.0


def check_recording_options(seconds: float, fps: float, log_hz: float, delay: float, video_start: float,
                            mask_every: int, noise_tau: float, background_frames: int | None) -> int:
    """Frames of the video, after refusing options that cannot work (:class:`UsageError`, naming the option)."""
    if not (np.isfinite(fps) and fps > 0):
        raise UsageError(f"--fps {fps}: must be a positive number of frames per second")
    if not (np.isfinite(log_hz) and 0 < log_hz <= MAX_LOG_HZ):
        raise UsageError(f"--log-hz {log_hz}: must be in (0, {MAX_LOG_HZ:g}] samples per second")
    frames = check_sequence_options(1, seconds, fps, noise_tau)
    if not (np.isfinite(delay) and abs(delay) < seconds):
        raise UsageError(f"--delay {delay}: must be a number of s with |delay| < --seconds {seconds}")
    if not np.isfinite(video_start):
        raise UsageError(f"--video-start {video_start}: must be a finite number of s")
    if isinstance(mask_every, bool) or int(mask_every) != mask_every or mask_every < 1:
        raise UsageError(f"--mask-every {mask_every}: must be a whole number >= 1")
    if background_frames is not None and background_frames < 1:
        raise UsageError(f"--background-frames {background_frames}: must be >= 1")
    return frames


def _write_csv(path: Path, rows) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        csv.writer(f, lineterminator="\n").writerows(rows)


def _write_yaml(path: Path, data: dict) -> None:
    path.write_text(yaml.safe_dump(data, sort_keys=False, default_flow_style=None), encoding="utf-8")


def _open_target(out: Path, overwrite: bool) -> Path:
    """The hidden folder to fill; refuses an existing non-empty ``out`` unless ``overwrite``."""
    if out.exists() and not overwrite and (not out.is_dir() or any(out.iterdir())):
        raise FileExistsError(f"{out} exists and is not empty; pass overwrite=True "
                              "(strasnet generate --overwrite) to replace it")
    out.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out)
    tmp = temporary_sibling(out)
    tmp.mkdir()
    return tmp


def generate_recording(
    out: str | Path,
    *,
    seconds: float = 4.0,
    fps: float = 25.0,
    log_hz: float = 200.0,
    delay: float = 0.12,
    video_start: float = 1000.0,
    size: tuple[int, int] = (96, 128),
    mask_every: int = 10,
    noise_tau: float = 0.0,
    noise_scale: float = 1.0,
    seed: int = 0,
    backgrounds=None,
    background_frames: int | None = None,
    robot: Robot | None = None,
    max_hz: float = 0.4,
    supersample: int | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Write one recording session of ``seconds`` s at ``out`` (module docstring); returns ``out``.

    fps / log_hz: the video's and the log's rates; delay (s): the offset S of the contract, the frame
    at log-clock time t shows the joints logged at t + delay; video_start (s): the log-clock time of
    the first frame; mask_every: masks of every mask_every-th frame; noise_tau / noise_scale: the k_s
    noise's correlation time (0: white per log sample) and a factor on the robot's noise_sigma;
    background_frames: length of backgrounds.mp4 (default: the video's); max_hz: the trajectories'
    highest frequency; other arguments as :func:`strasnet.data.sequence.generate_sequence`.
    """
    out = Path(out)
    default = robot is None or robot.to_dict() == default_robot().to_dict()
    robot = robot if robot is not None else default_robot()
    height, width = (int(v) for v in size)
    n = check_recording_options(seconds, fps, log_hz, delay, video_start, mask_every, noise_tau, background_frames)
    n_bg = n if background_frames is None else int(background_frames)
    ss = default_supersample(height) if supersample is None else int(supersample)
    check_generate_options(out, n, seed, height, width, 1, ss)
    if not (np.isfinite(noise_scale) and noise_scale >= 0):
        raise UsageError(f"noise_scale {noise_scale}: must be >= 0")
    source = _background_source(backgrounds, height, width)
    traj_seq, noise_seq, map_seq, scene_seq, video_seq, bg_seq = np.random.SeedSequence(seed).spawn(6)

    # The robot's state on the log's grid, and the joint log as written.
    motion = draw_trajectory(np.random.default_rng(traj_seq), robot, max_hz)
    frame_T = np.arange(n) / fps  # (N,) true times of the frames
    grid = log_grid(float(frame_T[-1]), seconds, delay, log_hz)
    sigma = np.asarray(robot.joints.noise_sigma, float) * noise_scale
    noise = correlated_noise(np.random.default_rng(noise_seq), len(grid.index), sigma, 1.0 / log_hz, noise_tau)
    index = grid.index[grid.written]
    ks_log = motion(grid.times(log_hz))[grid.written] + noise[grid.written]  # (n_log, J)
    mapping = draw_mapping(np.random.default_rng(map_seq), robot)
    raw = mapping.to_raw(ks_log)
    stamps = stamps_ms(index, log_hz, video_start, delay)
    # The truth: k at the frames, k_s as the written log describes it at frame time + delay.
    frame_t = video_start + frame_T  # (N,) log-clock times of the frames
    k = motion(frame_T)
    ks = log_at(frame_t + delay, stamps, mapping.to_joints(raw))
    joint_cols = [f"k_{j}" for j in robot.joints.names] + [f"ks_{j}" for j in robot.joints.names]
    masked = list(range(0, n, int(mask_every)))

    renderer = ReferenceRenderer(robot, height, width, supersample=ss)
    border = endoscope_border(height, width)
    scene = ClipBackground.draw(source, np.random.default_rng(scene_seq))
    columns = [TextColumn("[bold]recording"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn()]
    tmp = _open_target(out, overwrite)
    try:
        with renderer, Progress(*columns, disable=not progress) as bar:
            task = bar.add_task("frames", total=n + n_bg)
            (tmp / MASKS_DIR).mkdir()
            with VideoWriter(tmp / VIDEO_FILE, fps, (height, width)) as video:
                for i, frame_seq in enumerate(video_seq.spawn(n)):
                    rng = np.random.default_rng(frame_seq)
                    image, masks = render_frame(renderer, k[i], scene.frame(frame_T[i], rng), rng, border)
                    video.write(image)
                    if i % mask_every == 0:
                        for name, m in zip(robot.instrument_names, masks):
                            (tmp / MASKS_DIR / f"{i:06d}_{name}.png").write_bytes(encode_png(m.astype(np.uint8) * 255))
                    bar.update(task, advance=1)
            with VideoWriter(tmp / BACKGROUNDS_FILE, fps, (height, width)) as video:
                for b, frame_seq in enumerate(bg_seq.spawn(n_bg)):
                    video.write(scene.frame(b / fps, np.random.default_rng(frame_seq)))
                    bar.update(task, advance=1)
        check_video(tmp / VIDEO_FILE, n, (height, width))
        check_video(tmp / BACKGROUNDS_FILE, n_bg, (height, width))
        _write_csv(tmp / JOINTS_FILE, log_rows(stamps, raw, mapping))
        _write_yaml(tmp / MAPPING_FILE, mapping.to_yaml(robot))
        _write_csv(tmp / FRAME_TIMES_FILE, [["frame", "time"]] + [[i, repr(float(t))] for i, t in enumerate(frame_t)])
        _write_csv(tmp / TRUTH_FILE, [["frame", "time", *joint_cols]] + [
            [i, repr(float(frame_t[i])), *(repr(float(v)) for v in (*k[i], *ks[i]))] for i in range(n)])
        manifest = {} if default else {"robot": ROBOT_FILE}
        if not default:
            _write_yaml(tmp / ROBOT_FILE, robot.to_dict())
        manifest |= {"backgrounds": BACKGROUNDS_FILE, "sessions": [{
            "recording": VIDEO_FILE, "joints": JOINTS_FILE, "mapping": MAPPING_FILE,
            "frame_times": FRAME_TIMES_FILE, "video_start": float(video_start), "masks": MASKS_DIR}]}
        _write_yaml(tmp / MANIFEST_FILE, manifest)
        _write_yaml(tmp / TRUTH_META_FILE, {
            "delay_s": float(delay), "video_start_s": float(video_start), "fps": float(fps),
            "log_hz": float(log_hz), "seed": int(seed), "generator": GENERATOR_NAME, "version": __version__,
            "seconds": float(seconds), "frames": n, "size": [height, width], "supersample": ss,
            "log_samples": len(stamps), "log_span_ms": [float(stamps[0]), float(stamps[-1])],
            "mask_every": int(mask_every), "masked_frames": len(masked), "background_frames": n_bg,
            "noise_tau_s": float(noise_tau), "noise_scale": float(noise_scale), "max_hz": float(max_hz),
            "backgrounds": source.describe(),
            "convention": "the frame at log-clock time t shows the joints the log holds at t + delay_s; "
                          "truth ks_* = the log's joints linearly interpolated at frame time + delay_s",
        })
        move_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
