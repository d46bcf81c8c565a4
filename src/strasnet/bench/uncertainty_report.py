"""The uncertainty benchmark's statistics and report: Spearman correlation of each score with the
true per-frame error (torchmetrics), the error of the most trusted frames, and the Markdown."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch
from torchmetrics.functional import spearman_corrcoef

from strasnet.evaluation.tables import fmt, md_table
from strasnet.result_files import write_pair

NAME = "bench-uncertainty"

# score -> (the error it is judged against, what that prediction is, per-joint score or per-frame)
SCORES = {
    "ensemble_std": ("error_ensemble", "ensemble mean", True),
    "tta_std": ("error_single", "first model", True),
    "fit_score_ks": ("error_single", "first model", False),
    "fit_score": ("error_single", "first model", False),
    "fit_score_relative": ("error_single", "first model", False),
}
ABOUT = {
    "ensemble_std": "std of the model files' predictions (mean over joints, normalised units)",
    "tta_std": "std over the first model's photometric variants (mean over joints, normalised units)",
    "fit_score_ks": "reconstruction loss L_r of the frame under the predicted joints, beta fed the measured k_s",
    "fit_score": "the same, beta fed the prediction itself (no k_s, as on a user's video)",
    "fit_score_relative": "fit_score over L_r(x_b, x), the loss of the background alone (strasnet predict's fit score)",
}


def spearman(score: torch.Tensor, error: torch.Tensor) -> float | None:
    """Spearman's rho of two (N,) series; None when either is constant (no ranking)."""
    if score.numel() < 3 or float(score.std()) == 0.0 or float(error.std()) == 0.0:
        return None
    rho = float(spearman_corrcoef(score.double(), error.double()))
    return None if math.isnan(rho) else rho


def trusted_error(score: torch.Tensor, error: torch.Tensor, keep: float) -> float:
    """Mean error of the ``ceil(keep * N)`` frames with the lowest score (ties: frame order)."""
    n = max(1, math.ceil(keep * score.numel()))
    order = torch.sort(score, stable=True).indices[:n]
    return float(error[order].mean())


def score_rows(raw: dict[str, Any], keep: float) -> dict[str, dict[str, Any]]:
    """Per score present in ``raw["per_frame"]``: its statistics (see the module docstring)."""
    pf = raw["per_frame"]
    inst = raw["instrument_joints"]
    rows = {}
    for name, (error_name, judges, per_joint) in SCORES.items():
        if name not in pf:
            continue
        err_j = torch.tensor(pf[error_name], dtype=torch.float64)  # (N, n)
        error = err_j.mean(1)  # (N,)
        value = torch.tensor(pf[name], dtype=torch.float64)
        score = value.mean(1) if per_joint else value  # (N,)
        n = math.ceil(keep * error.numel())
        row = {
            "about": ABOUT[name], "judges": judges,
            "spearman": spearman(score, error),
            "error_all": float(error.mean()),
            "error_trusted": trusted_error(score, error, keep),
            "error_oracle": float(torch.sort(error).values[:n].mean()),
            "per_instrument": {},
        }
        for label, joints in zip(raw["instruments"], inst):
            e_i = err_j[:, joints].mean(1)
            s_i = value[:, joints].mean(1) if per_joint else score
            row["per_instrument"][label] = {"spearman": spearman(s_i, e_i), "error_all": float(e_i.mean()),
                                            "error_trusted": trusted_error(s_i, e_i, keep)}
        rows[name] = row
    return rows


def markdown(report: dict[str, Any]) -> str:
    keep = report["keep"]
    pct = f"{keep:.0%}"
    lines = [
        "# Uncertainty scores against the true per-frame error",
        "",
        f"Dataset `{report['data']}`, split `{report['split']}`: {report['frames']} frames with ground-truth k, "
        f"at {report['image_size'][0]} x {report['image_size'][1]}. Model files: "
        + ", ".join(f"`{m}` ({meth})" for m, meth in zip(report["models"], report["methods"])) + ".",
        "",
        "Error of a frame: mean over joints of |k_hat - k| in normalised units (each joint over its range). "
        f"A good score ranks frames like their error (Spearman rho near 1) and its {pct} most trusted "
        "frames (lowest score) have a lower error than all frames (the oracle keeps the lowest true errors).",
        "",
    ]
    scores = report["scores"]
    lines += md_table(["score", "judges", "Spearman rho", "error, all", f"error, {pct} trusted", f"oracle {pct}"],
                      ([f"`{name}`", row["judges"], fmt(row["spearman"], ".3f", "n/a"), fmt(row["error_all"], ".4f", "n/a"),
                        fmt(row["error_trusted"], ".4f", "n/a"), fmt(row["error_oracle"], ".4f", "n/a")]
                       for name, row in scores.items()))
    lines += ["", "Per instrument (the instrument's joints' error; std scores over its joints, the fit score per frame):", ""]
    lines += md_table(["score", "instrument", "Spearman rho", "error, all", "error, trusted"],
                      ([f"`{name}`", label, fmt(r["spearman"], ".3f", "n/a"), fmt(r["error_all"], ".4f", "n/a"),
                        fmt(r["error_trusted"], ".4f", "n/a")]
                       for name, row in scores.items() for label, r in row["per_instrument"].items()))
    lines += ["", "Scores:", ""] + [f"- `{name}`: {ABOUT[name]}" for name in report["scores"]]
    if report["fit_score_model"] and report["fit_score_loss"] == "none":
        lines.append(f"- fit score from `{report['fit_score_model']}`: its fit's L_r was the pixel loss "
                     "(perceptual_backbone=none), so the score is the frame's mean squared pixel error.")
    elif report["fit_score_model"]:
        lines.append(f"- fit score from `{report['fit_score_model']}`: L_r = `{report['fit_score_loss']}` "
                     f"features (Gamma's weights as the fit used them: {report['fit_score_gamma_weights']}).")
    else:
        lines.append("- no fit score: no model file carries the decoder (`strasnet export --with-decoder`).")
    if report["tta_variants"]:
        lines.append("- TTA variants: " + ", ".join(f"{k} {v:g}" for k, v in report["tta_variants"]) + " (and the frame).")
    return "\n".join(lines) + "\n"


def write_report(report: dict[str, Any], out: str | Path) -> list[Path]:
    """``OUT/bench-uncertainty.{json,md}`` (:func:`strasnet.result_files.write_pair`)."""
    return list(write_pair(out, NAME, report, markdown(report)))
