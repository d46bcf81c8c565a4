"""Every experiment composes with every stage it is meant for, and what it composes is accepted by
the classes it names: each ``_target_`` imports, each key is a constructor argument (the tasks and
DataModules reject unknown ones), and the trainer, DataModule and the cheaper tasks instantiate.

Which stages an experiment serves: ``smoke`` and ``demo`` all of them; ``paper_<dataset>`` the
stages that read the dataset without stage-specific values (baseline, evaluate; cv_fold for
in-vivo); ``paper_<dataset>_<stage>`` that stage (see conf/experiment/paper_semisynthetic.yaml).
The plugin configs (Optuna sweeper, SLURM launcher) are composed only where the plugins are
installed; their YAML is checked either way.
"""

from __future__ import annotations

import importlib.util
import inspect
import json
import subprocess
import sys
from pathlib import Path

import hydra
import lightning as L
import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import InstantiationException
from omegaconf import OmegaConf

from strasnet.paths import CONF_DIR
from strasnet.train import trainer_numerics

STAGES = ("physical", "inpaint", "baseline", "bottleneck", "evaluate")
PAPER_STAGE_FILES = ("physical", "inpaint", "bottleneck")
# Filled in by the runner from the data (strasnet.tasks.registry.task_kwargs), not by configs.
RUNNER_ARGS = {"robot", "image_size", "dataset_name"}


def stages_of(experiment: str) -> tuple[str, ...]:
    if not experiment.startswith("paper_"):
        return STAGES
    suffix = experiment.rsplit("_", 1)[-1]
    if suffix in PAPER_STAGE_FILES:
        return (suffix,)
    return ("baseline", "evaluate", "cv_fold") if experiment == "paper_invivo" else ("baseline", "evaluate")


EXPERIMENTS = sorted(p.stem for p in (CONF_DIR / "experiment").glob("*.yaml"))
CASES = [(e, s) for e in EXPERIMENTS for s in stages_of(e)]


def plugin_installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:  # the hydra_plugins namespace itself is absent
        return False


def compose_cfg(overrides: list[str], config_name: str = "config", hydra_cfg: bool = False):
    """The composed config; paths fixed so that it resolves outside a Hydra run."""
    GlobalHydra.instance().clear()
    paths = ["paths.root_dir=/tmp/strasnet-test-root", "paths.output_dir=/tmp/strasnet-test-root/run"]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name=config_name, overrides=[*paths, *overrides], return_hydra_config=hydra_cfg)


def accepted_arguments(cls: type) -> tuple[set[str], bool]:
    """Named constructor arguments of ``cls``, following ``**kwargs`` into the base classes it is
    handed on to; and whether the chain still ends in an open ``**kwargs``."""
    names: set[str] = set()
    for klass in cls.__mro__:
        if "__init__" not in vars(klass):
            continue
        params = inspect.signature(klass.__init__).parameters.values()
        names |= {p.name for p in params if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD) and p.name != "self"}
        if not any(p.kind == p.VAR_KEYWORD for p in params):
            return names, False
    return names, True


def assert_accepts(node, what: str) -> type:
    cls = hydra.utils.get_class(node._target_)
    names, open_kwargs = accepted_arguments(cls)
    keys = set(node.keys()) - {"_target_", "_convert_", "_partial_"}
    assert not open_kwargs or cls is L.Trainer, f"{what}: {cls.__name__} takes **kwargs; cannot check keys"
    assert keys <= names, f"{what}: {cls.__name__} does not take {sorted(keys - names)}"
    return cls


def test_every_experiment_is_exercised():
    assert {"smoke", "demo"} <= set(EXPERIMENTS)
    for ds in ("semisynthetic", "phantom", "invivo"):
        assert f"paper_{ds}" in EXPERIMENTS
        for stage in PAPER_STAGE_FILES:
            assert f"paper_{ds}_{stage}" in EXPERIMENTS


