"""The label-free checkpoint criteria (docs/criteria.md): their maths on hand-made cases, the
Spearman of the study against hand computations and a reference library, the study tool on a
synthetic metrics.csv, and fits that log every ``val/crit/*`` key and monitor the one chosen."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
import torch
import yaml
from torchmetrics.functional import spearman_corrcoef

from strasnet.bench.criteria import average_ranks, choose, short_names, spearman, study
from strasnet.bench.criteria_report import write_report
from strasnet.errors import UsageError
from strasnet.evaluation.criteria import MaskAgreement, UntilRise, foreground, union
from strasnet.robot.config import default_robot
from strasnet.tasks.criteria import FrozenCopies, ValidationCriteria, criteria_settings

# -- the maths ----------------------------------------------------------------------------------


def test_foreground_is_where_the_backgroundizer_changed_the_image():
    x = torch.zeros(1, 3, 4, 5)
    x_b = x.clone()
    x_b[0, :, 1:3, 2:4] = 0.5  # changed by 0.5 in every channel
    x_b[0, 0, 0, 0] = 0.2  # one channel by 0.2: mean 0.067, under the threshold
    fg = foreground(x, x_b, threshold=0.1)
    expected = torch.zeros(1, 1, 4, 5, dtype=torch.bool)
    expected[0, 0, 1:3, 2:4] = True
    assert fg.shape == (1, 1, 4, 5) and torch.equal(fg, expected)
    assert torch.equal(union(torch.tensor([[[[0.2, 0.9]], [[0.7, 0.1]]]])), torch.tensor([[[[0.7, 0.9]]]]))


def test_identical_masks_agree_perfectly_and_disjoint_ones_not_at_all():
    m = torch.zeros(2, 1, 4, 4)
    m[0, 0, :2], m[1, 0, :, 1] = 1.0, 1.0
    same, apart = MaskAgreement(), MaskAgreement()
    same.update(m, m)
    apart.update(m, 1.0 - m)
    assert same.compute() == {"iou": 1.0, "dice": 1.0}
    assert apart.compute() == {"iou": 0.0, "dice": 0.0}


def test_mask_agreement_pools_pixels_over_frames_by_hand():
    # frame 0: pred 2 px, ref 3 px, 1 shared; frame 1: pred 0.5 on 4 px, ref 2 of them.
    pred, ref = torch.zeros(2, 1, 1, 6), torch.zeros(2, 1, 1, 6)
    pred[0, 0, 0, :2], ref[0, 0, 0, 1:4] = 1.0, 1.0
    pred[1, 0, 0, :4], ref[1, 0, 0, :2] = 0.5, 1.0
    a = MaskAgreement()
    a.update(pred[:1], ref[:1])
    a.update(pred[1:], ref[1:])
    got = a.compute()
    # hard (p > 0.5): frame 1's pred is empty. inter 1, union 4 + 2 = 6.
    assert got["iou"] == pytest.approx(1 / 6)
    # soft: sum p r = 1 + 0.5 * 2 = 2; sum p + sum r = (2 + 2) + (3 + 2) = 9.
    assert got["dice"] == pytest.approx(2 * 2 / 9)


def test_until_rise_keeps_the_epoch_before_the_first_rise():
    r = UntilRise()
    out = [r.step(v) for v in (5.0, 4.0, 3.0, 3.5, 2.0)]
    assert out == [5.0, 4.0, 3.0, math.inf, math.inf]  # falls again at 2.0: stopped for good
    assert choose(out) == 2
    slow = UntilRise(min_delta=0.1)
    assert [slow.step(v) for v in (10.0, 8.0, 7.5)] == [10.0, 8.0, math.inf]  # 7.5 > 8 * 0.9
    resumed = UntilRise()
    resumed.load_state_dict(UntilRise().state_dict())
    head = UntilRise()
    head.step(5.0)
    resumed.load_state_dict(head.state_dict())
    assert resumed.step(6.0) == math.inf


def test_criteria_are_batch_weighted_and_a_sanity_check_does_not_advance_early_stopping():
    c = ValidationCriteria(["select", "loss_a", "mse_ks", "mae_ks"], {"mask_ks": ("ks", "iou")})
    assert c.names == ["select", "loss_a", "mse_ks", "mae_ks", "mask_ks", "loss_a_rise", "mse_ks_rise"]
    for v, n in ((1.0, 2), (4.0, 1)):
        for name in ("select", "loss_a", "mse_ks", "mae_ks"):
            c.add(name, torch.tensor(v), n)
    c.agree("ks", torch.ones(1, 1, 2, 2), torch.ones(1, 1, 2, 2))
    first = c.compute(advance=True)
    assert first["loss_a"] == pytest.approx(2.0) and first["mask_ks"] == 0.0 and first["loss_a_rise"] == pytest.approx(2.0)
    c.add("loss_a", torch.tensor(3.0), 1)
    assert c.compute(advance=False)["loss_a_rise"] == math.inf  # would stop, but a sanity check
    c.add("loss_a", torch.tensor(1.0), 1)
    assert c.compute(advance=True)["loss_a_rise"] == pytest.approx(1.0)  # the state saw only 2.0


def test_criteria_settings_fill_defaults_and_reject_unknown_keys():
    assert criteria_settings({"frozen_epochs": [2, 0, 2]})["frozen_epochs"] == [0, 2]
    with pytest.raises(UsageError, match="stage.task.criteria"):
        criteria_settings({"fg_treshold": 0.2})


def test_frozen_copies_are_taken_once_and_survive_a_checkpoint():
    net = torch.nn.Linear(2, 1)
    fc = FrozenCopies([1])
    fc.take(net, 0)
    assert fc.copies == {}
    fc.take(net, 1)
    with torch.no_grad():
        net.weight += 1.0  # training goes on; the copy stays
    fc.take(net, 1)
    frozen = fc.copies[1]
    assert not torch.equal(frozen.weight, net.weight) and not frozen.weight.requires_grad
    back = FrozenCopies([1])
    back.load_state(fc.state(), like=net)
    assert torch.equal(back.copies[1].weight, frozen.weight)


# -- Spearman ------------------------------------------------------------------------------------


def test_spearman_against_hand_computations_and_torchmetrics():
    # d = (-1, 1, -1, 1, 0): rho = 1 - 6 * 4 / (5 * 24) = 0.8
    assert spearman([1, 2, 3, 4, 5], [2, 1, 4, 3, 5]) == pytest.approx(0.8)
    # ties: ranks (1, 2.5, 2.5, 4) and (1, 3, 2, 4): cov 4.5, var 4.5 and 5
    assert average_ranks([1, 2, 2, 3]) == [1.0, 2.5, 2.5, 4.0]
    assert spearman([1, 2, 2, 3], [1, 3, 2, 4]) == pytest.approx(4.5 / math.sqrt(4.5 * 5))
    assert spearman([1, 2, 3], [3, 2, 1]) == pytest.approx(-1.0)
    assert spearman([1, 1, 1], [1, 2, 3]) is None and spearman([1, 2], [1, 2]) is None
    g = torch.Generator().manual_seed(0)
    a, b = torch.randn(12, generator=g, dtype=torch.float64), torch.randn(12, generator=g, dtype=torch.float64)
    assert spearman(a.tolist(), b.tolist()) == pytest.approx(float(spearman_corrcoef(a, b)), abs=1e-6)
    assert average_ranks([3.0, math.inf, math.inf, 1.0]) == [2.0, 3.5, 3.5, 1.0]  # stopped epochs tie last


# -- the study on a synthetic metrics.csv -------------------------------------------------------


def write_run(run: Path, rows: list[dict], tolerance: float = 0.1) -> Path:
    (run / "csv").mkdir(parents=True)
    keys = sorted({k for r in rows for k in r})
    with open(run / "csv" / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["epoch", "step", "train/loss", *keys])
        w.writeheader()
        for e, r in enumerate(rows):
            w.writerow({"epoch": "", "step": e, "train/loss": 1.0})  # a training row: no val/ keys
            w.writerow({"epoch": e, "step": e, **r})
    (run / "csv" / "hparams.yaml").write_text(yaml.safe_dump({"robot": default_robot().to_dict(), "tolerance": tolerance}))
    return run


IOU = [0.50, 0.70, 0.65, 0.60, 0.55]  # validation IoU peaks at epoch 1


def synthetic_rows(mae_left_t: list[float], ious: list[float] = IOU) -> list[dict]:
    rows = []
    for e, iou in enumerate(ious):
        rows.append({"val/gt/iou_left": iou, "val/gt/iou_right": iou, "val/gt/iou_ks_left": 0.4,
                     "val/crit/good": 1.0 - iou, "val/crit/falls": 5.0 - e, "val/crit/late": math.nan if e < 2 else e,
                     "val/select": 5.0 - e,
                     **{f"val/gt/mae_{n}": (mae_left_t[e] if n == "left_t" else 1.0) for n in default_robot().joints.names}})
    return rows


def test_the_study_ranks_chooses_and_pools_on_a_synthetic_run(tmp_path):
    mae = [9.0, 5.0, 6.0, 7.0, 8.0]
    run = write_run(tmp_path / "seed0" / "bsup_soft_ks", synthetic_rows(mae))
    report = study([run])
    r = report["runs"][0]
    assert r["method"] == "bsup_soft_ks" and r["epochs"] == [0, 1, 2, 3, 4]
    # falls: ranks (5, 4, 3, 2, 1) against 1 - IoU's (5, 1, 2, 3, 4): sum d^2 = 20, rho = 1 - 120 / 120
    assert r["rho"]["good"]["iou_mean"] == pytest.approx(1.0) and r["rho"]["falls"]["iou_mean"] == pytest.approx(0.0)
    assert r["choice"]["good"]["epoch"] == 1 and r["choice"]["falls"]["epoch"] == 4
    assert r["choice"]["late"]["epoch"] == 2  # NaN epochs are never chosen
    assert r["best"]["iou_mean"] == {"epoch": 1, "value": pytest.approx(0.3)}
    # normalised MAE: left_t's MAE over its range, the other five joints 1 / their range
    joints = default_robot().joints
    span = dict(zip(joints.names, map(float, joints.span)))
    expect = [(m / span["left_t"] + sum(1.0 / span[n] for n in joints.names if n != "left_t")) / 6 for m in mae]
    assert r["gt"]["nmae_mean"] == pytest.approx(expect)
    assert r["rho"]["good"]["nmae_mean"] == pytest.approx(1.0)
    pooled = report["pooled"]["all"]
    assert pooled["falls"]["regret"]["iou_mean"] == pytest.approx(IOU[1] - IOU[4])
    assert pooled["good"]["best_hits"]["iou_mean"] == 1
    assert pooled["last_epoch"]["rho"]["iou_mean"] == pytest.approx(0.0)  # later is not better here
    assert "falls_rise" not in pooled and "loss_a_rise" not in pooled  # no loss_a logged


def test_the_oracle_is_pooled_on_its_own_never_into_all(tmp_path):
    """oracle_k's val/crit/* are losses against the true k: they must not vote in the label-free pool."""
    write_run(tmp_path / "runs" / "a", synthetic_rows([9.0, 5.0, 6.0, 7.0, 8.0]))
    oracle = write_run(tmp_path / "runs" / "oracle", synthetic_rows([5.0] * 5, [0.50, 0.55, 0.60, 0.65, 0.70]), tolerance=0.0)
    hp = yaml.safe_load((oracle / "csv" / "hparams.yaml").read_text())
    (oracle / "csv" / "hparams.yaml").write_text(yaml.safe_dump({**hp, "target": "k"}))
    report = study([tmp_path / "runs"])
    assert [r["method"] for r in report["runs"]] == ["bsup_soft_ks", "oracle_k"]
    assert report["pooled"]["all"]["last_epoch"]["runs"] == 1
    assert report["pooled"]["all"]["last_epoch"]["rho"]["iou_mean"] == pytest.approx(0.0)  # run a alone
    assert report["pooled"]["oracle_k"]["last_epoch"]["rho"]["iou_mean"] == pytest.approx(1.0)


