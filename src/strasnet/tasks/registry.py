"""How the runner builds and reloads stages: the arguments a task gets from its DataModule,
and loading a task (or a frozen stage) from a checkpoint with ``weights_only=True``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import hydra
import lightning as L
import torch
from omegaconf import DictConfig


def task_kwargs(cfg: DictConfig, datamodule: L.LightningDataModule) -> dict[str, Any]:
    """The robot and image size come from the data (a dataset on disk carries its own robot)."""
    robot = datamodule.robot
    return {"robot": robot.to_dict(), "image_size": list(datamodule.image_size)}


def read_checkpoint(path: str | Path) -> dict:
    """A Lightning checkpoint as plain tensors and containers (never unpickles code)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path}: no such file")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # corrupted file or one holding arbitrary objects
        raise ValueError(f"checkpoint {path}: cannot be read with weights_only=True ({e})") from e


def load_from_checkpoint(cls: type, path: str | Path, **overrides: Any) -> L.LightningModule:
    """Rebuild ``cls`` from the hyper-parameters stored in its checkpoint, then load the weights."""
    ckpt = read_checkpoint(path)
    hparams = dict(ckpt.get("hyper_parameters", {}))
    hparams.update(overrides)
    task = cls(**hparams)
    task.load_state_dict(ckpt["state_dict"])
    return task


def load_task(cfg: DictConfig, path: str | Path) -> L.LightningModule:
    """The configured stage's class, restored from ``path``."""
    cls = hydra.utils.get_class(cfg.stage.task._target_)
    return load_from_checkpoint(cls, path)


def load_frozen(cls: type, path: str | Path) -> torch.nn.Module:
    """A trained stage in eval mode with every parameter frozen (the paper freezes rho and beta)."""
    task = load_from_checkpoint(cls, path)
    task.eval()
    task.requires_grad_(False)
    return task


def regression_method_name(cfg: DictConfig) -> str:
    """The Table II row a trained regressor fills."""
    if cfg.stage.name == "bottleneck":
        return "ours"
    return "bsup_ks" if float(cfg.stage.task.tolerance) == 0.0 else "bsup_soft_ks"


def build_test_task(cfg: DictConfig, datamodule: L.LightningDataModule) -> L.LightningModule:
    """What `strasnet test` runs: a regressor stage is evaluated beside the raw k_s; the frozen
    stages test themselves from their checkpoint."""
    from omegaconf import OmegaConf

    from strasnet.tasks.evaluate import EvaluationTask

    name = cfg.stage.name
    common = task_kwargs(cfg, datamodule)
    common["dataset_name"] = str(getattr(datamodule, "root", "") or "")
    if name == "evaluate":
        spec = OmegaConf.to_container(cfg.stage.task, resolve=True)
        spec.pop("_target_")
        return EvaluationTask(**common, **spec)
    if not cfg.get("ckpt"):
        raise ValueError(f"strasnet test stage={name} needs ckpt=PATH (a checkpoint of that stage)")
    if name in ("bottleneck", "baseline"):
        return EvaluationTask(**common, methods={regression_method_name(cfg): cfg.ckpt})
    return load_task(cfg, cfg.ckpt)
