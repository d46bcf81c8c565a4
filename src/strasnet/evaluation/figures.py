"""Figures next to results (`strasnet report DIR`), drawn with matplotlib's Agg canvas.

From a test run's per_frame.csv (one row per frame and method):
- ``errors.png``: per-joint absolute errors, one box per method, one panel per joint (data with
  ground-truth k only); the mean (the table's MAE) is a white diamond and printed below.
- ``iou.png``: per-frame IoU of the re-projected masks, one box per method, a panel per
  instrument; the mean (the table's IoU) as above.
From a trained bottleneck checkpoint and its test frames:
- ``qualitative.png``: like the paper's Fig. 5, one row per frame: the image with the
  silhouettes of k_s, of the prediction and (where known) of the ground truth as contours, the
  reconstruction x_hat = phi(rho(psi(x)), x_b), and the backgroundized image x_b = beta(x, k_s).
From multirun summaries: ``cv_iou.png`` (IoU per day and method) and ``sweep.png`` (the
label-free criterion and the ground-truth IoU of every run).

Sizes are fixed (``FIGSIZE`` x ``DPI``) so that reports line up; no pyplot state is used.
"""

from __future__ import annotations

import csv
import json
import logging
import math
from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from strasnet.evaluation.tables import LABELS

log = logging.getLogger("strasnet")

DPI = 100
FIGSIZE = {"errors": (12.0, 7.0), "iou": (10.0, 4.5), "cv": (12.0, 4.5), "sweep": (9.0, 4.5)}
COLORS = {"raw_ks": "#8c8c8c", "bsup_ks": "#e08a2c", "bsup_soft_ks": "#c9b12b", "ours": "#2f6fb5"}
PANEL_IN = 3.2
UNITS = {"t": "mm", "r": "deg", "b": "mm"}
JOINT_NAMES = {"t": "translation", "r": "rotation", "b": "bending"}
# Contours of the qualitative panel: source -> (colour, line style).
CONTOURS = {"k_s": ("#ffd21f", "--"), "predicted": ("#19e3ff", "-"), "ground truth": ("#ffffff", ":")}


def figure_px(kind: str) -> tuple[int, int]:
    """(width, height) in pixels of the figures of fixed size."""
    w, h = FIGSIZE[kind]
    return round(w * DPI), round(h * DPI)


def qualitative_size(n_frames: int, image_size: Sequence[int]) -> tuple[float, float]:
    """Figure size in inches of qualitative.png: three panels of 3.2 in a row, one row a frame."""
    h, w = int(image_size[0]), int(image_size[1])
    return 3 * PANEL_IN, n_frames * PANEL_IN * h / w + 0.9


def qualitative_px(n_frames: int, image_size: Sequence[int]) -> tuple[int, int]:
    """(width, height) in pixels of qualitative.png."""
    w, h = qualitative_size(n_frames, image_size)
    return round(w * DPI), round(h * DPI)


def _color(method: str, i: int) -> str:
    return COLORS.get(method, f"C{i % 10}")


def _label(method: str) -> str:
    return LABELS.get(method, method)


def _save(fig: Figure, out: Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI)
    return out


# --------------------------------------------------------------------------- per_frame.csv


def read_per_frame(path: str | Path) -> list[dict]:
    """Rows of a per_frame.csv; numeric cells as float, empty cells as None."""
    rows = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            parsed: dict = {}
            for key, value in row.items():
                if key in ("method", "day"):
                    parsed[key] = value
                elif key == "frame":
                    parsed[key] = int(value)
                else:
                    parsed[key] = float(value) if value not in ("", None) else None
            rows.append(parsed)
    if not rows:
        raise ValueError(f"{path}: no rows")
    return rows


def _methods(rows: list[dict]) -> list[str]:
    seen: list[str] = []
    for r in rows:
        if r["method"] not in seen:
            seen.append(r["method"])
    return seen


def _values(rows: list[dict], method: str, column: str) -> np.ndarray:
    v = [r[column] for r in rows if r["method"] == method and r.get(column) is not None]
    return np.asarray(v, dtype=float)


def column_means(rows: list[dict], methods: list[str], column: str) -> dict[str, float]:
    """Mean of ``column`` per method over the frames that have it (what the boxes are labelled with)."""
    return {m: float(v.mean()) for m in methods if (v := _values(rows, m, column)).size}


