"""Video files: writing RGB frames as an mp4 that ordinary players open, and reading videos back.

Writing (:class:`VideoWriter`): H.264 (``libx264``, 4:2:0 ``yuv420p``, what every player,
browser and phone plays) through PyAV, which bundles FFmpeg; when that PyAV build has no H.264
encoder, OpenCV's MPEG-4 Part 2 (``mp4v``) instead. The file keeps the frames' exact size
(570 x 760 stays 570 x 760: no padding, no scaling). 4:2:0 halves the colour planes, so it needs
even sides: an odd height or width is written as H.264 4:4:4 (``yuv444p``), still of the exact
size, which FFmpeg-based players (VLC, mpv, ffplay) play but some others (browsers, QuickTime)
do not; the OpenCV fallback would crop an odd side, so there an odd size is refused. The file
appears only when the writer closes without an error (a hidden temporary name renamed into
place, :func:`strasnet.paths.atomic_file`); an error leaves nothing.

Reading (:func:`read_video`, :func:`video_info`, :func:`check_video`) uses PyAV for any container
FFmpeg knows (mp4, avi, mov, mkv, ...). A file that is missing, not a video, or holds no frame is
a :class:`VideoError` (one line, naming the file).
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path
from typing import Iterator

import av
import cv2
import numpy as np

from strasnet.errors import UserError
from strasnet.paths import atomic_file

# Container of the written file by its suffix (PyAV is told the format: the temporary name has none).
CONTAINERS = {".mp4": "mp4", ".mov": "mov", ".mkv": "matroska", ".avi": "avi"}
H264 = "libx264"


class VideoError(UserError, ValueError):
    """A video that cannot be read or written as asked; the message names the file."""


def has_h264_encoder() -> bool:
    """Whether this PyAV build can encode H.264 (``libx264``)."""
    try:
        av.codec.Codec(H264, "w")
    except Exception:  # PyAV raises UnknownCodecError (a ValueError) or FFmpegError by version
        return False
    return True


class VideoWriter:
    """Write RGB uint8 frames (H, W, 3) to ``path`` at ``fps`` frames per second::

        with VideoWriter("clip.mp4", fps=25, size=(570, 760)) as video:
            for rgb in frames:
                video.write(rgb)

    ``size`` is (height, width) in pixels; every frame must have it. ``crf`` is x264's constant
    quality (0 lossless, 18 visually near-lossless, 23 its default); ``backend`` ``"auto"``
    (PyAV H.264, else OpenCV mp4v), ``"pyav"`` or ``"opencv"``. After closing, ``frames`` holds
    the number written and ``codec`` the encoder used.
    """

    def __init__(self, path: str | Path, fps: float, size: tuple[int, int], crf: int = 18,
                 preset: str = "fast", backend: str = "auto") -> None:
        self.path = Path(path)
        self.height, self.width = (int(v) for v in size)
        if self.height < 2 or self.width < 2:
            raise VideoError(f"{self.path}: frame size {self.height}x{self.width} is too small for a video")
        if not np.isfinite(fps) or fps <= 0:
            raise VideoError(f"{self.path}: fps must be a positive number, got {fps}")
        if self.path.suffix.lower() not in CONTAINERS:
            raise VideoError(f"{self.path}: unknown video suffix; use one of {', '.join(CONTAINERS)}")
        if backend not in ("auto", "pyav", "opencv"):
            raise ValueError(f"backend must be auto, pyav or opencv, got {backend!r}")
        self.fps, self.crf, self.preset = float(fps), int(crf), preset
        self.backend = ("pyav" if has_h264_encoder() else "opencv") if backend == "auto" else backend
        odd = self.height % 2 or self.width % 2
        if self.backend == "opencv" and odd:
            raise VideoError(f"{self.path}: {self.height}x{self.width} has an odd side, which OpenCV's "
                             "mp4v writer would crop; use even sizes or a PyAV with libx264")
        self.pix_fmt = "yuv444p" if odd else "yuv420p"
        self.codec = H264 if self.backend == "pyav" else "mp4v"
        self.frames = 0
        self._atomic = None
        self._container = self._stream = self._cv = None

    def __enter__(self) -> "VideoWriter":
        self._atomic = atomic_file(self.path, keep_suffix=True)
        tmp = self._atomic.__enter__()
        try:
            if self.backend == "pyav":
                self._open_pyav(tmp)
            else:
                self._open_opencv(tmp)
        except BaseException as e:
            self._atomic.__exit__(type(e), e, e.__traceback__)
            raise
        return self

    def _open_pyav(self, tmp: Path) -> None:
        self._container = av.open(str(tmp), "w", format=CONTAINERS[self.path.suffix.lower()])
        rate = Fraction(self.fps).limit_denominator(1001)
        self._stream = self._container.add_stream(H264, rate=rate)
        self._stream.width, self._stream.height = self.width, self.height
        self._stream.pix_fmt = self.pix_fmt
        self._stream.options = {"crf": str(self.crf), "preset": self.preset}

    def _open_opencv(self, tmp: Path) -> None:
        self._cv = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (self.width, self.height))
        if not self._cv.isOpened():
            raise VideoError(f"{self.path}: OpenCV cannot open an mp4v writer here")

    def write(self, rgb: np.ndarray) -> None:
        """Append one frame, uint8 RGB (H, W, 3) of the writer's size."""
        rgb = np.asarray(rgb)
        if rgb.dtype != np.uint8 or rgb.shape != (self.height, self.width, 3):
            raise ValueError(f"{self.path}: frame {self.frames} must be uint8 (H, W, 3) = "
                             f"({self.height}, {self.width}, 3), got {rgb.dtype} {tuple(rgb.shape)}")
        if self._stream is not None:
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
            for packet in self._stream.encode(frame):
                self._container.mux(packet)
        elif self._cv is not None:
            self._cv.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        else:
            raise RuntimeError("VideoWriter.write outside its `with` block")
        self.frames += 1

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None and self.frames == 0:
                raise VideoError(f"{self.path}: no frame was written")
            if self._stream is not None and exc_type is None:
                for packet in self._stream.encode():  # flush the encoder's delayed frames
                    self._container.mux(packet)
        except BaseException as e:
            exc_type, exc, tb = type(e), e, e.__traceback__
            raise
        finally:
            if self._container is not None:
                self._container.close()
            if self._cv is not None:
                self._cv.release()
            self._container = self._stream = self._cv = None
            atomic, self._atomic = self._atomic, None
            if atomic is not None:
                atomic.__exit__(exc_type, exc, tb)  # rename on success, remove on error


