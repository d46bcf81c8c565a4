"""PhysicalModuleTask: train the learned renderer rho (normalised k -> one mask per instrument).

Paper section II-C: a generator-like network trained with BCE on pairs (k, m) rendered by the
robot model. Here the pairs come from ``KinematicPairsDataModule`` (reference or analytic
renderer); IoU is the mean of per-frame IoUs (see ``strasnet.evaluation.metrics``).

``lr_schedule``: ``constant`` (Adam at ``lr``) or ``onecycle`` (per step: warm up to ``lr`` over
the first 15 % of the fit, then cosine down to ``lr / 1e4``). Measured at 64 x 80 (800 steps of 64
fresh pairs, bce+dice, one thread): one-cycle to 3e-3 reached test IoU 0.92, where the constant
5e-4 of 384 steps reached 0.86; CoordConv inputs added nothing (0.918 against 0.920).
``subpixel``: the network's stack at 1 / s of the size and a sub-pixel output (docs/networks.md,
"The learned rho"; about 5x cheaper a step at 128 x 160). ``per_instrument``: one stack for
every instrument, each from its own joints (``PhysicalModule``).
"""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F

from strasnet.evaluation.metrics import MaskIoU
from strasnet.evaluation.tables import fmt, md_table
from strasnet.models.physical import PhysicalModule
from strasnet.tasks.base import BaseTask
from strasnet.tasks.defaults import stage_defaults

D = stage_defaults("physical")  # conf/stage/physical.yaml: the hyper-parameters' one source


def dice_loss(pred: torch.Tensor, target: torch.Tensor, eps: float = 1.0) -> torch.Tensor:
    """Soft Dice loss over each mask (B, I, H, W), averaged."""
    inter = (pred * target).flatten(2).sum(-1)
    total = pred.flatten(2).sum(-1) + target.flatten(2).sum(-1)
    return (1 - (2 * inter + eps) / (total + eps)).mean()


class PhysicalModuleTask(BaseTask):
    stage = "physical"

    def __init__(
        self,
        robot: dict,
        image_size: Sequence[int],
        base_channels: int = D["base_channels"],
        max_channels: int = D["max_channels"],
        lr: float = D["lr"],
        loss: str = D["loss"],
        dice_weight: float = D["dice_weight"],
        lr_schedule: str = D["lr_schedule"],
        subpixel: int = D["subpixel"],
        per_instrument: bool = D["per_instrument"],
    ):
        super().__init__(robot, image_size)
        if loss not in ("bce", "dice", "bce+dice"):
            raise ValueError(f"stage.task.loss: expected bce, dice or bce+dice, got '{loss}'")
        if lr_schedule not in ("constant", "onecycle"):
            raise ValueError(f"stage.task.lr_schedule: expected constant or onecycle, got '{lr_schedule}'")
        self.save_hyperparameters()
        self.net = PhysicalModule(
            n_joints=self.robot.n_joints,
            n_instruments=len(self.robot.instruments),
            height=self.image_size[0],
            width=self.image_size[1],
            base_channels=base_channels,
            max_channels=max_channels,
            subpixel=subpixel,
            per_instrument=per_instrument,
        )
        n_inst = len(self.robot.instruments)
        self.val_iou = MaskIoU(n_inst)
        self.test_iou = MaskIoU(n_inst)

    def forward(self, k_norm: torch.Tensor) -> torch.Tensor:
        return self.net(k_norm)  # (B, I, H, W) in (0, 1)

    def _loss(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        loss = logits.new_zeros(())
        if "bce" in self.hparams.loss:  # on logits: the numerically safe form of the paper's BCE
            loss = loss + F.binary_cross_entropy_with_logits(logits, target)
        if "dice" in self.hparams.loss:
            loss = loss + self.hparams.dice_weight * dice_loss(torch.sigmoid(logits), target)
        return loss

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        loss = self._loss(self.net.logits(batch["k_norm"]), batch["masks"])
        self.log("train/loss", loss, prog_bar=True, on_step=True, on_epoch=True, batch_size=batch["k_norm"].shape[0])
        return loss

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        logits = self.net.logits(batch["k_norm"])
        pred = torch.sigmoid(logits)
        self.log("val/loss", self._loss(logits, batch["masks"]), prog_bar=True, sync_dist=True,
                 batch_size=logits.shape[0])
        self.val_iou.update(pred, batch["masks"])
        if batch_idx == 0:
            self.log_image_grid("val/gt_vs_pred", [batch["masks"], pred])

    def on_validation_epoch_end(self) -> None:
        iou = self.val_iou.compute()
        self.val_iou.reset()
        for name, v in zip(self.robot.instrument_names, iou):
            self.log(f"val/iou_{name}", v)
        self.log("val/iou", iou.mean(), prog_bar=True)

    def test_step(self, batch: dict, batch_idx: int) -> None:
        self.test_iou.update(self(batch["k_norm"]), batch["masks"])

    def on_test_epoch_end(self) -> None:
        iou = self.test_iou.compute()
        count = self.test_iou.count
        self.test_iou.reset()
        names = self.robot.instrument_names
        for name, v in zip(names, iou):
            self.log(f"test/iou_{name}", v)
        self.log("test/iou", iou.mean())
        results = {
            "stage": "physical",
            "metric": "mean of per-frame IoU (frames where both masks are empty left out)",
            "iou": float(iou.mean()),
            "instruments": {n: {"iou": float(v), "frames": int(c)} for n, v, c in zip(names, iou, count)},
            "image_size": list(self.image_size),
        }
        table = md_table(
            ["instrument", "IoU", "frames"],
            [*([n, fmt(v, ".3f"), int(c)] for n, v, c in zip(names, iou, count)), ["mean", fmt(iou.mean(), ".3f"), ""]],
        )
        md = (
            "# Physical module (rho) on its test pairs\n\n"
            f"Image size {self.image_size[0]} x {self.image_size[1]}; IoU = mean of per-frame IoUs.\n\n"
            + "\n".join(table) + "\n\n"
            "Paper (570 x 760, 100 epochs on 100k pairs): mean IoU 0.943.\n"
        )
        self.write_results(results, md)

    def configure_optimizers(self):
        opt = torch.optim.Adam(self.parameters(), lr=self.hparams.lr)
        if self.hparams.lr_schedule == "constant":
            return opt
        steps = self.trainer.estimated_stepping_batches  # the whole fit, epochs x batches
        sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=self.hparams.lr, total_steps=max(2, int(steps)), pct_start=0.15)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}
