"""The summary of a `strasnet fit -m ...` sweep: sweep.json and sweep.md in the multirun folder.

Per run (one job folder ``<multirun>/<job num>/``): its overrides, the label-free criterion the
checkpoint callback monitored (``val/select`` for the regressors; ``fit.json``'s ``best_score``),
and beside it the ground-truth validation metrics (``val/gt/...``) of the *same* epoch, read from
the run's CSV log (or, without one, fit.json's last-epoch values, marked so). The best run by the
label-free criterion is named, and so is the one the ground truth would have picked, so the
reader sees how well the criterion chooses (the paper tuned t by such a search).

:class:`SweepSummary` is the Hydra callback (``conf/hydra/default.yaml``) that writes it at the
end of every multirun; a multirun whose jobs wrote no fit.json (``strasnet test -m``, ``strasnet
cv``) is left alone. ``strasnet report MULTIRUN_DIR`` rewrites it by hand (e.g. after a failed job).
This module imports nothing heavy: Hydra instantiates the callback for every run.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import re
from pathlib import Path
from typing import Any

import yaml
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from strasnet.evaluation.tables import md_head

log = logging.getLogger("strasnet")

SWEEP_JSON, SWEEP_MD = "sweep.json", "sweep.md"
_BEST_EPOCH = re.compile(r"best-(\d+)")
GT_PREFIX = "val/gt/"
RECONSTRUCTION = "val/loss_r"
_JOINT_ORDER = {"t": 0, "r": 1, "b": 2}
_UNITS = {"t": "mm", "r": "deg", "b": "mm"}


def job_dirs(multirun_dir: str | Path) -> list[Path]:
    """The job folders of a multirun (those Hydra wrote a ``.hydra/`` into), in job order."""
    root = Path(multirun_dir)
    jobs = [p for p in root.iterdir() if p.is_dir() and (p / ".hydra").is_dir()] if root.is_dir() else []
    return sorted(jobs, key=lambda p: (0, int(p.name), "") if p.name.isdigit() else (1, 0, p.name))


def _read_yaml(path: Path) -> Any:
    try:
        return yaml.safe_load(path.read_text()) if path.is_file() else None
    except yaml.YAMLError:
        return None


def _finite(v: Any) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _split_override(o: str) -> tuple[str, str]:
    key, _, value = o.partition("=")
    return key.lstrip("+~"), value


def metrics_at_epoch(csv_path: Path, epoch: int, prefix: str = GT_PREFIX) -> dict[str, float] | None:
    """The ``prefix`` metrics logged at the validation of ``epoch`` in a CSVLogger metrics.csv."""
    if not csv_path.is_file():
        return None
    found: dict[str, float] = {}
    with open(csv_path, newline="") as f:
        for row in csv.DictReader(f):
            if _finite(row.get("epoch")) != float(epoch):
                continue
            for key, value in row.items():
                if key and key.startswith(prefix) and _finite(value) is not None:
                    found[key] = _finite(value)
    return found or None


def read_run(job: Path) -> dict | None:
    """One job of a fit sweep as a row of the summary; None when it wrote no fit.json."""
    fit_path = job / "fit.json"
    if not fit_path.is_file():
        return None
    fit = json.loads(fit_path.read_text())
    overrides = _read_yaml(job / ".hydra" / "overrides.yaml") or []
    config = _read_yaml(job / ".hydra" / "config.yaml") or {}
    stage = config.get("stage") or {}
    best_ckpt = fit.get("best_ckpt")
    m = _BEST_EPOCH.search(Path(best_ckpt).name) if best_ckpt else None
    best_epoch = int(m.group(1)) if m else None
    at_best = metrics_at_epoch(job / "csv" / "metrics.csv", best_epoch, "val/") if best_epoch is not None else None
    gt = {k: v for k, v in (at_best or {}).items() if k.startswith(GT_PREFIX)} or None
    label_free = {k: v for k, v in (at_best or {}).items() if not k.startswith(GT_PREFIX)}
    gt_source = f"csv/metrics.csv at the best epoch ({best_epoch})" if gt else None
    if gt is None:
        gt = {k: v for k, v in (fit.get("metrics") or {}).items() if k.startswith(GT_PREFIX) and _finite(v) is not None}
        gt_source = "fit.json metrics (last epoch)" if gt else None
    return {
        "job": job.name,
        "dir": str(job),
        "overrides": [str(o) for o in overrides],
        "stage": fit.get("stage"),
        "monitor": fit.get("monitor"),
        "mode": stage.get("mode") or "min",
        "criterion": _finite(fit.get("best_score")),
        "best_epoch": best_epoch,
        "best_ckpt": best_ckpt,
        "epochs": fit.get("epochs"),
        "label_free": label_free,
        "gt": gt,
        "gt_source": gt_source,
        "tolerance": _finite(config.get("tolerance")),
        "tolerance_physical": _tolerance_physical(job, config),
    }


def _tolerance_physical(job: Path, config: dict) -> dict[str, float] | None:
    """t * span per joint (mm, deg), from the robot the task trained with (its hparams.yaml)."""
    t = _finite(config.get("tolerance"))
    if t is None:
        return None
    robot = None
    for hp in (job / "csv" / "hparams.yaml", job / "tensorboard" / "hparams.yaml"):
        robot = (_read_yaml(hp) or {}).get("robot")
        if robot:
            break
    robot = robot or config.get("robot")
    if not robot:
        return None
    try:
        from strasnet.robot.config import robot_from_dict

        joints = robot_from_dict(robot).joints
    except Exception:  # an unresolved or foreign robot config: no physical units then
        return None
    return {name: float(t * s) for name, s in zip(joints.names, joints.span)}


def _swept_keys(runs: list[dict]) -> list[str]:
    """Override keys whose value differs between runs (what the sweep varied), in order."""
    per_run = [dict(_split_override(o) for o in r["overrides"]) for r in runs]
    order: list[str] = []
    for ov in per_run:
        order += [k for k in ov if k not in order]
    return [k for k in order if len({ov.get(k) for ov in per_run}) > 1]


def _mean_gt_iou(run: dict) -> float | None:
    ious = [v for k, v in (run.get("gt") or {}).items() if re.fullmatch(r"val/gt/iou_(?!ks_).+", k)]
    return sum(ious) / len(ious) if ious else None


def _pick(runs: list[dict], key, mode: str) -> dict | None:
    scored = [r for r in runs if key(r) is not None]
    if not scored:
        return None
    return (max if mode == "max" else min)(scored, key=key)


def summarise_sweep(multirun_dir: str | Path) -> dict | None:
    """The summary of a fit multirun, or None when no job of it wrote a fit.json."""
    root = Path(multirun_dir)
    jobs = job_dirs(root)
    runs, failed = [], []
    for job in jobs:
        row = read_run(job)
        if row is None:
            failed.append(job.name)
        else:
            runs.append(row)
    if not runs:
        return None
    swept = _swept_keys(runs)
    for r in runs:
        ov = dict(_split_override(o) for o in r["overrides"])
        r["swept"] = {k: ov.get(k) for k in swept}
    monitors = sorted({r["monitor"] for r in runs if r["monitor"]})
    mode = runs[0]["mode"]
    # Runs chosen by different monitors (a sweep over stages) have no common criterion.
    best = _pick(runs, lambda r: r["criterion"], mode) if len(monitors) == 1 else None
    best_gt = _pick(runs, _mean_gt_iou, "max")
    # val/select holds L_a(t), which shrinks as t grows: across tolerances it leans to large t.
    # The reconstruction loss (bottleneck) is label-free and does not depend on t.
    t_swept = any(k.split(".")[-1] == "tolerance" for k in swept)
    best_rec = _pick(runs, lambda r: (r.get("label_free") or {}).get(RECONSTRUCTION), "min") if t_swept else None
    summary = {
        "multirun_dir": str(root),
        "n_runs": len(runs),
        "failed_jobs": failed,
        "swept": swept,
        "criterion": {"monitor": monitors[0] if len(monitors) == 1 else monitors, "mode": mode,
                      "note": "label-free: the value the checkpoint callback selected on (fit.json best_score)"},
        "runs": runs,
        "best": _brief(best),
        "best_by_reconstruction": _brief(best_rec),
        "best_by_gt_iou": _brief(best_gt),
    }
    if best is not None and best_gt is not None:
        ranked = sorted((r for r in runs if _mean_gt_iou(r) is not None), key=_mean_gt_iou, reverse=True)
        jobs_ranked = [r["job"] for r in ranked]
        summary["best_gt_iou_rank"] = (1 + jobs_ranked.index(best["job"])) if best["job"] in jobs_ranked else None
    return summary


def _brief(run: dict | None) -> dict | None:
    if run is None:
        return None
    return {"job": run["job"], "swept": run["swept"], "overrides": run["overrides"],
            "criterion": run["criterion"], "mean_gt_iou": _mean_gt_iou(run), "best_ckpt": run["best_ckpt"]}


def _fmt(v: Any, digits: int = 4) -> str:
    f = _finite(v)
    return "" if f is None else f"{f:.{digits}g}"


def sweep_markdown(summary: dict) -> str:
    runs = summary["runs"]
    swept = summary["swept"]
    gt_keys = list(dict.fromkeys(k for r in runs for k in (r["gt"] or {}) if "iou_ks_" not in k))
    gt_keys.sort(key=_gt_order)
    rec = any(RECONSTRUCTION in (r.get("label_free") or {}) for r in runs)
    crit = summary["criterion"]
    monitor = crit["monitor"] if isinstance(crit["monitor"], str) else ", ".join(crit["monitor"])
    head = ["job", *swept, f"{monitor} ({crit['mode']}, label-free)", *([RECONSTRUCTION] if rec else []),
            "best epoch", *(_gt_header(k) for k in gt_keys)]
    lines = [
        "# Sweep summary",
        "",
        f"{summary['n_runs']} runs in `{summary['multirun_dir']}`; swept: "
        f"{', '.join(swept) if swept else '(no override differs)'}. The criterion is what each run's "
        f"checkpoint was chosen by, without labels; the `val/gt/...` columns are ground-truth validation "
        f"metrics of that same epoch (MAE in mm / deg, IoU), shown for judging the criterion, never used "
        f"to choose. Bold: the best run by the criterion.",
        "",
        *md_head(head),
    ]
    best_job = (summary.get("best") or {}).get("job")
    for r in runs:
        cells = [r["job"], *(str(r["swept"].get(k)) for k in swept), _fmt(r["criterion"]),
                 *([_fmt((r.get("label_free") or {}).get(RECONSTRUCTION))] if rec else []),
                 "" if r["best_epoch"] is None else str(r["best_epoch"]),
                 *(_fmt((r["gt"] or {}).get(k)) for k in gt_keys)]
        if r["job"] == best_job:
            cells = [f"**{c}**" if c else c for c in cells]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    best, best_gt = summary.get("best"), summary.get("best_by_gt_iou")
    if best:
        lines.append(f"Best by the label-free criterion: job {best['job']} ({_swept_text(best)}).")
    if any(k.split(".")[-1] == "tolerance" for k in swept):
        note = (f"Caution: {monitor} contains L_a with the run's own t, which falls as t grows, so across "
                f"tolerances it leans towards large t.")
        best_rec = summary.get("best_by_reconstruction")
        if best_rec:
            note += (f" The reconstruction loss {RECONSTRUCTION}, also label-free, does not depend on t: it "
                     f"picks job {best_rec['job']} ({_swept_text(best_rec)}).")
        lines.append(note)
    if best_gt:
        rank = summary.get("best_gt_iou_rank")
        lines.append(
            f"Best by mean ground-truth IoU: job {best_gt['job']} ({_swept_text(best_gt)}); the criterion's "
            f"choice ranks {rank} of {sum(1 for r in runs if _mean_gt_iou(r) is not None)} by that IoU."
        )
    tol = [r for r in runs if r.get("tolerance_physical")]
    if tol and any(k.split(".")[-1] == "tolerance" for k in swept):
        lines += ["", "Tolerance t in physical units (t x joint range):", "",
                  "| job | t | " + " | ".join(tol[0]["tolerance_physical"]) + " |",
                  "| --- | --- | " + " | ".join("---" for _ in tol[0]["tolerance_physical"]) + " |"]
        for r in tol:
            lines.append(f"| {r['job']} | {_fmt(r['tolerance'])} | "
                         + " | ".join(f"{v:.3g}" for v in r["tolerance_physical"].values()) + " |")
    if summary["failed_jobs"]:
        lines += ["", f"Jobs without fit.json (failed or still running): {', '.join(summary['failed_jobs'])}."]
    sources = sorted({r["gt_source"] for r in runs if r["gt_source"]})
    if sources:
        lines += ["", "Ground-truth columns from: " + "; ".join(sources) + "."]
    return "\n".join(lines) + "\n"


def _gt_order(key: str) -> tuple:
    """IoU columns first, then MAE per instrument in joint order t, r, b."""
    name = key.removeprefix(GT_PREFIX)
    if name.startswith("iou_"):
        return (0, name, 0)
    inst, _, joint = name.removeprefix("mae_").rpartition("_")
    return (1, inst, _JOINT_ORDER.get(joint, 9))


def _gt_header(key: str) -> str:
    name = key.removeprefix(GT_PREFIX)
    unit = _UNITS.get(name.rpartition("_")[2]) if name.startswith("mae_") else None
    return f"{name} [{unit}]" if unit else name


def _swept_text(brief: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in brief["swept"].items()) or "the only configuration"


def write_sweep_summary(multirun_dir: str | Path) -> dict | None:
    """Write sweep.json and sweep.md into ``multirun_dir``; None (and nothing written) when the
    multirun holds no fit run."""
    summary = summarise_sweep(multirun_dir)
    if summary is None:
        return None
    root = Path(multirun_dir)
    for name, text in ((SWEEP_JSON, json.dumps(summary, indent=2)), (SWEEP_MD, sweep_markdown(summary))):
        tmp = root / f".{name}.tmp"
        tmp.write_text(text)
        tmp.replace(root / name)
    return summary


def multirun_dir_of(config: DictConfig) -> Path | None:
    """The multirun folder (``hydra.sweep.dir``) of a Hydra config, or None."""
    try:
        value = OmegaConf.select(config, "hydra.sweep.dir")
    except Exception:  # an interpolation that cannot resolve here
        return None
    return Path(str(value)) if value else None


class MultirunSummary(Callback):
    """A Hydra callback that writes a summary of a finished multirun (and its figure).

    Subclasses name the writer (``root -> summary or None`` when the multirun is not theirs),
    the figure and the file the log points to. A failing summary never fails the finished jobs.
    """

    what = "multirun summary"
    summary_file = ""

    def __init__(self, figure: bool = True):
        self.figure = figure

    def write(self, root: Path) -> dict | None:
        raise NotImplementedError

    def draw(self, summary: dict, root: Path) -> None:
        raise NotImplementedError

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        root = multirun_dir_of(config)
        if root is None or not root.is_dir():
            return
        try:
            summary = self.write(root)
            if summary is None:
                return
            log.info("%s: %s", self.what, root / self.summary_file)
            if self.figure:
                self.draw(summary, root)
        except Exception as e:  # never turn finished jobs into a failed command
            log.warning("%s of %s failed: %s", self.what, root, e)


class SweepSummary(MultirunSummary):
    """sweep.json / sweep.md (and sweep.png) at the end of a fit multirun."""

    what, summary_file = "sweep summary", SWEEP_MD

    def write(self, root: Path) -> dict | None:
        return write_sweep_summary(root)

    def draw(self, summary: dict, root: Path) -> None:
        from strasnet.evaluation.figures import sweep_figure

        sweep_figure(summary, root / "sweep.png")