@pytest.mark.parametrize("experiment,stage", CASES)
def test_experiment_composes_and_its_targets_accept_every_key(experiment, stage, tmp_path):
    extra = ["stage.task.inpaint_ckpt=/nonexistent/inpaint.ckpt"] if stage == "bottleneck" else []
    extra += [] if stage in ("physical", "inpaint") else [f"data.root={tmp_path}"]
    cfg = compose_cfg([f"stage={stage}", f"experiment={experiment}", *extra],
                      "test" if stage == "evaluate" else "config")
    resolved = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    trainer_cfg = trainer_numerics(resolved)[0]  # precision: auto resolved, channels_last out, as the runner does
    assert_accepts(trainer_cfg, f"{experiment} trainer")
    data_cls = assert_accepts(resolved.data, f"{experiment} data")
    if stage != "cv_fold":
        task_node = OmegaConf.create({k: v for k, v in resolved.stage.task.items()})
        assert not (set(task_node) & RUNNER_ARGS), f"{experiment}: sets {set(task_node) & RUNNER_ARGS}"
        assert_accepts(task_node, f"{experiment} stage={stage} task")
    # The DataModule builds without touching its data (that happens in setup).
    dm = hydra.utils.instantiate(resolved.data, _convert_="all")
    assert isinstance(dm, data_cls) and isinstance(dm, L.LightningDataModule)
    # The trainer builds; a GPU setting is built for the CPU here, its other values kept.
    tr = OmegaConf.to_container(trainer_cfg)
    if tr.get("accelerator") == "gpu" and not torch.cuda.is_available():
        tr.update(accelerator="cpu", precision="32-true", sync_batchnorm=False)
    trainer = hydra.utils.instantiate(tr, logger=False, enable_checkpointing=False, enable_progress_bar=False)
    assert trainer.max_epochs == resolved.trainer.max_epochs


PAPER = {
    # stage, experiment, what the paper says (section IV-A)
    "physical": ("paper_semisynthetic_physical", {"trainer.max_epochs": 100, "data.batch_size": 64,
                                                  "stage.task.lr": 5e-4, "data.train_size": 100_000,
                                                  "data.test_size": 10_000, "stage.task.loss": "bce"}),
    "inpaint": ("paper_semisynthetic_inpaint", {"data.batch_size": 12, "stage.task.lr": 1e-3,
                                                "stage.task.grid": [6, 8], "stage.task.perceptual_backbone": "vgg16",
                                                "stage.task.perceptual_weights": "imagenet"}),
    "bottleneck": ("paper_semisynthetic_bottleneck", {"trainer.max_epochs": 100, "data.batch_size": 36,
                                                      "stage.task.lr": 5e-4, "stage.task.lr_decoder": 1e-5,
                                                      "stage.task.alpha_a": 10.0, "stage.task.alpha_r": 0.001,
                                                      "stage.task.perceptual_backbone": "vgg16",
                                                      "stage.task.regressor.backbone": "resnet50",
                                                      "stage.task.regressor.cut": "layer2",
                                                      "stage.task.regressor.weights": "imagenet",
                                                      "stage.task.physical": "learned"}),
    "baseline": ("paper_invivo", {"trainer.max_epochs": 100, "data.batch_size": 36,
                                  "stage.task.regressor.backbone": "resnet50", "stage.task.lr": 5e-4}),
}


@pytest.mark.parametrize("stage", sorted(PAPER))
def test_paper_experiments_hold_the_papers_numbers(stage):
    experiment, expected = PAPER[stage]
    extra = ["stage.task.inpaint_ckpt=x.ckpt"] if stage == "bottleneck" else []
    cfg = compose_cfg([f"stage={stage}", f"experiment={experiment}", *extra])
    assert list(cfg.data.image_size) == [570, 760]
    assert cfg.trainer.accelerator == "gpu"
    for key, value in expected.items():
        got = OmegaConf.select(cfg, key)
        got = list(got) if OmegaConf.is_list(got) else got
        assert got == value, f"{experiment}: {key} = {got}, paper {value}"


