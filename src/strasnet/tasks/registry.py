"""How the runner builds and reloads stages: the arguments a task gets from its DataModule, the
task classes by name, restoring a task from its checkpoint, and what `strasnet test` runs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
from omegaconf import DictConfig, OmegaConf

from strasnet.console import route_lightning
from strasnet.errors import UsageError
from strasnet.tasks.base import BaseTask
from strasnet.tasks.baseline import BaselineTask
from strasnet.tasks.bottleneck import BottleneckTask
from strasnet.tasks.checkpoint import checkpoint_bytes, expect_task, info, read_checkpoint
from strasnet.tasks.evaluate import EvaluationTask
from strasnet.tasks.inpaint import InpaintTask
from strasnet.tasks.physical import PhysicalModuleTask

TASKS: dict[str, type[BaseTask]] = {
    cls.__name__: cls for cls in (PhysicalModuleTask, InpaintTask, BaselineTask, BottleneckTask)
}
TASK_OF_STAGE = {cls.stage: name for name, cls in TASKS.items()}
route_lightning()  # Lightning is imported: in the `strasnet` application, its lines go to the run's log


def task_kwargs(cfg: DictConfig, datamodule: L.LightningDataModule) -> dict[str, Any]:
    """The robot and image size come from the data (a dataset on disk carries its own robot)."""
    robot = datamodule.robot
    return {"robot": robot.to_dict(), "image_size": list(datamodule.image_size)}


def load_task(path: str | Path, expected: str | None = None, asked: str = "") -> BaseTask:
    """The task a checkpoint holds, rebuilt from it alone (Lightning's ``load_from_checkpoint``
    with ``weights_only=True``; a strasnet 0.1 file is upgraded in memory first). ``expected``: the
    task class the command asked for (``asked`` names the option), else a one-line error."""
    ckpt = read_checkpoint(path)
    meta = info(ckpt)
    if expected is not None:
        expect_task(meta, expected, path, asked)
    cls = TASKS[meta["task"]]
    # Lightning reads the file itself; give it the checked (and, for 0.1 files, upgraded) content.
    ckpt.setdefault("pytorch-lightning_version", L.__version__)
    task = cls.load_from_checkpoint(checkpoint_bytes(ckpt), map_location="cpu", weights_only=True)
    task.eval()
    return task


def build_test_task(cfg: DictConfig, datamodule: L.LightningDataModule) -> L.LightningModule:
    """What `strasnet test` runs: a regressor stage is evaluated beside the raw k_s (its row named
    by the checkpoint, not the command line); the frozen stages test themselves."""
    name = cfg.stage.name
    common = task_kwargs(cfg, datamodule)
    common["dataset_name"] = str(getattr(datamodule, "root", "") or "")
    if name == "evaluate":
        spec = OmegaConf.to_container(cfg.stage.task, resolve=True)
        spec.pop("_target_")
        return EvaluationTask(**common, **spec)
    if not cfg.get("ckpt"):
        raise UsageError(f"strasnet test stage={name} needs ckpt=PATH (a checkpoint of that stage)")
    expected = TASK_OF_STAGE.get(name)
    if name in ("bottleneck", "baseline"):
        meta = info(read_checkpoint(cfg.ckpt))
        expect_task(meta, expected, cfg.ckpt, f"stage={name}")
        return EvaluationTask(**common, methods={meta["method"]: cfg.ckpt})
    return load_task(cfg.ckpt, expected, f"stage={name}")
