"""Every stage trains and tests through the real CLI on a tiny generated dataset (experiment=smoke).

One module-scoped pipeline: physical module, inpainting, both baselines, the bottleneck, then
`strasnet test`. Each test checks one behaviour of it against an independent reference (an
untrained network, the checkpoint of a frozen stage, the optimiser step counts).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from strasnet.cli import app

runner = CliRunner()
pytestmark = pytest.mark.filterwarnings("ignore")


def cli(*args: str) -> None:
    res = runner.invoke(app, list(args), catch_exceptions=False)
    assert res.exit_code == 0, res.output


def fit(run_dir: Path, *overrides: str) -> dict:
    cli("fit", "experiment=smoke", *overrides, f"hydra.run.dir={run_dir}")
    return json.loads((run_dir / "fit.json").read_text())


def epoch_metric(run_dir: Path, name: str) -> list[float]:
    """Per-epoch values of a logged metric from the run's CSV log."""
    with open(run_dir / "csv" / "metrics.csv") as f:
        return [float(r[name]) for r in csv.DictReader(f) if r.get(name) not in (None, "")]


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    from strasnet.data.generate import generate_dataset

    base = tmp_path_factory.mktemp("smoke")
    data = generate_dataset(base / "data", frames=72, seed=3, size=(32, 40), days=1)
    runs = {}
    runs["physical"] = (base / "physical", fit(base / "physical", "stage=physical", "trainer.limit_train_batches=40", "stage.task.lr=2e-3",
                                              "stage.task.lr_schedule=onecycle", "stage.task.loss=bce+dice"))
    runs["inpaint"] = (base / "inpaint", fit(base / "inpaint", "stage=inpaint", f"data.root={data}"))
    d = ["data=semisynthetic", f"data.root={data}"]
    runs["bsup_ks"] = (base / "bsup_ks", fit(base / "bsup_ks", "stage=baseline", *d, "tolerance=0"))
    runs["bsup_soft_ks"] = (base / "bsup_soft_ks", fit(base / "bsup_soft_ks", "stage=baseline", *d))
    runs["oracle_k"] = (base / "oracle_k", fit(base / "oracle_k", "stage=baseline", *d, "tolerance=0", "stage.task.target=k"))
    inpaint_ckpt = runs["inpaint"][1]["best_ckpt"]
    runs["ours"] = (
        base / "ours",
        fit(base / "ours", "stage=bottleneck", *d, f"stage.task.inpaint_ckpt={inpaint_ckpt}"),
    )
    return {"data": data, "base": base, "runs": runs}


def test_physical_module_learns_and_beats_an_untrained_network(pipeline):
    from strasnet.tasks.physical import PhysicalModuleTask

    run_dir, summary = pipeline["runs"]["physical"]
    loss = epoch_metric(run_dir, "train/loss_epoch")
    assert loss[-1] < loss[0]
    out = pipeline["base"] / "physical_test"
    cli("test", "experiment=smoke", "stage=physical", f"ckpt={summary['best_ckpt']}", f"hydra.run.dir={out}")
    trained = json.loads((out / "results.json").read_text())["iou"]
    # The same test, same pairs, with the network as it was before training (same seed).
    task = PhysicalModuleTask.load_from_checkpoint(summary["best_ckpt"], weights_only=True)
    torch.manual_seed(0)
    fresh = PhysicalModuleTask(**task.hparams)
    out0 = pipeline["base"] / "physical_test_untrained"
    ckpt0 = out0 / "untrained.ckpt"
    out0.mkdir()
    torch.save({"hyper_parameters": dict(task.hparams), "state_dict": fresh.state_dict(), "strasnet": fresh.describe()}, ckpt0)
    cli("test", "experiment=smoke", "stage=physical", f"ckpt={ckpt0}", f"hydra.run.dir={out0}")
    untrained = json.loads((out0 / "results.json").read_text())["iou"]
    assert trained > untrained + 0.1, (trained, untrained)