def _boxes(ax, rows: list[dict], methods: list[str], column: str, digits: int) -> None:
    """One box per method of ``column``; the mean as a diamond and as text under the box."""
    data = [_values(rows, m, column) for m in methods]
    keep = [i for i, d in enumerate(data) if d.size]
    if not keep:
        ax.text(0.5, 0.5, "no values", ha="center", va="center", transform=ax.transAxes)
        return
    pos = np.arange(1, len(keep) + 1)
    bp = ax.boxplot([data[i] for i in keep], positions=pos, widths=0.6, patch_artist=True,
                    showfliers=True, flierprops={"markersize": 3, "alpha": 0.5})
    for patch, i in zip(bp["boxes"], keep):
        patch.set_facecolor(_color(methods[i], i))
        patch.set_alpha(0.75)
    for median in bp["medians"]:
        median.set_color("black")
    means = [float(data[i].mean()) for i in keep]
    ax.scatter(pos, means, marker="D", s=28, color="white", edgecolor="black", zorder=3)
    ax.set_xticks(pos, [f"{_label(methods[i])}\nmean {m:.{digits}f}" for i, m in zip(keep, means)], fontsize=8)
    ax.grid(axis="y", alpha=0.3)


def error_boxplots(rows: list[dict], out: str | Path, title: str = "") -> Path | None:
    """errors.png: a panel per joint (rows: instruments, columns: t, r, b); None without k."""
    joints = [c.removeprefix("abs_err_") for c in rows[0] if c.startswith("abs_err_")]
    joints = [j for j in joints if any(r.get(f"abs_err_{j}") is not None for r in rows)]
    if not joints:
        return None
    methods = [m for m in _methods(rows) if any(r["method"] == m and r.get(f"abs_err_{joints[0]}") is not None for r in rows)]
    instruments = list(dict.fromkeys(j.rsplit("_", 1)[0] for j in joints))
    kinds = list(dict.fromkeys(j.rsplit("_", 1)[1] for j in joints))
    fig = Figure(figsize=FIGSIZE["errors"], layout="constrained")
    axes = fig.subplots(len(instruments), len(kinds), squeeze=False)
    for a, inst in enumerate(instruments):
        for b, kind in enumerate(kinds):
            ax = axes[a][b]
            name = f"{inst}_{kind}"
            if name in joints:
                _boxes(ax, rows, methods, f"abs_err_{name}", 2)
            unit = UNITS.get(kind, "")
            ax.set_title(f"{inst} {JOINT_NAMES.get(kind, kind)} ({kind})", fontsize=10)
            ax.set_ylabel(f"|error| [{unit}]" if unit else "|error|")
    fig.suptitle(title or "Absolute joint errors per test frame (diamond and value: mean = MAE)", fontsize=11)
    return _save(fig, Path(out))


def iou_boxplots(rows: list[dict], out: str | Path, title: str = "") -> Path | None:
    """iou.png: a panel per instrument, a box of per-frame IoU per method; None without IoU."""
    instruments = [c.removeprefix("iou_") for c in rows[0] if c.startswith("iou_")]
    instruments = [i for i in instruments if any(r.get(f"iou_{i}") is not None for r in rows)]
    if not instruments:
        return None
    methods = _methods(rows)
    fig = Figure(figsize=FIGSIZE["iou"], layout="constrained")
    axes = fig.subplots(1, len(instruments), squeeze=False)[0]
    for ax, inst in zip(axes, instruments):
        _boxes(ax, rows, methods, f"iou_{inst}", 3)
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(inst, fontsize=10)
        ax.set_ylabel("IoU per frame")
    fig.suptitle(title or "IoU of the re-projected masks per test frame (diamond and value: mean)", fontsize=11)
    return _save(fig, Path(out))


# --------------------------------------------------------------------------- qualitative panel


def pick_frames(rows: list[dict], n: int, method: str = "ours") -> list[int]:
    """``n`` test frames spread over the range of ``method``'s mean IoU (best to worst), or
    evenly over the frame ids when it has no IoU."""
    iou_cols = [c for c in rows[0] if c.startswith("iou_")]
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
            parts = [f"{c.removeprefix('iou_')} {r[c]:.2f}" for c in r if c.startswith("iou_") and r[c] is not None]
            if parts:
                notes[r["frame"]] = "IoU " + " ".join(parts)
    return notes


def _contours(ax, masks: np.ndarray, source: str) -> None:
    """Outline each instrument mask (I, H, W) bool at the pixel-centre grid of imshow."""
    color, style = CONTOURS[source]
    for m in masks:
        if m.any() and not m.all():
            ax.contour(m.astype(float), levels=[0.5], colors=[color], linestyles=[style], linewidths=1.4)


