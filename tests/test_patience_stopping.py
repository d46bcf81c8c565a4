"""PatienceStopping: the patience rule applies from trainer.min_epochs on, and a metric that
improves again inside the min_epochs window keeps the fit going (hand-computed schedules)."""

import lightning as L
import pytest
import torch
from torch.utils.data import DataLoader, TensorDataset

from strasnet.tasks.callbacks import PatienceStopping


class Scripted(L.LightningModule):
    """Logs ``val/select`` from a fixed list, one value per epoch; trains one weight on nothing."""

    def __init__(self, values):
        super().__init__()
        self.values = values
        self.w = torch.nn.Parameter(torch.zeros(1))

    def training_step(self, batch, batch_idx):
        return (self.w * batch[0]).sum()

    def validation_step(self, batch, batch_idx):
        self.log("val/select", float(self.values[self.current_epoch]))

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.0)


def epochs_run(values, patience, min_epochs, callback=PatienceStopping):
    data = DataLoader(TensorDataset(torch.ones(2, 1)), batch_size=2)
    stop = callback(monitor="val/select", mode="min", patience=patience, min_delta=0.0)
    trainer = L.Trainer(max_epochs=len(values), min_epochs=min_epochs, callbacks=[stop], logger=False,
                        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                        num_sanity_val_steps=0)
    trainer.fit(Scripted(values), data, data)
    return trainer.current_epoch


# best at epoch 1, no new best in epochs 2-4 (patience 3 runs out at epoch 4, inside min_epochs=6),
# new bests at 5 and 6, then none in 7-9: the rule stops after epoch 9 (10 epochs run)
RECOVERS = [5, 4, 4.5, 4.5, 4.5, 3.9, 3.8, 3.9, 3.9, 3.9, 3.9, 3.9, 3.9, 3.9]


def test_a_metric_that_improves_inside_the_min_epochs_window_is_trained_on():
    assert epochs_run(RECOVERS, patience=3, min_epochs=6) == 10


def test_lightnings_early_stopping_latches_and_stops_at_min_epochs():
    """The defect PatienceStopping removes (Lightning-AI/pytorch-lightning#19966); if Lightning
    fixes it, this test says so and PatienceStopping can go."""
    from lightning.pytorch.callbacks import EarlyStopping

    assert epochs_run(RECOVERS, patience=3, min_epochs=6, callback=EarlyStopping) == 6


@pytest.mark.parametrize("min_epochs, expected", [(0, 5), (3, 5), (8, 8)])
def test_without_a_recovery_it_stops_as_early_stopping_does(min_epochs, expected):
    """Best at epoch 1, none after: patience 3 runs out at epoch 4 (5 epochs run), or at
    min_epochs when that is later."""
    values = [5, 4, 4.5, 4.5, 4.5, 4.5, 4.5, 4.5, 4.5, 4.5, 4.5, 4.5]
    assert epochs_run(values, patience=3, min_epochs=min_epochs) == expected
