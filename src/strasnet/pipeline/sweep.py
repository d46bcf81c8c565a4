"""Reading the runs of a `strasnet fit -m ...` sweep: one row per job folder ``<multirun>/<job num>/``.

Per run: its overrides, the label-free criterion the checkpoint callback monitored (``val/select``
for the regressors; ``fit.json``'s ``best_score``), and beside it the ground-truth validation
metrics (``val/gt/...``) of the *same* epoch, read from the run's CSV log (or, without one,
fit.json's last-epoch values, marked so), and the robot the run trained with (its joints' names,
order and units). :mod:`strasnet.pipeline.sweep_summary` makes sweep.json / sweep.md of them.
"""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path
from typing import Any

import yaml

from strasnet.losses.soft_mse import tolerance_per_joint, tolerance_physical
from strasnet.robot.config import JointSpace, robot_from_dict

_BEST_EPOCH = re.compile(r"best-(\d+)")
GT_PREFIX = "val/gt/"
RECONSTRUCTION = "val/loss_r"


def read_yaml(path: Path) -> Any:
    """A YAML file's content; None when it is missing or unreadable."""
    try:
        return yaml.safe_load(path.read_text()) if path.is_file() else None
    except yaml.YAMLError:
        return None


def finite(v: Any) -> float | None:
    """``v`` as a finite float, else None."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def metrics_at_epoch(csv_path: Path, epoch: int, prefix: str = GT_PREFIX) -> dict[str, float] | None:
    """The ``prefix`` metrics logged at the validation of ``epoch`` in a CSVLogger metrics.csv."""
    if not csv_path.is_file():
        return None
    found: dict[str, float] = {}
    with open(csv_path, newline="") as f:
        for row in csv.DictReader(f):
            if finite(row.get("epoch")) != float(epoch):
                continue
            for key, value in row.items():
                if key and key.startswith(prefix) and finite(value) is not None:
                    found[key] = finite(value)
    return found or None


def run_joints(job: Path) -> JointSpace | None:
    """The joints of the robot a run trained with: the task's (its logged hparams.yaml), else the
    robot group of its config; None when neither describes a robot."""
    robot = None
    for hp in (job / "csv" / "hparams.yaml", job / "tensorboard" / "hparams.yaml"):
        robot = (read_yaml(hp) or {}).get("robot")
        if robot:
            break
    robot = robot or (read_yaml(job / ".hydra" / "config.yaml") or {}).get("robot")
    if not robot:
        return None
    try:
        return robot_from_dict(robot).joints
    except Exception:  # an unresolved or foreign robot config: no physical units then
        return None


def read_run(job: Path) -> dict | None:
    """One job of a fit sweep as a row of the summary; None when it wrote no fit.json."""
    fit_path = job / "fit.json"
    if not fit_path.is_file():
        return None
    fit = json.loads(fit_path.read_text())
    overrides = read_yaml(job / ".hydra" / "overrides.yaml") or []
    config = read_yaml(job / ".hydra" / "config.yaml") or {}
    stage = config.get("stage") or {}
    best_ckpt = fit.get("best_ckpt")
    m = _BEST_EPOCH.search(Path(best_ckpt).name) if best_ckpt else None
    best_epoch = int(m.group(1)) if m else None
    at_best = metrics_at_epoch(job / "csv" / "metrics.csv", best_epoch, "val/") if best_epoch is not None else None
    gt = {k: v for k, v in (at_best or {}).items() if k.startswith(GT_PREFIX)} or None
    label_free = {k: v for k, v in (at_best or {}).items() if not k.startswith(GT_PREFIX)}
    gt_source = f"csv/metrics.csv at the best epoch ({best_epoch})" if gt else None
    if gt is None:
        gt = {k: v for k, v in (fit.get("metrics") or {}).items() if k.startswith(GT_PREFIX) and finite(v) is not None}
        gt_source = "fit.json metrics (last epoch)" if gt else None
    return {
        "job": job.name,
        "dir": str(job),
        "overrides": [str(o) for o in overrides],
        "stage": fit.get("stage"),
        "monitor": fit.get("monitor"),
        "mode": stage.get("mode") or "min",
        "criterion": finite(fit.get("best_score")),
        "best_epoch": best_epoch,
        "best_ckpt": best_ckpt,
        "epochs": fit.get("epochs"),
        "label_free": label_free,
        "gt": gt,
        "gt_source": gt_source,
        "tolerance": finite(config.get("tolerance")),
        "tolerance_physical": _tolerance_physical(job, config),
    }


def _tolerance_physical(job: Path, config: dict) -> dict[str, float] | None:
    """The tolerance per joint in physical units (mm, deg), from the robot the task trained with:
    t * span, or t * sigma with ``tolerance_unit=noise``."""
    t = finite(config.get("tolerance"))
    joints = run_joints(job) if t is not None else None
    if joints is None:
        return None
    physical = tolerance_physical(tolerance_per_joint(t, config.get("tolerance_unit") or "range", joints), joints)
    return {name: float(v) for name, v in zip(joints.names, physical)}


def mean_gt_iou(run: dict) -> float | None:
    """The mean ground-truth validation IoU of a run over its instruments (k_s's left out)."""
    ious = [v for k, v in (run.get("gt") or {}).items() if re.fullmatch(r"val/gt/iou_(?!ks_).+", k)]
    return sum(ious) / len(ious) if ious else None