def qualitative_panel(
    ckpt: str | Path,
    data_root: str | Path,
    frames: Sequence[int],
    out: str | Path,
    title: str = "",
    notes: dict[int, str] | None = None,
) -> Path:
    """qualitative.png for the dataset frames ``frames`` (ids of frames.csv), with the bottleneck
    checkpoint ``ckpt``: image + silhouettes | reconstruction | backgroundized image. ``notes``:
    a line of text per frame id, written under its row label."""
    import torch

    from strasnet.data.datamodule import FrameDataset, collate_frames
    from strasnet.data.format import read_dataset
    from strasnet.tasks.bottleneck import BottleneckTask
    from strasnet.tasks.registry import load_from_checkpoint

    task = load_from_checkpoint(BottleneckTask, ckpt)
    task.eval()
    dataset = read_dataset(data_root)
    by_id = {r.frame: r for r in dataset.records}
    missing = [f for f in frames if f not in by_id]
    if missing:
        raise ValueError(f"dataset {data_root}: no frame {missing[0]} in frames.csv (is it the dataset of these results?)")
    items = FrameDataset(dataset, [by_id[f] for f in frames], task.image_size)
    batch = collate_frames([items[i] for i in range(len(items))])
    with torch.no_grad():
        x = batch["image"]  # (B, 3, H, W)
        k_hat_norm = task.psi(x)  # (B, n)
        x_b = task.backgroundize(batch)  # (B, 3, H, W)
        x_hat = task.phi(task.rho(k_hat_norm), x_b)  # (B, 3, H, W)
        k_hat = task.robot.joints.denormalise(k_hat_norm)
        pred = task.eval_renderer.hard(k_hat).cpu().numpy()  # (B, I, H, W) bool
        ks = task.eval_renderer.hard(batch["ks"]).cpu().numpy()
    gt = batch["masks"].numpy() > 0.5
    has_gt = batch["has_masks"].numpy()

    def rgb(t: torch.Tensor) -> np.ndarray:
        return t.clamp(0, 1).permute(1, 2, 0).cpu().numpy()  # (H, W, 3)

    n = len(frames)
    fig = Figure(figsize=qualitative_size(n, task.image_size), layout="constrained")
    axes = fig.subplots(n, 3, squeeze=False)
    heads = ("image, silhouettes", "reconstruction  x_hat", "backgroundized  x_b")
    for i, frame in enumerate(frames):
        a0, a1, a2 = axes[i]
        a0.imshow(rgb(x[i]), interpolation="nearest")
        _contours(a0, ks[i], "k_s")
        _contours(a0, pred[i], "predicted")
        if has_gt[i]:
            _contours(a0, gt[i], "ground truth")
        a1.imshow(rgb(x_hat[i]), interpolation="nearest")
        a2.imshow(rgb(x_b[i]), interpolation="nearest")
        note = (notes or {}).get(frame)
        a0.set_ylabel(f"frame {frame} (day {batch['day'][i]})" + (f"\n{note}" if note else ""), fontsize=9)
        for j, ax in enumerate(axes[i]):
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(heads[j], fontsize=10)
    handles = [Line2D([], [], color=c, linestyle=s, linewidth=2, label=name) for name, (c, s) in CONTOURS.items()]
    legend = fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=9, facecolor="#404040",
                        framealpha=1.0)
    for text in legend.get_texts():
        text.set_color("white")
    fig.suptitle(title or f"Kinematic bottleneck on test frames ({Path(ckpt).name})", fontsize=11)
    return _save(fig, Path(out))


# --------------------------------------------------------------------------- multirun summaries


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
            vals = [summary["folds"][d]["methods"].get(m, {}).get(inst, {}).get("iou", math.nan) for d in days]
            vals.append(mean[m].get(inst, {}).get("iou", math.nan))
            xs = np.arange(len(groups)) + (j - (len(methods) - 1) / 2) * width
            ax.bar(xs, vals, width=width, color=_color(m, j), label=_label(m))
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
    return _save(fig, Path(out))


