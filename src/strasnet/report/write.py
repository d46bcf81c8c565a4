"""Every figure of a test run folder (results.json + per_frame.csv): ``errors.png``, ``iou.png``
and, when its bottleneck checkpoint and dataset are on disk, ``qualitative.png``.

A folder without results.json (a sweep or cv multirun) is the pipeline's: it writes the summary,
then draws it with :mod:`strasnet.report.multirun`.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from strasnet.report.boxplots import error_boxplots, iou_boxplots
from strasnet.report.per_frame import frame_notes, pick_frames, read_per_frame
from strasnet.report.qualitative import qualitative_panel

log = logging.getLogger("strasnet")

RESULTS, PER_FRAME = "results.json", "per_frame.csv"


def is_test_run(run_dir: str | Path) -> bool:
    """Whether ``run_dir`` is a test run's folder (it holds results.json)."""
    return (Path(run_dir) / RESULTS).is_file()


def write_report(
    run_dir: str | Path, ckpt: str | Path | None = None, data: str | Path | None = None, frames: int = 4
) -> list[Path]:
    """The figures of the test run in ``run_dir``; returns the files written.

    errors.png (data with k), iou.png and, when a bottleneck checkpoint is known (``ckpt``, else
    results.json's ``ours``) and its dataset is on disk (``data``, else results.json's),
    qualitative.png of ``frames`` test frames from best to worst IoU of ours.
    """
    root = Path(run_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"strasnet report: {root} is not a folder")
    results_path, per_frame = root / RESULTS, root / PER_FRAME
    if not results_path.is_file():
        raise FileNotFoundError(f"strasnet report: {root} holds no {RESULTS} + {PER_FRAME}")
    if not per_frame.is_file():
        raise FileNotFoundError(f"strasnet report: {root} has {RESULTS} but no {PER_FRAME}")
    results = json.loads(results_path.read_text())
    rows = read_per_frame(per_frame)
    written = [p for p in (error_boxplots(rows, root / "errors.png"), iou_boxplots(rows, root / "iou.png")) if p]
    for given, what in ((ckpt, "checkpoint"), (data, "dataset")):
        if given is not None and not Path(given).exists():
            raise FileNotFoundError(f"strasnet report: {what} {given} does not exist")
    ckpt = ckpt or (results.get("sources", {}).get("ours") or {}).get("checkpoint")
    data = data or (results.get("cv") or {}).get("dataset") or results.get("dataset") or None
    if ckpt and data and Path(ckpt).is_file() and Path(data).is_dir():
        picked = pick_frames(rows, frames)
        title = f"Kinematic bottleneck ({Path(ckpt).name}) on test frames, best to worst IoU of ours"
        written.append(qualitative_panel(ckpt, data, picked, root / "qualitative.png", title, frame_notes(rows)))
    elif ckpt or data:
        log.info("qualitative.png skipped: checkpoint %s / dataset %s not found", ckpt, data)
    return written
