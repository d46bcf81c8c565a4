"""`strasnet report DIR`: the figures (and summaries) of whatever kind of folder DIR is.

- a test run (results.json + per_frame.csv): errors.png, iou.png and qualitative.png;
- a cross-validation multirun (fold folders whose results.json has a ``cv`` block): cv.json,
  cv.md and cv_iou.png;
- a fit sweep (job folders with fit.json): sweep.json, sweep.md and sweep.png.
"""

from __future__ import annotations

from pathlib import Path

from strasnet.pipeline.cv.summary import CV_FIGURE, CV_JSON, CV_MD, write_cv_summary
from strasnet.pipeline.sweep_summary import SWEEP_FIGURE, SWEEP_JSON, SWEEP_MD, write_sweep_summary
from strasnet.report.multirun import cv_figure, sweep_figure
from strasnet.report.write import write_report


def write_any_report(
    path: str | Path, ckpt: str | Path | None = None, data: str | Path | None = None, frames: int = 4
) -> list[Path]:
    """Every figure ``path`` supports (a multirun's summary rewritten first); the files written.

    For a test run, ``ckpt`` (default: results.json's ``ours``) and ``data`` (default:
    results.json's dataset) give qualitative.png its ``frames`` test frames."""
    root = Path(path)
    if not root.is_dir():
        raise FileNotFoundError(f"strasnet report: {root} is not a folder")
    if (root / "results.json").is_file():
        if not (root / "per_frame.csv").is_file():
            raise FileNotFoundError(f"strasnet report: {root} has results.json but no per_frame.csv")
        return write_report(root, ckpt=ckpt, data=data, frames=frames)
    cv = write_cv_summary(root)
    if cv is not None:
        return [root / CV_JSON, root / CV_MD, cv_figure(cv, root / CV_FIGURE)]
    sweep = write_sweep_summary(root)
    if sweep is not None:
        return [root / SWEEP_JSON, root / SWEEP_MD, sweep_figure(sweep, root / SWEEP_FIGURE)]
    raise FileNotFoundError(
        f"strasnet report: {root} holds no results.json + per_frame.csv, and no job of a sweep or cv"
    )
