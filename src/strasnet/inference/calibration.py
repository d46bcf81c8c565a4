"""``strasnet check-calibration``: do a robot YAML and recorded joints put the instruments where a
user's frames show them? Before any training.

For every frame of a folder (sorted file names; frame i is the i-th) that has a row in the k_s
table (``data/ks_table.py``), the instruments are projected from the recorded joints with the
robot's camera resized to the frame (``render/overlay.py``). Printed, and written to
``calibration.json``: the outside fraction (``calibration_metrics.outside_fraction``) and, where
masks are given, the edge offset [px], IoU and edge shift against them. Masks: in the masks
folder, ``<stem>_<instrument>.png`` per instrument (as a dataset's ``masks/``), else
``<stem>.png`` with all instruments in one mask; any non-zero pixel is instrument. With an
output folder, ``overlays/<stem>.png`` shows the projected instruments and the masks' edges.

Warnings (``calibration_report.judge``; the CLI exits 3 with them): a mean edge offset above
``max_offset_px``, more than 10 % of (frame, instrument) pairs shown by only one of mask and
projection, a systematic edge shift (above 1 % of the image diagonal and three standard errors
over at least 3 frames), or instruments mostly projected outside the image. The offset includes the error of the
recorded joints themselves: :attr:`CalibrationReport.noise_offset` is what the robot's
``joints.noise_sigma`` alone gives on these frames (the projection of k_s against that of k_s
plus the noise), and the default ``max_offset_px`` is 1.5 times that, at least 1 % of the
image diagonal.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from strasnet.data.ks_table import KsTable
from strasnet.errors import InputError
from strasnet.inference.calibration_report import CalibrationReport, FrameCheck, default_max_offset, judge
from strasnet.inference.calibration_metrics import edge_offset, edge_shift, iou, outside_fraction, unmatched
from strasnet.inference.sources import list_images
from strasnet.paths import write_atomically
from strasnet.render.distortion import undistortion_grid
from strasnet.render.overlay import MASK_COLOR, MEASURED_COLOR, draw_instruments, draw_legend, instrument_masks
from strasnet.result_files import write_json
from strasnet.robot.config import Camera, Robot

NOISE_DRAWS = 2  # perturbations per frame for the noise baseline


def read_rgb(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f"{path}: cannot be read as an image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_masks(masks_dir: Path | None, stem: str, robot: Robot, size: tuple[int, int]) -> np.ndarray | None:
    """(I, H, W) per-instrument masks or (1, H, W) one mask of all, or None when there are none."""
    if masks_dir is None:
        return None
    per = [masks_dir / f"{stem}_{name}.png" for name in robot.instrument_names]
    files = per if all(p.is_file() for p in per) else [masks_dir / f"{stem}.png"]
    if not files[0].is_file():
        return None
    masks = []
    for p in files:
        m = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if m is None:
            raise InputError(f"{p}: cannot be read as a mask image")
        if m.shape != size:
            raise InputError(f"{p}: mask is {m.shape[0]} x {m.shape[1]}, its frame {size[0]} x {size[1]}")
        masks.append(m > 0)
    return np.stack(masks)


def _noise_offset(k, robot, camera, distortion, valid, rng) -> float:
    """Mean edge offset between the projection of k and of k + N(0, noise_sigma)."""
    sigma = np.asarray(robot.joints.noise_sigma, dtype=np.float64)
    if not (sigma > 0).any():
        return math.nan
    base = instrument_masks(k, robot, camera, distortion)
    vals = []
    for _ in range(NOISE_DRAWS):
        moved = instrument_masks(k + rng.standard_normal(k.shape) * sigma, robot, camera, distortion)
        vals += [edge_offset(a, b, valid) for a, b in zip(base, moved)]
    vals = [v for v in vals if math.isfinite(v)]
    return float(np.mean(vals)) if vals else math.nan


def check_frame(index: int, path: Path, image: np.ndarray, k: np.ndarray, robot: Robot, camera: Camera,
                masks: np.ndarray | None, distortion: bool, rng=None) -> FrameCheck:
    """The numbers of one frame; ``rng`` draws the k_s noise of the noise baseline (None: none)."""
    h, w = image.shape[:2]
    check = FrameCheck(index, path.name, (h, w), outside_fraction(k, robot, camera, distortion))
    if masks is None:
        return check
    valid = undistortion_grid(camera)[2] if distortion else None
    projected = instrument_masks(k, robot, camera, distortion)
    if len(masks) == 1:
        projected = projected.any(0, keepdims=True)
    check.offset = np.array([edge_offset(p, m, valid) for p, m in zip(projected, masks)])
    check.iou = np.array([iou(p, m) for p, m in zip(projected, masks)])
    check.shift = np.stack([edge_shift(p, m, valid) for p, m in zip(projected, masks)])
    check.unmatched = np.array([unmatched(p, m, valid) for p, m in zip(projected, masks)])
    if rng is not None:
        check.noise_offset = _noise_offset(k, robot, camera, distortion, valid, rng)
    return check


def overlay(image, k, robot, camera, masks, distortion) -> np.ndarray:
    """The frame with the instruments projected from k_s and, when given, the masks' edges."""
    out = draw_instruments(image, k, robot, camera, color=MEASURED_COLOR, alpha=0.3, distortion=distortion)
    entries = [("projected from k_s", MEASURED_COLOR)]
    if masks is not None:
        th = max(1, round(min(image.shape[:2]) / 285))
        for m in masks:
            contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            cv2.drawContours(out, contours, -1, MASK_COLOR, th, lineType=cv2.LINE_AA)
        entries.append(("mask", MASK_COLOR))
    return draw_legend(out, entries)


