"""Frames on the log's clock: each frame's time, k_s interpolated there, gaps and the log's ends.

A frame's log-clock time comes from a frame-times CSV (``frame,time``: 0-based index, seconds on
the log's clock), else from the container's timestamp (PyAV ``frame.time``, variable frame rate
included; a folder of frames: index / fps) plus ``video_start`` (the log-clock time of the
video's timestamp 0). With the offset S the frame at log-clock time t shows the joints the log
holds at t + S. k_s there is linear in time; a rotation joint (degrees) is interpolated on the
unwrapped angle (period 360) and given on the branch of its nearer log sample. A frame outside
the log's span, or between two log samples more than ``max_gap`` s apart, is left out and counted.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import av
import cv2
import numpy as np

from strasnet.data.backgrounds.files import IMAGE_SUFFIXES
from strasnet.data.recording.log import JointLog
from strasnet.data.video import VideoError, open_video
from strasnet.errors import InputError, UsageError

OUTSIDE, GAP = "outside_log", "gap"  # why a frame is left out (the keys of the counts)


@dataclass(frozen=True)
class FrameSource:
    """A video or a folder of frames: ``count`` frames of ``size`` (H, W); ``stamps`` (count,)
    the container's timestamps in s (a folder: index / fps)."""

    path: Path
    files: tuple[Path, ...] | None  # a folder's images in order; None for a video
    size: tuple[int, int]
    stamps: np.ndarray

    @property
    def count(self) -> int:
        return len(self.stamps)


def _natural_key(path: Path):
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", path.name)]


def _decode(path: Path) -> Iterator[av.VideoFrame]:
    if path.stat().st_size == 0:
        raise VideoError(f"{path}: the file is empty (0 bytes), not a video")
    container, stream = open_video(path)
    try:
        stream.thread_type = "AUTO"
        n = 0
        try:
            for frame in container.decode(stream):
                n += 1
                yield frame
        except av.error.FFmpegError as e:
            raise VideoError(f"{path}: frame {n} cannot be decoded ({' '.join(str(e).split())})") from None
        if n == 0:
            raise VideoError(f"{path}: the video holds no frame")
    finally:
        container.close()


