"""What the bottleneck and its baselines share: the regressor psi, its EMA, schedules, the
finite-loss guard, and the validation metrics.

Model selection is label-free (paper's setting: no annotation): each task logs a label-free
validation loss under ``val/select`` and the checkpoint callback monitors it. Ground-truth
metrics (per-joint MAE where k is known, IoU where k or masks are) are logged for the reader
under ``val/gt/...`` and never used to choose anything.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch.optim.swa_utils import AveragedModel

from strasnet.evaluation.metrics import JointMAE, MaskIoU
from strasnet.losses.soft_mse import SoftMSELoss
from strasnet.models.regressor import Regressor
from strasnet.render.soft import SoftRenderer
from strasnet.tasks.base import BaseTask


def build_regressor(spec: dict, robot, weights: bool = True) -> Regressor:
    """psi from a ``conf/regressor/*.yaml`` mapping; ``weights=False`` skips pretrained loading
    (a checkpoint is about to overwrite them)."""
    spec = dict(spec)
    if "head_hidden" in spec:
        spec["head_hidden"] = tuple(spec["head_hidden"])
    if not weights:
        spec["weights"] = None
    return Regressor(n_instruments=len(robot.instruments), instrument_names=robot.instrument_names, **spec)


def ema_with_warmup(decay: float):
    """EMA update whose decay grows as min(decay, (1 + n) / (10 + n)) with the n updates so far,
    so that a short run is not dominated by the initial weights."""

    def update(averaged: torch.Tensor, current: torch.Tensor, num_averaged: torch.Tensor) -> torch.Tensor:
        n = num_averaged.to(averaged.dtype)  # a tensor on the model's device: no host sync
        d = ((1.0 + n) / (10.0 + n)).clamp(max=decay)
        return averaged * d + current * (1.0 - d)

    return update


class RegressionTask(BaseTask):
    monitor = "val/select"
    mode = "min"

    def __init__(
        self,
        robot: dict,
        image_size: Sequence[int],
        regressor: dict | None = None,
        tolerance: float = 0.1,
        lr: float = 5e-4,
        weight_decay: float = 0.0,
        lr_schedule: str = "cosine",
        grad_clip: float | None = 1.0,
        ema_decay: float = 0.99,
    ):
        super().__init__(robot, image_size)
        if lr_schedule not in ("cosine", "constant"):
            raise ValueError(f"stage.task.lr_schedule: expected cosine or constant, got '{lr_schedule}'")
        self.automatic_optimization = False
        self.tolerance = float(tolerance)
        self.soft_mse = SoftMSELoss(self.tolerance)  # L_a, tolerance in normalised units
        self.lr, self.weight_decay, self.lr_schedule, self.grad_clip = lr, weight_decay, lr_schedule, grad_clip
        self.regressor = build_regressor(regressor or {}, self.robot)
        # An exponential moving average of psi's weights is what validation, test and export
        # use: one epoch's luck weighs little in it (DESIGN: these trainings swing).
        self.ema = (
            AveragedModel(self.regressor, avg_fn=ema_with_warmup(ema_decay), use_buffers=True)
            if ema_decay > 0
            else None
        )
        self.eval_renderer = SoftRenderer(self.robot, *self.image_size)
        n, n_inst = self.robot.n_joints, len(self.robot.instruments)
        self.val_mae, self.val_iou, self.val_iou_ks = JointMAE(n), MaskIoU(n_inst), MaskIoU(n_inst)
        self.skipped_steps = 0

    # -- parts -----------------------------------------------------------------------------
    @property
    def psi(self) -> torch.nn.Module:
        """The regressor used for evaluation (the EMA when enabled)."""
        return self.ema.module if self.ema is not None else self.regressor

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """Images (B, 3, H, W) in [0, 1] -> joints (B, n) in physical units."""
        return self.robot.joints.denormalise(self.psi(image))

    def loss_a(self, k_hat_norm: torch.Tensor, ks_norm: torch.Tensor) -> torch.Tensor:
        return self.soft_mse(k_hat_norm, ks_norm)

    def guarded_step(self, opt, loss: torch.Tensor, params_owner: torch.nn.Module) -> bool:
        """Backward, clip and step, unless the loss is not finite (then skip and count)."""
        if not torch.isfinite(loss):
            self.count_skipped_step()
            opt.zero_grad(set_to_none=True)
            return False
        opt.zero_grad(set_to_none=True)
        self.manual_backward(loss)
        if self.grad_clip:
            self.clip_gradients(opt, gradient_clip_val=self.grad_clip, gradient_clip_algorithm="norm")
        opt.step()
        return True

    def count_skipped_step(self) -> None:
        """A step not taken because its loss was not finite: counted and logged."""
        self.skipped_steps += 1
        self.log("train/skipped_steps", float(self.skipped_steps))

    def update_ema(self) -> None:
        if self.ema is not None:
            self.ema.update_parameters(self.regressor)

    def make_optimizer(self, params, lr: float):
        opt = torch.optim.Adam(params, lr=lr, weight_decay=self.weight_decay)
        if self.lr_schedule == "constant":
            return opt, None
        epochs = max(1, int(self.trainer.max_epochs or 1)) if self._trainer is not None else 1
        return opt, torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs, eta_min=lr * 0.05)

    def on_train_epoch_end(self) -> None:
        scheds = self.lr_schedulers()
        for s in scheds if isinstance(scheds, list) else [scheds] if scheds is not None else []:
            s.step()

    # -- validation ------------------------------------------------------------------------
    def gt_masks(self, batch: dict) -> torch.Tensor | None:
        """Ground-truth masks where the data has them, else rendered from k where known."""
        if bool(batch["has_masks"].all()):
            return batch["masks"]
        if bool(batch["has_k"].all()):
            return self.eval_renderer.hard(batch["k"]).float()
        return None

    def update_gt_metrics(self, batch: dict, k_hat: torch.Tensor) -> None:
        if bool(batch["has_k"].all()):
            self.val_mae.update(k_hat, batch["k"])
        gt = self.gt_masks(batch)
        if gt is not None:
            self.val_iou.update(self.eval_renderer.hard(k_hat), gt)
            self.val_iou_ks.update(self.eval_renderer.hard(batch["ks"]), gt)

    def log_gt_metrics(self) -> None:
        names, inst = self.robot.joints.names, self.robot.instrument_names
        if self.val_mae.count > 0:
            for name, v in zip(names, self.val_mae.compute()):
                self.log(f"val/gt/mae_{name}", v)
        if self.val_iou.count.sum() > 0:
            for name, v, v_ks in zip(inst, self.val_iou.compute(), self.val_iou_ks.compute()):
                self.log(f"val/gt/iou_{name}", v)
                self.log(f"val/gt/iou_ks_{name}", v_ks)
        for m in (self.val_mae, self.val_iou, self.val_iou_ks):
            m.reset()

    def on_validation_epoch_end(self) -> None:
        self.log_gt_metrics()
        self.log("train/skipped_steps_total", float(self.skipped_steps))
