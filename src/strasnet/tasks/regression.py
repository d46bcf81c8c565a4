"""What the bottleneck and its baselines share: the regressor psi, schedules, the finite-loss
guard, and the validation metrics.

Model selection is label-free (paper's setting: no annotation): each task logs several label-free
criteria under ``val/crit/<name>`` (:mod:`strasnet.tasks.criteria`, docs/criteria.md), one of
which, ``stage.task.select``, it logs again as ``val/select``: the checkpoint callback monitors
that. Ground-truth
metrics (per-joint MAE where k is known, IoU where k or masks are) are logged for the reader
under ``val/gt/...`` and never used to choose anything. The weights validated, tested and
exported are an exponential moving average (``callbacks.ema``, :class:`~strasnet.tasks.callbacks.WarmupEMA`).
"""

from __future__ import annotations

from typing import Any, Sequence

import torch

from strasnet.evaluation.metrics import JointMAE, MaskIoU
from strasnet.losses.soft_mse import SoftMSELoss, tolerance_per_joint
from strasnet.models.regressor import Regressor, build_regressor
from strasnet.render.soft import SoftRenderer
from strasnet.tasks.base import BaseTask
from strasnet.tasks.checkpoint import CheckpointError, psi_state
from strasnet.tasks.criteria import KS_MEANS, ValidationCriteria, check_select, criteria_settings

CRITERIA_KEY = "strasnet_criteria"  # the criteria's state across epochs, in a fit's checkpoint


