"""The delay search of ``strasnet import --find-offset`` over every session at once.

At most :data:`MAX_FRAMES` frames, spread evenly over the sessions (in proportion to their
frames, at least one each), are handed to :func:`strasnet.data.recording.offset.find_offset`
with one ``joints_at``. The sessions' clocks are laid end to end on one time axis: session k's
frame times are shifted by ``shift_k`` so that, widened by the largest candidate delay, no two
sessions' windows meet; ``joints_at(t)`` evaluates the log of the window ``t`` falls in at
``t - shift_k`` (NaN between windows). The chosen delay serves every session.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from strasnet.data.recording.sync import interpolate, iter_frames
from strasnet.robot.config import Robot

OFFSET_CURVE = "offset_search.csv"  # the score curve, in the dataset's folder
MAX_FRAMES = 200


def candidate_offsets(lo: float, hi: float, step: float) -> np.ndarray:
    """``lo, lo + step, ...`` up to ``hi`` (included when it is on the grid), rounded to 1e-9 s."""
    n = int(math.floor((hi - lo) / step + 1e-9)) + 1
    return np.round(lo + step * np.arange(n), 9)


def spread(counts: Sequence[int], budget: int = MAX_FRAMES) -> list[np.ndarray]:
    """Frame indices of each session: evenly spaced, at most ``budget`` in all (or one per session)."""
    total = sum(counts)
    out = []
    for c in counts:
        k = min(c, max(1, int(budget * c // total)))
        out.append(np.unique(np.round(np.linspace(0, c - 1, k)).astype(int)))
    return out


def laid_end_to_end(prepared, reach: float) -> tuple[list[float], list[tuple[float, float]]]:
    """The shift of each session and its window on the shared axis (see the module's text)."""
    shifts, windows, end = [], [], -math.inf
    for p in prepared:
        lo, hi = float(np.min(p.times)) - reach, float(np.max(p.times)) + reach
        shift = 0.0 if end == -math.inf else end + 1.0 - lo
        shifts.append(shift)
        windows.append((lo + shift, hi + shift))
        end = hi + shift
    return shifts, windows


def search_offset(prepared, robot: Robot, options, curve_path: Path) -> tuple[float, dict[str, Any]]:
    """Run the delay search; write its score curve to ``curve_path``; (offset, provenance)."""
    from strasnet.data.recording.offset import find_offset, write_offset_curve

    lo, hi = options.offset_range
    candidates = candidate_offsets(lo, hi, options.offset_step)
    reach = float(np.max(np.abs(candidates))) + 1.0
    shifts, windows = laid_end_to_end(prepared, reach)
    kinds, n = robot.joints.kinds, robot.n_joints

    def joints_at(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        out = np.full((len(t), n), np.nan)
        for p, shift, (a, b) in zip(prepared, shifts, windows):
            inside = (t >= a) & (t <= b)
            if inside.any():
                out[inside] = interpolate(p.log, t[inside] - shift, kinds, options.max_gap)[0]
        return out

    frames, times = [], []
    for p, shift, idx in zip(prepared, shifts, spread([p.source.count for p in prepared])):
        for i, rgb in iter_frames(p.source, {int(v) for v in idx}):
            frames.append(rgb)
            times.append(p.times[i] + shift)
    search = find_offset(frames, np.asarray(times), joints_at, robot, candidates)
    write_offset_curve(curve_path, search)
    return float(search.offset_s), {
        "range_s": [float(lo), float(hi)], "step_s": float(options.offset_step),
        "candidates": int(len(search.candidates)), "frames_used": int(search.frames_used),
        "best_score": float(np.nanmax(search.scores)), "curve": OFFSET_CURVE,
    }
