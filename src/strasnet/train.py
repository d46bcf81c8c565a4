"""Hydra entry points behind `strasnet fit` and `strasnet test`.

The composed configuration (``conf/config.yaml``) names a stage; the stage's config names its
LightningModule (``stage.task``) and, through its defaults, its DataModule (``data``). Modules
receive plain values and objects, never the whole config.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import hydra
import lightning as L
from lightning.pytorch.callbacks import ModelCheckpoint
from omegaconf import DictConfig

from strasnet.paths import CONF_DIR

log = logging.getLogger("strasnet")

HYDRA_ARGS = dict(version_base="1.3", config_path=str(CONF_DIR), config_name="config")


def build_callbacks(cfg: DictConfig) -> list:
    return [hydra.utils.instantiate(c) for c in (cfg.get("callbacks") or {}).values() if c]


def build_loggers(cfg: DictConfig) -> list:
    return [hydra.utils.instantiate(c) for c in (cfg.get("logger") or {}).values() if c]


def build_datamodule(cfg: DictConfig) -> L.LightningDataModule:
    # The robot group is passed to DataModules that make their own data (pairs, backgrounds);
    # a dataset on disk carries its own robot in meta.yaml.
    return hydra.utils.instantiate(cfg.data, _convert_="all")


def build_task(cfg: DictConfig, datamodule: L.LightningDataModule) -> L.LightningModule:
    from strasnet.tasks.registry import task_kwargs

    extra = task_kwargs(cfg, datamodule)
    return hydra.utils.instantiate(cfg.stage.task, _convert_="all", **extra)


def build_trainer(cfg: DictConfig, testing: bool = False) -> L.Trainer:
    callbacks = build_callbacks(cfg)
    if testing:  # a test run saves no checkpoint
        callbacks = [c for c in callbacks if not isinstance(c, ModelCheckpoint)]
    return hydra.utils.instantiate(cfg.trainer, callbacks=callbacks, logger=build_loggers(cfg) or False)


def output_dir(cfg: DictConfig) -> Path:
    out = Path(cfg.paths.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    return out


def run_fit(cfg: DictConfig) -> dict:
    """Train the configured stage; returns the run summary also written to ``fit.json``."""
    L.seed_everything(cfg.seed, workers=True)
    datamodule = build_datamodule(cfg)
    task = build_task(cfg, datamodule)
    trainer = build_trainer(cfg)
    trainer.fit(task, datamodule=datamodule, ckpt_path=cfg.get("ckpt"))
    best_cb = next((c for c in trainer.checkpoint_callbacks if c.monitor), None)
    last_cb = next((c for c in trainer.checkpoint_callbacks if not c.monitor), None)
    summary = {
        "stage": cfg.stage.name,
        "output_dir": str(output_dir(cfg)),
        "best_ckpt": (best_cb.best_model_path or None) if best_cb else None,
        "last_ckpt": (last_cb.best_model_path or None) if last_cb else None,
        "monitor": cfg.stage.monitor,
        "best_score": _to_float(best_cb.best_model_score) if best_cb else None,
        "metrics": {k: _to_float(v) for k, v in trainer.callback_metrics.items()},
        "epochs": trainer.current_epoch,
        "global_step": trainer.global_step,
    }
    if trainer.is_global_zero:  # one summary per run, not one per DDP process
        (output_dir(cfg) / "fit.json").write_text(json.dumps(summary, indent=2))
    log.info("fit done: %s", json.dumps({k: summary[k] for k in ("best_ckpt", "best_score")}))
    return summary


def run_test(cfg: DictConfig) -> dict:
    """Evaluate on the test split; the task writes results.json / results.md to the run folder."""
    from strasnet.tasks.registry import build_test_task

    L.seed_everything(cfg.seed, workers=True)
    datamodule = build_datamodule(cfg)
    task = build_test_task(cfg, datamodule)
    task.results_dir = output_dir(cfg)
    trainer = build_trainer(cfg, testing=True)
    trainer.test(task, datamodule=datamodule)
    results_path = output_dir(cfg) / "results.json"
    return json.loads(results_path.read_text()) if results_path.exists() else {}


def _to_float(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


@hydra.main(**HYDRA_ARGS)
def fit_main(cfg: DictConfig) -> float | None:
    summary = run_fit(cfg)
    return summary["best_score"]  # Hydra sweepers (Optuna) optimise this value


@hydra.main(**{**HYDRA_ARGS, "config_name": "test"})
def test_main(cfg: DictConfig) -> None:
    run_test(cfg)


ENTRY_ENV = "STRASNET_ENTRY"
ENTRY_POINTS = {"fit": fit_main, "test": test_main}


def invoke(entry: str, args: list[str]) -> None:
    """Run the Hydra entry point ``entry`` (fit | test) with ``args`` as its command line.

    argv[0] is this file and the entry is kept in the environment: Lightning's DDP launcher starts
    the other ranks by running sys.argv[0] again with the same arguments (see ``__main__`` below).
    """
    import os
    import sys

    os.environ[ENTRY_ENV] = entry
    sys.argv = [__file__, *args]
    ENTRY_POINTS[entry]()


if __name__ == "__main__":
    # Re-entry point of the processes Lightning's DDP launcher starts.
    import os

    ENTRY_POINTS[os.environ.get(ENTRY_ENV, "fit")]()