def test_pooling_is_the_mean_of_the_per_run_rho_and_legacy_runs_are_read(tmp_path):
    a = write_run(tmp_path / "runs" / "a", synthetic_rows([9.0, 5.0, 6.0, 7.0, 8.0]))
    rising = [0.50, 0.55, 0.60, 0.65, 0.70]  # the latest epoch is the best: last_epoch's rho is +1
    legacy = [{k: v for k, v in r.items() if not k.startswith("val/crit/")} for r in synthetic_rows([5.0] * 5, rising)]
    for e, r in enumerate(legacy):
        r["val/loss_a"] = [3.0, 2.0, 2.5, 1.0, 1.0][e]
    write_run(tmp_path / "runs" / "b", legacy, tolerance=0.0)
    report = study([tmp_path / "runs"])  # a folder of runs
    assert [r["method"] for r in report["runs"]] == ["bsup_soft_ks", "bsup_ks"]
    assert [r["run"] for r in report["runs"]] == ["runs/a", "runs/b"]
    assert short_names([Path("x/demo/runs/ours"), Path("x/demo2/runs/ours")]) == ["demo/runs/ours", "demo2/runs/ours"]
    b = report["runs"][1]
    assert set(b["criteria"]) == {"select", "loss_a", "loss_a_rise", "last_epoch"}
    assert b["criteria"]["loss_a_rise"] == [3.0, 2.0, math.inf, math.inf, math.inf]
    assert [r["rho"]["last_epoch"]["iou_mean"] for r in report["runs"]] == [pytest.approx(0.0), pytest.approx(1.0)]
    assert report["pooled"]["all"]["last_epoch"]["rho"]["iou_mean"] == pytest.approx(0.5)
    assert report["pooled"]["all"]["select"]["runs"] == 1 and report["pooled"]["bsup_ks"]["loss_a_rise"]["runs"] == 1
    paths = write_report(report, tmp_path / "reports")
    data = json.loads(paths[0].read_text())  # strict JSON: non-finite values as null
    assert data["runs"][1]["criteria"]["loss_a_rise"][2] is None
    md = paths[1].read_text()
    assert "| `good` |" in md and "best by IoU (GT)" in md


