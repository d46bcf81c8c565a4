"""Every training stage trains under ``trainer.precision=bf16-mixed`` with channels_last weights
(the setting ``auto`` picks on a CPU with native bf16; emulated, and so slow, on one without):
the real CLI on the smoke experiment, its losses finite and falling, the Trainer in bf16."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from strasnet.cli import app

pytestmark = pytest.mark.filterwarnings("ignore")
BF16 = ("trainer.precision=bf16-mixed", "trainer.channels_last=true")


def fit(run_dir: Path, *overrides: str) -> dict:
    res = CliRunner().invoke(app, ["fit", "experiment=smoke", *BF16, *overrides, f"hydra.run.dir={run_dir}"],
                             catch_exceptions=False)
    assert res.exit_code == 0, res.output
    return json.loads((run_dir / "fit.json").read_text())


def epoch_metric(run_dir: Path, name: str) -> list[float]:
    with open(run_dir / "csv" / "metrics.csv") as f:
        return [float(r[name]) for r in csv.DictReader(f) if r.get(name) not in (None, "")]


def assert_trains(run_dir: Path, summary: dict, *metrics: str) -> None:
    assert summary["precision"] == "bf16-mixed" and summary["channels_last"] is True
    for name in metrics:
        loss = epoch_metric(run_dir, name)
        assert len(loss) == 3 and all(math.isfinite(v) for v in loss), (name, loss)
        assert loss[-1] < loss[0], (name, loss)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from strasnet.data.generate import generate_dataset

    base = tmp_path_factory.mktemp("bf16")
    data = generate_dataset(base / "data", frames=72, seed=3, size=(32, 40), days=1)
    d = ["data=semisynthetic", f"data.root={data}"]
    out = {"physical": fit(base / "physical", "stage=physical", "stage.task.lr=2e-3"),
           "inpaint": fit(base / "inpaint", "stage=inpaint", f"data.root={data}"),
           "baseline": fit(base / "baseline", "stage=baseline", *d, "tolerance=0")}
    out["bottleneck"] = fit(base / "bottleneck", "stage=bottleneck", *d,
                            f"stage.task.inpaint_ckpt={out['inpaint']['best_ckpt']}")
    return base, out


@pytest.mark.parametrize("stage, metrics", [
    ("physical", ["train/loss_epoch"]),  # PhysicalModuleTask
    ("inpaint", ["train/loss_epoch"]),  # InpaintTask
    ("baseline", ["train/loss_a_epoch"]),  # BaselineTask
    ("bottleneck", ["train/loss_psi_epoch", "train/loss_r_epoch"]),  # BottleneckTask, manual optimisation
])
def test_stage_trains_in_bf16(runs, stage, metrics):
    base, summaries = runs
    assert_trains(base / stage, summaries[stage], *metrics)