def test_dataset_experiments_choose_their_data_and_phantom_backgrounds_are_augmented():
    assert compose_cfg(["stage=baseline", "experiment=paper_phantom"]).data._target_.endswith("PhantomDataModule")
    inv = compose_cfg(["stage=bottleneck", "experiment=paper_invivo_bottleneck", "stage.task.inpaint_ckpt=x"])
    assert inv.data._target_.endswith("InVivoDataModule")
    ph = compose_cfg(["stage=inpaint", "experiment=paper_phantom_inpaint"])
    assert ph.data._target_.endswith("BackgroundsDataModule") and ph.data.augment == "heavy"
    # the frozen stages keep their own data under every paper experiment
    assert compose_cfg(["stage=physical", "experiment=paper_invivo_physical"]).data._target_.endswith("PairsDataModule")


def test_ddp_trainer_config_is_lightnings():
    cfg = compose_cfg(["stage=baseline", "trainer=ddp"])
    trainer_cfg = trainer_numerics(cfg)[0]
    assert_accepts(trainer_cfg, "trainer=ddp")
    assert trainer_cfg.strategy.startswith("ddp") and trainer_cfg.accelerator == "gpu"
    tr = OmegaConf.to_container(trainer_cfg, resolve=True)
    tr.update(accelerator="cpu", precision="32-true", devices=2)  # the same strategy on CPU processes
    trainer = hydra.utils.instantiate(tr, logger=False, enable_checkpointing=False)
    assert type(trainer.strategy).__name__ == "DDPStrategy" and trainer.num_devices == 2


def test_slurm_launcher_config():
    raw = OmegaConf.load(CONF_DIR / "hydra" / "launcher" / "slurm.yaml")
    assert "submitit_slurm" in raw.defaults and raw.gpus_per_node == 1 and raw.tasks_per_node == 1
    if not plugin_installed("hydra_plugins.hydra_submitit_launcher"):
        pytest.skip("hydra-submitit-launcher is not installed (pip install -e '.[cluster]')")
    cfg = compose_cfg(["stage=baseline", "hydra/launcher=slurm"], hydra_cfg=True)
    assert cfg.hydra.launcher._target_.endswith("SlurmLauncher")


@pytest.mark.parametrize(
    "experiment,stage",
    [("smoke", "physical"), ("smoke", "inpaint"), ("smoke", "baseline"), ("smoke", "evaluate"),
     ("paper_semisynthetic_physical", "physical"), ("paper_semisynthetic_inpaint", "inpaint"),
     ("paper_semisynthetic", "baseline")],
)
def test_task_builds_or_names_the_missing_pretrained_file(experiment, stage):
    """The task of the composed config builds as the runner builds it; where ImageNet weights
    are asked for and absent (no download here), it stops with PretrainedWeightsNotFound saying
    where the file goes."""
    from strasnet.models.pretrained import PretrainedWeightsNotFound
    from strasnet.robot.config import default_robot

    cfg = compose_cfg([f"stage={stage}", f"experiment={experiment}"])
    extra = {"robot": default_robot().to_dict(), "image_size": list(cfg.data.image_size)}
    try:
        task = hydra.utils.instantiate(cfg.stage.task, _convert_="all", **extra)
    except InstantiationException as e:
        cause = e.__cause__
        if not isinstance(cause, PretrainedWeightsNotFound):
            raise
        assert "imagenet" in OmegaConf.to_yaml(OmegaConf.to_container(cfg.stage.task, resolve=True))
        assert "hub/checkpoints" in str(cause) and "Nothing is downloaded" in str(cause), str(cause)
        return
    assert isinstance(task, hydra.utils.get_class(cfg.stage.task._target_))
    assert tuple(task.image_size) == tuple(cfg.data.image_size)


def strasnet_command() -> list[str]:
    """The installed `strasnet` script beside this interpreter, else `python -m strasnet.cli`."""
    script = Path(sys.executable).with_name("strasnet")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "strasnet.cli"]


