"""Live sources of `strasnet predict`: a camera, a stream URL or standard input, read as frames arrive.

:func:`is_live` tells a live INPUT from a path; :func:`open_live` opens it with PyAV (a one-line
:class:`~strasnet.errors.InputError` when it cannot) and returns a :class:`LiveSource`. The kinds:

- a camera: ``/dev/videoN`` or ``camera:N`` (V4L2 on Linux, AVFoundation device N on macOS);
- a stream URL: ``rtsp:// rtsps:// rtmp:// udp:// tcp:// rtp:// srt:// http:// https://``;
- standard input, ``-``: a stream piped in (MPEG-TS, raw H.264, ...; FFmpeg's ``pipe:0``).

:meth:`LiveSource.start` starts a reader thread that decodes (PyAV releases the GIL while it
does) into a bounded queue; each :class:`LiveFrame` carries its arrival time (``time.perf_counter()``
and ``time.time()`` right after decoding) and its stream time (the frame's timestamp from the
first frame's, or the arrival from the first arrival where the stream has none). A full queue
either blocks the reader (``drop_when_full=False``: nothing is lost here, the stream waits in the
pipe, socket or driver buffers upstream) or lets the oldest queued frame go, counted in
``dropped_queue_full``. :meth:`LiveSource.take` gives the next frames, dropping (and counting)
those older than a latency bound. The stream ends when the writer closes it, after ``frames``
frames, or when nothing arrives for ``timeout_s`` (a URL; a pipe waits for its end of file).
"""

from __future__ import annotations

import queue
import re
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import av

from strasnet.errors import InputError, UsageError
from strasnet.inference.sources import Frame

SCHEMES = ("rtsp", "rtsps", "rtmp", "udp", "tcp", "rtp", "srt", "http", "https")
CAMERA = re.compile(r"^(?:/dev/video(\d+)|camera:(\d+))$")
_END = object()


def is_live(spec: str | Path) -> bool:
    """Whether INPUT ``spec`` names a live source (``-``, a camera, a URL of :data:`SCHEMES`)."""
    s = str(spec)
    return s == "-" or bool(CAMERA.match(s)) or s.split("://", 1)[0].lower() in SCHEMES and "://" in s


@dataclass
class LiveFrame:
    frame: Frame
    arrival: float  # time.perf_counter() when decoded
    arrival_unix: float  # time.time() when decoded


def _reason(e: BaseException) -> str:
    return " ".join(str(getattr(e, "strerror", None) or e).split())


def _target(spec: str, fmt: str | None) -> tuple[Any, str | None, str]:
    """(what av.open opens, its format, the kind of source: camera | stream | stdin)."""
    cam = CAMERA.match(spec)
    if cam:
        n = int(cam.group(1) or cam.group(2))
        if sys.platform == "darwin":
            return f"{n}:none", fmt or "avfoundation", "camera"
        device = Path(f"/dev/video{n}")
        if not device.exists():
            raise InputError(f"{spec}: no such camera device ({device} does not exist)")
        return str(device), fmt or "v4l2", "camera"
    if spec == "-":
        if sys.stdin is None or sys.stdin.isatty():
            raise UsageError("-: standard input is a terminal; pipe a stream into it "
                             "(e.g. `ffmpeg -i URL -c copy -f mpegts - | strasnet predict MODEL - --out DIR`)")
        return "pipe:0", fmt, "stdin"
    return spec, fmt, "stream"