def open_recording(path: str | Path, fps: float | None = None) -> FrameSource:
    """A video (its timestamps read by decoding it once) or a folder of frames at ``fps``."""
    path = Path(path)
    if path.is_dir():
        files = sorted((p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
                       key=_natural_key)
        if not files:
            raise InputError(f"{path}: no images ({', '.join(IMAGE_SUFFIXES)}) in this folder of frames")
        first = _read_image(files[0])
        rate = 1.0 if fps is None else fps
        return FrameSource(path, tuple(files), first.shape[:2], np.arange(len(files)) / rate)
    if not path.is_file():
        raise InputError(f"{path}: no such video or folder of frames")
    stamps, size = [], None
    for i, frame in enumerate(_decode(path)):
        size = size or (frame.height, frame.width)
        t = frame.time
        stamps.append(np.nan if t is None else float(t))
    stamps = np.asarray(stamps, dtype=np.float64)
    if np.any(np.isnan(stamps)):  # a container without timestamps: its nominal rate
        with av.open(str(path)) as c:
            rate = float(c.streams.video[0].average_rate or c.streams.video[0].guessed_rate or 0) or fps
        if not rate:
            raise InputError(f"{path}: frames without timestamps and no frame rate; give --frame-times or --fps")
        stamps = np.arange(len(stamps)) / rate
    return FrameSource(path, None, size, stamps)


def _read_image(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None or img.size == 0:
        raise InputError(f"{path}: cannot be read as an image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def iter_frames(source: FrameSource, wanted: set[int] | None = None) -> Iterator[tuple[int, np.ndarray]]:
    """(index, RGB uint8 (H, W, 3)) of every frame, or of those in ``wanted``, in order."""
    if source.files is not None:
        for i, f in enumerate(source.files):
            if wanted is None or i in wanted:
                img = _read_image(f)
                if img.shape[:2] != source.size:
                    raise InputError(f"{f}: {img.shape[0]}x{img.shape[1]}, the folder's first frame is "
                                     f"{source.size[0]}x{source.size[1]}")
                yield i, img
        return
    last = max(wanted) if wanted else None
    for i, frame in enumerate(_decode(source.path)):
        if wanted is None or i in wanted:
            yield i, frame.to_ndarray(format="rgb24")
        if last is not None and i >= last:
            return


def read_frame_times(path: str | Path, source: FrameSource) -> np.ndarray:
    """A frame-times CSV (``frame,time``) of ``source``: every frame once, times increasing."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:
            rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise InputError(f"{path}: cannot read the frame times ({' '.join(str(e).split())})") from None
    header = [c.strip() for c in rows[0]] if rows else []
    if "frame" not in header or "time" not in header:
        raise InputError(f"{path}: needs columns frame,time; the header has {', '.join(header) or 'nothing'}")
    jf, jt = header.index("frame"), header.index("time")
    times = np.full(source.count, np.nan)
    for i, r in enumerate(rows[1:], start=1):
        try:
            frame, t = int(r[jf]), float(r[jt])
        except (ValueError, IndexError):
            raise InputError(f"{path} row {i}: frame '{r[jf] if jf < len(r) else ''}' or time is not a number") from None
        if not 0 <= frame < source.count:
            raise InputError(f"{path} row {i} column frame: frame {frame} is not in {source.path} "
                             f"(frames 0..{source.count - 1})")
        if not np.isfinite(t):
            raise InputError(f"{path} row {i} column time: '{r[jt].strip()}' is not a finite number")
        if np.isfinite(times[frame]):
            raise InputError(f"{path} row {i} column frame: frame {frame} is listed twice")
        times[frame] = t
    absent = np.flatnonzero(np.isnan(times))
    if absent.size:
        raise InputError(f"{path}: lists {source.count - absent.size} of the {source.count} frames of {source.path} "
                         f"(frame {absent[0]} missing)")
    back = np.flatnonzero(np.diff(times) <= 0)
    if back.size:
        raise InputError(f"{path} column time: frame {back[0] + 1}'s time is not after frame {back[0]}'s")
    return times


def frame_times(source: FrameSource, times_csv: str | Path | None = None, video_start: float = 0.0,
                fps: float | None = None) -> np.ndarray:
    """Each frame's log-clock time (s): the CSV's, else the timestamps plus ``video_start``."""
    if times_csv is not None:
        return read_frame_times(times_csv, source)
    if source.files is not None and fps is None:
        raise UsageError(f"{source.path} is a folder of frames: give --fps (or --frame-times)")
    back = np.flatnonzero(np.diff(source.stamps) <= 0)
    if back.size:
        raise InputError(f"{source.path}: the timestamp of frame {back[0] + 1} is not after frame {back[0]}'s; "
                         "give the frame times with --frame-times")
    return source.stamps + float(video_start)


@dataclass(frozen=True)
class Synced:
    """Frames synchronised to a log: ``ks`` (N, n), NaN rows where ``reasons`` says why left out."""

    times: np.ndarray
    ks: np.ndarray
    reasons: np.ndarray  # (N,) "" kept, OUTSIDE or GAP

    @property
    def kept(self) -> np.ndarray:
        return self.reasons == ""

    def left_out(self) -> dict[str, int]:
        return {r: int(np.sum(self.reasons == r)) for r in (OUTSIDE, GAP)}


def interpolate(log: JointLog, t: np.ndarray, kinds: tuple[str, ...], max_gap: float) -> tuple[np.ndarray, np.ndarray]:
    """(values (len(t), n), reasons (len(t),)) of ``log`` at log-clock times ``t``."""
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    lt, v = log.times, log.values
    reasons = np.full(t.shape, "", dtype=object)
    reasons[(t < lt[0]) | (t > lt[-1]) | ~np.isfinite(t)] = OUTSIDE
    i = np.clip(np.searchsorted(lt, t, side="right") - 1, 0, len(lt) - 2)
    on_sample = np.isin(t, lt)
    reasons[(reasons == "") & ~on_sample & (lt[i + 1] - lt[i] > max_gap)] = GAP
    out = np.empty((len(t), v.shape[1]))
    nearer = np.where(np.abs(t - lt[i]) <= np.abs(lt[i + 1] - t), i, i + 1)
    for j, kind in enumerate(kinds):
        if kind == "r":
            u = np.unwrap(v[:, j], period=360.0)
            out[:, j] = np.interp(t, lt, u) - (u[nearer] - v[nearer, j])
        else:
            out[:, j] = np.interp(t, lt, v[:, j])
    out[reasons != ""] = np.nan
    return out, reasons


def synchronise(times: np.ndarray, log: JointLog, offset_s: float, kinds: tuple[str, ...],
                max_gap: float) -> Synced:
    """k_s of every frame at its log-clock time + ``offset_s``."""
    ks, reasons = interpolate(log, np.asarray(times) + offset_s, kinds, max_gap)
    return Synced(np.asarray(times, dtype=np.float64), ks, reasons)


def joints_at(log: JointLog, kinds: tuple[str, ...], max_gap: float) -> Callable[[np.ndarray], np.ndarray]:
    """``f(t) -> (len(t), n)`` joints of ``log`` at log-clock times ``t``, NaN rows where not covered."""
    return lambda t: interpolate(log, t, kinds, max_gap)[0]


def check_overlap(times: np.ndarray, log: JointLog, offsets: tuple[float, float], recording: Path) -> None:
    """Refuse a log whose span no frame time + an offset in ``offsets`` (min, max) reaches."""
    a, b = log.span
    lo, hi = float(np.min(times)) + offsets[0], float(np.max(times)) + offsets[1]
    if hi < a or lo > b:
        shift = f"{offsets[0]:g} s" if offsets[0] == offsets[1] else f"{offsets[0]:g} .. {offsets[1]:g} s"
        raise InputError(f"{log.path} (log clock {a:.3f} .. {b:.3f} s) does not overlap {recording} (frames at "
                         f"{np.min(times):.3f} .. {np.max(times):.3f} s on the log's clock, offset {shift})")