@pytest.mark.slow
def test_ddp_trains_the_bottleneck_on_two_cpu_processes(tmp_path):
    """trainer=ddp with the bottleneck's alternating optimisers, on two gloo processes, through the
    real `strasnet fit` command: Lightning's launcher starts rank 1 by re-running that command line
    with `hydra.run.dir=<the run> hydra.job.name=train_ddp_process_1 hydra.output_subdir=null`."""
    from strasnet.data.generate import generate_dataset
    from strasnet.hydra_app import run_stage

    data = generate_dataset(tmp_path / "data", frames=30, seed=2, size=(32, 40), days=1, progress=False)
    short = ["experiment=smoke", "trainer.max_epochs=1", "trainer.limit_train_batches=2", "trainer.limit_val_batches=1"]
    inpaint = run_stage("fit", [*short, "stage=inpaint", f"data.root={data}"], tmp_path / "inpaint")
    run_dir = tmp_path / "ddp"
    out = subprocess.run(
        [*strasnet_command(), "fit", *short, "stage=bottleneck", f"data.root={data}",
         f"stage.task.inpaint_ckpt={inpaint['best_ckpt']}", "trainer=ddp", "trainer.accelerator=cpu",
         "trainer.devices=2", "trainer.precision=32-true", "trainer.sync_batchnorm=false", f"hydra.run.dir={run_dir}"],
        capture_output=True, text=True, timeout=600, cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "GLOBAL_RANK: 1" in out.stdout + out.stderr
    fit = json.loads((run_dir / "fit.json").read_text())
    assert Path(fit["best_ckpt"]).is_file() and fit["global_step"] == 2 * 2  # two optimiser steps a batch
    # rank 1 ran in the same run folder and left rank 0's saved config alone
    assert (run_dir / "train_ddp_process_1.log").is_file() and (run_dir / "train.log").is_file()
    assert OmegaConf.load(run_dir / ".hydra" / "config.yaml").trainer.devices == 2


ABLATIONS = sorted((CONF_DIR / "experiment" / "ablation").glob("*.yaml"))
GENERALISATIONS = sorted((CONF_DIR / "experiment" / "generalisation").glob("*.yaml"))


def flat(node, prefix: str = "") -> dict:
    """``{dotted.key: value}`` of a nested mapping, lists as values."""
    out = {}
    for key, value in node.items():
        if isinstance(value, dict):
            out |= flat(value, f"{prefix}{key}.")
        else:
            out[f"{prefix}{key}"] = value
    return out


def test_the_generalisation_checks_are_a_data_seed_and_a_tissue():
    assert [p.stem for p in GENERALISATIONS] == ["data_seed_1", "serosa"]


def test_the_ablations_are_the_contracts_set():
    assert [p.stem for p in ABLATIONS] == sorted(["cold", "size_64x80", "noise_t", "hole_sampled", "augment",
                                                  "alpha_a_2_5", "select_mse_ks", "converge"])


@pytest.mark.parametrize("path", ABLATIONS + GENERALISATIONS, ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_an_ablation_is_bench_cpu_but_for_the_keys_it_sets(path):
    """Each ablation and generalisation check inherits bench_cpu alone, and composes to bench_cpu's
    config with exactly its own keys changed, each to the value it sets; a generalisation check
    changes the dataset alone."""
    text = path.read_text()
    assert text.startswith("# @package _global_\n")
    own = yaml.safe_load(text)
    assert own.pop("defaults") == ["/experiment/bench_cpu", "_self_"]
    sets = flat(own)
    base = flat(OmegaConf.to_container(compose_cfg(["stage=bottleneck", "experiment=bench_cpu"])))
    ablation = flat(OmegaConf.to_container(compose_cfg(["stage=bottleneck",
                                                        f"experiment={path.parent.name}/{path.stem}"])))
    changed = {k for k in base.keys() | ablation.keys() if base.get(k, "absent") != ablation.get(k, "absent")}
    assert changed == set(sets), path.stem
    assert {k: ablation[k] for k in sets} == sets
    assert isinstance(base["protocol.description"], str) and base["protocol.description"]  # what the report says
    what = "protocol.ablation" if path.parent.name == "ablation" else "protocol.generalisation"
    assert isinstance(sets[what], str) and sets[what]  # what its report says it changes
    if path.parent.name == "generalisation":
        assert set(sets) - {what} <= {"protocol.tissue", "protocol.data_seed"}