class LiveSource:
    """Frames of a live source, read by a thread into a bounded queue (see the module's docstring)."""

    def __init__(self, spec: str, timeout_s: float | None = 10.0, queue_size: int = 32, fmt: str | None = None,
                 options: dict[str, str] | None = None, frames: int | None = None, drop_when_full: bool = False):
        self.spec, self.frames_limit = str(spec), frames
        self.timeout_s = float(timeout_s) if timeout_s else None  # None: wait for ever
        self.drop_when_full = drop_when_full
        target, fmt, self.via = _target(self.spec, fmt)
        opts = {str(k): str(v) for k, v in (options or {}).items()}
        waits = (self.timeout_s, self.timeout_s) if self.timeout_s else None  # (open, each read)
        try:
            self.container = av.open(target, format=fmt, options=opts, timeout=waits)
        except av.error.ExitError:
            raise InputError(f"{self.spec}: nothing arrived within {self.timeout_s:g} s (--timeout)") from None
        except (av.error.FFmpegError, OSError, UnicodeDecodeError) as e:
            what = "standard input is not a video stream" if self.via == "stdin" else "cannot open the live source"
            raise InputError(f"{self.spec}: {what} ({_reason(e)})") from None
        if not self.container.streams.video:
            self.container.close()
            raise InputError(f"{self.spec}: holds no video stream")
        self.stream = self.container.streams.video[0]
        self.format = self.container.format.name
        rate = self.stream.average_rate  # None when the short probe did not measure it
        self.fps = float(rate) if rate else None
        self.queue: queue.Queue = queue.Queue(maxsize=max(1, int(queue_size)))
        self.received = 0  # frames decoded (the reader's count)
        self.dropped_queue_full = 0
        self.end: str | None = None  # why the stream ended, once it has
        self.error: BaseException | None = None  # a programming error of the reader, raised by take()
        self._stop = threading.Event()
        self._ended = False
        self._thread = threading.Thread(target=self._read, name="strasnet-live-reader", daemon=True)

    def describe(self) -> dict[str, Any]:
        return {"kind": "live", "url": self.spec, "via": self.via, "format": self.format, "fps": self.fps,
                "time": "the stream's timestamps from its first frame (arrival times where it has none)"}

    def start(self) -> None:
        self._thread.start()

    def _put(self, item) -> None:
        while not self._stop.is_set():
            try:
                self.queue.put(item, timeout=0.1)
                return
            except queue.Full:
                if self.drop_when_full and item is not _END:
                    try:
                        self.queue.get_nowait()
                        self.dropped_queue_full += 1
                    except queue.Empty:
                        pass

    def _read(self) -> None:
        first_pts = first_arrival = None
        try:
            for frame in self.container.decode(self.stream):
                arrival, arrival_unix = time.perf_counter(), time.time()
                if self._stop.is_set():
                    break
                if frame.pts is not None and frame.time_base is not None:
                    first_pts = frame.pts if first_pts is None else first_pts
                    t = float((frame.pts - first_pts) * frame.time_base)
                else:
                    first_arrival = arrival if first_arrival is None else first_arrival
                    t = arrival - first_arrival
                i = self.received
                rgb = frame.to_ndarray(format="rgb24")
                self.received += 1
                self._put(LiveFrame(Frame(i, t, f"live#{i}", rgb), arrival, arrival_unix))
                if self.frames_limit is not None and self.received >= self.frames_limit:
                    self.end = f"{self.frames_limit} frames read (--frames)"
                    break
            else:
                self.end = "end of stream"
        except av.error.ExitError:
            self.end = f"nothing arrived for {self.timeout_s:g} s (--timeout)"
        except (av.error.FFmpegError, OSError) as e:
            self.end = f"the stream stopped: {_reason(e)}"
        except BaseException as e:  # a bug: take() raises it in the main thread
            self.error, self.end = e, f"reader failed: {type(e).__name__}"
        finally:
            try:
                self.container.close()
            except Exception:
                pass
            self._put(_END)

    def _next(self, deadline: float | None, block: bool):
        """The next queued item, or None (nothing yet when not blocking, or the deadline passed)."""
        while True:
            if deadline is not None and time.perf_counter() >= deadline:
                return None
            try:
                return self.queue.get(timeout=0.1) if block else self.queue.get_nowait()
            except queue.Empty:
                if not block:
                    return None

    def take(self, size: int, max_latency_s: float | None = None,
             deadline: float | None = None) -> tuple[list[LiveFrame], int]:
        """(up to ``size`` frames: the first waited for, the others those already queued; frames
        dropped for being older than ``max_latency_s``). No frames: the stream ended or the
        ``deadline`` (a ``time.perf_counter()`` value) passed."""
        frames: list[LiveFrame] = []
        late = 0
        while len(frames) < size and not self._ended:
            item = self._next(deadline, block=not frames)
            if item is None:
                break
            if item is _END:
                self._ended = True
                if self.error is not None:
                    raise self.error
                break
            if max_latency_s is not None and time.perf_counter() - item.arrival > max_latency_s:
                late += 1
                continue
            frames.append(item)
        return frames, late

    def stop(self) -> None:
        """Stop reading (the frames still queued are let go); waits a little for the reader."""
        self._stop.set()
        self._drain()
        if self._thread.is_alive():
            self._thread.join(timeout=min(self.timeout_s or 2.0, 2.0) + 0.5)
        elif not self._thread.ident:
            self.container.close()
        self._drain()

    def _drain(self) -> None:
        while True:
            try:
                self.queue.get_nowait()
            except queue.Empty:
                return
