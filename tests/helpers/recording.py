"""A hand-made recording session for the tests of `strasnet import`: a short video (or folder of
frames) whose frame i is a flat grey of :func:`level` (i), a joint log at 100 Hz of joints that
are known functions of time (:func:`truth`: ramps, a rotation that crosses +-180 deg, a sine), raw
motor columns with a mapping (scale, offset, sign flips, radians, ms stamps) or the robot's names
in s, and masks of some frames."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np
import yaml

from strasnet.data.video import VideoWriter

FPS, N, H, W = 10, 12, 32, 40
LOG_HZ = 100
NAMES = ("left_t", "left_r", "left_b", "right_t", "right_r", "right_b")
# joint = sign * scale * raw + offset; left_r is logged in radians with its sign flipped.
MAPPING = {"left_t": ("m0", 0.01, -12.0, 1), "left_r": ("m1", float(np.degrees(1.0)), 0.0, -1),
           "left_b": ("m2", 0.001, 0.0, 1), "right_t": ("m3", 0.01, 3.0, -1),
           "right_r": ("m4", 1.0, 0.0, 1), "right_b": ("m5", 0.002, -0.5, 1)}
# |f''| of right_b (2 sin 2 pi t) is at most 2 (2 pi)^2: linear interpolation errs by h^2/8 of it.
INTERP_BOUND = 2 * (2 * np.pi) ** 2 / LOG_HZ**2 / 8


def wrap(a):
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def truth(t) -> np.ndarray:
    """(len(t), 6) physical joints (mm, deg, mm) at log-clock times t (s)."""
    t = np.asarray(t, dtype=np.float64)
    return np.stack([2 + 20 * t, wrap(170 + 40 * t), -1 + 0.5 * t, 5 - 2 * t, 10 + 20 * t,
                     2 * np.sin(2 * np.pi * t)], axis=1)


def level(i: int) -> int:
    return 10 + 20 * i


def frame(i: int, blank: bool = False) -> np.ndarray:
    return np.full((H, W, 3), 128 if blank else level(i), np.uint8)


def write_video(path: Path, n: int = N, pts_ms=None, blank: bool = False) -> Path:
    """An H.264 video of n frames at FPS, or with the given timestamps (ms: variable frame rate)."""
    if pts_ms is None:
        with VideoWriter(path, fps=FPS, size=(H, W)) as video:
            for i in range(n):
                video.write(frame(i, blank))
        return path
    with av.open(str(path), "w", format="matroska") as c:
        s = c.add_stream("libx264", rate=FPS)
        s.width, s.height, s.pix_fmt = W, H, "yuv420p"
        s.codec_context.time_base = s.time_base = Fraction(1, 1000)
        for i, p in enumerate(pts_ms):
            f = av.VideoFrame.from_ndarray(frame(i, blank), format="rgb24")
            f.pts, f.time_base = int(p), Fraction(1, 1000)
            for pk in s.encode(f):
                c.mux(pk)
        for pk in s.encode():
            c.mux(pk)
    return path


def write_frames(folder: Path, n: int = N, levels=None) -> Path:
    folder.mkdir(parents=True)
    for i in range(n):
        img = frame(i) if levels is None else np.full((H, W, 3), int(levels[i]), np.uint8)
        cv2.imwrite(str(folder / f"f{i}.png"), img)  # f2 before f10: natural order
    return folder


def log_times(start: float = 0.0, stop: float = 1.5, gap: tuple[float, float] | None = None) -> np.ndarray:
    k = np.arange(int(round(start * LOG_HZ)), int(round(stop * LOG_HZ)) + 1)
    if gap is not None:
        k = k[(k <= gap[0] * LOG_HZ) | (k >= gap[1] * LOG_HZ)]
    return k / LOG_HZ


def write_log(path: Path, times: np.ndarray, mapped: bool = True) -> Path:
    """The log of :func:`truth` at ``times``: raw motor columns and ms stamps, or names and s."""
    values = truth(times)
    if mapped:
        header = ["stamp"] + [MAPPING[n][0] for n in NAMES]
        raw = [(values[:, j] - MAPPING[n][2]) / (MAPPING[n][3] * MAPPING[n][1]) for j, n in enumerate(NAMES)]
        table = np.column_stack([np.round(times * 1000)] + raw)
        fmt = ["%d"] + ["%.17g"] * 6
    else:
        header, table, fmt = ["time", *NAMES], np.column_stack([times, values]), ["%.17g"] * 7
    np.savetxt(path, table, delimiter=",", header=",".join(header), comments="", fmt=fmt)
    return path


def write_mapping(path: Path, unit: str = "ms") -> Path:
    joints = {n: {"column": c, "scale": s, "offset": o, "sign": g} for n, (c, s, o, g) in MAPPING.items()}
    path.write_text(yaml.safe_dump({"time": {"column": "stamp", "unit": unit}, "joints": joints}, sort_keys=False))
    return path


def mask_of(i: int, instrument: int) -> np.ndarray:
    """A rectangle that moves with the frame: 0 / 255 uint8 (H, W)."""
    m = np.zeros((H, W), np.uint8)
    if instrument == 0:
        m[4:20, 2 + i:10 + i] = 255
    else:
        m[10 + i % 5:30, 25:38] = 255
    return m


def write_masks(folder: Path, frames, instruments=("left", "right")) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for i in frames:
        for j, name in enumerate(instruments):
            cv2.imwrite(str(folder / f"{i:06d}_{name}.png"), mask_of(i, j))
    return folder


def make_session(root: Path, mapped: bool = True, masks=(), **log) -> dict[str, Path]:
    """video.mp4, joints.csv (+ mapping.yaml), masks/ in ``root``; the paths by role."""
    root.mkdir(parents=True, exist_ok=True)
    out = {"video": write_video(root / "video.mp4"), "joints": write_log(root / "joints.csv", log_times(**log), mapped)}
    if mapped:
        out["mapping"] = write_mapping(root / "mapping.yaml")
    if masks:
        out["masks"] = write_masks(root / "masks", masks)
    return out
