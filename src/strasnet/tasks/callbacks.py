"""Lightning callbacks of the regression stages: the EMA of the weights used for validation,
test and export, and the patience rule of the fits trained to their convergence.

:class:`WarmupEMA` is Lightning's ``WeightAveraging`` with an exponential average whose decay
grows with the number of updates n as ``min(decay, (1 + n) / (10 + n))``, so that a short CPU run
is not dominated by its initial weights (DESIGN: these trainings swing from epoch to epoch).
Lightning swaps the average in for every validation, saves it as the checkpoint's ``state_dict``
(the current weights go to ``current_model_state`` for resuming) and leaves it in the module when
fitting ends.

:class:`PatienceStopping` is Lightning's ``EarlyStopping`` with ``trainer.min_epochs`` honoured
as "never before": it stops at the first epoch at or past ``min_epochs`` whose last ``patience``
epochs brought no new best. Lightning's own callback latches ``trainer.should_stop`` when its
patience runs out inside the ``min_epochs`` window, so a fit whose metric then improves again is
still stopped the moment ``min_epochs`` is reached (Lightning-AI/pytorch-lightning#19966).
"""

from __future__ import annotations

from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import EarlyStopping, WeightAveraging


def ema_with_warmup(decay: float):
    """``avg_fn`` of ``torch.optim.swa_utils.AveragedModel``: EMA with the warm-up above.

    A tensor that did not change (the frozen stages, constant buffers) is kept exactly: the blend
    of two equal values could differ from them in the last bit."""

    def update(averaged: torch.Tensor, current: torch.Tensor, num_averaged: torch.Tensor) -> torch.Tensor:
        n = num_averaged.to(averaged.dtype) if averaged.is_floating_point() else num_averaged.float()
        d = ((1.0 + n) / (10.0 + n)).clamp(max=decay)  # a tensor on the model's device: no host sync
        return torch.where(averaged == current, averaged, averaged * d + current * (1.0 - d))

    return update


class WarmupEMA(WeightAveraging):
    """EMA of every weight of the task (psi; for the bottleneck also phi, whose average then
    reconstructs validation images from the averaged psi's masks)."""

    def __init__(self, decay: float = 0.99, device: Any = None):
        if not 0.0 < decay < 1.0:
            raise ValueError(f"callbacks.ema.decay: expected 0 < decay < 1, got {decay} (remove the callback for no EMA)")
        super().__init__(device=device, use_buffers=True, avg_fn=ema_with_warmup(decay))
        self.decay = decay

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        # Lightning calls callbacks' setup before the module's, which builds the frozen stages a
        # bottleneck reads when fitting starts: the averaged copy is made once those exist.
        pass

    def _build(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self._average_model is None:
            super().setup(trainer, pl_module, "fit")

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._build(trainer, pl_module)

    def on_load_checkpoint(self, trainer: L.Trainer, pl_module: L.LightningModule, checkpoint: dict) -> None:
        if trainer.state.fn == "fit":  # resuming: the average must exist to receive its state
            self._build(trainer, pl_module)
        super().on_load_checkpoint(trainer, pl_module, checkpoint)


class PatienceStopping(EarlyStopping):
    """``EarlyStopping`` whose verdict inside the ``trainer.min_epochs`` window is not latched
    (module docstring): there the trainer would ignore a stop anyway, so it is dropped and derived
    again at the next check; at or past ``min_epochs`` it stops exactly as ``EarlyStopping``."""

    def _run_early_stopping_check(self, trainer: L.Trainer) -> None:
        latched = trainer.should_stop  # set by someone else (an interruption, another callback)
        super()._run_early_stopping_check(trainer)
        # the check runs at the end of epoch current_epoch; the loop acts on it before the next
        if trainer.should_stop and not latched and trainer.current_epoch + 1 < (trainer.fit_loop.min_epochs or 0):
            trainer.should_stop = False
            self.stopped_epoch = 0
