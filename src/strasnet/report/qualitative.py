"""``qualitative.png``, like the paper's Fig. 5, from a trained bottleneck checkpoint and its test
frames: one row per frame, the image with the silhouettes of k_s, of the prediction and (where
known) of the ground truth as contours; the reconstruction x_hat = phi(rho(psi(x)), x_b); and the
backgroundized image x_b = beta(x, k_s)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from strasnet.data.datamodule import FrameDataset, collate_frames
from strasnet.data.format import read_dataset
from strasnet.errors import InputError
from strasnet.report.canvas import DPI, save
from strasnet.tasks.bottleneck import BottleneckTask
from strasnet.tasks.registry import load_task

PANEL_IN = 3.2
HEADS = ("image, silhouettes", "reconstruction  x_hat", "backgroundized  x_b")
# Contours of the qualitative panel: source -> (colour, line style).
CONTOURS = {"k_s": ("#ffd21f", "--"), "predicted": ("#19e3ff", "-"), "ground truth": ("#ffffff", ":")}


def qualitative_size(n_frames: int, image_size: Sequence[int]) -> tuple[float, float]:
    """Figure size in inches of qualitative.png: three panels of 3.2 in a row, one row a frame."""
    h, w = int(image_size[0]), int(image_size[1])
    return 3 * PANEL_IN, n_frames * PANEL_IN * h / w + 0.9


def qualitative_px(n_frames: int, image_size: Sequence[int]) -> tuple[int, int]:
    """(width, height) in pixels of qualitative.png."""
    w, h = qualitative_size(n_frames, image_size)
    return round(w * DPI), round(h * DPI)


def reconstruct(task: BottleneckTask, batch: dict) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The bottleneck's forward on ``batch``: k_hat normalised (B, n), the backgroundized image
    x_b (B, 3, H, W) and the reconstruction x_hat = phi(rho(psi(x)), x_b) (B, 3, H, W)."""
    out = task.model(batch["image"], batch["ks"])
    return out.k_hat, out.x_b, out.x_hat


def _contours(ax, masks: np.ndarray, source: str) -> None:
    """Outline each instrument mask (I, H, W) bool at the pixel-centre grid of imshow."""
    colour, style = CONTOURS[source]
    for m in masks:
        if m.any() and not m.all():
            ax.contour(m.astype(float), levels=[0.5], colors=[colour], linestyles=[style], linewidths=1.4)


def _rgb(t: torch.Tensor) -> np.ndarray:
    return t.clamp(0, 1).permute(1, 2, 0).cpu().numpy()  # (H, W, 3)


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
    task = load_task(ckpt, expected="BottleneckTask", asked="qualitative.png")
    task.eval()
    dataset = read_dataset(data_root)
    by_id = {r.frame: r for r in dataset.records}
    missing = [f for f in frames if f not in by_id]
    if missing:
        raise InputError(f"dataset {data_root}: no frame {missing[0]} in frames.csv (is it the dataset of these results?)")
    items = FrameDataset(dataset, [by_id[f] for f in frames], task.image_size)
    batch = collate_frames([items[i] for i in range(len(items))])
    with torch.no_grad():
        x = batch["image"]  # (B, 3, H, W)
        k_hat_norm, x_b, x_hat = reconstruct(task, batch)
        k_hat = task.robot.joints.denormalise(k_hat_norm)
        pred = task.eval_renderer.hard(k_hat).cpu().numpy()  # (B, I, H, W) bool
        ks = task.eval_renderer.hard(batch["ks"]).cpu().numpy()
    gt = batch["masks"].numpy() > 0.5
    has_gt = batch["has_masks"].numpy()

    n = len(frames)
    fig = Figure(figsize=qualitative_size(n, task.image_size), layout="constrained")
    axes = fig.subplots(n, 3, squeeze=False)
    for i, frame in enumerate(frames):
        a0, a1, a2 = axes[i]
        a0.imshow(_rgb(x[i]), interpolation="nearest")
        _contours(a0, ks[i], "k_s")
        _contours(a0, pred[i], "predicted")
        if has_gt[i]:
            _contours(a0, gt[i], "ground truth")
        a1.imshow(_rgb(x_hat[i]), interpolation="nearest")
        a2.imshow(_rgb(x_b[i]), interpolation="nearest")
        note = (notes or {}).get(frame)
        a0.set_ylabel(f"frame {frame} (day {batch['day'][i]})" + (f"\n{note}" if note else ""), fontsize=9)
        for j, ax in enumerate(axes[i]):
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(HEADS[j], fontsize=10)
    handles = [Line2D([], [], color=c, linestyle=s, linewidth=2, label=name) for name, (c, s) in CONTOURS.items()]
    legend = fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=9, facecolor="#404040",
                        framealpha=1.0)
    for text in legend.get_texts():
        text.set_color("white")
    fig.suptitle(title or f"Kinematic bottleneck on test frames ({Path(ckpt).name})", fontsize=11)
    return save(fig, out)
