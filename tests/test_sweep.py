"""Fit sweeps: one run folder per value, no collisions, and the sweep summary (sweep.json / .md).

The summary is checked on hand-made job folders whose right answers are known by construction
(the best criterion, the epoch its ground-truth metrics must come from), then through a real
two-job multirun of the cheapest stage. The slow test sweeps the bottleneck's tolerance.
"""

from __future__ import annotations

import csv
import importlib.util
import json
from pathlib import Path

import pytest
import yaml
from omegaconf import OmegaConf
from typer.testing import CliRunner

from strasnet.cli import app
from strasnet.paths import CONF_DIR
from strasnet.pipeline.sweep_summary import SweepSummary, write_sweep_summary

runner = CliRunner()
pytestmark = pytest.mark.filterwarnings("ignore")


def cli(*args: str) -> None:
    res = runner.invoke(app, list(args), catch_exceptions=False)
    assert res.exit_code == 0, res.output


def make_job(root: Path, num: int, overrides: list[str], best_epoch: int, per_epoch: list[dict],
             tolerance: float | None = None, with_csv: bool = True) -> Path:
    """A fit job folder as `strasnet fit -m` leaves it; ``per_epoch``: the val metrics of each epoch."""
    job = root / str(num)
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    (job / ".hydra" / "config.yaml").write_text(yaml.safe_dump(
        {"tolerance": tolerance, "stage": {"name": "bottleneck", "monitor": "val/select", "mode": "min"}}))
    best = per_epoch[best_epoch]
    last = per_epoch[-1]
    fit = {"stage": "bottleneck", "best_ckpt": str(job / "checkpoints" / f"best-{best_epoch:03d}.ckpt"),
           "last_ckpt": str(job / "checkpoints" / "last.ckpt"), "monitor": "val/select",
           "best_score": best["val/select"], "metrics": dict(last), "epochs": len(per_epoch), "global_step": 10}
    (job / "fit.json").write_text(json.dumps(fit))
    if with_csv:
        (job / "csv").mkdir()
        keys = sorted({k for e in per_epoch for k in e})
        with open(job / "csv" / "metrics.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=["epoch", "step", "train/loss_psi_epoch", *keys])
            w.writeheader()
            for e, m in enumerate(per_epoch):
                w.writerow({"epoch": e, "step": 3 * e, "train/loss_psi_epoch": 1.0})  # a training row
                w.writerow({"epoch": e, "step": 3 * e + 2, **m})
    return job


def epoch(select: float, iou_l: float, iou_r: float, loss_r: float) -> dict:
    return {"val/select": select, "val/loss_r": loss_r, "val/gt/iou_left": iou_l, "val/gt/iou_right": iou_r,
            "val/gt/iou_ks_left": 0.2, "val/gt/mae_left_t": 5.0 - iou_l}


@pytest.fixture
def sweep_dir(tmp_path) -> Path:
    root = tmp_path / "multirun"
    root.mkdir()
    common = ["stage=bottleneck", "data.root=/d"]
    # job 0: t=0.02, best at epoch 1; its last epoch has other gt values (must not be reported)
    make_job(root, 0, [*common, "tolerance=0.02"], 1,
             [epoch(0.9, 0.30, 0.40, 50.0), epoch(0.5, 0.60, 0.70, 40.0), epoch(0.7, 0.10, 0.10, 45.0)], 0.02)
    # job 1: t=0.05, the lowest criterion (0.4) at epoch 0, a lower ground-truth IoU there
    make_job(root, 1, [*common, "tolerance=0.05"], 0, [epoch(0.4, 0.50, 0.55, 42.0), epoch(0.6, 0.9, 0.9, 30.0)], 0.05)
    # job 2: t=0.1, no CSV log: gt from fit.json's last epoch
    make_job(root, 2, [*common, "tolerance=0.1"], 0, [epoch(0.45, 0.2, 0.2, 41.0), epoch(0.8, 0.33, 0.35, 41.5)],
             0.1, with_csv=False)
    # job 3: failed (no fit.json)
    (root / "3" / ".hydra").mkdir(parents=True)
    (root / "3" / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump([*common, "tolerance=0.2"]))
    return root


def test_summary_picks_the_label_free_best_and_reports_gt_of_that_epoch(sweep_dir):
    s = write_sweep_summary(sweep_dir)
    assert s == json.loads((sweep_dir / "sweep.json").read_text())
    assert s["n_runs"] == 3 and s["failed_jobs"] == ["3"]
    assert s["swept"] == ["tolerance"]
    assert s["criterion"]["monitor"] == "val/select" and s["criterion"]["mode"] == "min"
    runs = {r["job"]: r for r in s["runs"]}
    assert runs["0"]["swept"] == {"tolerance": "0.02"} and runs["0"]["criterion"] == 0.5
    # ground truth at the best epoch (1), not the last one
    assert runs["0"]["best_epoch"] == 1 and runs["0"]["gt"]["val/gt/iou_left"] == 0.60
    assert runs["0"]["gt_source"].startswith("csv/metrics.csv")
    assert runs["2"]["gt"]["val/gt/iou_left"] == 0.33 and "last epoch" in runs["2"]["gt_source"]
    assert s["best"]["job"] == "1" and s["best"]["swept"] == {"tolerance": "0.05"}
    # mean gt IoU (iou_ks_ left out): job 0 0.65, job 1 0.525, job 2 0.34
    assert s["best_by_gt_iou"]["job"] == "0" and s["best_gt_iou_rank"] == 2
    # reconstruction loss at the best epochs: 40, 42, none from CSV for job 2
    assert s["best_by_reconstruction"]["job"] == "0"
    md = (sweep_dir / "sweep.md").read_text()
    assert "| **1** | **0.05** | **0.4** |" in md
    assert "ranks 2 of 3" in md and "leans towards large t" in md and "Jobs without fit.json" in md


def test_report_command_rewrites_the_sweep_summary(sweep_dir):
    res = runner.invoke(app, ["report", str(sweep_dir)], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    for name in ("sweep.json", "sweep.md", "sweep.png"):
        assert f"wrote {sweep_dir / name}" in res.output and (sweep_dir / name).stat().st_size > 0
    assert json.loads((sweep_dir / "sweep.json").read_text())["best"]["job"] == "1"
    assert not (sweep_dir / "cv.json").exists()


def test_tolerance_is_also_reported_in_physical_units(tmp_path):
    from strasnet.robot.config import default_robot

    robot = default_robot()
    root = tmp_path / "m"
    for i, t in enumerate((0.05, 0.1)):
        job = make_job(root, i, [f"tolerance={t}"], 0, [epoch(0.5 + i, 0.5, 0.5, 40.0)], t)
        (job / "csv" / "hparams.yaml").write_text(yaml.safe_dump({"robot": robot.to_dict(), "tolerance": t}))
    s = write_sweep_summary(root)
    phys = s["runs"][1]["tolerance_physical"]
    for name, span in zip(robot.joints.names, robot.joints.span):
        assert phys[name] == pytest.approx(0.1 * span)
    # the MAE columns carry the unit of the run's robot's joint
    head = (root / "sweep.md").read_text().split("\n| job |")[1].split("\n")[0]
    assert f"mae_left_t [{robot.joints.units[robot.joints.names.index('left_t')]}]" in head


def test_a_tolerance_in_noise_units_is_reported_as_t_sigma(tmp_path):
    from strasnet.robot.config import default_robot

    robot = default_robot()
    root = tmp_path / "m"
    for i, t in enumerate((0.25, 0.5)):
        job = make_job(root, i, [f"tolerance={t}"], 0, [epoch(0.5 + i, 0.5, 0.5, 40.0)], t)
        config = yaml.safe_load((job / ".hydra" / "config.yaml").read_text())
        (job / ".hydra" / "config.yaml").write_text(yaml.safe_dump({**config, "tolerance_unit": "noise"}))
        (job / "csv" / "hparams.yaml").write_text(yaml.safe_dump({"robot": robot.to_dict(), "tolerance": t}))
    phys = write_sweep_summary(root)["runs"][1]["tolerance_physical"]
    for name, sigma in zip(robot.joints.names, robot.joints.noise_sigma):
        assert phys[name] == pytest.approx(0.5 * sigma)


def test_callback_leaves_other_multiruns_alone(tmp_path):
    # a test multirun (results.json) and a cv multirun (fit.json only in sub-folders of the jobs)
    root = tmp_path / "multi"
    for j in ("0", "1"):
        (root / j / ".hydra").mkdir(parents=True)
        (root / j / "results.json").write_text("{}")
        (root / j / "ours").mkdir()
        (root / j / "ours" / "fit.json").write_text("{}")
    cfg = OmegaConf.create({"hydra": {"sweep": {"dir": str(root)}}})
    SweepSummary().on_multirun_end(cfg)
    assert not (root / "sweep.json").exists() and not (root / "sweep.md").exists()
    SweepSummary().on_multirun_end(OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path / "absent")}}}))
    SweepSummary().on_multirun_end(OmegaConf.create({}))


