"""BaselineTask: the regressor alone, trained on L_a against k_s (paper, section V).

``tolerance=0`` is BSupK_s (plain MSE to the measured kinematics); the bottleneck's tolerance
gives BSupSoftK_s. Selection is label-free: by default (``stage.task.select=select``) the
validation L_a against k_s; the other criteria it logs are those of every regressor
(:mod:`strasnet.tasks.criteria`: there is no x_b here, so no reconstruction or foreground one).

``target=k`` trains the same network on the true joints instead (``oracle_k``, tolerance 0 in
the protocol): not a method but the ceiling, what an image of this size can give with perfect
labels; its checkpoint is chosen on the validation loss against k. It needs data with k.
"""

from __future__ import annotations

from typing import Sequence

import torch

from strasnet.errors import UsageError
from strasnet.tasks.defaults import stage_defaults
from strasnet.tasks.regression import RegressionTask

D = stage_defaults("baseline")  # conf/stage/baseline.yaml: the hyper-parameters' one source

TARGETS = {"ks": "ks_norm", "k": "k_norm"}  # stage.task.target -> the batch key L_a compares with


class BaselineTask(RegressionTask):
    stage = "baseline"
    psi_prefix = "psi."

    def __init__(
        self,
        robot: dict,
        image_size: Sequence[int],
        regressor: dict | None = None,
        tolerance: float = D["tolerance"],
        tolerance_unit: str = D["tolerance_unit"],
        target: str = D["target"],
        psi_init: str | None = D["psi_init"],
        lr: float = D["lr"],
        weight_decay: float = D["weight_decay"],
        decoupled_weight_decay: bool = D["decoupled_weight_decay"],
        lr_schedule: str = D["lr_schedule"],
        grad_clip: float | None = D["grad_clip"],
        select: str = D["select"],
        criteria: dict | None = D["criteria"],
    ):
        super().__init__(robot, image_size, regressor=regressor, tolerance=tolerance, tolerance_unit=tolerance_unit,
                         lr=lr, weight_decay=weight_decay, lr_schedule=lr_schedule, grad_clip=grad_clip,
                         decoupled_weight_decay=decoupled_weight_decay, select=select, criteria=criteria,
                         psi_init=psi_init)
        if target not in TARGETS:
            raise UsageError(f"stage.task.target: expected one of {sorted(TARGETS)}, got '{target}'")
        self.save_hyperparameters()
        self.target = target
        self.psi = self.build_psi()

    @property
    def method(self) -> str:
        if self.target == "k":
            return "oracle_k"
        return "bsup_ks" if self.tolerance == 0.0 else "bsup_soft_ks"

    def target_of(self, batch: dict) -> torch.Tensor:
        """What L_a compares psi's output with: k_s, or for the oracle the true k (B, n), normalised."""
        if self.target == "k" and not bool(batch["has_k"].all()):
            raise UsageError("stage.task.target=k (oracle_k) needs ground-truth k for every frame; this data has none")
        return batch[TARGETS[self.target]]

    def training_step(self, batch: dict, batch_idx: int) -> None:
        opt = self.optimizers()
        loss = self.loss_a(self.psi(batch["image"]), self.target_of(batch))
        if torch.isfinite(loss):
            opt.zero_grad(set_to_none=True)
            self.manual_backward(loss)
            self.clip(opt)
            opt.step()
        else:  # skip the step
            opt.zero_grad(set_to_none=True)
            self.count_skipped_step()
        self.log("train/loss_a", loss, prog_bar=True, on_step=True, on_epoch=True, batch_size=batch["image"].shape[0])

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        k_hat_norm = self.psi(batch["image"])
        loss_a = self.loss_a(k_hat_norm, self.target_of(batch))
        self.log("val/loss_a", loss_a, sync_dist=True, batch_size=k_hat_norm.shape[0])
        self.update_validation(batch, k_hat_norm, {"select": loss_a})
        if batch_idx == 0:
            r, k_hat = self.eval_renderer, self.robot.joints.denormalise(k_hat_norm)
            self.log_image_grid(
                "val/image_ks_pred", [batch["image"], r.hard(batch["ks"]).float(), r.hard(k_hat).float()]
            )

    def configure_optimizers(self):
        opt, sched = self.make_optimizer(self.psi.parameters(), self.lr)
        return opt if sched is None else {"optimizer": opt, "lr_scheduler": sched}
