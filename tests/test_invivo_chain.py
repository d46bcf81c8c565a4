"""The in-vivo pipeline end to end on a robot's recordings, as `docs/own-robot.md` lists it:
generate two recording sessions and a third of the same robot (as a robot writes them: a video, a
joint log in motor units on its own clock, a background clip, masks of some frames) -> `strasnet
import` -> `check-data --kind invivo` -> `fit stage=inpaint` on the background clip -> `fit
stage=bottleneck data=invivo` -> `test` on the annotated frames -> `export` -> `predict` on the
third recording. No ground-truth joints are used anywhere: the bottleneck sees k_s only, and the
test reads the masks of the annotated frames."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from strasnet.cli import app

runner = CliRunner()
pytestmark = pytest.mark.filterwarnings("ignore")
QUIET = ["~callbacks.rich_progress_bar", "~callbacks.rich_model_summary", "logger=csv"]
# A few hundred steps of the bottleneck at the smoke size: enough to beat raw k_s on the masks.
OURS_SCHEDULE = ["trainer.max_epochs=5", "trainer.limit_train_batches=1.0"]


def cli(*args: str | Path) -> str:
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res.output


def session_args(rec: Path) -> list[str | Path]:
    return ["--recording", rec / "video.mp4", "--joints", rec / "joints.csv", "--mapping", rec / "mapping.yaml",
            "--frame-times", rec / "frame_times.csv", "--masks", rec / "masks"]


def best_ckpt(run: Path) -> str:
    return json.loads((run / "fit.json").read_text())["best_ckpt"]


def epoch_values(run: Path, key: str) -> list[float]:
    with open(run / "csv" / "metrics.csv") as f:
        return [float(r[key]) for r in csv.DictReader(f) if r.get(key)]


def test_recordings_to_a_trained_model_to_predict(tmp_path):
    recs = {name: tmp_path / name for name in ("day1", "day2", "other")}
    for seed, (name, rec) in enumerate(recs.items(), start=1):
        seconds = "4" if name == "other" else "8"
        cli("generate", rec, "--recording", "--seconds", seconds, "--fps", "25", "--size", "32x40", "--seed", str(seed))
    data = tmp_path / "data"
    out = cli("import", data, *session_args(recs["day1"]), *session_args(recs["day2"]),
              "--backgrounds", recs["day1"] / "backgrounds.mp4", "--offset", "0.12")
    assert "200 of 200 frames imported" in out
    cli("check-data", data, "--kind", "invivo")

    d = ["experiment=smoke", "data=invivo", f"data.root={data}", *QUIET]
    cli("fit", "experiment=smoke", "stage=inpaint", f"data.root={data}", *QUIET, f"hydra.run.dir={tmp_path / 'inpaint'}")
    ours = tmp_path / "ours"
    cli("fit", *d, "stage=bottleneck", f"stage.task.inpaint_ckpt={best_ckpt(tmp_path / 'inpaint')}", *OURS_SCHEDULE,
        f"hydra.run.dir={ours}")
    loss_r = epoch_values(ours, "train/loss_r_epoch")
    assert loss_r[-1] < 0.5 * loss_r[0], loss_r

    test = tmp_path / "test"
    cli("test", *d, "stage=evaluate", f"stage.task.methods.ours={best_ckpt(ours)}", f"hydra.run.dir={test}")
    results = json.loads((test / "results.json").read_text())
    assert results["n_frames"] == 40  # the annotated frames: every 10th of both sessions
    for inst in ("left", "right"):  # masks only: IoU, no joint error
        assert results["methods"]["ours"][inst]["iou"] > results["methods"]["raw_ks"][inst]["iou"] + 0.05, results

    model = tmp_path / "model.pt"
    cli("export", best_ckpt(ours), model)
    pred = tmp_path / "pred"
    cli("predict", model, recs["other"] / "video.mp4", "--out", pred)
    with open(pred / "predictions.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["frame"]) for r in rows] == list(range(100))
    assert all(math.isfinite(float(r[c])) for r in rows for c in ("left_t_mm", "right_r_deg", "right_b_mm"))
