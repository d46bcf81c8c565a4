"""The summary of a `strasnet fit -m ...` sweep: sweep.json and sweep.md in the multirun folder.

One row per run (read by :mod:`strasnet.pipeline.sweep`): the label-free criterion its checkpoint
was chosen by, and beside it the ground-truth validation metrics of that same epoch. The best run
by the label-free criterion is named, and so is the one the ground truth would have picked, so the
reader sees how well the criterion chooses (the paper tuned t by such a search).

:class:`SweepSummary` is the Hydra callback (``conf/hydra/default.yaml``) that writes it at the
end of every multirun; a multirun whose jobs wrote no fit.json (``strasnet test -m``, ``strasnet
cv``) is left alone. ``strasnet report MULTIRUN_DIR`` rewrites it by hand (e.g. after a failed job).
Hydra instantiates the callback for every run: importing this module adds matplotlib (~0.5 s)
to a run that imports Lightning anyway.
"""

from __future__ import annotations

from pathlib import Path

from strasnet.evaluation.tables import fmt, md_head, md_row, md_table
from strasnet.pipeline.multirun import MultirunSummary, job_dirs, split_override
from strasnet.pipeline.sweep import GT_PREFIX, RECONSTRUCTION, mean_gt_iou, read_run, run_joints
from strasnet.robot.config import JointSpace
from strasnet.report.multirun import sweep_figure
from strasnet.result_files import write_pair

SWEEP = "sweep"  # the pair sweep.json / sweep.md
SWEEP_JSON, SWEEP_MD, SWEEP_FIGURE = f"{SWEEP}.json", f"{SWEEP}.md", "sweep.png"


def _swept_keys(runs: list[dict]) -> list[str]:
    """Override keys whose value differs between runs (what the sweep varied), in order."""
    per_run = [dict(split_override(o) for o in r["overrides"]) for r in runs]
    order: list[str] = []
    for ov in per_run:
        order += [k for k in ov if k not in order]
    return [k for k in order if len({ov.get(k) for ov in per_run}) > 1]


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
        ov = dict(split_override(o) for o in r["overrides"])
        r["swept"] = {k: ov.get(k) for k in swept}
    monitors = sorted({r["monitor"] for r in runs if r["monitor"]})
    mode = runs[0]["mode"]
    # Runs chosen by different monitors (a sweep over stages) have no common criterion.
    best = _pick(runs, lambda r: r["criterion"], mode) if len(monitors) == 1 else None
    best_gt = _pick(runs, mean_gt_iou, "max")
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
        ranked = sorted((r for r in runs if mean_gt_iou(r) is not None), key=mean_gt_iou, reverse=True)
        jobs_ranked = [r["job"] for r in ranked]
        summary["best_gt_iou_rank"] = (1 + jobs_ranked.index(best["job"])) if best["job"] in jobs_ranked else None
    return summary


def _brief(run: dict | None) -> dict | None:
    if run is None:
        return None
    return {"job": run["job"], "swept": run["swept"], "overrides": run["overrides"],
            "criterion": run["criterion"], "mean_gt_iou": mean_gt_iou(run), "best_ckpt": run["best_ckpt"]}


def sweep_markdown(summary: dict, joints: JointSpace | None = None) -> str:
    """sweep.md: one row per run; MAE columns in the order and units of ``joints`` (the robot's)."""
    runs = summary["runs"]
    swept = summary["swept"]
    gt_keys = list(dict.fromkeys(k for r in runs for k in (r["gt"] or {}) if "iou_ks_" not in k))
    gt_keys.sort(key=lambda k: _gt_order(k, joints))
    rec = any(RECONSTRUCTION in (r.get("label_free") or {}) for r in runs)
    crit = summary["criterion"]
    monitor = crit["monitor"] if isinstance(crit["monitor"], str) else ", ".join(crit["monitor"])
    head = ["job", *swept, f"{monitor} ({crit['mode']}, label-free)", *([RECONSTRUCTION] if rec else []),
            "best epoch", *(_gt_header(k, joints) for k in gt_keys)]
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
        cells = [r["job"], *(str(r["swept"].get(k)) for k in swept), fmt(r["criterion"], ".4g", ""),
                 *([fmt((r.get("label_free") or {}).get(RECONSTRUCTION), ".4g", "")] if rec else []),
                 "" if r["best_epoch"] is None else str(r["best_epoch"]),
                 *(fmt((r["gt"] or {}).get(k), ".4g", "") for k in gt_keys)]
        if r["job"] == best_job:
            cells = [f"**{c}**" if c else c for c in cells]
        lines.append(md_row(cells))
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
            f"choice ranks {rank} of {sum(1 for r in runs if mean_gt_iou(r) is not None)} by that IoU."
        )
    tol = [r for r in runs if r.get("tolerance_physical")]
    if tol and any(k.split(".")[-1] == "tolerance" for k in swept):
        rows = ([r["job"], fmt(r["tolerance"], ".4g", ""), *(fmt(v, ".3g") for v in r["tolerance_physical"].values())]
                for r in tol)
        lines += ["", "Tolerance t in physical units (t x joint range):", "",
                  *md_table(["job", "t", *tol[0]["tolerance_physical"]], rows)]
    if summary["failed_jobs"]:
        lines += ["", f"Jobs without fit.json (failed or still running): {', '.join(summary['failed_jobs'])}."]
    sources = sorted({r["gt_source"] for r in runs if r["gt_source"]})
    if sources:
        lines += ["", "Ground-truth columns from: " + "; ".join(sources) + "."]
    return "\n".join(lines) + "\n"


def _gt_order(key: str, joints: JointSpace | None) -> tuple:
    """IoU columns first, then MAE in the robot's joint order (unknown joints last)."""
    name = key.removeprefix(GT_PREFIX)
    if name.startswith("iou_"):
        return (0, 0, name)
    joint = name.removeprefix("mae_")
    names = list(joints.names) if joints is not None else []
    return (1, names.index(joint) if joint in names else len(names), name)


def _gt_header(key: str, joints: JointSpace | None) -> str:
    """The column head of a ground-truth metric: an MAE with its joint's unit."""
    name = key.removeprefix(GT_PREFIX)
    joint = name.removeprefix("mae_")
    if name.startswith("mae_") and joints is not None and joint in joints.names:
        return f"{name} [{joints.units[joints.names.index(joint)]}]"
    return name


def _swept_text(brief: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in brief["swept"].items()) or "the only configuration"


def write_sweep_summary(multirun_dir: str | Path) -> dict | None:
    """Write sweep.json and sweep.md into ``multirun_dir``; None (and nothing written) when the
    multirun holds no fit run."""
    summary = summarise_sweep(multirun_dir)
    if summary is None:
        return None
    root = Path(multirun_dir)
    joints = next((j for r in summary["runs"] if (j := run_joints(Path(r["dir"]))) is not None), None)
    write_pair(root, SWEEP, summary, sweep_markdown(summary, joints))
    return summary


class SweepSummary(MultirunSummary):
    """sweep.json / sweep.md (and sweep.png) at the end of a fit multirun."""

    what, summary_file = "sweep summary", SWEEP_MD

    def write(self, root: Path) -> dict | None:
        return write_sweep_summary(root)

    def draw(self, summary: dict, root: Path) -> None:
        sweep_figure(summary, root / SWEEP_FIGURE)