class RegressionTask(BaseTask):
    """A task whose product is psi; subclasses hold it (``self.psi``) and name their ``method``.
    Its hyper-parameters have no defaults here: each subclass's signature takes them from its
    stage config (:mod:`strasnet.tasks.defaults`)."""

    def __init__(
        self,
        robot: dict,
        image_size: Sequence[int],
        *,
        regressor: dict | None,
        tolerance: float,
        tolerance_unit: str,
        lr: float,
        weight_decay: float,
        lr_schedule: str,
        grad_clip: float | None,
        decoupled_weight_decay: bool,
        select: str,
        criteria: dict | None,
        psi_init: str | None,
    ):
        super().__init__(robot, image_size)
        if lr_schedule not in ("cosine", "constant"):
            raise ValueError(f"stage.task.lr_schedule: expected cosine or constant, got '{lr_schedule}'")
        self.automatic_optimization = False
        self.tolerance, self.tolerance_unit = float(tolerance), tolerance_unit
        # L_a, its tolerance per joint in normalised units
        self.tolerance_joints = tolerance_per_joint(self.tolerance, tolerance_unit, self.robot.joints)
        # (a scalar buffer in range units, as in the checkpoints written before tolerance_unit)
        self.soft_mse = SoftMSELoss(self.tolerance if tolerance_unit == "range" else self.tolerance_joints)
        self.lr, self.weight_decay, self.lr_schedule, self.grad_clip = lr, weight_decay, lr_schedule, grad_clip
        self.decoupled_weight_decay = bool(decoupled_weight_decay)
        self.regressor_spec = dict(regressor or {})
        self.eval_renderer = SoftRenderer(self.robot, *self.image_size)
        n, n_inst = self.robot.n_joints, len(self.robot.instruments)
        self.val_mae, self.val_iou, self.val_iou_ks = JointMAE(n), MaskIoU(n_inst), MaskIoU(n_inst)
        self.skipped_steps = 0
        self.criteria_spec = criteria_settings(criteria)
        means, agreements = self.criteria_layout()
        self.criteria = ValidationCriteria(means, agreements, self.criteria_spec["rise_min_delta"])
        self.select = check_select(select, self.criteria.names)
        self.psi_init = psi_init

    # -- parts -----------------------------------------------------------------------------
    def build_psi(self) -> Regressor:
        """psi's architecture (random init); its pretrained weights load when fitting starts."""
        return build_regressor(self.regressor_spec, self.robot, load_weights=False)

    psi: Regressor  # set by the subclass
    psi_prefix: str = ""  # where psi's weights sit in the state_dict

    @property
    def method(self) -> str:
        """The Table II row this task fills."""
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "method": self.method, "tolerance": self.tolerance,
                "tolerance_unit": self.tolerance_unit, "tolerance_joints": self.tolerance_joints.tolist(),
                "psi_prefix": self.psi_prefix, "regressor": self.regressor_spec}

    def setup_fit(self) -> None:
        super().setup_fit()
        self.psi.load_pretrained(self.regressor_spec.get("weights"))
        if self.psi_init:  # start from another regressor's psi (e.g. ours from BSupSoftK_s)
            self.load_psi_init(self.psi_init)

    def load_psi_init(self, path: str) -> None:
        """psi's weights from the regressor checkpoint ``stage.task.psi_init``: the same
        architecture and joints, else a clear error naming the file."""
        state = psi_state(path, "stage.task.psi_init")
        try:
            self.psi.load_state_dict(state)
        except RuntimeError as e:
            detail = str(e).strip().splitlines()[0]
            raise CheckpointError(f"stage.task.psi_init={path}: its psi is not this fit's regressor "
                                  f"({self.regressor_spec.get('backbone', '?')}, {self.robot.n_joints} joints): {detail}") from e

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """Images (B, 3, H, W) in [0, 1] -> joints (B, n) in physical units."""
        return self.robot.joints.denormalise(self.psi(image))

    def loss_a(self, k_hat_norm: torch.Tensor, ks_norm: torch.Tensor) -> torch.Tensor:
        return self.soft_mse(k_hat_norm, ks_norm)

    def count_skipped_step(self) -> None:
        """A step not taken because its loss was not finite: counted and logged."""
        self.skipped_steps += 1
        self.log("train/skipped_steps", float(self.skipped_steps))

    def clip(self, opt) -> None:
        if self.grad_clip:
            self.clip_gradients(opt, gradient_clip_val=self.grad_clip, gradient_clip_algorithm="norm")

    def make_optimizer(self, params, lr: float):
        """Adam with ``weight_decay`` as its L2 term (added to the gradient, then scaled by Adam's
        per-parameter step), or with ``decoupled_weight_decay`` AdamW's decay (every step,
        p -= lr * weight_decay * p, outside Adam's scaling; Loshchilov & Hutter): on every
        parameter either way. With the cosine schedule, its learning rate."""
        adam = torch.optim.AdamW if self.decoupled_weight_decay else torch.optim.Adam
        opt = adam(params, lr=lr, weight_decay=self.weight_decay)
        if self.lr_schedule == "constant":
            return opt, None
        epochs = max(1, int(self.trainer.max_epochs or 1)) if self._trainer is not None else 1
        return opt, torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs, eta_min=lr * 0.05)

    def on_train_epoch_end(self) -> None:
        scheds = self.lr_schedulers()
        for s in scheds if isinstance(scheds, list) else [scheds] if scheds is not None else []:
            s.step()

    # -- validation ------------------------------------------------------------------------
    def criteria_layout(self) -> tuple[list[str], dict[str, tuple[str, str]]]:
        """The batch-mean criteria and the mask agreements (``{name: (state, iou|dice)}``) this
        task logs; subclasses add their own."""
        return list(KS_MEANS), {"mask_ks": ("ks", "iou")}

    def update_validation(self, batch: dict, k_hat_norm: torch.Tensor, losses: dict[str, torch.Tensor]) -> None:
        """One validation batch into the criteria and the ground-truth metrics. ``losses``: the
        task's own batch-mean criteria (``select`` at least); k_hat_norm (B, n) normalised."""
        n, ks_norm, c = k_hat_norm.shape[0], batch["ks_norm"], self.criteria
        c.add("loss_a", self.loss_a(k_hat_norm, ks_norm), n)
        c.add("mse_ks", ((k_hat_norm - ks_norm) ** 2).mean(), n)  # tolerance 0, whatever the task's
        c.add("mae_ks", (k_hat_norm - ks_norm).abs().mean(), n)
        for name, value in losses.items():
            c.add(name, value, n)
        k_hat = self.robot.joints.denormalise(k_hat_norm)
        hat, ks_mask = self.eval_renderer.hard(k_hat), self.eval_renderer.hard(batch["ks"])  # (B, I, H, W)
        c.agree("ks", hat, ks_mask)
        self.update_gt_metrics(batch, k_hat, hat, ks_mask)

    def log_criteria(self) -> None:
        sanity = self._trainer is not None and self.trainer.sanity_checking
        values = self.criteria.compute(advance=not sanity)
        for name, v in values.items():
            self.log(f"val/crit/{name}", v)
        self.log("val/select", values[self.select], prog_bar=True)

    def criteria_state(self) -> dict[str, Any]:
        """What the criteria carry from epoch to epoch (into a fit's checkpoint)."""
        return {"rises": self.criteria.state()}

    def load_criteria_state(self, state: dict[str, Any]) -> None:
        self.criteria.load_state(state.get("rises", {}))

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        super().on_save_checkpoint(checkpoint)
        checkpoint[CRITERIA_KEY] = self.criteria_state()

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        if CRITERIA_KEY in checkpoint:
            self.load_criteria_state(checkpoint[CRITERIA_KEY])

    def gt_masks(self, batch: dict) -> torch.Tensor | None:
        """Ground-truth masks where the data has them, else rendered from k where known."""
        if bool(batch["has_masks"].all()):
            return batch["masks"]
        if bool(batch["has_k"].all()):
            return self.eval_renderer.hard(batch["k"]).float()
        return None

    def update_gt_metrics(self, batch: dict, k_hat: torch.Tensor, hat: torch.Tensor | None = None,
                          ks_mask: torch.Tensor | None = None) -> None:
        """Ground truth only, for the reader; ``hat`` / ``ks_mask``: the renders of k_hat / k_s
        when the caller has them."""
        if bool(batch["has_k"].all()):
            self.val_mae.update(k_hat, batch["k"])
        gt = self.gt_masks(batch)
        if gt is not None:
            self.val_iou.update(self.eval_renderer.hard(k_hat) if hat is None else hat, gt)
            self.val_iou_ks.update(self.eval_renderer.hard(batch["ks"]) if ks_mask is None else ks_mask, gt)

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
        self.log_criteria()
        self.log_gt_metrics()
        self.log("train/skipped_steps_total", float(self.skipped_steps))
