"""A test run's per_frame.csv (one row per frame and method, written by the evaluation task):
reading it, the values and means of a column, and which frames the qualitative panel shows."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from strasnet.errors import InputError
from strasnet.evaluation.metrics import IOU_PREFIX

TEXT_COLUMNS = ("method", "day")


def read_per_frame(path: str | Path) -> list[dict]:
    """Rows of a per_frame.csv; numeric cells as float, empty cells as None."""
    rows = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            parsed: dict = {}
            for key, value in row.items():
                if key in TEXT_COLUMNS:
                    parsed[key] = value
                elif key == "frame":
                    parsed[key] = int(value)
                else:
                    parsed[key] = float(value) if value not in ("", None) else None
            rows.append(parsed)
    if not rows:
        raise InputError(f"{path}: no rows")
    return rows


def methods_of(rows: list[dict]) -> list[str]:
    """The methods of ``rows``, in the order first seen."""
    return list(dict.fromkeys(r["method"] for r in rows))


def values(rows: list[dict], method: str, column: str) -> np.ndarray:
    """``column``'s values of ``method``'s rows that have one."""
    v = [r[column] for r in rows if r["method"] == method and r.get(column) is not None]
    return np.asarray(v, dtype=float)


def column_means(rows: list[dict], methods: list[str], column: str) -> dict[str, float]:
    """Mean of ``column`` per method over the frames that have it (what the boxes are labelled with)."""
    return {m: float(v.mean()) for m in methods if (v := values(rows, m, column)).size}


def pick_frames(rows: list[dict], n: int, method: str = "ours") -> list[int]:
    """``n`` test frames spread over the range of ``method``'s mean IoU (best to worst), or
    evenly over the frame ids when it has no IoU."""
    iou_cols = [c for c in rows[0] if c.startswith(IOU_PREFIX)]
    scored = []
    for r in rows:
        if r["method"] != method:
            continue
        v = [r[c] for c in iou_cols if r.get(c) is not None]
        if v:
            scored.append((float(np.mean(v)), r["frame"]))
    if scored:
        order = [f for _, f in sorted(scored, key=lambda s: (-s[0], s[1]))]
    else:
        order = sorted({r["frame"] for r in rows})
    if len(order) <= n:
        return order
    idx = np.unique(np.round(np.linspace(0, len(order) - 1, n)).astype(int))
    return [order[i] for i in idx]


def frame_notes(rows: list[dict], method: str = "ours") -> dict[int, str]:
    """Per frame id, ``method``'s IoU per instrument from per_frame.csv ("IoU left 0.41 right 0.62")."""
    notes = {}
    for r in rows:
        if r["method"] == method:
            parts = [f"{c.removeprefix(IOU_PREFIX)} {r[c]:.2f}" for c in r if c.startswith(IOU_PREFIX) and r[c] is not None]
            if parts:
                notes[r["frame"]] = "IoU " + " ".join(parts)
    return notes