def test_a_named_study_is_written_beside_the_default_one(tmp_path):
    """--name writes reports/<name>.{json,md}, and the default name stays criteria-study."""
    from strasnet.bench.criteria import bench

    write_run(tmp_path / "runs" / "a", synthetic_rows([9.0, 5.0, 6.0, 7.0, 8.0]))
    out = tmp_path / "reports"
    bench([tmp_path / "runs"], out)
    bench([tmp_path / "runs"], out, "criteria-study-long")
    assert sorted(p.name for p in out.iterdir()) == ["criteria-study-long.json", "criteria-study-long.md",
                                                     "criteria-study.json", "criteria-study.md"]
    named, default = (json.loads((out / f"{n}.json").read_text()) for n in ("criteria-study-long", "criteria-study"))
    assert named["command"] == "make bench-criteria NAME=criteria-study-long"
    assert default["command"] == "make bench-criteria" and named["runs"] == default["runs"]
    with pytest.raises(UsageError, match="a file name without folders"):  # refused before any reading
        bench([tmp_path / "runs"], out, "../elsewhere")
    assert len(list(out.iterdir())) == 4 and not (tmp_path / "elsewhere.json").exists()


# -- fits ----------------------------------------------------------------------------------------

FIT = ["experiment=smoke", "trainer.max_epochs=3", "trainer.limit_train_batches=2", "trainer.limit_val_batches=2",
       "regressor.cut=layer1", "regressor.head_channels=8", "regressor.head_hidden=[8,8]", "logger=csv",
       "callbacks.rich_progress_bar=null", "callbacks.rich_model_summary=null"]