def test_callback_is_registered_for_every_multirun():
    cfg = OmegaConf.load(CONF_DIR / "hydra" / "default.yaml")
    targets = {c._target_ for c in cfg.callbacks.values()}
    assert "strasnet.pipeline.sweep_summary.SweepSummary" in targets
    assert "strasnet.pipeline.cv.summary.CVSummary" in targets


def _fit_multirun(logs: Path, *values: str) -> Path:
    """A real two-job sweep of the cheapest stage; returns its multirun folder."""
    before = set((logs / "fit" / "multiruns").glob("*")) if (logs / "fit" / "multiruns").exists() else set()
    cli("fit", "-m", "stage=physical", "experiment=smoke", f"paths.log_dir={logs}", f"seed={','.join(values)}",
        "trainer.max_epochs=1", "trainer.limit_train_batches=1", "trainer.limit_val_batches=1",
        "data.train_size=16", "data.val_size=8", "data.test_size=8", "data.batch_size=8",
        "~callbacks.rich_progress_bar", "~callbacks.rich_model_summary")
    (new,) = set((logs / "fit" / "multiruns").glob("*")) - before
    return new


def test_a_real_sweep_gives_one_folder_per_value_and_reruns_do_not_collide(tmp_path):
    logs = tmp_path / "logs"
    first = _fit_multirun(logs, "0", "1")
    again = _fit_multirun(logs, "0")  # the same command again: a new multirun folder
    assert first != again and first.parent == again.parent  # the folder name has microseconds
    assert sorted(p.name for p in again.iterdir() if p.is_dir()) == ["0"]
    assert json.loads((first / "0" / "fit.json").read_text())["best_ckpt"] != json.loads(
        (again / "0" / "fit.json").read_text())["best_ckpt"]
    for root in (first,):
        assert sorted(p.name for p in root.iterdir() if p.is_dir()) == ["0", "1"]
        fits = [json.loads((root / j / "fit.json").read_text()) for j in ("0", "1")]
        for j, fit in zip(("0", "1"), fits):
            assert Path(fit["output_dir"]) == root / j
            assert Path(fit["best_ckpt"]).parent == root / j / "checkpoints"
            # TensorBoard version pinned: event files directly in <job>/tensorboard/
            assert list((root / j / "tensorboard").glob("events.out.tfevents.*"))
            assert not list((root / j / "tensorboard").glob("version_*"))
        s = json.loads((root / "sweep.json").read_text())
        assert [r["job"] for r in s["runs"]] == ["0", "1"] and s["swept"] == ["seed"]
        assert s["criterion"] == {**s["criterion"], "monitor": "val/iou", "mode": "max"}
        best = max(fits, key=lambda f: f["best_score"])
        assert s["best"]["best_ckpt"] == best["best_ckpt"]
        assert (root / "sweep.md").is_file() and (root / "sweep.png").stat().st_size > 0


