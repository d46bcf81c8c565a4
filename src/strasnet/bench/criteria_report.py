"""``reports/criteria-study.{json,md}`` of the criterion study (:mod:`strasnet.bench.criteria`):
the pooled table per criterion (all runs, then per method) and each run's chosen epochs."""

from __future__ import annotations

import math
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Sequence

from strasnet.evaluation.tables import fmt, md_table
from strasnet.result_files import write_pair

ABOUT = {
    "select": "the stage's val/select (ours: alpha_a L_a + alpha_r L_r; baselines: L_a)",
    "loss_a": "val L_a against k_s at the task's tolerance",
    "mse_ks": "val MSE against k_s, tolerance 0 (normalised units)",
    "mae_ks": "val MAE against k_s (normalised units)",
    "mask_ks": "1 - IoU of the masks of k_hat and of k_s",
    "loss_a_rise": "val L_a until its first rise, then +inf (early stopping)",
    "mse_ks_rise": "val MSE to k_s until its first rise, then +inf (early stopping)",
    "loss_r": "val L_r (phi of that epoch)",
    "mask_fg": "1 - IoU of m_hat with beta's foreground |x - x_b| > tau",
    "dice_fg": "1 - soft Dice of m_hat with beta's foreground",
    "last_epoch": "reference: the latest epoch is best",
}


def about(name: str) -> str:
    if name.startswith("loss_r_frozen"):
        return f"val L_r through phi frozen at the validation of epoch {name[len('loss_r_frozen'):]}"
    return ABOUT.get(name, "")


def _targets(pooled: dict) -> list[str]:
    seen = dict.fromkeys(t for row in pooled.values() for t in row["rho"])
    iou = [t for t in seen if t.startswith("iou_") and t != "iou_mean"]
    nmae = [t for t in seen if t.startswith("nmae_") and t != "nmae_mean"]
    return [*iou, *(["iou_mean"] if "iou_mean" in seen else []), *(["nmae_mean"] if "nmae_mean" in seen else []), *nmae]


def score(row: dict) -> float:
    """The order of the tables: the mean of rho on mean IoU and on mean normalised MAE."""
    vals = [row["rho"].get(t) for t in ("iou_mean", "nmae_mean")]
    vals = [v for v in vals if v is not None]
    return sum(vals) / len(vals) if vals else -math.inf


def pooled_table(pooled: dict) -> list[str]:
    targets = _targets(pooled)
    head = ["criterion", "runs", *(f"rho {t}" for t in targets), "IoU regret", "nMAE regret [% range]", "best IoU epoch"]
    rows = []
    for name, row in sorted(pooled.items(), key=lambda kv: -score(kv[1])):
        reg_iou, reg_mae = row["regret"].get("iou_mean"), row["regret"].get("nmae_mean")
        rows.append([f"`{name}`", row["runs"], *(fmt(row["rho"].get(t), "+.2f") for t in targets), fmt(reg_iou, ".3f"),
                     fmt(None if reg_mae is None else 100 * reg_mae), f"{row['best_hits'].get('iou_mean', 0)}/{row['runs']}"])
    return md_table(head, rows)


def choice_table(runs: Sequence[dict]) -> list[str]:
    head = ["criterion", *(f"{r['run']} ({r['method']})" for r in runs)]

    def cell(c: dict | None) -> str:
        if not c:
            return "-"
        iou, mae = c["gt"].get("iou_mean"), c["gt"].get("nmae_mean")
        parts = [f"e{c['epoch']}"]
        if iou is not None:
            parts.append(f"IoU {fmt(1 - iou, '.3f')}")
        if mae is not None:
            parts.append(f"nMAE {fmt(100 * mae)} %")
        return " ".join(parts)

    def at_best(r: dict, b: dict | None) -> str:
        if not b:
            return "-"
        return cell({"epoch": b["epoch"], "gt": {t: g[r["epochs"].index(b["epoch"])] for t, g in r["gt"].items()}})

    rows = [[label, *(at_best(r, r["best"].get(target)) for r in runs)]
            for target, label in (("iou_mean", "best by IoU (GT)"), ("nmae_mean", "best by nMAE (GT)"))]
    names = list(dict.fromkeys(n for r in runs for n in r["criteria"]))
    rows += [[f"`{name}`", *(cell(r["choice"].get(name)) for r in runs)] for name in names]
    return md_table(head, rows)


def markdown(report: dict) -> str:
    runs = report["runs"]
    lines = [
        "# Label-free checkpoint criteria: how well each ranks the epochs by the ground truth",
        "",
        f"{len(runs)} run(s): " + ", ".join(f"`{r['dir']}` ({r['method']}, {len(r['epochs'])} epochs)" for r in runs) + ".",
        "",
        "rho: Spearman's rank correlation over a run's validation epochs between the criterion (lower is better) and a",
        "ground-truth loss: `iou_<inst>` / `iou_mean` = 1 - validation IoU, `nmae_*` = joint MAE over the joint's range",
        "(mean over joints, or per kind). +1: the criterion orders the epochs exactly as the ground truth; 0: not at all.",
        "Pooled: the mean of the per-run rho (each run weighs the same). Regret: the ground-truth loss at the epoch the",
        "criterion chooses (its first minimum) minus the best epoch's, mean over runs. Best IoU epoch: runs where it chose",
        "an epoch of the best mean IoU. Ground truth chooses the criterion here, never a checkpoint (docs/criteria.md).",
        "",
    ]
    for group, pooled in report["pooled"].items():
        title = "All label-free runs (every method but oracle_k, whose criteria look at k)" if group == "all" else group
        lines += [f"## {title}", "", *pooled_table(pooled), ""]
    lines += ["## Epoch each criterion chooses (mean IoU and nMAE there)", "", *choice_table(runs), "", "## Criteria", ""]
    names = list(dict.fromkeys(n for r in runs for n in r["criteria"]))
    lines += [f"- `{n}`: {about(n)}" for n in names]
    return "\n".join(lines) + "\n"


NAME = "criteria-study"  # the report's default file name


def write_report(report: dict, out: Path, name: str = NAME) -> list[Path]:
    """``OUT/<name>.{json,md}`` (default ``criteria-study``; another name keeps a study beside it)."""
    report = {**report, "created": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    return list(write_pair(out, name, report, markdown(report)))
