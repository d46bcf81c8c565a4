"""The overlay of `strasnet predict --overlay OUT`: every frame at its own size with the predicted
instruments (silhouette, outline, centre line) and, when known, those of the measured k_s in
another colour; OUT is a video (``.mp4`` / ``.avi`` / ``.mov`` / ``.mkv``: H.264 through PyAV,
checked to decode after writing) or a folder of PNGs. Either appears whole when the run ends and
not at all when it fails."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
from omegaconf import DictConfig

from strasnet.data.video import CONTAINERS, VideoWriter, check_video
from strasnet.errors import UserError
from strasnet.inference.sources import VIDEO_SUFFIXES
from strasnet.paths import temporary_sibling
from strasnet.render.overlay import draw_instruments, draw_legend
from strasnet.robot.config import Robot


class OverlayOutput:
    """Frames in, an overlay video or PNG folder out (``add`` each frame, then ``close`` or ``abort``)."""

    def __init__(self, target: str | Path, robot: Robot, cfg: DictConfig, fps: float):
        self.target = Path(target)
        self.robot, self.cfg, self.fps = robot, cfg, float(fps)
        self.video = self.target.suffix.lower() in VIDEO_SUFFIXES
        if self.video and self.target.suffix.lower() not in CONTAINERS:
            raise UserError(f"--overlay {self.target}: videos are written as {', '.join(CONTAINERS)}")
        self.writer: VideoWriter | None = None
        self.size: tuple[int, int] | None = None
        self.count = 0
        self.camera = None
        self.tmp_dir = None if self.video else temporary_sibling(self.target)
        if not self.video and self.target.exists() and (not self.target.is_dir() or any(self.target.iterdir())):
            raise UserError(f"--overlay {self.target}: exists and is not an empty folder (a video needs "
                            f"a suffix among {', '.join(VIDEO_SUFFIXES)})")

    def _open(self, shape: tuple[int, int]) -> None:
        self.size = shape
        self.camera = self.robot.camera.resized(*shape)
        if self.video:
            self.writer = VideoWriter(self.target, self.fps, size=shape)
            self.writer.__enter__()
        else:
            self.tmp_dir.mkdir(parents=True)

    def draw(self, rgb: np.ndarray, k: np.ndarray, ks: np.ndarray | None) -> np.ndarray:
        c = self.cfg
        img = rgb.copy()
        if ks is not None:
            img = draw_instruments(img, ks, self.robot, self.camera, color=tuple(c.ks_color), alpha=float(c.alpha) / 2,
                                   distortion=bool(c.distortion))
        img = draw_instruments(img, k, self.robot, self.camera, color=tuple(c.predicted_color), alpha=float(c.alpha),
                               distortion=bool(c.distortion))
        labels = [("predicted", tuple(c.predicted_color))] + ([("measured k_s", tuple(c.ks_color))] if ks is not None else [])
        return draw_legend(img, labels)

    def add(self, rgb: np.ndarray, k: np.ndarray, ks: np.ndarray | None, clock) -> None:
        shape = tuple(rgb.shape[:2])
        if self.size is None:
            self._open(shape)
        elif shape != self.size:
            raise UserError(f"--overlay {self.target}: frame {self.count} is {shape[0]} x {shape[1]}, the first "
                            f"was {self.size[0]} x {self.size[1]} (one overlay holds one frame size)")
        with clock.part("drawing"):
            img = self.draw(rgb, k, ks)
        with clock.part("encoding"):
            if self.video:
                self.writer.write(img)
            else:
                cv2.imwrite(str(self.tmp_dir / f"{self.count:06d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        self.count += 1

    def close(self) -> Path | None:
        if self.size is None:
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
