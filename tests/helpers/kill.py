"""A callback that sends its own process a signal at a given training step, as a scheduler or a
user would: ``+callbacks.kill._target_=helpers.kill.KillAt +callbacks.kill.step=5
+callbacks.kill.signum=9``. ``when=write``: in the middle of writing the first checkpoint saved
at or after that step (the signal is sent while torch.save is pickling the checkpoint)."""

from __future__ import annotations

import os

import lightning as L


class _SignalWhenPickled:
    def __init__(self, signum: int):
        self.signum = signum

    def __reduce__(self):
        os.kill(os.getpid(), self.signum)
        return (int, (0,))


class KillAt(L.Callback):
    def __init__(self, step: int, signum: int = 9, when: str = "batch"):
        self.step, self.signum, self.when = int(step), int(signum), when

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if self.when == "batch" and trainer.global_step == self.step:
            os.kill(os.getpid(), self.signum)

    def on_save_checkpoint(self, trainer, pl_module, checkpoint) -> None:
        if self.when == "write" and trainer.global_step >= self.step:
            # after the state dict: torch.save has written part of the file when it gets here
            checkpoint["zz_signal"] = _SignalWhenPickled(self.signum)