def sweep_figure(summary: dict, out: str | Path) -> Path:
    """sweep.png: the label-free criterion of every run and, beside it, its mean val/gt IoU."""
    runs = summary["runs"]
    swept = summary["swept"]
    labels = [", ".join(f"{k.split('.')[-1]}={r['swept'][k]}" for k in swept) or r["job"] for r in runs]
    crit = [r["criterion"] if r["criterion"] is not None else math.nan for r in runs]
    fig = Figure(figsize=FIGSIZE["sweep"], layout="constrained")
    ax = fig.subplots()
    xs = np.arange(len(runs))
    ax.plot(xs, crit, "o-", color="#2f6fb5", label="label-free criterion")
    monitor = summary["criterion"]["monitor"]
    ax.set_ylabel(f"{monitor if isinstance(monitor, str) else 'criterion'} ({summary['criterion']['mode']})",
                  color="#2f6fb5")
    best = (summary.get("best") or {}).get("job")
    for x, r in zip(xs, runs):
        if r["job"] == best:
            ax.plot([x], [crit[x]], marker="*", markersize=16, color="#2f6fb5", linestyle="none")
    ious = []
    for r in runs:
        v = [val for k, val in (r.get("gt") or {}).items() if k.startswith("val/gt/iou_") and "iou_ks_" not in k]
        ious.append(float(np.mean(v)) if v else math.nan)
    if not all(math.isnan(v) for v in ious):
        ax2 = ax.twinx()
        ax2.plot(xs, ious, "s--", color="#d0542c", label="mean val/gt IoU (not used to choose)")
        ax2.set_ylabel("mean val/gt IoU", color="#d0542c")
    ax.set_xticks(xs, labels, rotation=20 if len(runs) > 4 else 0, fontsize=8)
    ax.set_xlim(-0.5, len(runs) - 0.5)
    ax.grid(alpha=0.3)
    handles = [h for a in fig.axes for h in a.get_legend_handles_labels()[0]]
    fig.legend(handles=handles, loc="outside lower center", ncol=2, fontsize=8)
    fig.suptitle("Sweep: the label-free criterion (star: chosen) and the ground truth beside it", fontsize=11)
    return _save(fig, Path(out))


# --------------------------------------------------------------------------- report


def write_report(
    results_dir: str | Path, ckpt: str | Path | None = None, data: str | Path | None = None, frames: int = 4
) -> list[Path]:
    """Every figure ``results_dir`` supports; returns the files written.

    A test run (results.json + per_frame.csv): errors.png, iou.png and, when a bottleneck
    checkpoint is known (``ckpt``, else results.json's ``ours``) and its dataset is on disk
    (``data``, else results.json's), qualitative.png. A multirun folder: its sweep or cv
    summary is (re)written, with sweep.png or cv_iou.png.
    """
    root = Path(results_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"strasnet report: {root} is not a folder")
    written: list[Path] = []
    results_path, per_frame = root / "results.json", root / "per_frame.csv"
    if results_path.is_file() and per_frame.is_file():
        results = json.loads(results_path.read_text())
        rows = read_per_frame(per_frame)
        where = results.get("dataset") or ""
        for fn, name in ((error_boxplots, "errors.png"), (iou_boxplots, "iou.png")):
            path = fn(rows, root / name)
            if path is not None:
                written.append(path)
        for given, what in ((ckpt, "checkpoint"), (data, "dataset")):
            if given is not None and not Path(given).exists():
                raise FileNotFoundError(f"strasnet report: {what} {given} does not exist")
        ckpt = ckpt or (results.get("sources", {}).get("ours") or {}).get("checkpoint")
        data = data or (results.get("cv") or {}).get("dataset") or where or None
        if ckpt and data and Path(ckpt).is_file() and Path(data).is_dir():
            picked = pick_frames(rows, frames)
            title = f"Kinematic bottleneck ({Path(ckpt).name}) on test frames, best to worst IoU of ours"
            written.append(qualitative_panel(ckpt, data, picked, root / "qualitative.png", title, frame_notes(rows)))
        elif ckpt or data:
            log.info("qualitative.png skipped: checkpoint %s / dataset %s not found", ckpt, data)
    elif not results_path.is_file():
        from strasnet.pipeline.cv import write_cv_summary
        from strasnet.pipeline.sweep import write_sweep_summary

        cv = write_cv_summary(root)
        if cv is not None:
            written += [root / "cv.json", root / "cv.md", cv_figure(cv, root / "cv_iou.png")]
        sweep = write_sweep_summary(root) if cv is None else None
        if sweep is not None:
            written += [root / "sweep.json", root / "sweep.md", sweep_figure(sweep, root / "sweep.png")]
        if cv is None and sweep is None:
            raise FileNotFoundError(
                f"strasnet report: {root} holds no results.json + per_frame.csv, and no job of a sweep or cv"
            )
    else:
        raise FileNotFoundError(f"strasnet report: {root} has results.json but no per_frame.csv")
    return written
