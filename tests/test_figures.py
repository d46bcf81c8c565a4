"""Figures next to results (strasnet.report): sizes, content that follows the data, the qualitative
panel of an (untrained) bottleneck checkpoint on dataset frames, and the multirun figures."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from strasnet.report import boxplots, canvas, per_frame, qualitative
from strasnet.report.multirun import cv_figure, sweep_figure
from strasnet.report.write import is_test_run, write_report

JOINTS = ["left_t", "left_r", "left_b", "right_t", "right_r", "right_b"]
METHODS = ["raw_ks", "bsup_ks", "ours"]
pytestmark = pytest.mark.filterwarnings("ignore")


def write_per_frame(path: Path, n: int = 12, with_k: bool = True, seed: int = 0) -> list[dict]:
    """A per_frame.csv as EvaluationTask writes it; returns the rows written (numbers)."""
    rng = np.random.default_rng(seed)
    rows = []
    for m_i, m in enumerate(METHODS):
        for f in range(n):
            row = {"method": m, "frame": 100 + f, "day": 1 + f % 2}
            for j in JOINTS:
                row[f"abs_err_{j}"] = float(rng.gamma(2.0, 1.0 + m_i)) if with_k else ""
            for inst in ("left", "right"):
                # frame 103's right instrument is empty in both masks: no IoU
                row[f"iou_{inst}"] = "" if (f == 3 and inst == "right") else float(rng.uniform(0.2 + 0.2 * m_i, 1.0))
            rows.append(row)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return rows


def png(path: Path) -> np.ndarray:
    assert path.is_file() and path.stat().st_size > 0
    img = cv2.imread(str(path))
    assert img is not None and img.std() > 5  # drawn, not blank
    return img


def test_error_and_iou_figures(tmp_path):
    written = write_per_frame(tmp_path / "per_frame.csv")
    rows = per_frame.read_per_frame(tmp_path / "per_frame.csv")
    assert rows[3]["iou_right"] is None and rows[0]["frame"] == 100
    err = boxplots.error_boxplots(rows, tmp_path / "errors.png")
    iou = boxplots.iou_boxplots(rows, tmp_path / "iou.png")
    w, h = canvas.figure_px("errors")
    assert png(err).shape == (h, w, 3)
    w, h = canvas.figure_px("iou")
    assert png(iou).shape == (h, w, 3)
    # the boxes' labels: per-method means over the frames that have a value
    means = per_frame.column_means(rows, METHODS, "iou_right")
    for m in METHODS:
        vals = [r["iou_right"] for r in written if r["method"] == m and r["iou_right"] != ""]
        assert len(vals) == 11 and means[m] == pytest.approx(np.mean(vals))


def test_no_error_figure_without_ground_truth_k(tmp_path):
    write_per_frame(tmp_path / "per_frame.csv", with_k=False)
    rows = per_frame.read_per_frame(tmp_path / "per_frame.csv")
    assert boxplots.error_boxplots(rows, tmp_path / "errors.png") is None
    assert not (tmp_path / "errors.png").exists()
    assert boxplots.iou_boxplots(rows, tmp_path / "iou.png") is not None


def test_frames_are_picked_from_best_to_worst(tmp_path):
    rows = [{"method": "ours", "frame": f, "day": "1", "iou_left": v, "iou_right": v}
            for f, v in zip(range(7), [0.5, 0.9, 0.1, 0.7, 0.3, 0.8, 0.2])]
    rows.append({"method": "raw_ks", "frame": 99, "day": "1", "iou_left": 1.0, "iou_right": 1.0})
    assert per_frame.pick_frames(rows, 3) == [1, 0, 2]  # best 0.9, median 0.5, worst 0.1
    assert per_frame.pick_frames(rows, 20) == [1, 5, 3, 0, 4, 6, 2]
    assert per_frame.frame_notes(rows)[1] == "IoU left 0.90 right 0.90"


@pytest.fixture(scope="module")
def bottleneck_ckpt(tmp_path_factory) -> Path:
    """An untrained bottleneck (and the inpainting checkpoint it loads), saved as Lightning does."""
    from strasnet.robot.config import default_robot
    from strasnet.tasks.bottleneck import BottleneckTask
    from strasnet.tasks.inpaint import InpaintTask

    tmp_path = tmp_path_factory.mktemp("ckpt")
    torch.manual_seed(0)
    robot = default_robot().to_dict()
    inpaint = InpaintTask(robot, (32, 40), base=8, depth=2, w_perceptual=0.0)
    ickpt = {"hyper_parameters": dict(inpaint.hparams), "state_dict": inpaint.state_dict()}
    inpaint.on_save_checkpoint(ickpt)
    torch.save(ickpt, tmp_path / "i.ckpt")
    task = BottleneckTask(robot, (32, 40), inpaint_ckpt=str(tmp_path / "i.ckpt"),
                          regressor={"backbone": "resnet18", "cut": "layer1", "head_channels": 8, "head_hidden": [8, 8]},
                          decoder_base=4, decoder_depth=2, perceptual_weights=None)
    task.setup_fit()  # the frozen stages (beta from i.ckpt) travel inside the checkpoint
    ckpt = {"hyper_parameters": dict(task.hparams), "state_dict": task.state_dict()}
    task.on_save_checkpoint(ckpt)  # what it is (checkpoint["strasnet"]), as a Trainer's save writes it
    torch.save(ckpt, tmp_path / "b.ckpt")
    return tmp_path / "b.ckpt"


def test_qualitative_panel_of_a_checkpoint(tmp_path, make_dataset, bottleneck_ckpt):
    root = make_dataset(tmp_path / "d", n=6, size=(32, 40), days=1)
    out = qualitative.qualitative_panel(bottleneck_ckpt, root, [4, 1], tmp_path / "q.png", notes={4: "IoU left 0.5"})
    w, h = qualitative.qualitative_px(2, (32, 40))
    assert png(out).shape == (h, w, 3)
    with pytest.raises(ValueError, match="no frame 77"):
        qualitative.qualitative_panel(bottleneck_ckpt, root, [77], tmp_path / "q2.png")


def test_report_writes_what_the_test_run_supports(tmp_path, make_dataset, bottleneck_ckpt):
    root = make_dataset(tmp_path / "d", n=12, size=(32, 40), days=1)
    res_dir = tmp_path / "results"
    res_dir.mkdir()
    write_per_frame(res_dir / "per_frame.csv", n=12)
    (res_dir / "results.json").write_text(json.dumps(
        {"dataset": str(root), "methods": {}, "sources": {"ours": {"checkpoint": str(bottleneck_ckpt)}}}))
    # per_frame.csv frame ids are 100..111; the dataset's are 0..11: remap to dataset frames
    text = (res_dir / "per_frame.csv").read_text()
    for f in range(12):
        text = text.replace(f",{100 + f},", f",{f},")
    (res_dir / "per_frame.csv").write_text(text)
    assert is_test_run(res_dir)
    written = write_report(res_dir, frames=2)
    assert written == [res_dir / name for name in ("errors.png", "iou.png", "qualitative.png")]
    assert png(res_dir / "qualitative.png").shape[:2][::-1] == qualitative.qualitative_px(2, (32, 40))
    empty = tmp_path / "empty"
    empty.mkdir()
    assert not is_test_run(empty)
    with pytest.raises(FileNotFoundError, match="holds no results.json"):
        write_report(empty)
    (empty / "results.json").write_text("{}")
    with pytest.raises(FileNotFoundError, match="no per_frame.csv"):
        write_report(empty)
    with pytest.raises(FileNotFoundError, match="dataset .* does not exist"):
        write_report(res_dir, data=tmp_path / "nowhere")


def test_multirun_figures_of_summaries(tmp_path):
    entry = {"left": {"iou": 0.6}, "right": {"iou": 0.7}}
    cv = {"days": ["1", "2"], "mean": {"raw_ks": entry, "ours": entry}, "std": {"ours": {"left": {"iou": 0.05}}},
          "folds": {d: {"methods": {"raw_ks": entry, "ours": entry}} for d in ("1", "2")}}
    w, h = canvas.figure_px("cv")
    assert png(cv_figure(cv, tmp_path / "cv_iou.png")).shape == (h, w, 3)
    runs = [{"job": str(i), "swept": {"stage.task.alpha_r": a}, "criterion": c,
             "gt": {"val/gt/iou_left": 0.5 + a, "val/gt/iou_ks_left": 0.1}} for i, (a, c) in enumerate([(0.01, 0.7), (0.1, 0.6)])]
    sweep = {"runs": runs, "swept": ["stage.task.alpha_r"], "criterion": {"monitor": "val/select", "mode": "min"},
             "best": {"job": "1"}}
    w, h = canvas.figure_px("sweep")
    assert png(sweep_figure(sweep, tmp_path / "sweep.png")).shape == (h, w, 3)