def _fit(run_dir: Path, *overrides: str) -> dict:
    from typer.testing import CliRunner

    from strasnet.cli import app

    res = CliRunner().invoke(app, ["fit", *FIT, *overrides, f"hydra.run.dir={run_dir}"])
    assert res.exit_code == 0, res.output
    return json.loads((run_dir / "fit.json").read_text())


def per_epoch(run_dir: Path) -> list[dict[str, float]]:
    with open(run_dir / "csv" / "metrics.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("val/select")]
    return [{k: float(v) for k, v in r.items() if v not in ("", None)} for r in rows]


@pytest.mark.filterwarnings("ignore")
def test_a_bottleneck_fit_logs_every_criterion(tmp_path, make_dataset):
    data = make_dataset(tmp_path / "data", n=24)
    inpaint = _fit(tmp_path / "inpaint", "stage=inpaint", f"data.images={data / 'images'}", "data.root=null",
                   "trainer.max_epochs=1", "stage.task.base=8", "stage.task.depth=2", "stage.task.w_perceptual=0")
    run = tmp_path / "ours"
    _fit(run, "stage=bottleneck", "data=semisynthetic", f"data.root={data}", f"stage.task.inpaint_ckpt={inpaint['best_ckpt']}",
         "stage.task.decoder_base=4", "stage.task.decoder_depth=2", "stage.task.perceptual_backbone=none")
    epochs = per_epoch(run)
    names = ["select", "loss_a", "mse_ks", "mae_ks", "mask_ks", "loss_a_rise", "mse_ks_rise", "loss_r",
             "loss_r_frozen0", "loss_r_frozen1", "mask_fg", "dice_fg"]
    assert len(epochs) == 3 and all(f"val/crit/{n}" in e for e in epochs for n in names)
    for e in epochs:
        assert e["val/select"] == e["val/crit/select"]
        assert e["val/crit/loss_r"] == pytest.approx(e["val/loss_r"]) and 0.0 <= e["val/crit/mask_fg"] <= 1.0
    # phi frozen at epoch e is phi itself at that epoch; before it, no copy
    assert epochs[0]["val/crit/loss_r_frozen0"] == pytest.approx(epochs[0]["val/crit/loss_r"])
    assert epochs[1]["val/crit/loss_r_frozen1"] == pytest.approx(epochs[1]["val/crit/loss_r"])
    assert math.isnan(epochs[0]["val/crit/loss_r_frozen1"])
    saved = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)["strasnet_criteria"]
    assert sorted(saved["frozen_phi"]) == [0, 1] and set(saved["rises"]) == {"loss_a_rise", "mse_ks_rise"}


