"""What every stage's LightningModule shares: hyper-parameters, image grids, result files."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import lightning as L
import torch
from lightning.pytorch.loggers import TensorBoardLogger
from torchvision.utils import make_grid

from strasnet.robot.config import Robot, robot_from_dict


class BaseTask(L.LightningModule):
    """A stage of the pipeline. Subclasses set ``monitor`` / ``mode`` and build their parts in
    ``configure_models``; constructor arguments are plain values (saved as hyper-parameters, so
    a checkpoint alone rebuilds the task)."""

    monitor: str = "val/loss"
    mode: str = "min"

    def __init__(self, robot: dict, image_size: Sequence[int]):
        super().__init__()
        self.robot: Robot = robot_from_dict(robot)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.camera = self.robot.camera.resized(*self.image_size)
        # Where `strasnet test` writes results.json / results.md (set by the runner).
        self.results_dir: Path | None = None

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
                rows.append(img)
        grid = make_grid(rows, nrow=len(columns), padding=2, pad_value=1.0)
        tb.experiment.add_image(tag, grid, global_step=self.global_step)

    # -- results -------------------------------------------------------------------------
    def write_results(self, results: dict, markdown: str) -> None:
        """Write results.json and results.md atomically into ``results_dir`` (if set)."""
        if self.results_dir is None or not self.trainer.is_global_zero:
            return
        out = Path(self.results_dir)
        out.mkdir(parents=True, exist_ok=True)
        for name, text in (("results.json", json.dumps(results, indent=2)), ("results.md", markdown)):
            tmp = out / f".{name}.tmp"
            tmp.write_text(text)
            tmp.replace(out / name)
