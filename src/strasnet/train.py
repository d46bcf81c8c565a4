"""Running a stage: `run_fit` / `run_test` on a composed configuration, the Hydra entry points of
`strasnet fit` / `strasnet test`, and the in-process run of a stage for the multi-stage jobs.

Every stage runs through :func:`run_fit` / :func:`run_test`, from wherever it is started:

- `strasnet fit|test ARGS`: :func:`hydra_command` hands ARGS to Hydra's own parser and runner,
  which call :func:`fit_main` / :func:`test_main` with the composed config (``sys.argv`` is
  read, never rewritten);
- a multi-stage job (the protocol of `make demo` and of the accuracy benchmark, a cv fold):
  :func:`run_stage` composes the stage's config with Hydra's compose API (:func:`compose_stage`)
  and runs it in a given folder (:func:`stage_job`), writing what a `strasnet fit` run writes.

The config (``conf/config.yaml``) names a stage, whose config names its LightningModule
(``stage.task``) and DataModule (``data``); modules receive plain values, never the config.
"""

from __future__ import annotations

import copy
import json
import logging
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, Sequence

import hydra
import lightning as L
import torch
from hydra import compose, initialize_config_dir, version

# Hydra's own command line: no public API parses a given list, and @hydra.main runs these two.
from hydra._internal.utils import _run_hydra, get_args_parser
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import configure_log, env_override
from hydra.types import RunMode
from lightning.pytorch.callbacks import ModelCheckpoint
from omegaconf import DictConfig, OmegaConf, open_dict

from strasnet.data.order import SamplerEpoch
from strasnet.errors import UserError, signals_to_lightning
from strasnet.inference.model_file import export_model
from strasnet.inference.runtime import cpu_bf16_flags
from strasnet.paths import CONF_DIR
from strasnet.result_files import write_json
from strasnet.tasks.interrupt import Interruption, deferred, user_errors_of_run
from strasnet.tasks.precision import ChannelsLast, resolve_channels_last, resolve_precision
from strasnet.tasks.processes import InProcessDevicesError, refuse_child_processes  # noqa: F401 (re-exported)
from strasnet.tasks.registry import build_test_task, task_kwargs
from strasnet.tasks.resume import (LAST, AtomicCheckpointIO, RandomState, keep_csv_history, prepare_checkpoint_dir,
                                   resume_checkpoint)
from strasnet.tasks.regression import RegressionTask
from strasnet.tasks.bottleneck import BottleneckTask

MODEL_FILE = "model.pt"  # next to checkpoints/ in a regressor's run folder: `strasnet export` of best_ckpt

log = logging.getLogger("strasnet")

VERSION_BASE = "1.3"
HYDRA_ARGS = dict(version_base=VERSION_BASE, config_path=str(CONF_DIR), config_name="config")
# The root config of each entry point; a stage run's hydra.job.name (its log: <run>/train.log).
CONFIG_NAMES = {"fit": "config", "test": "test"}
JOB_NAME = "train"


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
        "global_step": trainer.global_step,
        "resumed_from": str(resume_from) if resume_from else None,
        "precision": str(trainer.precision),
        "channels_last": any(isinstance(c, ChannelsLast) for c in trainer.callbacks),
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


def _in_multirun() -> bool:
    """A job of a `-m` multirun: its jobs share the process (basic launcher) or the command line."""
    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


@hydra.main(**HYDRA_ARGS)
def fit_main(cfg: DictConfig) -> float | None:
    with user_errors_of_run(Path(HydraConfig.get().runtime.output_dir), single_run=not _in_multirun()):
        return run_fit(cfg, in_process=_in_multirun())["best_score"]  # what Hydra sweepers (Optuna) optimise


@hydra.main(**{**HYDRA_ARGS, "config_name": CONFIG_NAMES["test"]})
def test_main(cfg: DictConfig) -> None:
    with user_errors_of_run(Path(HydraConfig.get().runtime.output_dir), single_run=not _in_multirun()):
        run_test(cfg, in_process=_in_multirun())


RUNS = {"fit": run_fit, "test": run_test}


def hydra_command(task_function: Callable[[DictConfig], object], config_name: str, args: Sequence[str]) -> None:
    """Run ``task_function`` on ``conf/<config_name>.yaml`` as ``@hydra.main`` does, with ``args``
    (overrides and Hydra's flags: ``-m``, ``--cfg job``, ...) in place of ``sys.argv[1:]``.

    Hydra names the job after the task function's module (``fit_main``: ``train``, the log file
    ``<run>/train.log``); ``sys.argv`` is left as it is (Lightning's DDP launcher re-runs it)."""
    version.setbase(VERSION_BASE)
    parser = get_args_parser()
    # Hydra prints an exception of the task with its traceback and exits; with HYDRA_FULL_ERROR it
    # raises it instead, so that the CLI shows a user's mistake as one line (cli.main).
    with env_override({"HYDRA_FULL_ERROR": "1"}):
        _run_hydra(args=parser.parse_args(list(args)), args_parser=parser, task_function=task_function,
                   config_path=str(CONF_DIR), config_name=config_name)
    if deferred:
        raise deferred.pop()