@pytest.mark.slow
def test_tolerance_sweep_of_the_bottleneck(tmp_path):
    from strasnet.data.generate import generate_dataset

    data = generate_dataset(tmp_path / "data", frames=40, seed=5, size=(32, 40), days=1, progress=False)
    short = ["trainer.limit_train_batches=3", "trainer.limit_val_batches=2",
             "~callbacks.rich_progress_bar", "~callbacks.rich_model_summary"]
    cli("fit", "experiment=smoke", "stage=inpaint", f"data.root={data}", f"hydra.run.dir={tmp_path / 'inpaint'}",
        "trainer.max_epochs=1", *short)
    inpaint = json.loads((tmp_path / "inpaint" / "fit.json").read_text())["best_ckpt"]
    logs = tmp_path / "logs"
    cli("fit", "-m", "experiment=smoke", "stage=bottleneck", f"data.root={data}", "tolerance=0.02,0.05",
        f"stage.task.inpaint_ckpt={inpaint}", f"paths.log_dir={logs}", "trainer.max_epochs=2", *short)
    (root,) = list((logs / "fit" / "multiruns").iterdir())
    s = json.loads((root / "sweep.json").read_text())
    assert [r["swept"] for r in s["runs"]] == [{"tolerance": "0.02"}, {"tolerance": "0.05"}]
    for r in s["runs"]:
        assert r["stage"] == "bottleneck" and r["criterion"] is not None
        assert {"val/gt/iou_left", "val/gt/mae_left_t"} <= set(r["gt"])  # semi-synthetic: k and masks
        assert "val/loss_r" in r["label_free"]
    assert s["best"]["job"] == min(s["runs"], key=lambda r: r["criterion"])["job"]


def _plugin(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


def test_optuna_search_config():
    raw = OmegaConf.load(CONF_DIR / "hparams_search" / "optuna_tolerance.yaml")
    sweeper = raw.hydra.sweeper
    assert "override /hydra/sweeper" in OmegaConf.to_yaml(raw.defaults)
    # fit_main returns the label-free val/select: lower is better
    assert sweeper.direction == "minimize" and "tolerance" in sweeper.params
    assert "interval(" in sweeper.params.tolerance
    if not _plugin("hydra_plugins.hydra_optuna_sweeper"):
        pytest.skip("hydra-optuna-sweeper is not installed (pip install -e '.[cluster]')")
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=["stage=baseline", "hparams_search=optuna_tolerance"],
                      return_hydra_config=True)
    assert cfg.hydra.sweeper._target_.endswith("OptunaSweeper")