@pytest.mark.filterwarnings("ignore")
def test_the_switch_chooses_what_the_checkpoint_monitors(tmp_path, make_dataset):
    data = make_dataset(tmp_path / "data", n=24)
    run = tmp_path / "bsup"
    fit = _fit(run, "stage=baseline", "data=semisynthetic", f"data.root={data}", "stage.task.select=mae_ks")
    epochs = per_epoch(run)
    assert [e["val/select"] for e in epochs] == [e["val/crit/mae_ks"] for e in epochs]
    assert {n for e in epochs for n in e if n.startswith("val/crit/")} == {
        f"val/crit/{n}" for n in ("select", "loss_a", "mse_ks", "mae_ks", "mask_ks", "loss_a_rise", "mse_ks_rise")}
    chosen = choose([e["val/crit/mae_ks"] for e in epochs])
    assert Path(fit["best_ckpt"]).name == f"best-{chosen:03d}.ckpt"
    assert fit["best_score"] == pytest.approx(epochs[chosen]["val/crit/mae_ks"])


def test_a_select_the_task_does_not_log_is_a_usage_error():
    from strasnet.tasks.baseline import BaselineTask

    with pytest.raises(UsageError, match="stage.task.select: 'mask_fg'"):
        BaselineTask(default_robot().to_dict(), (32, 40), regressor={"backbone": "resnet18"}, select="mask_fg")