def hydra_overrides(args: Sequence[str]) -> list[str]:
    """The overrides of a Hydra command line, its flags (``-m``, ``--cfg job``, ...) left out."""
    return list(get_args_parser().parse_args(list(args)).overrides)


# --------------------------------------------------------------------------- in-process stages


def compose_config(config_name: str, overrides: Sequence[str], hydra_node: bool = False) -> DictConfig:
    """``conf/<config_name>.yaml`` composed with ``overrides`` (Hydra's compose API).

    Inside a Hydra job (a cv fold) the job's own Hydra, which reads ``conf/``, composes; elsewhere
    a Hydra for ``conf/`` is set up for the call (``initialize_config_dir`` puts back what was
    there before)."""
    gh = GlobalHydra.instance()
    if gh.is_initialized():
        sources = gh.config_loader().get_sources()
        if not any(s.provider == "main" and Path(s.path).resolve() == CONF_DIR.resolve() for s in sources):
            raise RuntimeError(f"a Hydra application with another configuration than {CONF_DIR} is running")
        return compose(config_name, overrides=list(overrides), return_hydra_config=hydra_node)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=VERSION_BASE, job_name=JOB_NAME):
        return compose(config_name, overrides=list(overrides), return_hydra_config=hydra_node)


def compose_stage(entry: str, overrides: Sequence[str], run_dir: str | Path) -> DictConfig:
    """The config of `strasnet <entry> <overrides> hydra.run.dir=<run_dir>`, hydra node included,
    completed as Hydra's run_job completes it before the task runs."""
    run_dir = Path(run_dir).resolve()
    # hydra.mode=RUN: the override Hydra's runner adds to a single run (hydra.yaml stays the same)
    overrides = [*overrides, f"hydra.run.dir={run_dir}", "hydra.mode=RUN"]
    cfg = compose_config(CONFIG_NAMES[entry], overrides, hydra_node=True)
    with open_dict(cfg.hydra):
        cfg.hydra.job.name = JOB_NAME
        cfg.hydra.runtime.output_dir = os.path.abspath(str(cfg.hydra.run.dir))
    return cfg


@contextmanager
def hydra_config(cfg: DictConfig) -> Iterator[None]:
    """``cfg`` (with its hydra node) as the Hydra config of the job while the block runs; the
    caller's (a cv fold's, or none) is put back afterwards. Hydra's API needs it: ``${hydra:...}``
    interpolations (``paths.output_dir``, ``paths.root_dir``) resolve from this one global."""
    instance = HydraConfig.instance()
    saved = instance.cfg
    instance.set_config(cfg)
    try:
        yield
    finally:
        instance.cfg = saved


@contextmanager
def stage_job(cfg: DictConfig) -> Iterator[DictConfig]:
    """Around a stage run in this process, what Hydra's run_job does around a task function: the
    run folder with ``.hydra/{config,hydra,overrides}.yaml``, logging to the console and to
    ``<run>/train.log``, ``hydra.job.env_set``. Yields the task config (the hydra node removed);
    the caller's logging and Hydra config (a cv fold's) are put back afterwards."""
    task_cfg = copy.deepcopy(cfg)
    with open_dict(task_cfg):
        del task_cfg["hydra"]
    root = logging.getLogger()
    saved_handlers, saved_level = root.handlers[:], root.level
    try:
        with hydra_config(cfg):
            out = Path(cfg.hydra.runtime.output_dir)
            out.mkdir(parents=True, exist_ok=True)
            configure_log(cfg.hydra.job_logging, cfg.hydra.verbose)
            if cfg.hydra.output_subdir is not None:
                folder = out / str(cfg.hydra.output_subdir)
                folder.mkdir(parents=True, exist_ok=True)
                for name, node in (("config.yaml", task_cfg), ("hydra.yaml", HydraConfig.instance().cfg),
                                   ("overrides.yaml", cfg.hydra.overrides.task)):
                    (folder / name).write_text(OmegaConf.to_yaml(node), encoding="utf-8")
            with env_override(cfg.hydra.job.env_set):
                yield task_cfg
    finally:  # the stage's console and train.log handlers out, the caller's back (reopened on use)
        for handler in root.handlers[:]:
            if handler not in saved_handlers:
                root.removeHandler(handler)
                handler.close()
        for handler in saved_handlers:
            root.addHandler(handler)
        root.setLevel(saved_level)


def run_stage(entry: str, overrides: Sequence[str], run_dir: str | Path) -> dict:
    """`strasnet <entry> <overrides> hydra.run.dir=<run_dir>` in this process; returns its summary
    (what it writes to fit.json) or its results (results.json)."""
    cfg = compose_stage(entry, overrides, run_dir)
    with stage_job(cfg) as task_cfg:
        summary = RUNS[entry](task_cfg, in_process=True)
    if not summary:
        raise RuntimeError(f"strasnet {entry} {' '.join(overrides)}: no results.json in {run_dir}")
    return summary
