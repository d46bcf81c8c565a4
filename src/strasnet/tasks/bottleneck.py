"""BottleneckTask: training the kinematic bottleneck (paper, sections II and IV-A).

The network is :class:`~strasnet.models.bottleneck.KinematicBottleneck` (``self.model``): psi,
rho, beta, phi. rho (physical module) and beta (backgroundizer) are frozen. Per batch, alternating,
one step each (manual optimisation, two Adam optimisers):
  1. psi on  alpha_a L_a(k_hat, k_s) + alpha_r L_r   (gradient through phi and rho into psi)
  2. phi on  L_r with k_hat detached                 (phi learns to paint instruments on x_b)
The training L_r may weigh each instrument by its own area (``instrument_balance``); validation
and every criterion use the plain mean over the image.
Both steps come from one forward and one backward (see :meth:`BottleneckTask.step_losses`).
Label-free selection: ``val/select`` is the criterion ``stage.task.select`` names; by default
``select`` = alpha_a L_a + alpha_r L_r on the validation split. Beside the regressors' criteria
(:mod:`strasnet.tasks.criteria`) the bottleneck logs ``loss_r``, ``loss_r_frozen<e>`` (val L_r
through a copy of phi frozen at the validation of epoch e, ``stage.task.criteria.frozen_epochs``)
and the agreement of m_hat with beta's foreground ``|x - x_b|`` (``mask_fg``, ``dice_fg``).
beta being frozen, x_b is computed once per dataset frame and fit (``xb_cache``,
:mod:`strasnet.tasks.background_cache`).

The frozen parts come from other stages' checkpoints (``inpaint_ckpt``, ``physical_ckpt``), read
when fitting starts (``expansion``, when set, replaces the hole expansion the inpainting checkpoint
records: the partial-convolution inpainter fills any hole); their architecture is recorded in this task's hyper-parameters
(``backgroundizer``, ``physical_module``) and their weights in its checkpoint, which therefore
loads on its own.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Any, Iterator, Sequence

import torch

from strasnet.errors import UsageError
from strasnet.evaluation.criteria import foreground, union
from strasnet.losses.instrument_balance import cells_to_regions, instrument_balance_weight, instrument_cells
from strasnet.losses.perceptual import PerceptualLoss
from strasnet.models.backgroundizer import Backgroundizer, canonical_expansion, expansion_options
from strasnet.models.bottleneck import KinematicBottleneck
from strasnet.models.decoder import UUNet
from strasnet.models.inpaint import PartialConvUNet
from strasnet.models.physical import architecture_of
from strasnet.models.rho import build_rho
from strasnet.tasks.background_cache import OFF, BackgroundCache
from strasnet.tasks.checkpoint import stage_state, sub_state
from strasnet.tasks.criteria import FrozenCopies
from strasnet.tasks.defaults import stage_defaults
from strasnet.tasks.regression import RegressionTask

D = stage_defaults("bottleneck")  # conf/stage/bottleneck.yaml: the hyper-parameters' one source


@contextmanager
def scaled_lr(opt, scale: float) -> Iterator[None]:
    """The optimiser's learning rates times ``scale`` for one step, restored after it (the
    epoch-wise schedule keeps its own values)."""
    if scale == 1.0:
        yield
        return
    groups = opt.param_groups
    rates = [g["lr"] for g in groups]
    for g in groups:
        g["lr"] *= scale
    try:
        yield
    finally:
        for g, lr in zip(groups, rates):
            g["lr"] = lr


class BottleneckTask(RegressionTask):
    stage = "bottleneck"
    psi_prefix = "model.psi."

    def __init__(
        self,
        robot: dict,
        image_size: Sequence[int],
        regressor: dict | None = None,
        tolerance: float = D["tolerance"],
        tolerance_unit: str = D["tolerance_unit"],
        physical: str = D["physical"],
        physical_ckpt: str | None = D["physical_ckpt"],
        inpaint_ckpt: str | None = None,
        expansion: str | None = D["expansion"],
        rho_sharpness: float | None = D["rho_sharpness"],
        decoder_base: int = D["decoder_base"],
        decoder_depth: int = D["decoder_depth"],
        psi_init: str | None = D["psi_init"],
        lr: float = D["lr"],
        lr_decoder: float = D["lr_decoder"],
        alpha_a: float = D["alpha_a"],
        alpha_r: float = D["alpha_r"],
        phi_warmup_steps: int = D["phi_warmup_steps"],
        lr_warmup_steps: int = D["lr_warmup_steps"],
        perceptual_backbone: str = D["perceptual_backbone"],
        perceptual_weights: str | None = D["perceptual_weights"],
        pixel_weight: float = D["pixel_weight"],
        instrument_balance: float = D["instrument_balance"],
        weight_decay: float = D["weight_decay"],
        decoupled_weight_decay: bool = D["decoupled_weight_decay"],
        lr_schedule: str = D["lr_schedule"],
        grad_clip: float | None = D["grad_clip"],
        select: str = D["select"],
        criteria: dict | None = D["criteria"],
        xb_cache: str = D["xb_cache"],
        xb_cache_max_gb: float = D["xb_cache_max_gb"],
        backgroundizer: dict | None = None,
        physical_module: dict | None = None,
    ):
        super().__init__(robot, image_size, regressor=regressor, tolerance=tolerance, tolerance_unit=tolerance_unit,
                         lr=lr, weight_decay=weight_decay, lr_schedule=lr_schedule, grad_clip=grad_clip,
                         decoupled_weight_decay=decoupled_weight_decay, select=select, criteria=criteria,
                         psi_init=psi_init)
        self.save_hyperparameters()
        if expansion:  # today's name; an unknown one fails before any fitting
            self.hparams.expansion = canonical_expansion(expansion)
        psi = self.build_psi()
        rho = self.build_rho(physical_module) if physical == "analytic" or physical_module else None
        beta = self.build_beta(backgroundizer) if backgroundizer else None
        phi = UUNet(mask_channels=len(self.robot.instruments), base=decoder_base, depth=decoder_depth)
        self.model = KinematicBottleneck(psi, rho, beta, phi)
        self.loss_r = PerceptualLoss(backbone=perceptual_backbone, weights=perceptual_weights, defer_weights=True,
                                     pixel_weight=pixel_weight)
        if not 0.0 <= instrument_balance <= 1.0:
            raise UsageError(f"stage.task.instrument_balance={instrument_balance}: expected a share in [0, 1]")
        self._cells: dict[bytes, torch.Tensor] = {}  # k_s bytes -> (I, rows, cols): reconstruction_weight
        self.frozen_phi = FrozenCopies(self.criteria_spec["frozen_epochs"])  # not parameters of the task
        # x_b of each dataset frame, computed once per fit (tasks/background_cache.py); "off": every step
        self.backgrounds = None if xb_cache == OFF else BackgroundCache(xb_cache, xb_cache_max_gb * 1e9)

    # -- parts -----------------------------------------------------------------------------
    @property
    def psi(self):
        return self.model.psi

    @property
    def method(self) -> str:
        return "ours"

    def build_rho(self, architecture: dict | None):
        hp = self.hparams
        return build_rho(hp.physical, self.robot, self.image_size, hp.rho_sharpness, architecture)

    def build_beta(self, spec: dict) -> Backgroundizer:
        """beta (frozen) from its architecture: ``{base, depth}`` and the expansion options of an InpaintTask."""
        inpainter = PartialConvUNet(in_channels=3, base=int(spec["base"]), depth=int(spec["depth"]))
        beta = Backgroundizer(self.robot, self.image_size, inpainter, **expansion_options(spec))
        return beta.eval().requires_grad_(False)

    def setup_fit(self) -> None:
        """Load what a fit starts from: psi's and Gamma's pretrained weights, and the frozen
        stages from their checkpoints (once; a resumed fit's checkpoint then restores them)."""
        super().setup_fit()
        self.loss_r.load_pretrained()
        hp = self.hparams
        if self.model.beta is None:
            if not hp.inpaint_ckpt:
                raise UsageError("stage=bottleneck needs stage.task.inpaint_ckpt=PATH (an InpaintTask checkpoint)")
            inp, state = stage_state(hp.inpaint_ckpt, "InpaintTask", "stage.task.inpaint_ckpt", self.image_size)
            hp.backgroundizer = {"base": inp["base"], "depth": inp["depth"], **expansion_options(inp)}
            if hp.expansion:  # beta cuts another hole than its inpainter was trained on
                hp.backgroundizer["expansion"] = hp.expansion
            self.model.beta = self.build_beta(hp.backgroundizer).to(self.device)
            self.model.beta.inpainter.load_state_dict(sub_state(state, "backgroundizer.inpainter."))
        if self.model.rho is None:  # physical=learned, first fit
            if not hp.physical_ckpt:
                raise UsageError("physical=learned needs stage.task.physical_ckpt=PATH (a PhysicalModuleTask checkpoint)")
            php, state = stage_state(hp.physical_ckpt, "PhysicalModuleTask", "stage.task.physical_ckpt", self.image_size)
            hp.physical_module = architecture_of(php)
            self.model.rho = self.build_rho(hp.physical_module).to(self.device)
            self.model.rho.net.load_state_dict(sub_state(state, "net."))

    def on_fit_start(self) -> None:
        if self.backgrounds is not None:  # one fit's beta, one fit's frames
            self.backgrounds.clear()

    def background_of(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """(x_b (B, 3, H, W), hole (B, 1, H, W)) of a batch of dataset frames: from the cache
        where it holds them (``frame`` ids, items not ``augmented``), else computed by beta."""
        x, ks = batch["image"], batch["ks"]
        if self.backgrounds is None or "frame" not in batch:
            return self.model.background(x, ks)
        return self.backgrounds.backgrounds(self.model.background, x, ks, batch["frame"], batch.get("augmented"))

    def train(self, mode: bool = True):
        super().train(mode)
        # Frozen parts stay in eval mode (BatchNorm statistics must not drift).
        for frozen in (self.model.beta, self.model.rho, self.loss_r):
            if frozen is not None:
                frozen.eval()
        return self

    # -- steps -------------------------------------------------------------------------------
    def training_step(self, batch: dict, batch_idx: int) -> None:
        opt_psi, opt_phi = self.optimizers()
        l_a, l_r, loss_psi, loss_both = self.step_losses(batch)
        if torch.isfinite(loss_psi):
            opt_psi.zero_grad(set_to_none=True)
            opt_phi.zero_grad(set_to_none=True)
            self.manual_backward(loss_both)
            for opt, scale in ((opt_psi, self.psi_lr_scale()), (opt_phi, 1.0)):  # 1. regressor, 2. decoder
                self.clip(opt)
                with scaled_lr(opt, scale):
                    opt.step()
        else:  # skip both steps
            self.count_skipped_step()
        # L_r of this forward: at psi's masks with phi before its step, what both steps minimise
        n = batch["image"].shape[0]
        self.log_dict({"train/loss_a": l_a, "train/loss_psi": loss_psi}, on_step=True, on_epoch=True, batch_size=n)
        self.log("train/loss_r", l_r, prog_bar=True, on_step=True, on_epoch=True, batch_size=n)

    def step_losses(self, batch: dict) -> tuple[torch.Tensor, ...]:
        """``(L_a, L_r, loss_psi, loss_both)`` of a training batch.

        The two optimiser steps of the paper's alternation, from one forward and one backward:
        phi's step minimises L_r at psi's masks (detached) with phi as it was before psi's step,
        which is exactly this forward (psi's step does not change phi). So ``loss_both =
        alpha_a L_a + L_r`` is backpropagated with the gradient that leaves phi towards m_hat
        scaled by alpha_r: psi receives d loss_psi / d psi (step 1) and phi d L_r / d phi
        (step 2), as two separate passes would give them (tests/test_bottleneck_step.py), for one
        decoder forward and backward instead of two.
        """
        x = batch["image"]
        alpha_a, alpha_r = self.hparams.alpha_a, self.hparams.alpha_r
        if self.phi_warming_up():  # psi on L_a alone; phi learns L_r at psi's masks as always
            alpha_r = 0.0
        out = self.model(x, batch["ks"], mask_grad_scale=alpha_r, x_b=self.background_of(batch)[0])
        l_a = self.loss_a(out.k_hat, batch["ks_norm"])
        l_r = self.loss_r(out.x_hat, x, self.reconstruction_weight(batch["ks"]))
        return l_a, l_r, alpha_a * l_a + alpha_r * l_r, alpha_a * l_a + l_r

    @torch.no_grad()
    def reconstruction_weight(self, ks: torch.Tensor) -> torch.Tensor | None:
        """The per-pixel weight of the training L_r (``instrument_balance``; None at 0, the paper's
        mean over the image): each instrument's share spread over the grid cells of beta's hole
        that its silhouette at k_s touches (:mod:`strasnet.losses.instrument_balance`). The cells
        of each k_s are rendered once and kept (a few bytes a frame; they depend on k_s alone)."""
        balance = self.hparams.instrument_balance
        if not balance:
            return None
        keys = [row.tobytes() for row in ks.detach().float().cpu().numpy()]
        todo = [i for i, key in enumerate(keys) if key not in self._cells]
        if todo:
            cells = instrument_cells(self.eval_renderer.hard(ks[todo]), *self.model.beta.grid).cpu()
            self._cells.update((keys[i], c) for i, c in zip(todo, cells))
        cells = torch.stack([self._cells[key] for key in keys]).to(ks.device)
        return instrument_balance_weight(cells_to_regions(cells, *self.image_size), balance)

    def completed_batches(self) -> int | None:
        """Training batches completed in this fit (a resumed fit counts those before it); None
        outside a trainer."""
        trainer = self._trainer
        return None if trainer is None else trainer.fit_loop.epoch_loop.batch_progress.total.completed

    def psi_lr_scale(self) -> float:
        """The factor on psi's scheduled learning rate: (b + 1) / ``lr_warmup_steps`` at the fit's
        b-th batch, 1 after them. A fit started from a trained psi (``psi_init``) restarts Adam:
        its first steps, before Adam's moments settle, move every weight by about the full rate."""
        n, done = self.hparams.lr_warmup_steps, self.completed_batches()
        return 1.0 if not n or done is None else min(1.0, (done + 1) / n)

    def phi_warming_up(self) -> bool:
        """Within the first ``phi_warmup_steps`` training batches of the fit (a resumed fit counts
        the batches before it): L_r's gradient does not reach psi until phi has learnt to draw
        from the masks (a fresh phi's reconstruction pulls psi anywhere)."""
        done = self.completed_batches()
        return bool(self.hparams.phi_warmup_steps) and done is not None and done < self.hparams.phi_warmup_steps

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        x = batch["image"]
        out = self.model(x, batch["ks"], x_b=self.background_of(batch)[0])  # beta once per frame and fit
        l_a = self.loss_a(out.k_hat, batch["ks_norm"])
        l_r = self.loss_r(out.x_hat, x)
        # mean |x_hat - x| on the image (label-free): how well phi keeps colour and brightness
        pixel_l1 = (out.x_hat.float() - x.float()).abs().mean()
        self.log_dict({"val/loss_a": l_a, "val/loss_r": l_r, "val/pixel_l1": pixel_l1}, sync_dist=True,
                      batch_size=x.shape[0])
        select = self.hparams.alpha_a * l_a + self.hparams.alpha_r * l_r
        losses = {"select": select, "loss_r": l_r, **self.frozen_reconstruction(out, x, batch_idx)}
        fg = foreground(x, out.x_b, self.criteria_spec["fg_threshold"])  # (B, 1, H, W)
        self.criteria.agree("fg", union(out.m_hat), fg)
        self.update_validation(batch, out.k_hat, losses)
        if batch_idx == 0:
            ks_mask = self.eval_renderer.hard(batch["ks"]).float()
            self.log_image_grid("val/image_ks_pred_xb_recon", [x, ks_mask, out.m_hat, out.x_b, out.x_hat])

    # -- label-free criteria of the bottleneck (docs/criteria.md) ------------------------------
    def criteria_layout(self) -> tuple[list[str], dict[str, tuple[str, str]]]:
        means, agreements = super().criteria_layout()
        frozen = [f"loss_r_frozen{e}" for e in self.criteria_spec["frozen_epochs"]]
        return [*means, "loss_r", *frozen], {**agreements, "mask_fg": ("fg", "iou"), "dice_fg": ("fg", "dice")}

    def frozen_reconstruction(self, out, x: torch.Tensor, batch_idx: int) -> dict[str, torch.Tensor]:
        """``loss_r_frozen<e>``: L_r of phi as it was at the validation of epoch e (the copy is
        taken at that validation's first batch, EMA weights swapped in) fed this epoch's m_hat;
        NaN before epoch e."""
        if batch_idx == 0 and not (self._trainer is not None and self.trainer.sanity_checking):
            self.frozen_phi.take(self.model.phi, self.current_epoch)
        nan = torch.tensor(float("nan"), device=x.device)
        losses = {f"loss_r_frozen{e}": nan for e in self.frozen_phi.epochs}
        for e, phi in self.frozen_phi.items(x.device):
            losses[f"loss_r_frozen{e}"] = self.loss_r(phi(out.m_hat, out.x_b), x)
        return losses

    def criteria_state(self) -> dict[str, Any]:
        return {**super().criteria_state(), "frozen_phi": self.frozen_phi.state()}

    def load_criteria_state(self, state: dict[str, Any]) -> None:
        super().load_criteria_state(state)
        self.frozen_phi.load_state(state.get("frozen_phi", {}), self.model.phi)

    def configure_optimizers(self):
        opt_psi, s_psi = self.make_optimizer(self.model.psi.parameters(), self.lr)
        opt_phi, s_phi = self.make_optimizer(self.model.phi.parameters(), self.hparams.lr_decoder)
        if s_psi is None:
            return [opt_psi, opt_phi]
        return [opt_psi, opt_phi], [s_psi, s_phi]