def test_physical_onecycle_schedule_spans_the_fit(pipeline):
    """lr_schedule=onecycle: one warm-up and decay over the fit's 3 x 40 steps, stepped per batch,
    ending near lr / 1e4 (torch's OneCycleLR state in the last checkpoint)."""
    from strasnet.tasks.checkpoint import read_checkpoint

    state = read_checkpoint(pipeline["runs"]["physical"][1]["last_ckpt"])["lr_schedulers"][0]
    assert state["total_steps"] == 3 * 40 and state["last_epoch"] == 3 * 40
    assert state["_last_lr"][0] < 2e-3 / 1e3


def test_checkpoints_load_with_weights_only(pipeline):
    for run_dir, summary in pipeline["runs"].values():
        for key in ("best_ckpt", "last_ckpt"):
            ckpt = torch.load(summary[key], map_location="cpu", weights_only=True)
            assert ckpt["state_dict"] and "hyper_parameters" in ckpt


def test_inpainting_learns_and_beats_an_untrained_network(pipeline):
    from strasnet.tasks.inpaint import InpaintTask

    run_dir, summary = pipeline["runs"]["inpaint"]
    loss = epoch_metric(run_dir, "train/loss_epoch")
    assert loss[-1] < loss[0]
    out = pipeline["base"] / "inpaint_test"
    data = f"data.root={pipeline['data']}"
    cli("test", "experiment=smoke", "stage=inpaint", data, f"ckpt={summary['best_ckpt']}", f"hydra.run.dir={out}")
    res = json.loads((out / "results.json").read_text())["methods"]
    task = InpaintTask.load_from_checkpoint(summary["best_ckpt"], weights_only=True)
    torch.manual_seed(0)
    fresh = InpaintTask(**task.hparams)
    out0 = pipeline["base"] / "inpaint_test_untrained"
    out0.mkdir()
    torch.save({"hyper_parameters": dict(task.hparams), "state_dict": fresh.state_dict(), "strasnet": fresh.describe()},
               out0 / "u.ckpt")
    cli("test", "experiment=smoke", "stage=inpaint", data, f"ckpt={out0 / 'u.ckpt'}", f"hydra.run.dir={out0}")
    res0 = json.loads((out0 / "results.json").read_text())["methods"]
    assert res["partial_conv_unet"]["hole_l1"] < res0["partial_conv_unet"]["hole_l1"]
    assert "opencv_telea" in res


@pytest.mark.parametrize("method", ["bsup_ks", "bsup_soft_ks", "ours", "oracle_k"])
def test_regressors_train(pipeline, method):
    run_dir, summary = pipeline["runs"][method]
    name = "train/loss_psi_epoch" if method == "ours" else "train/loss_a_epoch"
    loss = epoch_metric(run_dir, name)
    assert len(loss) == 3 and loss[-1] < loss[0], loss
    assert summary["best_ckpt"] and summary["best_score"] is not None


def test_oracle_learns_the_true_joints_not_k_s(pipeline):
    """oracle_k's validation L_a is against k: it is what its checkpoint is chosen on, and it ends
    below BSupK_s's loss measured against k_s (k_s carries the noise the oracle never sees)."""
    from strasnet.tasks.checkpoint import info, read_checkpoint

    oracle_dir, summary = pipeline["runs"]["oracle_k"]
    assert info(read_checkpoint(summary["best_ckpt"]))["method"] == "oracle_k"
    oracle = epoch_metric(oracle_dir, "val/loss_a")
    bsup = epoch_metric(pipeline["runs"]["bsup_ks"][0], "val/loss_a")
    assert oracle[-1] < oracle[0] and oracle[-1] < bsup[-1], (oracle, bsup)


