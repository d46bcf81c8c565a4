"""Metrics shared by every stage, as torchmetrics states (correct under DDP and accumulation).

IoU convention: computed per frame and per instrument, then averaged over frames (the paper's
"IoU of the re-projected masks ... averaged"). A frame where both the prediction and the ground
truth of an instrument are empty has no defined IoU and is left out of that instrument's mean;
`count` says how many frames entered it.
"""

from __future__ import annotations

import torch
from torchmetrics import Metric

# The columns of a test run's per_frame.csv: ``abs_err_<joint>`` and ``iou_<instrument>``
# (written by the evaluation task, read by the figures and the paired comparison).
IOU_PREFIX, ERR_PREFIX = "iou_", "abs_err_"


def per_frame_iou(pred: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """IoU of boolean masks (B, I, H, W) -> iou (B, I) and defined (B, I)."""
    pred, target = pred.bool(), target.bool()
    inter = (pred & target).flatten(2).sum(-1).float()
    union = (pred | target).flatten(2).sum(-1).float()
    defined = union > 0
    return torch.where(defined, inter / union.clamp(min=1), torch.ones_like(union)), defined


class MaskIoU(Metric):
    """Mean per-frame IoU for each instrument; ``compute()`` -> (I,) tensor."""

    full_state_update = False

    def __init__(self, n_instruments: int, threshold: float = 0.5, **kwargs):
        super().__init__(**kwargs)
        self.threshold = threshold
        self.add_state("total", default=torch.zeros(n_instruments, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.zeros(n_instruments, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, pred: torch.Tensor, target: torch.Tensor) -> None:
        """pred: probabilities or booleans (B, I, H, W); target: {0, 1} (B, I, H, W)."""
        if pred.is_floating_point():
            pred = pred > self.threshold
        if target.is_floating_point():
            target = target > 0.5
        iou, defined = per_frame_iou(pred, target)
        self.total += (iou * defined).sum(0).double()
        self.count += defined.sum(0).double()

    def compute(self) -> torch.Tensor:
        return (self.total / self.count.clamp(min=1)).float()


class JointMAE(Metric):
    """Mean absolute error per joint in physical units; ``compute()`` -> (n,) tensor."""

    full_state_update = False

    def __init__(self, n_joints: int, **kwargs):
        super().__init__(**kwargs)
        self.add_state("total", default=torch.zeros(n_joints, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, pred: torch.Tensor, target: torch.Tensor) -> None:
        self.total += (pred - target).abs().sum(0).double()
        self.count += pred.shape[0]

    def compute(self) -> torch.Tensor:
        return (self.total / self.count.clamp(min=1)).float()
