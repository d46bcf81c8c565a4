"""Box plots of a test run's per_frame.csv (one box per method, the mean as a white diamond and
printed under the box, i.e. the table's number):

- ``errors.png``: per-joint absolute errors, a panel per joint (rows: instruments, columns: joint
  kinds); data with ground-truth k only;
- ``iou.png``: per-frame IoU of the re-projected masks, a panel per instrument.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from strasnet.evaluation.metrics import ERR_PREFIX, IOU_PREFIX
from strasnet.report.canvas import FIGSIZE, color, label, save
from strasnet.report.per_frame import methods_of, values
from strasnet.robot.config import JOINT_KIND_NAMES, JOINT_UNITS


def _boxes(ax, rows: list[dict], methods: list[str], column: str, digits: int) -> None:
    """One box per method of ``column``; the mean as a diamond and as text under the box."""
    data = [values(rows, m, column) for m in methods]
    keep = [i for i, d in enumerate(data) if d.size]
    if not keep:
        ax.text(0.5, 0.5, "no values", ha="center", va="center", transform=ax.transAxes)
        return
    pos = np.arange(1, len(keep) + 1)
    bp = ax.boxplot([data[i] for i in keep], positions=pos, widths=0.6, patch_artist=True,
                    showfliers=True, flierprops={"markersize": 3, "alpha": 0.5})
    for patch, i in zip(bp["boxes"], keep):
        patch.set_facecolor(color(methods[i], i))
        patch.set_alpha(0.75)
    for median in bp["medians"]:
        median.set_color("black")
    means = [float(data[i].mean()) for i in keep]
    ax.scatter(pos, means, marker="D", s=28, color="white", edgecolor="black", zorder=3)
    ax.set_xticks(pos, [f"{label(methods[i])}\nmean {m:.{digits}f}" for i, m in zip(keep, means)], fontsize=8)
    ax.grid(axis="y", alpha=0.3)


def error_boxplots(rows: list[dict], out: str | Path, title: str = "") -> Path | None:
    """errors.png: a panel per joint (rows: instruments, columns: kinds); None without k."""
    joints = [c.removeprefix(ERR_PREFIX) for c in rows[0] if c.startswith(ERR_PREFIX)]
    joints = [j for j in joints if any(r.get(f"{ERR_PREFIX}{j}") is not None for r in rows)]
    if not joints:
        return None
    first = f"{ERR_PREFIX}{joints[0]}"
    methods = [m for m in methods_of(rows) if any(r["method"] == m and r.get(first) is not None for r in rows)]
    instruments = list(dict.fromkeys(j.rsplit("_", 1)[0] for j in joints))
    kinds = list(dict.fromkeys(j.rsplit("_", 1)[1] for j in joints))
    fig = Figure(figsize=FIGSIZE["errors"], layout="constrained")
    axes = fig.subplots(len(instruments), len(kinds), squeeze=False)
    for a, inst in enumerate(instruments):
        for b, kind in enumerate(kinds):
            ax = axes[a][b]
            name = f"{inst}_{kind}"
            if name in joints:
                _boxes(ax, rows, methods, f"{ERR_PREFIX}{name}", 2)
            unit = JOINT_UNITS.get(kind, "")
            ax.set_title(f"{inst} {JOINT_KIND_NAMES.get(kind, kind)} ({kind})", fontsize=10)
            ax.set_ylabel(f"|error| [{unit}]" if unit else "|error|")
    fig.suptitle(title or "Absolute joint errors per test frame (diamond and value: mean = MAE)", fontsize=11)
    return save(fig, out)


def iou_boxplots(rows: list[dict], out: str | Path, title: str = "") -> Path | None:
    """iou.png: a panel per instrument, a box of per-frame IoU per method; None without IoU."""
    instruments = [c.removeprefix(IOU_PREFIX) for c in rows[0] if c.startswith(IOU_PREFIX)]
    instruments = [i for i in instruments if any(r.get(f"{IOU_PREFIX}{i}") is not None for r in rows)]
    if not instruments:
        return None
    methods = methods_of(rows)
    fig = Figure(figsize=FIGSIZE["iou"], layout="constrained")
    axes = fig.subplots(1, len(instruments), squeeze=False)[0]
    for ax, inst in zip(axes, instruments):
        _boxes(ax, rows, methods, f"{IOU_PREFIX}{inst}", 3)
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(inst, fontsize=10)
        ax.set_ylabel("IoU per frame")
    fig.suptitle(title or "IoU of the re-projected masks per test frame (diamond and value: mean)", fontsize=11)
    return save(fig, out)
