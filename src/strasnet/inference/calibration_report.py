"""The report of ``strasnet check-calibration``: its numbers per frame and overall, the warnings
they call for, and the lines it prints (the loop over frames is ``calibration.py``)."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from strasnet.data.ks_table import KsTable
from strasnet.robot.config import Robot

OUTSIDE_WARN = 0.25  # mean outside fraction of an instrument above which check-calibration warns
UNMATCHED_WARN = 0.1  # share of (frame, instrument) pairs shown by only one of projection and mask


@dataclass
class FrameCheck:
    """One frame: ``outside`` (I,); with masks ``offset``, ``iou``, ``unmatched`` (I,) and
    ``shift`` (I, 2) [px]; for a union mask these hold one value for all instruments together."""

    index: int
    name: str
    size: tuple[int, int]
    outside: np.ndarray
    offset: np.ndarray | None = None
    iou: np.ndarray | None = None
    shift: np.ndarray | None = None
    unmatched: np.ndarray | None = None
    noise_offset: float = math.nan


@dataclass
class CalibrationReport:
    robot: Robot
    frames: list[FrameCheck]
    skipped: list[str]
    max_offset_px: float
    warnings: list[str] = field(default_factory=list)

    def _stack(self, name: str) -> np.ndarray:
        rows = [getattr(f, name) for f in self.frames if getattr(f, name) is not None]
        return np.array(rows, dtype=np.float64) if rows else np.zeros((0, 0))

    @property
    def outside(self) -> np.ndarray:
        """(I,) mean outside fraction per instrument over the frames where it is out of its channel."""
        return _nanmean(self._stack("outside"))

    @property
    def offset(self) -> float:
        """Mean edge offset [px] over frames with masks (each frame: mean over its instruments)."""
        per_frame = [np.nanmean(f.offset) for f in self.frames if f.offset is not None and np.isfinite(f.offset).any()]
        return float(np.mean(per_frame)) if per_frame else math.nan

    @property
    def noise_offset(self) -> float:
        """Mean over frames of the edge offset the robot's k_s noise alone gives (nan: not asked);
        the same statistic as :attr:`offset`, so the two compare."""
        vals = [f.noise_offset for f in self.frames if math.isfinite(f.noise_offset)]
        return float(np.mean(vals)) if vals else math.nan

    def summary(self) -> dict:
        names = list(self.robot.instrument_names)
        masked = [f for f in self.frames if f.offset is not None]
        out = {"frames": len(self.frames), "skipped": len(self.skipped), "frames_with_masks": len(masked),
               "outside_fraction": dict(zip(names, _floats(self.outside))), "max_offset_px": self.max_offset_px,
               "warnings": list(self.warnings)}
        if masked:
            shift = self._stack("shift")
            out.update(edge_offset_px=_float(self.offset), unmatched=int(self._stack("unmatched").sum()), noise_offset_px=_float(self.noise_offset),
                       iou=_float(np.nanmean(self._stack("iou"))) if self._stack("iou").size else None,
                       shift_px=[_floats(s) for s in _nanmean(shift)] if shift.size else None)
        return out

    def to_json(self) -> dict:
        frames = [{"frame": f.index, "image": f.name, "outside_fraction": _floats(f.outside),
                   **({"edge_offset_px": _floats(f.offset), "iou": _floats(f.iou),
                       "shift_px": [_floats(s) for s in f.shift], "unmatched": f.unmatched.tolist(),
                       "noise_offset_px": _float(f.noise_offset)}
                      if f.offset is not None else {})} for f in self.frames]
        return {"robot": self.robot.name, "instruments": list(self.robot.instrument_names),
                "summary": self.summary(), "frames": frames, "skipped": self.skipped}


def _nanmean(a: np.ndarray) -> np.ndarray:
    if not a.size:
        return a
    with warnings.catch_warnings():  # an all-nan column (an instrument never out) stays nan
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(a, axis=0)


def _float(v) -> float | None:
    return None if v is None or not math.isfinite(float(v)) else round(float(v), 4)


def _floats(a) -> list:
    return [_float(v) for v in np.asarray(a, dtype=np.float64).ravel()]


def default_max_offset(report: CalibrationReport, diagonal: float) -> float:
    """Recorded k_s: 1 % of the image diagonal, or 1.5 times what the robot's k_s noise alone
    gives if more. Exact joints (``noisy=False``): 0.5 % of the diagonal, at least 1 px."""
    noise = report.noise_offset
    if not math.isfinite(noise):
        return max(1.0, 0.005 * diagonal)
    return max(0.01 * diagonal, 1.5 * noise)


def judge(report: CalibrationReport) -> list[str]:
    """The warnings the numbers call for (empty when the calibration looks right)."""
    warn, names = [], report.robot.instrument_names
    hint = "check the camera (fx, fy, cx, cy at camera.width x height), the exits and the joints' signs"
    for name, frac in zip(names, report.outside):
        if math.isfinite(frac) and frac > OUTSIDE_WARN:
            warn.append(f"instrument '{name}': {100 * frac:.0f} % of its centre line projects outside the image "
                        f"after coming into view (> {100 * OUTSIDE_WARN:.0f} %): {hint}")
    if math.isfinite(report.offset) and report.offset > report.max_offset_px:
        noise = report.noise_offset
        extra = f"; the robot's k_s noise alone gives about {noise:.1f} px" if math.isfinite(noise) else ""
        warn.append(f"mean edge offset {report.offset:.1f} px > {report.max_offset_px:.1f} px{extra}: {hint}")
    pairs = report._stack("unmatched")
    if pairs.size and pairs.mean() > UNMATCHED_WARN:
        warn.append(f"{int(pairs.sum())} of {pairs.size} (frame, instrument) pairs show an instrument in the mask "
                    f"and not in the projection, or the reverse: {hint}")
    shifts = report._stack("shift")
    if shifts.size and len(shifts) >= 3:
        diag = math.hypot(*report.frames[0].size)
        for j in range(shifts.shape[1]):
            s = shifts[:, j][np.isfinite(shifts[:, j]).all(-1)]
            if len(s) < 3:
                continue
            mean, se = s.mean(0), s.std(0, ddof=1) / math.sqrt(len(s))
            if np.hypot(*mean) > 0.01 * diag and (np.abs(mean) > 3 * se).any():
                who = f"instrument '{names[j]}'" if shifts.shape[1] > 1 else "the instruments"
                warn.append(f"{who}: the masks' edges sit systematically ({mean[0]:+.1f}, {mean[1]:+.1f}) px (du, dv) "
                            "from the projected ones: check cx / cy and the exit translations")
    return warn


def describe(report: CalibrationReport, frames_dir, table: KsTable, out_dir=None) -> list[str]:
    """The lines ``strasnet check-calibration`` prints, warnings last."""
    names, first = report.robot.instrument_names, report.frames[0]
    h, w = first.size
    cam = report.robot.camera
    resized = "" if (cam.height, cam.width) == (h, w) else f"; camera resized from {cam.width} x {cam.height}"
    lines = [f"robot '{report.robot.name}': {len(report.frames)} frame(s) of {frames_dir} ({w} x {h}{resized}), "
             f"{len(report.skipped)} without a row in {table.path.name}"]
    outside = ", ".join(f"{n} {100 * v:.1f} %" if math.isfinite(v) else f"{n} -" for n, v in zip(names, report.outside))
    lines.append(f"outside the image (of the centre line, after coming into view): {outside}")
    masked = [f for f in report.frames if f.offset is not None]
    if masked:
        s = report.summary()
        noise = f"; the k_s noise alone: {report.noise_offset:.2f} px" if math.isfinite(report.noise_offset) else ""
        lines.append(f"edge offset against the masks ({len(masked)} frame(s)): {report.offset:.2f} px mean "
                     f"(warning above {report.max_offset_px:.2f} px), IoU {s['iou']}{noise}; "
                     f"{s['unmatched']} instrument(s) in only one of mask and projection")
        who = names if len(s["shift_px"]) == len(names) else ["all"]
        shifts = ", ".join(f"{n} ({(v[0] or 0):+.2f}, {(v[1] or 0):+.2f})" for n, v in zip(who, s["shift_px"]))
        lines.append(f"mean shift of the masks' edges from the projection (du, dv) px: {shifts}")
    if out_dir is not None:
        lines.append(f"overlays: {Path(out_dir) / 'overlays'}/*.png, numbers: {Path(out_dir) / 'calibration.json'}")
    lines += [f"warning: {w}" for w in report.warnings] or ["the projection agrees with the frames"]
    return lines
