"""Running a stage: the builders of its parts (callbacks, loggers, DataModule, task, Trainer) and
:func:`run_fit` / :func:`run_test` on a composed configuration.

Every stage runs through them, from wherever it is started: `strasnet fit|test` (Hydra's command
line) and the in-process stages of the multi-stage jobs both come through
:mod:`strasnet.hydra_app`, which composes the config. The config (``conf/config.yaml``) names a
stage, whose config names its LightningModule (``stage.task``) and DataModule (``data``); modules
receive plain values, never the config.
"""

from __future__ import annotations

import copy
import json
import logging
from pathlib import Path

import hydra
import lightning as L
import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from omegaconf import DictConfig, open_dict

from strasnet.data.order import SamplerEpoch
from strasnet.errors import signals_to_lightning
from strasnet.inference.model_file import export_model
from strasnet.inference.runtime import cpu_bf16_flags
from strasnet.result_files import write_json
from strasnet.tasks.interrupt import Interruption
from strasnet.tasks.precision import ChannelsLast, resolve_channels_last, resolve_precision
from strasnet.tasks.processes import InProcessDevicesError, refuse_child_processes  # noqa: F401 (re-exported)
from strasnet.tasks.registry import build_test_task, task_kwargs
from strasnet.tasks.resume import (LAST, AtomicCheckpointIO, RandomState, keep_csv_history, prepare_checkpoint_dir,
                                   resume_checkpoint)
from strasnet.tasks.regression import RegressionTask
from strasnet.tasks.bottleneck import BottleneckTask

MODEL_FILE = "model.pt"  # next to checkpoints/ in a regressor's run folder: `strasnet export` of best_ckpt

log = logging.getLogger("strasnet")


def build_callbacks(cfg: DictConfig) -> list:
    return [hydra.utils.instantiate(c) for c in (cfg.get("callbacks") or {}).values() if c]


def build_loggers(cfg: DictConfig) -> list:
    return [hydra.utils.instantiate(c) for c in (cfg.get("logger") or {}).values() if c]


def build_datamodule(cfg: DictConfig) -> L.LightningDataModule:
    # The robot group is passed to DataModules that make their own data (pairs, backgrounds);
    # a dataset on disk carries its own robot in meta.yaml.
    return hydra.utils.instantiate(cfg.data, _convert_="all")


def build_task(cfg: DictConfig, datamodule: L.LightningDataModule) -> L.LightningModule:
    extra = task_kwargs(cfg, datamodule)
    return hydra.utils.instantiate(cfg.stage.task, _convert_="all", **extra)


def trainer_numerics(cfg: DictConfig, testing: bool = False) -> tuple[DictConfig, bool]:
    """``cfg.trainer`` with ``precision: auto`` resolved and ``channels_last`` taken out (its
    value is the second item); logs both choices and why, in one line (tasks/precision.py)."""
    tcfg = copy.deepcopy(cfg.trainer)
    accelerator, cuda = str(tcfg.get("accelerator", "auto")), torch.cuda.is_available()
    with open_dict(tcfg):
        asked_cl = tcfg.pop("channels_last", False)
        asked = tcfg.get("precision", "32-true")
        tcfg.precision, why = resolve_precision(asked, accelerator, cuda, cpu_bf16_flags(), testing)
    cl, why_cl = (False, "a test run fits nothing") if testing else resolve_channels_last(asked_cl, accelerator, cuda)
    log.info("precision %s (%s); channels_last %s (%s)", tcfg.precision, why, "on" if cl else "off", why_cl)
    return tcfg, cl


def build_trainer(cfg: DictConfig, testing: bool = False, in_process: bool = False) -> L.Trainer:
    callbacks = build_callbacks(cfg)
    tcfg, channels_last = trainer_numerics(cfg, testing)
    if testing:  # a test run saves no checkpoint
        callbacks = [c for c in callbacks if not isinstance(c, ModelCheckpoint)]
    else:  # resumable: random states in every checkpoint; the signal that stopped it
        callbacks = [ChannelsLast()] * channels_last + callbacks + [RandomState(), Interruption(), SamplerEpoch()]
    extra = {} if tcfg.get("plugins") else {"plugins": [AtomicCheckpointIO()]}
    trainer = hydra.utils.instantiate(tcfg, callbacks=callbacks, logger=build_loggers(cfg) or False, **extra)
    if in_process:
        refuse_child_processes(trainer)
    return trainer


