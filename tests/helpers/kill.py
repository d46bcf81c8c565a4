"""A callback that sends its own process a signal at a given training step, as a scheduler or a
user would: ``+callbacks.kill._target_=helpers.kill.KillAt +callbacks.kill.step=5
+callbacks.kill.signum=9`` (``when=save``: while the checkpoint of that step is being saved)."""

from __future__ import annotations

import os

import lightning as L


class KillAt(L.Callback):
    def __init__(self, step: int, signum: int = 9, when: str = "batch"):
        self.step, self.signum, self.when = int(step), int(signum), when

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if self.when == "batch" and trainer.global_step == self.step:
            os.kill(os.getpid(), self.signum)

    def on_save_checkpoint(self, trainer, pl_module, checkpoint) -> None:
        if self.when == "save" and trainer.global_step >= self.step:
            os.kill(os.getpid(), self.signum)
