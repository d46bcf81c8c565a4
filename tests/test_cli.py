"""The command line and the Hydra composition behind it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import hydra
import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf
from typer.testing import CliRunner

from strasnet.cli import app
from strasnet.paths import CONF_DIR

runner = CliRunner()
SUBCOMMANDS = ["generate", "check-data", "fit", "test", "cv", "report", "demo", "export", "check-backends", "predict", "check-calibration", "import"]
STAGES = ["physical", "inpaint", "baseline", "bottleneck", "evaluate"]


def test_top_level_help_lists_every_subcommand():
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0
    for cmd in SUBCOMMANDS:
        assert cmd in res.output


@pytest.mark.parametrize("cmd", SUBCOMMANDS)
def test_subcommand_help(cmd):
    res = runner.invoke(app, [cmd, "--help"])
    assert res.exit_code == 0, res.output
    assert "Usage" in res.output


def test_generate_rejects_a_bad_size(tmp_path):
    res = runner.invoke(app, ["generate", str(tmp_path / "d"), "--size", "96by128"])
    assert res.exit_code != 0
    assert "HxW" in res.output
    assert not (tmp_path / "d").exists()


def _compose(overrides, config_name="config"):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name=config_name, overrides=overrides, return_hydra_config=True)


@pytest.mark.parametrize("stage", STAGES)
def test_every_stage_composes_and_names_its_task(stage):
    cfg = _compose([f"stage={stage}"])
    assert cfg.stage.name == stage
    cls = hydra.utils.get_class(cfg.stage.task._target_)
    assert cls.__name__.endswith("Task")


def test_stage_picks_its_data_and_overrides_reach_the_task():
    assert _compose(["stage=physical"]).data._target_.endswith("KinematicPairsDataModule")
    assert _compose(["stage=inpaint"]).data._target_.endswith("BackgroundsDataModule")
    cfg = _compose(["stage=bottleneck", "tolerance=0.05", "physical=learned"])
    assert cfg.data._target_.endswith("SemiSyntheticDataModule")
    assert cfg.stage.task.tolerance == 0.05 and cfg.stage.task.physical == "learned"
    assert _compose(["stage=baseline", "regressor=resnet18"]).stage.task.regressor.backbone == "resnet18"


def test_missing_stage_is_a_clear_error():
    from hydra.errors import ConfigCompositionException, MissingConfigException

    with pytest.raises((ConfigCompositionException, MissingConfigException, Exception)) as e:
        cfg = _compose([])
        OmegaConf.to_container(cfg, resolve=True)
    assert "stage" in str(e.value)


@pytest.mark.parametrize(
    "group", sorted(p.name for p in CONF_DIR.iterdir() if p.is_dir() and p.name not in ("hydra", "local", "hparams_search"))
)
def test_every_option_of_every_group_composes(group):
    for option in sorted((CONF_DIR / group).glob("*.yaml")):
        if group == "filter":  # a group of strasnet predict's config (conf/predict.yaml), not of fit's
            cfg = _compose([f"filter={option.stem}"], config_name="predict")
            assert cfg.filter.name.replace("-", "_") == option.stem
            continue
        extra = [] if group == "stage" else ["stage=physical"]
        cfg = _compose([*extra, f"{group}={option.stem}"])
        assert cfg is not None


def test_cfg_job_prints_the_composed_config(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "strasnet.cli", "fit", "stage=baseline", "tolerance=0.02", "--cfg", "job"],
        capture_output=True, text=True, cwd=tmp_path, timeout=120,
    )
    assert out.returncode == 0, out.stderr
    cfg = OmegaConf.create(out.stdout)
    assert cfg.tolerance == 0.02
    assert cfg.stage.task._target_ == "strasnet.tasks.baseline.BaselineTask"


def test_run_folders_follow_the_layout():
    cfg = _compose(["stage=physical"])
    raw = OmegaConf.to_container(cfg.hydra, resolve=False)
    assert raw["run"]["dir"].startswith("${paths.log_dir}/${task_name}/runs/")
    assert raw["sweep"]["dir"].startswith("${paths.log_dir}/${task_name}/multiruns/")
    assert raw["sweep"]["subdir"] == "${hydra.job.num}"
    assert cfg.task_name == "fit"
    assert _compose(["stage=physical"], config_name="test").task_name == "test"


def _strasnet(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "strasnet.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=300
    )


def test_bad_input_is_a_clear_error_with_no_output_left(tmp_path):
    target = tmp_path / "busy"
    target.mkdir()
    (target / "keep.txt").write_text("mine")
    res = _strasnet("generate", str(target), "--frames", "3", "--size", "16x20")
    assert res.returncode == 1
    assert "exists and is not empty" in res.stderr and "Traceback" not in res.stderr
    assert sorted(p.name for p in target.iterdir()) == ["keep.txt"]
    res = _strasnet("generate", str(tmp_path / "new"), "--frames", "3", "--backgrounds", str(tmp_path / "none"))
    assert res.returncode == 1 and str(tmp_path / "none") in res.stderr
    assert not (tmp_path / "new").exists() and not list(tmp_path.glob(".new*"))


def test_generate_draws_the_tissue_asked_for_and_refuses_an_unknown_one(tmp_path):
    res = _strasnet("generate", str(tmp_path / "s"), "--frames", "3", "--size", "16x20", "--tissue", "serosa")
    assert res.returncode == 0, res.stderr
    assert "backgrounds: procedural serosa" in (tmp_path / "s" / "meta.yaml").read_text()
    res = _strasnet("generate", str(tmp_path / "k"), "--frames", "3", "--size", "16x20", "--tissue", "skin")
    assert res.returncode == 1 and "'skin'" in res.stderr and "mucosa, serosa" in res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "k").exists()


def test_generate_then_check_data_through_the_cli(tmp_path):
    root = tmp_path / "ds"
    res = _strasnet("generate", str(root), "--frames", "6", "--size", "16x20", "--days", "2", "--seed", "1")
    assert res.returncode == 0, res.stderr
    assert (root / "preview.png").stat().st_size > 0
    ok = _strasnet("check-data", str(root), "--kind", "semisynthetic")
    assert ok.returncode == 0 and "no problem" in ok.stdout
    (root / "images" / "000002.png").write_bytes(b"not a png")
    bad = _strasnet("check-data", str(root))
    assert bad.returncode == 1 and "images/000002.png" in bad.stdout


def test_fit_hands_its_arguments_to_hydra_and_leaves_sys_argv_alone(monkeypatch):
    monkeypatch.setattr(sys, "argv", ["strasnet-under-test", "fit"])
    res = runner.invoke(app, ["fit", "stage=baseline", "tolerance=0.03", "--cfg", "job"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    cfg = OmegaConf.create(res.output)
    assert cfg.tolerance == 0.03 and cfg.stage.name == "baseline"
    assert sys.argv == ["strasnet-under-test", "fit"]  # Lightning's DDP launcher re-runs the real one


TINY_FIT = ["stage=physical", "experiment=smoke", "trainer.max_epochs=1", "trainer.limit_train_batches=1",
            "trainer.limit_val_batches=1", "data.train_size=16", "data.val_size=8", "data.test_size=8",
            "data.batch_size=8", "~callbacks.rich_progress_bar", "~callbacks.rich_model_summary"]


def _files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file() and "tfevents" not in p.name)


def test_an_in_process_stage_writes_what_strasnet_fit_writes(tmp_path, monkeypatch):
    """run_stage (the protocol's and the cv folds' way) against `strasnet fit hydra.run.dir=...`;
    the stage's config holds its run folder as a plain path, with no global Hydra config set."""
    import logging

    from hydra.core.hydra_config import HydraConfig

    from strasnet import hydra_app
    from strasnet.train import run_fit

    seen = {}

    def fit_seen(cfg, in_process):
        seen.update(hydra=HydraConfig.initialized(), output_dir=cfg.paths.output_dir)
        return run_fit(cfg, in_process)

    cli_dir, lib_dir = tmp_path / "cli", tmp_path / "lib"
    res = runner.invoke(app, ["fit", *TINY_FIT, f"hydra.run.dir={cli_dir}"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    monkeypatch.setattr(HydraConfig.instance(), "cfg", None)  # no Hydra job around the stage
    monkeypatch.setitem(hydra_app.RUNS, "fit", fit_seen)
    handlers = logging.getLogger().handlers[:]
    summary = hydra_app.run_stage("fit", TINY_FIT, lib_dir)
    assert seen == {"hydra": False, "output_dir": str(lib_dir.resolve())}
    assert logging.getLogger().handlers == handlers  # put back
    assert _files(cli_dir) == _files(lib_dir)
    assert ".hydra/config.yaml" in _files(lib_dir) and "train.log" in _files(lib_dir)
    for name in ("config.yaml", "overrides.yaml", "hydra.yaml"):
        cli_text = (cli_dir / ".hydra" / name).read_text().replace(str(cli_dir), str(lib_dir))
        assert (lib_dir / ".hydra" / name).read_text() == cli_text, name
    fit = json.loads((lib_dir / "fit.json").read_text())
    assert summary == fit
    cli_fit = json.loads((cli_dir / "fit.json").read_text().replace(str(cli_dir), str(lib_dir)))
    assert fit == cli_fit  # same seed, same numbers


def test_a_stage_of_a_multi_stage_job_refuses_to_start_processes(tmp_path, monkeypatch):
    from strasnet.hydra_app import run_stage
    from strasnet.train import InProcessDevicesError

    monkeypatch.delenv("LOCAL_RANK", raising=False)  # no launcher (torchrun, srun) started this one
    ddp = ["trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2", "trainer.precision=32-true",
           "trainer.sync_batchnorm=false"]
    with pytest.raises(InProcessDevicesError, match="trainer.devices=2 in a run that shares its process") as e:
        run_stage("fit", [*TINY_FIT, *ddp], tmp_path / "ddp")
    assert "\n" not in str(e.value)
    assert not (tmp_path / "ddp" / "fit.json").exists()
    # a job of a multirun too: rank 1 would re-run the whole `strasnet fit -m ...`
    res = runner.invoke(app, ["fit", "-m", *TINY_FIT, *ddp, f"paths.log_dir={tmp_path / 'logs'}"])
    assert res.exit_code != 0 and "in a run that shares its process" in res.output + str(res.exception)
    assert not list((tmp_path / "logs").rglob("fit.json"))