def output_dir(cfg: DictConfig) -> Path:
    out = Path(cfg.paths.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    return out


def run_fit(cfg: DictConfig, in_process: bool = False) -> dict:
    """Train the configured stage; returns the run summary also written to ``fit.json``.

    ``resume=PATH|auto`` (or ``ckpt=PATH``) continues a fit from its checkpoint, with the same
    result as the uninterrupted fit (docs/reliability.md). SIGTERM / SIGINT stop it at the next
    step: fit.json says ``"status": "interrupted"`` and :class:`Interrupted` is raised.
    ``in_process``: other runs share this process (see :func:`refuse_child_processes`)."""
    L.seed_everything(cfg.seed, workers=True)
    datamodule = build_datamodule(cfg)
    if hasattr(datamodule, "check_split"):  # a broken dataset or an empty val split: before anything
        datamodule.check_split("fit")
    task = build_task(cfg, datamodule)
    trainer = build_trainer(cfg, in_process=in_process)
    best_cb = next((c for c in trainer.checkpoint_callbacks if c.monitor), None)
    last_cb = next((c for c in trainer.checkpoint_callbacks if not c.monitor), None)
    ckpt_dir = Path(last_cb.dirpath) if last_cb and last_cb.dirpath else output_dir(cfg) / "checkpoints"
    asked = "resume" if cfg.get("resume") else "ckpt"
    resume_from = resume_checkpoint(cfg.get(asked), ckpt_dir, type(task).__name__, f"{asked} of stage={cfg.stage.name}")
    if trainer.is_global_zero:
        prepare_checkpoint_dir(ckpt_dir, resume_from, resuming=bool(cfg.get("resume")))
        keep_csv_history(trainer, resume_from)
    interruption = next(c for c in trainer.callbacks if isinstance(c, Interruption))
    try:
        with signals_to_lightning():
            trainer.fit(task, datamodule=datamodule, ckpt_path=resume_from)
    except SystemExit:  # Lightning's SIGTERMException, or its sys.exit(1) after a KeyboardInterrupt
        if interruption.signum is None:
            raise
    summary = {
        "stage": cfg.stage.name,
        "status": "interrupted" if interruption.signum else "finished",
        "output_dir": str(output_dir(cfg)),
        "best_ckpt": (best_cb.best_model_path or None) if best_cb else None,
        "last_ckpt": str(ckpt_dir / LAST) if last_cb and (ckpt_dir / LAST).is_file() else None,
        "monitor": cfg.stage.monitor,
        "best_score": _to_float(best_cb.best_model_score) if best_cb else None,
        "metrics": {k: _to_float(v) for k, v in trainer.callback_metrics.items()},
        "epochs": trainer.current_epoch,
        "global_step": trainer.global_step,  # optimiser steps: the bottleneck's are psi's and phi's
        "train_batches": trainer.fit_loop.epoch_loop.batch_progress.total.completed,  # one psi step each
        "resumed_from": str(resume_from) if resume_from else None,
        "precision": str(trainer.precision),
        "channels_last": any(isinstance(c, ChannelsLast) for c in trainer.callbacks),
        # an EarlyStopping callback (e.g. the protocol's ceiling) ended the fit before max_epochs
        "stopped_early": bool(trainer.early_stopping_callback and trainer.early_stopping_callback.stopped_epoch),
        "model_file": None,
    }
    if trainer.is_global_zero:  # one summary per run, not one per DDP process
        if isinstance(task, RegressionTask) and summary["best_ckpt"]:  # the product of a regressor's fit
            # the bottleneck's file also carries rho, beta and phi: `predict` gives its fit score
            summary["model_file"] = str(export_model(summary["best_ckpt"], output_dir(cfg) / MODEL_FILE,
                                                     with_decoder=isinstance(task, BottleneckTask)))
        write_json(output_dir(cfg) / "fit.json", summary)
    if interruption.signum:
        raise interruption.error(trainer.global_step, output_dir(cfg), in_process)
    log.info("fit done: %s", json.dumps({k: summary[k] for k in ("best_ckpt", "best_score")}))
    return summary


def run_test(cfg: DictConfig, in_process: bool = False) -> dict:
    """Evaluate on the test split; the task writes results.json / results.md to the run folder."""
    L.seed_everything(cfg.seed, workers=True)
    datamodule = build_datamodule(cfg)
    if hasattr(datamodule, "check_split"):
        datamodule.check_split("test")
    task = build_test_task(cfg, datamodule)
    task.results_dir = output_dir(cfg)
    trainer = build_trainer(cfg, testing=True, in_process=in_process)
    trainer.test(task, datamodule=datamodule)
    results_path = output_dir(cfg) / "results.json"
    return json.loads(results_path.read_text()) if results_path.exists() else {}


def _to_float(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return None
