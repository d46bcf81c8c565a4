"""What every stage's LightningModule shares: plain hyper-parameters, the checkpoint's own
description of what it holds, image grids for TensorBoard, and result files.

A task builds all its modules from its hyper-parameters in ``__init__`` (so that
``Task.load_from_checkpoint(path, weights_only=True)`` rebuilds it with no other file present);
files it needs only to *start* a fit (pretrained weights, frozen stages' checkpoints) are read in
:meth:`setup_fit`, called by ``setup("fit")``. Their weights then travel inside the task's own
checkpoint.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import lightning as L
import torch
from lightning.pytorch.loggers import TensorBoardLogger
from torchvision.utils import make_grid

import strasnet
from strasnet.result_files import write_pair
from strasnet.robot.config import Robot, robot_from_dict

# Version of the checkpoint layout written under the "strasnet" key (tasks/checkpoint.py reads 1
# too: the files of strasnet 0.1, which had no such key).
CHECKPOINT_FORMAT = 2
INFO_KEY = "strasnet"


class BaseTask(L.LightningModule):
    """A stage of the pipeline; ``stage`` is its name in ``conf/stage/``."""

    stage: str = ""

    def __init__(self, robot: dict, image_size: Sequence[int]):
        super().__init__()
        self.robot: Robot = robot_from_dict(robot)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.camera = self.robot.camera.resized(*self.image_size)
        # Where `strasnet test` writes results.json / results.md (set by the runner).
        self.results_dir: Path | None = None

    # -- what a checkpoint says it is ---------------------------------------------------
    def describe(self) -> dict[str, Any]:
        """The facts written into every checkpoint under ``"strasnet"``."""
        return {
            "format": CHECKPOINT_FORMAT,
            "task": type(self).__name__,
            "stage": self.stage,
            "robot": self.robot.name,
            "instruments": list(self.robot.instrument_names),
            "joints": list(self.robot.joints.names),
            "image_size": list(self.image_size),
            "strasnet_version": strasnet.__version__,
        }

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint[INFO_KEY] = self.describe()

    def setup(self, stage: str) -> None:
        if stage == "fit":
            self.setup_fit()

    def setup_fit(self) -> None:
        """Read what only a fit needs (pretrained weights, frozen stages); nothing by default."""

    # -- logging -------------------------------------------------------------------------
    def log_image_grid(self, tag: str, columns: Sequence[torch.Tensor], max_rows: int = 6) -> None:
        """Log rows of [col_0 | col_1 | ...] (each (B, C, H, W) in [0, 1]) to TensorBoard."""
        tb = next((lg for lg in self.loggers if isinstance(lg, TensorBoardLogger)), None)
        if tb is None:
            return
        rows = []
        n = min(max_rows, columns[0].shape[0])
        for i in range(n):
            for col in columns:
                img = col[i].detach().float().cpu().clamp(0, 1)
                if img.shape[0] == 1:
                    img = img.expand(3, -1, -1)
                elif img.shape[0] == 2:  # two instruments: red / green
                    img = torch.cat([img, torch.zeros_like(img[:1])], 0)
                elif img.shape[0] > 3:  # more instruments: their union
                    img = img.amax(0, keepdim=True).expand(3, -1, -1)
                rows.append(img)
        grid = make_grid(rows, nrow=len(columns), padding=2, pad_value=1.0)
        tb.experiment.add_image(tag, grid, global_step=self.global_step)

    # -- results -------------------------------------------------------------------------
    def write_results(self, results: dict, markdown: str) -> None:
        """Write results.json and results.md atomically into ``results_dir`` (if set)."""
        if self.results_dir is None or not self.trainer.is_global_zero:
            return
        write_pair(self.results_dir, "results", results, markdown)
