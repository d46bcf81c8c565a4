"""psi's backends scored on a dataset split, for the accuracy check (:mod:`strasnet.inference.acceptance`).

:func:`split_records` reads a split of a dataset and says, in one line naming the folder, why it
cannot be checked (no such split, other joints than the model's, frames without the true joints
k). :func:`score_backends` streams its frames in batches, at the model's size as psi sees them in
training (:class:`strasnet.data.frames.FrameDataset`: area-resized images, nearest-resized
masks), through every runner and gives, per backend:

- ``mae``: per-joint MAE against k in the robot's units (:class:`~strasnet.evaluation.metrics.JointMAE`);
- ``iou``: per-instrument IoU of the analytic renderer's masks of the predicted joints against the
  dataset's masks (the analytic render of k where a frame has none), by the test's convention
  (:class:`~strasnet.evaluation.metrics.MaskIoU`: per frame, then the mean over the frames where
  either mask is non-empty; None for an instrument no frame shows);
- ``k``: the predicted joints (N, n), for the per-frame deviations; ``seconds``: psi's time.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

import numpy as np
import torch

from strasnet.data.format import read_dataset
from strasnet.data.format.reader import Dataset
from strasnet.data.format.schema import FrameRecord
from strasnet.data.frames import FrameDataset, collate_frames
from strasnet.errors import UserError
from strasnet.evaluation.metrics import JointMAE, MaskIoU
from strasnet.render.soft import SoftRenderer
from strasnet.robot.config import Robot

SPLITS = ("train", "val", "test")


def split_records(data: str | Path, split: str, joints: list[str],
                  frames: int | None = None) -> tuple[Dataset, list[FrameRecord]]:
    """The dataset at ``data`` and the first ``frames`` records of ``split`` in frame order; a
    one-line :class:`UserError` naming ``data`` when they cannot be checked against a model of
    ``joints``."""
    if split not in SPLITS:
        raise UserError(f"--split must be one of {', '.join(SPLITS)}, got '{split}'")
    ds = read_dataset(data)
    if list(ds.robot.joints.names) != list(joints):
        raise UserError(f"{data}: its joints are {', '.join(ds.robot.joints.names)}; the model regresses "
                        f"{', '.join(joints)}")
    records = sorted(ds.select(split=split), key=lambda r: r.frame)[:frames]
    if not records:
        raise UserError(f"{data}: no frames in split '{split}' (frames.csv's split column)")
    unknown = [r.frame for r in records if r.k is None]
    if unknown:
        raise UserError(f"{data}: {len(unknown)} frame(s) of split '{split}' have no true joints k (frame "
                        f"{unknown[0]} ...); the accuracy check measures the MAE against k")
    return ds, records


def batches(ds: Dataset, records: list[FrameRecord], size: tuple[int, int], batch: int,
            soft: SoftRenderer) -> Iterator[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """(images (B, 3, H, W) in [0, 1], k (B, n), ground-truth masks (B, I, H, W) bool) at ``size``."""
    frames = FrameDataset(ds, records, size)
    for start in range(0, len(frames), batch):
        b = collate_frames([frames[i] for i in range(start, min(start + batch, len(frames)))])
        gt = b["masks"] > 0.5  # (B, I, H, W)
        missing = ~b["has_masks"]
        if bool(missing.any()):  # no masks on disk: the analytic render of the true joints
            gt[missing] = soft.hard(b["k"][missing])
        yield b["image"], b["k"], gt


def score_backends(runners: Mapping[str, Callable[[torch.Tensor], torch.Tensor]], robot: Robot, ds: Dataset,
                   records: list[FrameRecord], size: tuple[int, int], batch: int = 8,
                   log: Callable[[str], None] | None = None) -> dict[str, dict]:
    """Per backend of ``runners`` (backend -> images -> normalised joints): ``mae``, ``iou``, ``k``
    and ``seconds`` on ``records`` (see the module's docstring)."""
    soft = SoftRenderer(robot, *size)
    n, names, insts = robot.n_joints, list(robot.joints.names), list(robot.instrument_names)
    mae = {b: JointMAE(n) for b in runners}
    iou = {b: MaskIoU(len(insts)) for b in runners}
    preds: dict[str, list[torch.Tensor]] = {b: [] for b in runners}
    seconds = dict.fromkeys(runners, 0.0)
    done = 0
    with torch.inference_mode():
        for x, k, gt in batches(ds, records, size, batch, soft):
            for backend, run in runners.items():
                t0 = time.perf_counter()
                k_norm = run(x)  # (B, n)
                seconds[backend] += time.perf_counter() - t0
                k_hat = robot.joints.denormalise(k_norm.float())
                mae[backend].update(k_hat, k)
                iou[backend].update(soft.hard(k_hat), gt)
                preds[backend].append(k_hat)
            done += len(x)
            if log is not None:
                log(f"{done} / {len(records)} frames")
    out = {}
    for backend in runners:
        m, i = mae[backend].compute(), iou[backend].compute()
        shown = iou[backend].count > 0
        out[backend] = {"mae": {j: float(m[c]) for c, j in enumerate(names)},
                        "iou": {s: float(i[c]) if shown[c] else None for c, s in enumerate(insts)},
                        "k": torch.cat(preds[backend]).numpy(), "seconds": seconds[backend]}
    return out


def deviation(k: np.ndarray, reference: np.ndarray, names: list[str]) -> dict[str, dict[str, float]]:
    """Per-frame |k - reference| (N, n) per joint: its ``max_abs_d``, ``p95_abs_d`` (numpy's
    linear 95th percentile) and ``mean_abs_d``."""
    d = np.abs(np.asarray(k, np.float64) - np.asarray(reference, np.float64))  # (N, n)
    stats = {"max_abs_d": d.max(0), "p95_abs_d": np.percentile(d, 95, axis=0), "mean_abs_d": d.mean(0)}
    return {key: {j: float(v[c]) for c, j in enumerate(names)} for key, v in stats.items()}
