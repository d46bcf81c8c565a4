"""Figures of a multirun's summary dict (written by the pipeline): ``cv_iou.png`` (IoU per
held-out day and method, from cv.json) and ``sweep.png`` (the label-free criterion and the
ground-truth IoU of every run, from sweep.json)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from strasnet.report.canvas import FIGSIZE, color, label, save

CRITERION_COLOR, GT_COLOR = "#2f6fb5", "#d0542c"


def cv_figure(summary: dict, out: str | Path) -> Path:
    """cv_iou.png: IoU per held-out day and the mean, a bar per method, a panel per instrument."""
    days, mean = summary["days"], summary["mean"]
    methods = [m for m in mean if any("iou" in e for e in mean[m].values())]
    instruments = list(next(iter(mean.values())))
    fig = Figure(figsize=FIGSIZE["cv"], layout="constrained")
    axes = fig.subplots(1, len(instruments), squeeze=False)[0]
    groups = [*days, "mean"]
    width = 0.8 / max(1, len(methods))
    for ax, inst in zip(axes, instruments):
        for j, m in enumerate(methods):
            vals = [_value(summary["folds"][d]["methods"].get(m, {}).get(inst, {}).get("iou")) for d in days]
            vals.append(_value(mean[m].get(inst, {}).get("iou")))
            xs = np.arange(len(groups)) + (j - (len(methods) - 1) / 2) * width
            ax.bar(xs, vals, width=width, color=color(m, j), label=label(m))
            err = summary.get("std", {}).get(m, {}).get(inst, {}).get("iou")
            if err is not None:
                ax.errorbar(xs[-1], vals[-1], yerr=err, color="black", capsize=3, linewidth=1)
        ax.axvline(len(days) - 0.5, color="#707070", linewidth=0.8, linestyle=":")
        ax.set_xticks(np.arange(len(groups)), [f"day {d}" for d in days] + ["mean"])
        ax.set_ylim(0, 1)
        ax.set_ylabel("IoU")
        ax.set_title(inst, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=max(1, len(labels)), fontsize=9)
    fig.suptitle("Leave-one-day-out cross-validation: IoU on each held-out day (mean: bar +- std over days)",
                 fontsize=11)
    return save(fig, out)


def _value(v) -> float:
    """A number of a summary as a float to plot: nan where there is none (null in the JSON)."""
    return math.nan if v is None else float(v)


def _mean_gt_iou(run: dict) -> float:
    """A sweep run's mean validation ground-truth IoU over instruments (not that of k_s); nan without."""
    v = [val for k, val in (run.get("gt") or {}).items() if k.startswith("val/gt/iou_") and "iou_ks_" not in k]
    return float(np.mean(v)) if v else math.nan


def sweep_figure(summary: dict, out: str | Path) -> Path:
    """sweep.png: the label-free criterion of every run and, beside it, its mean val/gt IoU."""
    runs = summary["runs"]
    swept = summary["swept"]
    labels = [", ".join(f"{k.split('.')[-1]}={r['swept'][k]}" for k in swept) or r["job"] for r in runs]
    crit = [r["criterion"] if r["criterion"] is not None else math.nan for r in runs]
    fig = Figure(figsize=FIGSIZE["sweep"], layout="constrained")
    ax = fig.subplots()
    xs = np.arange(len(runs))
    ax.plot(xs, crit, "o-", color=CRITERION_COLOR, label="label-free criterion")
    monitor = summary["criterion"]["monitor"]
    ax.set_ylabel(f"{monitor if isinstance(monitor, str) else 'criterion'} ({summary['criterion']['mode']})",
                  color=CRITERION_COLOR)
    best = (summary.get("best") or {}).get("job")
    for x, r in zip(xs, runs):
        if r["job"] == best:
            ax.plot([x], [crit[x]], marker="*", markersize=16, color=CRITERION_COLOR, linestyle="none")
    ious = [_mean_gt_iou(r) for r in runs]
    if not all(math.isnan(v) for v in ious):
        ax2 = ax.twinx()
        ax2.plot(xs, ious, "s--", color=GT_COLOR, label="mean val/gt IoU (not used to choose)")
        ax2.set_ylabel("mean val/gt IoU", color=GT_COLOR)
    ax.set_xticks(xs, labels, rotation=20 if len(runs) > 4 else 0, fontsize=8)
    ax.set_xlim(-0.5, len(runs) - 0.5)
    ax.grid(alpha=0.3)
    handles = [h for a in fig.axes for h in a.get_legend_handles_labels()[0]]
    fig.legend(handles=handles, loc="outside lower center", ncol=2, fontsize=8)
    fig.suptitle("Sweep: the label-free criterion (star: chosen) and the ground truth beside it", fontsize=11)
    return save(fig, out)
