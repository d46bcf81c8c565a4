"""Hydra as the application around a stage: the command line of `strasnet fit|test|cv` and the
in-process stages of the multi-stage jobs. Both end in :func:`strasnet.train.run_fit` /
:func:`~strasnet.train.run_test`.

- `strasnet fit|test ARGS`: :func:`hydra_command` hands ARGS to Hydra's own parser and runner,
  which call :func:`fit_main` / :func:`test_main` with the composed config (``sys.argv`` is read,
  never rewritten: Lightning's DDP launcher re-runs it);
- a multi-stage job (the protocol of `make demo` and of the accuracy benchmark, a cv fold):
  :func:`run_stage` composes the stage's config with Hydra's compose API (:func:`compose_stage`)
  and runs it in a given folder (:func:`stage_job`), writing what a `strasnet fit` run writes
  (``.hydra/{config,hydra,overrides}.yaml``, ``<run>/train.log``). The stage's config gets its
  run folder as a plain path: no global Hydra config is set for it.

A run's job name, the stem of its log file, is ``hydra.job.name`` in ``conf/hydra/default.yaml``.
"""

from __future__ import annotations

import copy
import functools
import logging
import os
import re
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, Sequence

from hydra import compose, initialize_config_dir, version

# Hydra's own command line on a given argument list: hydra-core has no public API that parses or
# runs one (@hydra.main reads sys.argv), so these two private functions are used, here only, with
# hydra-core pinned to the tested range in pyproject.toml.
from hydra._internal.utils import _run_hydra, get_args_parser
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import configure_log, env_override
from hydra.types import RunMode
from omegaconf import DictConfig, ListConfig, OmegaConf, open_dict

from strasnet.errors import Interrupted, UserError
from strasnet.paths import CONF_DIR
from strasnet.tasks.interrupt import user_errors_of_run
from strasnet.train import run_fit, run_test

VERSION_BASE = "1.3"
# The root config of each entry point.
CONFIG_NAMES = {"fit": "config", "test": "test"}
RUNS = {"fit": run_fit, "test": run_test}


def _in_multirun() -> bool:
    """A job of a `-m` multirun: its jobs share the process (basic launcher) or the command line."""
    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def fit_main(cfg: DictConfig) -> float | None:
    """The task of `strasnet fit`; returns what Hydra sweepers (Optuna) optimise."""
    with user_errors_of_run(Path(HydraConfig.get().runtime.output_dir)):
        return run_fit(cfg, in_process=_in_multirun())["best_score"]


def test_main(cfg: DictConfig) -> None:
    """The task of `strasnet test`."""
    with user_errors_of_run(Path(HydraConfig.get().runtime.output_dir)):
        run_test(cfg, in_process=_in_multirun())


def hydra_command(task_function: Callable[[DictConfig], object], config_name: str, args: Sequence[str]) -> None:
    """Run ``task_function`` on ``conf/<config_name>.yaml`` as ``@hydra.main`` does, with ``args``
    (overrides and Hydra's flags: ``-m``, ``--cfg job``, ...) in place of ``sys.argv[1:]``.

    A single run's user error (a :class:`UserError`, an OSError, an interruption) is raised here
    once Hydra has returned, so that the CLI shows it as one line without Hydra's "Error executing
    job" line above it; a multirun job's goes through Hydra, which ends the multirun with it."""
    caught: list[BaseException] = []

    @functools.wraps(task_function)
    def task(cfg: DictConfig) -> object:
        try:
            return task_function(cfg)
        except (UserError, OSError, Interrupted) as e:
            if _in_multirun():
                raise
            caught.append(e)
            return None

    version.setbase(VERSION_BASE)
    parser = get_args_parser()
    # Hydra prints any other exception (a bad override, a programming error) itself and exits 1,
    # unless HYDRA_FULL_ERROR is set (its only switch): then it reaches cli.main, which shows a
    # user's mistake as one line.
    with env_override({"HYDRA_FULL_ERROR": "1"}):
        _run_hydra(args=parser.parse_args(list(args)), args_parser=parser, task_function=task,
                   config_path=str(CONF_DIR), config_name=config_name)
    if caught:
        raise caught[0]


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
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=VERSION_BASE):
        return compose(config_name, overrides=list(overrides), return_hydra_config=hydra_node)


def compose_stage(entry: str, overrides: Sequence[str], run_dir: str | Path) -> DictConfig:
    """The config of `strasnet <entry> <overrides> hydra.run.dir=<run_dir>`, hydra node included,
    completed as Hydra's run_job completes it before the task runs."""
    run_dir = Path(run_dir).resolve()
    # hydra.mode=RUN: the override Hydra's runner adds to a single run (hydra.yaml stays the same)
    overrides = [*overrides, f"hydra.run.dir={run_dir}", "hydra.mode=RUN"]
    cfg = compose_config(CONFIG_NAMES[entry], overrides, hydra_node=True)
    with open_dict(cfg.hydra):
        cfg.hydra.runtime.output_dir = os.path.abspath(str(cfg.hydra.run.dir))
    return cfg


HYDRA_VALUE = re.compile(r"\$\{hydra:([\w.]+)\}")


def plain_hydra_values(node: DictConfig | ListConfig, hydra_node: DictConfig) -> None:
    """Every ``${hydra:KEY}`` in ``node`` (``paths.output_dir``) replaced, in place, by KEY's value
    in ``hydra_node``: the config then resolves without a global Hydra config."""
    raw = OmegaConf.to_container(node, resolve=False)
    for key, value in raw.items() if isinstance(raw, dict) else enumerate(raw):
        if isinstance(value, (dict, list)):
            plain_hydra_values(node[key], hydra_node)
        elif isinstance(value, str) and HYDRA_VALUE.search(value):
            whole = HYDRA_VALUE.fullmatch(value)
            node[key] = (OmegaConf.select(hydra_node, whole.group(1)) if whole else
                         HYDRA_VALUE.sub(lambda m: str(OmegaConf.select(hydra_node, m.group(1))), value))


@contextmanager
def stage_job(cfg: DictConfig) -> Iterator[DictConfig]:
    """Around a stage run in this process, what Hydra's run_job does around a task function: the
    run folder with ``.hydra/{config,hydra,overrides}.yaml``, logging to the console and to
    ``<run>/<hydra.job.name>.log``, ``hydra.job.env_set``. Yields the task config: the hydra node
    removed, its ``${hydra:...}`` values plain (the run folder). The caller's logging (a cv fold's)
    is put back afterwards."""
    saved_cfg = copy.deepcopy(cfg)
    with open_dict(saved_cfg):
        del saved_cfg["hydra"]
    task_cfg = copy.deepcopy(saved_cfg)
    plain_hydra_values(task_cfg, cfg.hydra)
    root = logging.getLogger()
    saved_handlers, saved_level = root.handlers[:], root.level
    try:
        out = Path(cfg.hydra.runtime.output_dir)
        out.mkdir(parents=True, exist_ok=True)
        configure_log(cfg.hydra.job_logging, cfg.hydra.verbose)
        if cfg.hydra.output_subdir is not None:
            folder = out / str(cfg.hydra.output_subdir)
            folder.mkdir(parents=True, exist_ok=True)
            for name, node in (("config.yaml", saved_cfg), ("hydra.yaml", OmegaConf.masked_copy(cfg, "hydra")),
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