def open_video(path: str | Path):
    """A PyAV container of ``path`` and its first video stream; :class:`VideoError` if neither."""
    path = Path(path)
    if not path.is_file():
        raise VideoError(f"{path}: no such video file")
    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, UnicodeDecodeError) as e:
        raise VideoError(f"{path}: not a readable video ({' '.join(str(e).split())})") from None
    if not container.streams.video:
        container.close()
        raise VideoError(f"{path}: holds no video stream")
    return container, container.streams.video[0]


def read_video(path: str | Path) -> Iterator[tuple[int, float, np.ndarray]]:
    """Every frame of ``path`` in order: (index from 0, time in s from the first frame, RGB uint8
    (H, W, 3)). Times come from the frames' timestamps (variable frame rates stay exact), or
    index / fps where a container has none. :class:`VideoError` for a file with no frame."""
    container, stream = open_video(path)
    stream.thread_type = "AUTO"
    fps = float(stream.average_rate or stream.guessed_rate or 25)
    start = None
    index = -1
    try:
        for index, frame in enumerate(container.decode(stream)):
            if frame.pts is None or frame.time_base is None:
                t = index / fps
            else:
                start = frame.pts if start is None else start
                t = float((frame.pts - start) * frame.time_base)
            yield index, t, frame.to_ndarray(format="rgb24")
    except av.error.FFmpegError as e:
        raise VideoError(f"{path}: frame {index + 1} cannot be decoded ({' '.join(str(e).split())})") from None
    finally:
        container.close()
    if index < 0:
        raise VideoError(f"{path}: the video holds no frame")


def video_info(path: str | Path) -> tuple[int, float, tuple[int, int]]:
    """(frame count, frames per second, (height, width)) of ``path``. The count is the container's
    when it records one, else the number of video packets (demuxed, not decoded)."""
    container, stream = open_video(path)
    try:
        size = (int(stream.codec_context.height), int(stream.codec_context.width))
        fps = float(stream.average_rate or stream.guessed_rate or 0.0)
        frames = int(stream.frames or 0)
        if frames == 0:
            frames = sum(1 for p in container.demux(stream) if p.size > 0)
    except av.error.FFmpegError as e:
        raise VideoError(f"{path}: not a readable video ({' '.join(str(e).split())})") from None
    finally:
        container.close()
    if frames == 0:
        raise VideoError(f"{path}: the video holds no frame")
    return frames, fps, size


def check_video(path: str | Path, frames: int, size: tuple[int, int]) -> None:
    """Decode all of ``path`` and raise :class:`VideoError` unless it holds exactly ``frames``
    frames, each of ``size`` (height, width): the check that a written video plays. Frames are
    decoded but not converted to RGB (the check needs their size only)."""
    container, stream = open_video(path)
    stream.thread_type = "AUTO"
    count = 0
    try:
        for frame in container.decode(stream):
            if (frame.height, frame.width) != tuple(size):
                raise VideoError(f"{path}: frame {count} is {frame.height}x{frame.width}, expected {size[0]}x{size[1]}")
            count += 1
    except av.error.FFmpegError as e:
        raise VideoError(f"{path}: frame {count + 1} cannot be decoded ({' '.join(str(e).split())})") from None
    finally:
        container.close()
    if count != frames:
        raise VideoError(f"{path}: decodes to {count} frames, expected {frames}")
