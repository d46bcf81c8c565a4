"""A robot that is not STRAS, end to end: ``tests/data/robots/tri.yaml`` (three instruments) through
generate -> fit (inpainting, a baseline, the bottleneck; experiment=smoke) -> test -> results table.
Nothing but the YAML is needed: the dataset carries its robot, every stage takes it from there."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from strasnet.cli import app

TRI = Path(__file__).parent / "data" / "robots" / "tri.yaml"
runner = CliRunner()
pytestmark = pytest.mark.filterwarnings("ignore")


def cli(*args: str) -> None:
    res = runner.invoke(app, list(args))
    assert res.exit_code == 0, res.output


def test_three_instruments_from_generate_to_the_results_table(tmp_path):
    names = [inst["name"] for inst in yaml.safe_load(TRI.read_text())["instruments"]]
    data = tmp_path / "data"
    cli("generate", str(data), "--robot", str(TRI), "--frames", "48", "--size", "32x40", "--seed", "1", "--no-preview")
    d = ["experiment=smoke", "data=semisynthetic", f"data.root={data}"]
    cli("fit", "experiment=smoke", "stage=inpaint", f"data.root={data}", f"hydra.run.dir={tmp_path / 'inpaint'}")
    inpaint = json.loads((tmp_path / "inpaint" / "fit.json").read_text())["best_ckpt"]
    cli("fit", *d, "stage=baseline", "tolerance=0", f"hydra.run.dir={tmp_path / 'bsup_ks'}")
    cli("fit", *d, "stage=bottleneck", f"stage.task.inpaint_ckpt={inpaint}", f"hydra.run.dir={tmp_path / 'ours'}")
    with open(tmp_path / "bsup_ks" / "csv" / "metrics.csv") as f:
        loss = [float(r["train/loss_a_epoch"]) for r in csv.DictReader(f) if r.get("train/loss_a_epoch")]
    assert loss[-1] < loss[0], loss

    ckpts = {m: json.loads((tmp_path / m / "fit.json").read_text())["best_ckpt"] for m in ("bsup_ks", "ours")}
    out = tmp_path / "test"
    cli("test", *d, "stage=evaluate", *(f"stage.task.methods.{m}={c}" for m, c in ckpts.items()), f"hydra.run.dir={out}")
    results = json.loads((out / "results.json").read_text())
    assert list(results["methods"]) == ["raw_ks", "bsup_ks", "ours"]
    for per in results["methods"].values():
        assert list(per) == names
        for entry in per.values():
            assert set(entry) == {"t_mae_mm", "r_mae_deg", "b_mae_mm", "iou"}
    assert results["joints"]["names"] == [f"{n}_{k}" for n in names for k in ("t", "r", "b")]
    md = (out / "results.md").read_text()
    header = next(line for line in md.splitlines() if line.startswith("| method"))
    assert [f"{n} t [mm]" in header for n in names] == [True] * 3 and header.count("IoU") == 3
    rows = list(csv.DictReader(open(out / "per_frame.csv")))
    assert {f"iou_{n}" for n in names} <= set(rows[0])
