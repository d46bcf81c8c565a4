"""The maths of the label-free checkpoint criteria (docs/criteria.md): what each validation epoch
can be scored by without k or true masks.

Every criterion here reads only the image x, the measured joints k_s and what the networks make of
them (k_hat, m_hat, x_b). The convention is lower-is-better throughout, so that a ModelCheckpoint
with ``mode: min`` can monitor any of them: agreements are logged as ``1 - agreement``.

- :func:`foreground`: the pixels where the backgroundizer changed the image, ``|x - x_b| > tau``
  (mean over the colour channels, images in [0, 1]): where beta removed something, i.e. the
  instruments inside the expanded k_s mask (and the inpainting's own error there).
- :class:`MaskAgreement`: IoU and soft Dice of a predicted mask with a reference mask, pooled over
  every pixel of every frame of the split (sums of intersections and unions, not a mean of
  per-frame ratios: a frame with a tiny or empty foreground weighs in by its pixels).
- :class:`UntilRise`: early stopping as a monitorable value: the series itself until it first
  rises, +inf from then on, so that the minimum over epochs is the epoch before the first rise.
"""

from __future__ import annotations

import math

import torch
from torchmetrics import Metric


def foreground(x: torch.Tensor, x_b: torch.Tensor, threshold: float) -> torch.Tensor:
    """x, x_b (B, 3, H, W) in [0, 1] -> (B, 1, H, W) bool: mean_c |x - x_b| > threshold."""
    return (x - x_b).abs().mean(1, keepdim=True) > threshold


def union(masks: torch.Tensor) -> torch.Tensor:
    """Masks (B, I, H, W) -> their union (B, 1, H, W): the pixelwise maximum."""
    return masks.amax(1, keepdim=True)


class MaskAgreement(Metric):
    """Agreement of predicted masks with reference masks over a split, pooled over pixels.

    ``update(pred, ref)``: pred (B, C, H, W) probabilities in [0, 1] (or booleans), ref the same
    shape, {0, 1}. ``compute()`` -> ``{"iou": ..., "dice": ...}``: the IoU of ``pred > 0.5`` with
    ref, and the soft Dice ``2 sum(p r) / (sum p + sum r)`` of the probabilities. Both are 1 for
    identical binary masks, 0 for disjoint ones, and 1 when both are empty everywhere (nothing to
    disagree on).
    """

    full_state_update = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name in ("inter", "union", "soft_inter", "soft_total"):
            self.add_state(name, default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, pred: torch.Tensor, ref: torch.Tensor) -> None:
        p = pred.float()
        r = (ref > 0.5) if ref.is_floating_point() else ref.bool()
        hard = p > 0.5
        self.inter += (hard & r).sum().double()
        self.union += (hard | r).sum().double()
        rf = r.float()
        self.soft_inter += (p * rf).sum().double()
        self.soft_total += (p.sum() + rf.sum()).double()

    def compute(self) -> dict[str, float]:
        iou = float(self.inter / self.union) if float(self.union) > 0 else 1.0
        dice = float(2.0 * self.soft_inter / self.soft_total) if float(self.soft_total) > 0 else 1.0
        return {"iou": iou, "dice": dice}


class UntilRise:
    """A series of per-epoch values made monitorable as early stopping.

    ``step(v)`` returns ``v`` while every value so far has been lower than the one before it by
    more than ``min_delta`` (relative: ``v < prev * (1 - min_delta)``), and ``+inf`` from the
    first epoch that breaks this on (for good, even if the series falls again later). The minimum
    over the epochs is then the value of the epoch just before the first rise, which is what a
    ``mode: min`` checkpoint keeps. A non-finite ``v`` counts as a rise. The state is two numbers
    (:meth:`state_dict`), saved in the fit's checkpoint so a resumed fit continues it.
    """

    def __init__(self, min_delta: float = 0.0):
        if not 0.0 <= min_delta < 1.0:
            raise ValueError(f"min_delta: expected 0 <= min_delta < 1, got {min_delta}")
        self.min_delta = float(min_delta)
        self.prev: float | None = None
        self.stopped = False

    def step(self, value: float) -> float:
        v = float(value)
        if not self.stopped and self.prev is not None:
            self.stopped = not (v < self.prev * (1.0 - self.min_delta)) if math.isfinite(v) else True
        elif not math.isfinite(v):
            self.stopped = True
        self.prev = v
        return math.inf if self.stopped else v

    def state_dict(self) -> dict:
        return {"prev": self.prev, "stopped": self.stopped}

    def load_state_dict(self, state: dict) -> None:
        self.prev, self.stopped = state.get("prev"), bool(state.get("stopped", False))