def test_bottleneck_alternates_two_optimisers_and_keeps_frozen_stages(pipeline):
    from strasnet.tasks.bottleneck import BottleneckTask
    from strasnet.tasks.checkpoint import read_checkpoint

    run_dir, summary = pipeline["runs"]["ours"]
    # global_step counts every optimiser step: two per batch, 6 batches per epoch, 3 epochs.
    assert summary["global_step"] == 2 * 6 * 3
    ckpt = read_checkpoint(summary["last_ckpt"])
    opt_states = ckpt["optimizer_states"]
    assert len(opt_states) == 2
    assert [int(s["state"][0]["step"]) for s in opt_states] == [6 * 3, 6 * 3]
    # The backgroundizer inside the bottleneck equals the inpainting checkpoint it loaded.
    inpaint = read_checkpoint(pipeline["runs"]["inpaint"][1]["best_ckpt"])["state_dict"]
    state = ckpt["state_dict"]
    for key, value in inpaint.items():
        if key.startswith("backgroundizer.inpainter."):
            assert torch.equal(state["model.beta." + key.removeprefix("backgroundizer.")], value), key
    task = BottleneckTask.load_from_checkpoint(summary["last_ckpt"], weights_only=True)
    assert not any(p.requires_grad for p in task.model.beta.parameters())


def test_strasnet_test_writes_every_row(pipeline):
    out = pipeline["base"] / "evaluate"
    methods = [f"stage.task.methods.{m}={pipeline['runs'][m][1]['best_ckpt']}" for m in ("bsup_ks", "bsup_soft_ks", "ours", "oracle_k")]
    cli(
        "test", "experiment=smoke", "stage=evaluate", "data=semisynthetic", f"data.root={pipeline['data']}",
        *methods, f"hydra.run.dir={out}",
    )
    res = json.loads((out / "results.json").read_text())
    assert list(res["methods"]) == ["raw_ks", "bsup_ks", "bsup_soft_ks", "ours", "oracle_k"]
    raw, oracle, ours = (res["methods"][m]["left"] for m in ("raw_ks", "oracle_k", "ours"))
    share = res["gain_share"]["ours"]["left"]["t_mae_mm"]  # None when the tiny oracle is no better than raw
    if oracle["t_mae_mm"] < raw["t_mae_mm"]:
        assert share == pytest.approx((raw["t_mae_mm"] - ours["t_mae_mm"]) / (raw["t_mae_mm"] - oracle["t_mae_mm"]))
    else:
        assert share is None
    for per in res["methods"].values():
        for inst in ("left", "right"):
            assert set(per[inst]) == {"t_mae_mm", "r_mae_deg", "b_mae_mm", "iou"}
    md = (out / "results.md").read_text()
    assert "BSupSoftK_s" in md and "Table II" in md
    rows = list(csv.DictReader(open(out / "per_frame.csv")))
    assert len(rows) == 5 * res["n_frames"]


def test_oracle_target_needs_k_and_names_the_option():
    from strasnet.errors import UsageError
    from strasnet.robot.config import default_robot
    from strasnet.tasks.baseline import BaselineTask

    robot = default_robot().to_dict()
    psi = {"backbone": "resnet18", "cut": "layer1", "weights": None, "head_channels": 8, "head_hidden": [8, 8]}
    with pytest.raises(UsageError, match="stage.task.target"):
        BaselineTask(robot, [32, 40], regressor=psi, target="kk")
    task = BaselineTask(robot, [32, 40], regressor=psi, target="k")
    assert task.method == "oracle_k"
    k_norm, ks_norm = torch.full((2, 6), 0.25), torch.full((2, 6), 0.5)
    batch = {"k_norm": k_norm, "ks_norm": ks_norm, "has_k": torch.tensor([True, True])}
    assert task.target_of(batch) is k_norm
    with pytest.raises(UsageError, match="needs ground-truth k"):
        task.target_of({**batch, "has_k": torch.tensor([True, False])})
    plain = BaselineTask(robot, [32, 40], regressor=psi, tolerance=0.0)
    assert plain.method == "bsup_ks" and plain.target_of(batch) is ks_norm