def _write_png(path: Path, rgb: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    write_atomically(path, lambda tmp: tmp.write_bytes(buf.tobytes()))


def check_calibration(robot: Robot, frames_dir, table: KsTable, masks_dir=None, out_dir=None,
                      distortion: bool = False, max_offset_px: float | None = None, limit: int | None = None,
                      noisy: bool = True, seed: int = 0, progress=None) -> CalibrationReport:
    """Check ``robot`` against the frames of ``frames_dir`` and their recorded joints ``table``.

    distortion: project through the camera's lens model (frames as the lens took them); off for
                frames already undistorted, and for strasnet's own semi-synthetic data
    noisy:      the joints are measured k_s with the robot's ``noise_sigma`` (the noise baseline
                and threshold above); False for exact joints (a dataset's ground truth k)
    limit:      only the first ``limit`` frames of the folder
    progress:   an optional callable(done, total) after each frame
    """
    files = list_images(frames_dir)[: limit if limit else None]
    masks_dir = Path(masks_dir) if masks_dir is not None else None
    if masks_dir is not None and not masks_dir.is_dir():
        raise InputError(f"{masks_dir}: no such folder of masks")
    rng = np.random.default_rng(seed) if noisy else None
    checks, skipped, diag = [], [], None
    for index, path in enumerate(files):
        k = table.lookup(index, path.name)
        if k is None:
            skipped.append(path.name)
            continue
        image = read_rgb(path)
        h, w = image.shape[:2]
        diag = diag or math.hypot(h, w)
        camera = robot.camera.resized(h, w)
        masks = read_masks(masks_dir, path.stem, robot, (h, w))
        checks.append(check_frame(index, path, image, k, robot, camera, masks, distortion, rng))
        if out_dir is not None:
            _write_png(Path(out_dir) / "overlays" / f"{path.stem}.png", overlay(image, k, robot, camera, masks, distortion))
        if progress is not None:
            progress(index + 1, len(files))
    if not checks:
        raise InputError(f"{table.path}: no row for any of the {len(files)} frame(s) of {frames_dir} "
                         "(rows match by 'image' file name, else by 'frame' index from 0 in sorted file-name order)")
    if masks_dir is not None and not any(c.offset is not None for c in checks):
        raise InputError(f"{masks_dir}: no mask for any frame (expected <stem>_<instrument>.png or <stem>.png)")
    report = CalibrationReport(robot, checks, skipped, math.nan)
    report.max_offset_px = float(max_offset_px) if max_offset_px is not None else default_max_offset(report, diag)
    report.warnings = judge(report)
    if out_dir is not None:
        write_json(Path(out_dir) / "calibration.json", report.to_json())
    return report
