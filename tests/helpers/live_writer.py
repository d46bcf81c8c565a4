"""A live video source for tests: `python live_writer.py OUT --frames N [...]` writes N frames as an
MPEG-TS H.264 stream (x264 zerolatency, one packet flushed at a time) in real time at --fps, to
standard output (OUT ``-``) or a URL (``udp://127.0.0.1:PORT``), and logs each frame's send time.

- ``--log FILE``: one line ``index,time.time()`` per frame, written as the frame leaves;
- ``--hold K --until PATH``: after the first K frames, wait (30 s at most) until PATH exists
  (the reader's first row) before the rest, so that they are sent while the reader runs;
- ``--wait-udp PORT``: first wait (30 s at most) until a socket is bound to 127.0.0.1:PORT
  (/proc/net/udp), so that no datagram is sent before the reader listens.

Frame i is noise seeded by i (a different image each frame), its timestamp i / fps.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import av
import numpy as np


def udp_bound(port: int) -> bool:
    lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    return any(line.split()[1] == f"0100007F:{port:04X}" for line in lines)


def wait_for(check, seconds: float = 30.0) -> None:
    end = time.monotonic() + seconds
    while not check() and time.monotonic() < end:
        time.sleep(0.02)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--frames", type=int, required=True)
    ap.add_argument("--fps", type=int, default=25)
    ap.add_argument("--size", default="32x40")
    ap.add_argument("--log", type=Path)
    ap.add_argument("--hold", type=int, default=0)
    ap.add_argument("--until", type=Path)
    ap.add_argument("--wait-udp", type=int)
    a = ap.parse_args()
    h, w = (int(v) for v in a.size.split("x"))
    if a.wait_udp:
        wait_for(lambda: udp_bound(a.wait_udp))
    target = "pipe:1" if a.out == "-" else a.out
    container = av.open(target, "w", format="mpegts", options={"flush_packets": "1"})
    stream = container.add_stream("libx264", rate=a.fps)
    stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
    stream.options = {"preset": "ultrafast", "tune": "zerolatency"}
    log = open(a.log, "w") if a.log else None
    t0 = time.perf_counter()
    for i in range(a.frames):
        if a.hold and i == a.hold and a.until is not None:
            wait_for(a.until.exists)
            t0 = time.perf_counter() - i / a.fps
        while time.perf_counter() < t0 + i / a.fps:
            time.sleep(0.002)
        rgb = np.random.default_rng(i).integers(0, 256, (h, w, 3), dtype=np.uint8)
        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        frame.pts = i
        for packet in stream.encode(frame):
            container.mux(packet)
        if log:
            log.write(f"{i},{time.time():.6f}\n")
            log.flush()
    for packet in stream.encode():
        container.mux(packet)
    container.close()
    if log:
        log.close()


if __name__ == "__main__":
    main()
