"""The overlay of `strasnet predict --overlay OUT`: every frame at its own size with the predicted
instruments (silhouette, outline, centre line) and, when known, those of the measured k_s in
another colour; OUT is a video (``.mp4`` / ``.avi`` / ``.mov`` / ``.mkv``: H.264 through PyAV,
checked to decode after writing) or a folder of PNGs. Either appears whole when the run ends and
not at all when it fails.

Drawing (:meth:`OverlayOutput.draw`) and writing (:meth:`OverlayOutput.write`) are separate calls,
so that they can run in threads of their own (``predict_pipeline``). A drawing's geometry (masks,
contours, centre lines: :func:`~strasnet.render.overlay.instrument_drawing`) depends on the joints
and the camera only and is kept for the last :data:`GEOMETRY_CACHE` joint vectors, so joints that
repeat (a k_s that holds still, an input of repeated frames) are not rasterised again; the
frame itself is copied once and drawn on in place. The pixels are those of
``draw_instruments`` + ``draw_legend`` (tests/test_overlay_frames.py)."""

from __future__ import annotations

import shutil
from collections import OrderedDict
from pathlib import Path

import cv2
import numpy as np
from omegaconf import DictConfig

from strasnet.data.video import CONTAINERS, VideoWriter, check_video
from strasnet.errors import UserError
from strasnet.inference.sources import VIDEO_SUFFIXES
from strasnet.paths import temporary_sibling
from strasnet.render.overlay import InstrumentDrawing, default_thickness, draw_legend, instrument_drawing, paint_instruments
from strasnet.robot.config import Robot

GEOMETRY_CACHE = 8  # joint vectors whose drawing geometry is kept
PRESET = "veryfast"  # x264's preset of a video overlay (conf/predict.yaml overlay.preset)


class OverlayOutput:
    """Frames in, an overlay video or PNG folder out (``draw`` then ``write`` each frame, in order;
    then ``close`` or ``abort``)."""

    def __init__(self, target: str | Path, robot: Robot, cfg: DictConfig, fps: float):
        self.target = Path(target)
        self.robot, self.cfg, self.fps = robot, cfg, float(fps)
        self.video = self.target.suffix.lower() in VIDEO_SUFFIXES
        if self.video and self.target.suffix.lower() not in CONTAINERS:
            raise UserError(f"--overlay {self.target}: videos are written as {', '.join(CONTAINERS)}")
        self.writer: VideoWriter | None = None
        self.size: tuple[int, int] | None = None
        self.count = 0  # frames written
        self.drawn = 0
        self.camera = None
        self.thickness = 1
        self._drawings: OrderedDict[bytes, InstrumentDrawing] = OrderedDict()
        self.tmp_dir = None if self.video else temporary_sibling(self.target)
        if not self.video and self.target.exists() and (not self.target.is_dir() or any(self.target.iterdir())):
            raise UserError(f"--overlay {self.target}: exists and is not an empty folder (a video needs "
                            f"a suffix among {', '.join(VIDEO_SUFFIXES)})")

    def _open(self, shape: tuple[int, int]) -> None:
        self.size = shape
        self.camera = self.robot.camera.resized(*shape)
        self.thickness = default_thickness(*shape)

    def _geometry(self, k: np.ndarray) -> InstrumentDrawing:
        key = np.asarray(k, dtype=np.float64).tobytes()
        drawing = self._drawings.get(key)
        if drawing is None:
            drawing = instrument_drawing(k, self.robot, self.camera, bool(self.cfg.distortion))
            self._drawings[key] = drawing
            if len(self._drawings) > GEOMETRY_CACHE:
                self._drawings.popitem(last=False)
        else:
            self._drawings.move_to_end(key)
        return drawing

    def draw(self, rgb: np.ndarray, k: np.ndarray, ks: np.ndarray | None) -> np.ndarray:
        """The overlay frame of ``rgb`` (H, W, 3) uint8: k_s (when given) at half the opacity, k,
        the legend. Every frame must have the first one's size."""
        shape = tuple(rgb.shape[:2])
        if self.size is None:
            self._open(shape)
        elif shape != self.size:
            raise UserError(f"--overlay {self.target}: frame {self.drawn} is {shape[0]} x {shape[1]}, the first "
                            f"was {self.size[0]} x {self.size[1]} (one overlay holds one frame size)")
        self.drawn += 1
        c = self.cfg
        img = np.array(rgb, dtype=np.uint8, copy=True)
        if ks is not None:
            paint_instruments(img, self._geometry(ks), tuple(c.ks_color), float(c.alpha) / 2, self.thickness)
        paint_instruments(img, self._geometry(k), tuple(c.predicted_color), float(c.alpha), self.thickness)
        labels = [("predicted", tuple(c.predicted_color))] + ([("measured k_s", tuple(c.ks_color))] if ks is not None else [])
        return draw_legend(img, labels, inplace=True)

    def write(self, img: np.ndarray) -> None:
        """Append a drawn frame to the video (opened with the first) or the PNG folder."""
        if self.video:
            if self.writer is None:
                self.writer = VideoWriter(self.target, self.fps, size=img.shape[:2], preset=self.cfg.get("preset", PRESET))
                self.writer.__enter__()
            self.writer.write(img)
        else:
            if self.count == 0:
                self.tmp_dir.mkdir(parents=True)
            cv2.imwrite(str(self.tmp_dir / f"{self.count:06d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        self.count += 1

    def close(self) -> Path | None:
        """Finish the output (flush and check the video, or move the PNG folder into place)."""
        if self.count == 0:
            return None
        if self.video:
            self.writer.__exit__(None, None, None)
            check_video(self.target, self.count, self.size)
        else:
            if self.target.exists():
                self.target.rmdir()
            self.tmp_dir.rename(self.target)
        return self.target

    def abort(self) -> None:
        if self.writer is not None:
            try:
                self.writer.__exit__(RuntimeError, RuntimeError("aborted"), None)
            except Exception:
                pass
        if self.tmp_dir is not None and self.tmp_dir.exists():
            shutil.rmtree(self.tmp_dir, ignore_errors=True)
