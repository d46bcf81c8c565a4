"""How far apart the two renderers are: the analytic soft renderer (the bottleneck's rho, and the
learned rho's training masks) against the VTK reference (the dataset generator's masks).

This is the floor under any learned rho's IoU: a network that imitated the analytic renderer
perfectly would agree with the reference this well and no better.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from strasnet.evaluation.metrics import MaskIoU
from strasnet.render.soft import SoftRenderer
from strasnet.robot.config import Robot


def renderer_agreement(robot: Robot, image_size: Sequence[int], k: np.ndarray, chunk: int = 64) -> dict:
    """Mean per-frame IoU of the analytic and the reference masks of joints ``k`` (N, n) physical.

    Returns ``{"iou": mean over instruments, "instruments": {name: {"iou", "frames"}}, "frames": N}``
    in the layout of the physical module's test results.
    """
    # Local: VTK needs an OpenGL library (see strasnet.render.reference).
    from strasnet.render.reference import ReferenceRenderer

    h, w = int(image_size[0]), int(image_size[1])
    k = np.asarray(k, dtype=np.float32)
    soft = SoftRenderer(robot, h, w)
    iou = MaskIoU(len(robot.instruments))
    with ReferenceRenderer(robot, h, w, supersample=1) as ref, torch.no_grad():  # masks: pixel centres
        for start in range(0, len(k), chunk):
            part = k[start : start + chunk]
            iou.update(soft.hard(torch.from_numpy(part)), torch.from_numpy(ref.render_batch(part).masks))
    per = iou.compute()
    return {
        "iou": float(per.mean()),
        "instruments": {n: {"iou": float(v), "frames": int(c)} for n, v, c in zip(robot.instrument_names, per, iou.count)},
        "frames": int(len(k)),
    }
