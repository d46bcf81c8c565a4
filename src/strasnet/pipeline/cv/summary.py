"""The aggregate of a cross-validation multirun: cv.json and cv.md in the multirun folder.

Per held-out day, the fold's results.json (see :mod:`strasnet.pipeline.cv.fold`); per method,
instrument and metric, the plain mean of the per-day values and their standard deviation.
:class:`CVSummary` is the Hydra callback (``conf/hydra/default.yaml``) that writes them, with
cv_iou.png, once every fold of a cv multirun has returned; other multiruns are left alone.
"""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path
from typing import Any

from strasnet.errors import InputError
from strasnet.evaluation.tables import IOU_KEY, LABELS, fmt, md_table, metric_columns
from strasnet.pipeline.multirun import MultirunSummary, job_dirs
from strasnet.report.multirun import cv_figure
from strasnet.result_files import write_pair

CV = "cv"  # the pair cv.json / cv.md
CV_JSON, CV_MD, CV_FIGURE = f"{CV}.json", f"{CV}.md", "cv_iou.png"


def day_order(day: Any) -> tuple:
    """Sort key of days: numbers by value (2 before 10), then names."""
    text = str(day)
    return (0, int(text), "") if text.lstrip("-").isdigit() else (1, 0, text)


def fold_results(multirun_dir: str | Path) -> list[tuple[Path, dict]]:
    """(job folder, results.json) of every finished fold of a cv multirun, in job order."""
    found = []
    for job in job_dirs(multirun_dir):
        path = job / "results.json"
        if path.is_file():
            res = json.loads(path.read_text())
            if isinstance(res.get("cv"), dict) and "methods" in res:
                found.append((job, res))
    return found


def _stats(values: list[float]) -> dict[str, float]:
    return {"mean": statistics.fmean(values), "std": statistics.pstdev(values) if len(values) > 1 else 0.0,
            "n_days": len(values)}


def aggregate_cv(multirun_dir: str | Path) -> dict | None:
    """Per-day and mean metrics of a cv multirun; None when no fold result is there.

    The mean of a metric is the plain mean of the per-day values (the paper: "the average of
    the results obtained for each day"); ``std`` is their population standard deviation.
    """
    folds = fold_results(multirun_dir)
    if not folds:
        return None
    per_day: dict[str, dict] = {}
    for job, res in folds:
        day = str(res["cv"]["held_out_day"])
        if day in per_day:
            raise InputError(f"{multirun_dir}: two folds hold out day {day} ({per_day[day]['dir']}, {job})")
        per_day[day] = {
            "dir": str(job),
            "training_days": res["cv"].get("training_days"),
            "n_test_frames": res["cv"].get("n_test_frames", res.get("n_frames")),
            "backgrounds": res["cv"].get("backgrounds"),
            "methods": res["methods"],
        }
    days = sorted(per_day, key=day_order)
    values: dict[str, dict[str, dict[str, list[float]]]] = {}
    for d in days:
        for method, per_inst in per_day[d]["methods"].items():
            for inst, entry in per_inst.items():
                for key, v in entry.items():
                    if v is not None and math.isfinite(float(v)):
                        values.setdefault(method, {}).setdefault(inst, {}).setdefault(key, []).append(float(v))
    mean = {m: {i: {k: _stats(v)["mean"] for k, v in e.items()} for i, e in pi.items()} for m, pi in values.items()}
    std = {m: {i: {k: _stats(v)["std"] for k, v in e.items()} for i, e in pi.items()} for m, pi in values.items()}
    n_days = {m: {i: {k: len(v) for k, v in e.items()} for i, e in pi.items()} for m, pi in values.items()}
    first = folds[0][1]
    return {
        "protocol": "leave-one-day-out cross-validation: train on the other days, test on the held-out day",
        "multirun_dir": str(multirun_dir),
        "dataset": first["cv"].get("dataset") or first.get("dataset"),
        "image_size": first.get("image_size"),
        "iou_renderer": first.get("iou_renderer"),
        "days": days,
        "folds": {d: per_day[d] for d in days},
        "mean": mean,
        "std": std,
        "n_days": n_days,
    }


def cv_markdown(summary: dict) -> str:
    """cv.md: the IoU per day and mean like Table III, the mean joint errors, the folds."""
    days = summary["days"]
    mean = summary["mean"]
    instruments = list(next(iter(mean.values())))
    methods = list(mean)
    head = ["method"] + [f"{inst} day {d}" for inst in instruments for d in [*days, "mean"]]
    head = [h.replace("day mean", "mean") for h in head]
    lines = [
        "# Leave-one-day-out cross-validation (Table III layout)",
        "",
        f"Dataset {summary.get('dataset') or '-'}, days {', '.join(days)}; each column `day d` is the fold "
        f"trained on the other days and tested on day d's frames with masks; `mean` is the mean of the "
        f"per-day values. IoU of the re-projected masks ({summary.get('iou_renderer') or 'reference'} "
        f"renderer), higher is better.",
    ]

    def cell(m: str, inst: str, d: str | None, key: str, digits: int) -> str:
        if d is None:
            v = mean.get(m, {}).get(inst, {}).get(key)
        else:
            v = summary["folds"][d]["methods"].get(m, {}).get(inst, {}).get(key)
        return fmt(v, f".{digits}f", missing="")

    rows = ([LABELS.get(m, m), *(cell(m, i, d, IOU_KEY, 3) for i in instruments for d in [*days, None])]
            for m in methods)
    lines += ["", *md_table(head, rows)]
    mae = [c for c in metric_columns(mean) if c[0] != IOU_KEY]
    if mae:
        head = ["method"] + [f"{inst} {label}" for inst in instruments for _, label, _ in mae]
        rows = ([LABELS.get(m, m), *(cell(m, i, None, k, d) for i in instruments for k, _, d in mae)] for m in methods)
        lines += ["", "Mean absolute joint errors, mean over the days (the data has ground-truth k):", "",
                  *md_table(head, rows)]
    folds = ([f"day {d}", ", ".join(map(str, summary["folds"][d]["training_days"] or [])),
              summary["folds"][d]["n_test_frames"], _backgrounds_text(summary["folds"][d].get("backgrounds"), d),
              f"`{summary['folds'][d]['dir']}`"] for d in days)
    lines += ["", *md_table(["fold", "training days", "test frames", "backgroundizer images", "folder"], folds)]
    return "\n".join(lines) + "\n"


def _backgrounds_text(bg: dict | None, day: str) -> str:
    """What a fold's inpainting network trained on, for the fold table."""
    if not bg:
        return "-"
    if "used" not in bg:
        return f"all of {bg.get('source')}"
    text = f"{bg['used']} of days {', '.join(map(str, bg.get('days') or []))}"
    if bg.get("unattributed"):
        text += f" ({bg['unattributed']} of unknown day)"
    return text + f"; {bg.get('excluded_held_out_day', 0)} of day {day} left out"


def write_cv_summary(multirun_dir: str | Path) -> dict | None:
    """cv.json and cv.md in ``multirun_dir``; None (nothing written) without fold results."""
    summary = aggregate_cv(multirun_dir)
    if summary is None:
        return None
    root = Path(multirun_dir)
    write_pair(root, CV, summary, cv_markdown(summary))
    return summary


class CVSummary(MultirunSummary):
    """cv.json / cv.md (and cv_iou.png) once every fold of a cv multirun returned."""

    what, summary_file = "cross-validation summary", CV_MD

    def write(self, root: Path) -> dict | None:
        return write_cv_summary(root)

    def draw(self, summary: dict, root: Path) -> None:
        cv_figure(summary, root / CV_FIGURE)
