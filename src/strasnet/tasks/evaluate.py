"""EvaluationTask: any set of trained regressors, plus the raw k_s, on a dataset's test split.

Per method and instrument: MAE of t [mm], r [deg], b [mm] where k is known, and IoU where masks
or k are known. The IoU renders the predicted kinematics with the reference (VTK) renderer, the
geometry the dataset's masks were made with, and compares per frame with the ground-truth masks
(or, for data with k but no masks, with the reference render of k); frames where both masks are
empty are left out of an instrument's mean. Writes results.json, results.md (Table II / III
layout) and per_frame.csv (one row per frame and method, for figures). With an ``oracle_k`` row
(psi trained on the true k) results.json also holds each method's ``gain_share``: the share of the
gain raw k_s -> oracle it closes, per instrument and metric (None where the oracle is no better).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Sequence

import lightning as L
import numpy as np
import torch

from strasnet.evaluation.metrics import ERR_PREFIX, IOU_PREFIX, JointMAE, MaskIoU, per_frame_iou
from strasnet.evaluation.tables import LABELS, gain_shares, results_markdown
from strasnet.paths import write_atomically
from strasnet.render.soft import SoftRenderer
from strasnet.result_files import write_pair
from strasnet.robot.config import robot_from_dict
from strasnet.tasks.checkpoint import CheckpointError, describe, load_regressor, with_article
from strasnet.tasks.defaults import stage_defaults

METHOD_ORDER = ("raw_ks", "bsup_ks", "bsup_soft_ks", "ours", "oracle_k")
D = stage_defaults("evaluate")  # conf/stage/evaluate.yaml: the hyper-parameters' one source


class EvaluationTask(L.LightningModule):
    def __init__(
        self,
        robot: dict,
        image_size: Sequence[int],
        methods: dict[str, str | None] | None = D["methods"],
        iou_renderer: str = D["iou_renderer"],
        dataset_name: str = "",
    ):
        super().__init__()
        if iou_renderer not in ("reference", "analytic"):
            raise ValueError(f"stage.task.iou_renderer: expected reference or analytic, got '{iou_renderer}'")
        self.robot = robot_from_dict(robot)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.iou_renderer = iou_renderer
        self.dataset_name = dataset_name
        self.regressors = torch.nn.ModuleDict()
        self.method_info: dict[str, dict] = {"raw_ks": {"source": "measured kinematics k_s"}}
        for name, path in (methods or {}).items():
            if not path:
                continue
            net, meta = load_regressor(path)
            if name in LABELS and name != meta["method"]:  # a known row given another method's file
                raise CheckpointError(f"{Path(path).name} is {describe(meta)}; stage.task.methods.{name} expects "
                                      f"{with_article(LABELS[name])} checkpoint")
            if tuple(meta["image_size"]) != self.image_size:
                raise CheckpointError(f"method {name}: {path} was trained at {tuple(meta['image_size'])}, the data is {self.image_size}")
            if list(meta["joints"]) != list(self.robot.joints.names):
                raise CheckpointError(f"method {name}: {path} regresses joints {meta['joints']}, the data has "
                                      f"{list(self.robot.joints.names)}")
            self.regressors[name] = net
            self.method_info[name] = {"checkpoint": str(path), "method": meta["method"], "task": meta["task"],
                                      "tolerance": meta.get("tolerance"),
                                      "tolerance_unit": meta.get("tolerance_unit", "range"),
                                      "tolerance_joints": meta.get("tolerance_joints")}
        names = ["raw_ks", *self.regressors.keys()]
        n, n_inst = self.robot.n_joints, len(self.robot.instruments)
        self.mae = torch.nn.ModuleDict({m: JointMAE(n) for m in names})
        self.iou = torch.nn.ModuleDict({m: MaskIoU(n_inst) for m in names})
        self.soft = SoftRenderer(self.robot, *self.image_size)
        self._reference = None
        self.rows: list[dict] = []
        self.results_dir: Path | None = None

    def render(self, k: torch.Tensor) -> torch.Tensor:
        """Binary masks (B, I, H, W) of physical joints k (B, n)."""
        if self.iou_renderer == "analytic":
            return self.soft.hard(k)
        if self._reference is None:
            # VTK needs an OpenGL library: imported only when the reference renderer is used.
            from strasnet.render.reference import ReferenceRenderer

            self._reference = ReferenceRenderer(self.robot, *self.image_size)
        masks = [self._reference.render(ki).masks for ki in k.detach().cpu().numpy()]
        return torch.from_numpy(np.stack(masks)).to(k.device)

    def test_step(self, batch: dict, batch_idx: int) -> None:
        has_k = bool(batch["has_k"].all())
        gt = batch["masks"] if bool(batch["has_masks"].all()) else (self.render(batch["k"]) if has_k else None)
        preds = {"raw_ks": batch["ks"]}
        for name, net in self.regressors.items():
            preds[name] = self.robot.joints.denormalise(net(batch["image"]))
        for name, k_hat in preds.items():
            row_err = (k_hat - batch["k"]).abs() if has_k else None
            if has_k:
                self.mae[name].update(k_hat, batch["k"])
            iou = defined = None
            if gt is not None:
                pred_masks = self.render(k_hat)
                self.iou[name].update(pred_masks, gt)
                iou, defined = per_frame_iou(pred_masks, gt > 0.5)
            for i, frame in enumerate(batch["frame"]):
                row = {"method": name, "frame": int(frame), "day": batch["day"][i]}
                for j, jn in enumerate(self.robot.joints.names):
                    row[f"{ERR_PREFIX}{jn}"] = float(row_err[i, j]) if row_err is not None else ""
                for j, inst in enumerate(self.robot.instrument_names):
                    row[f"{IOU_PREFIX}{inst}"] = float(iou[i, j]) if iou is not None and defined[i, j] else ""
                self.rows.append(row)

    def on_test_epoch_end(self) -> None:
        methods: dict[str, dict] = {}
        joints = self.robot.joints
        for name in self.mae.keys():
            mae = self.mae[name].compute() if self.mae[name].count > 0 else None
            iou = self.iou[name].compute() if self.iou[name].count.sum() > 0 else None
            per_inst = {}
            for i, inst in enumerate(self.robot.instrument_names):
                entry: dict[str, float] = {}
                if mae is not None:
                    for j in joints.of_instrument(inst):
                        entry[joints.metric_key(j)] = float(mae[j])
                if iou is not None:
                    entry["iou"] = float(iou[i])
                per_inst[inst] = entry
                for key, v in entry.items():
                    self.log(f"test/{name}/{inst}_{key}", v)
            methods[name] = per_inst
        ordered = {m: methods[m] for m in sorted(methods, key=lambda m: (METHOD_ORDER + (m,)).index(m))}
        results = {
            "dataset": self.dataset_name,
            "split": "test",
            "image_size": list(self.image_size),
            "iou_renderer": self.iou_renderer,
            "n_frames": len(self.rows) // max(1, len(methods)),
            "methods": ordered,
            "sources": self.method_info,
            "joints": {"names": list(joints.names), "kinds": list(joints.kinds), "units": list(joints.units)},
        }
        shares = gain_shares(results)  # with an oracle_k row: each method's share of raw k_s -> oracle
        if shares:
            results["gain_share"] = shares
        if self.results_dir is not None and self.trainer.is_global_zero:
            write_test_results(self.results_dir, results, self.rows)
        self.results = results


def write_test_results(out_dir: str | Path, results: dict, rows: Sequence[dict]) -> None:
    """results.json, results.md (:func:`results_markdown`) and per_frame.csv (``rows``: one per
    frame and method) in ``out_dir``, each written atomically."""
    write_pair(out_dir, "results", results, results_markdown(results))

    def write_rows(path: Path) -> None:
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
            w.writeheader()
            w.writerows(rows)

    write_atomically(Path(out_dir) / "per_frame.csv", write_rows)
