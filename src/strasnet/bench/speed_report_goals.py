"""The speed report's sections on what counts: the trained models, the goals table (each goal's
best counted backend beside its accuracy check's numbers, the faster backends that failed it,
the ceilings) and the accuracy checks themselves, per model and backend."""

from __future__ import annotations

from typing import Any

from strasnet.evaluation.tables import fmt, md_table

VERDICT = {True: "met", False: "**not met**", None: "not measured"}


def cell(text: str) -> str:
    """Text for a Markdown table cell: its ``|`` escaped."""
    return str(text).replace("|", "\\|")


def per_unit(values: dict[str, float] | None, spec: str = ".2g") -> str:
    """``{"mm": 0.31, "deg": 1.2}`` -> ``0.31 mm, 1.2 deg``."""
    return ", ".join(f"{fmt(v, spec)} {unit}" for unit, v in (values or {}).items()) or "-"


def check_cells(check: dict[str, Any] | None) -> list[str]:
    """A check's numbers (:func:`strasnet.bench.speed_check.numbers`) as table cells: largest
    |d MAE| / allowance (its joint), d IoU, per-frame |d| max and p95."""
    if not check:
        return ["-", "-", "-", "-"]
    if check.get("reference"):
        return ["reference", "0", "0", "0"]
    if check.get("passed") is None:
        return [cell(f"not checked: {check.get('why')}"), "-", "-", "-"]
    where = ", checked on the CPU" if check.get("checked_on") == "cpu" else ""
    return [f"{fmt(check['mae_fraction'], '.2f')} ({check['mae_joint']}{where})", fmt(check["d_iou"], "+.4f"),
            per_unit(check["max_abs_d"]), per_unit(check["p95_abs_d"])]


def _ceiling(g: dict[str, Any]) -> str:
    if not g["ceilings"]:
        return "-"
    accepted = g.get("ceiling_format")
    with_parts = g.get("ceilings_with_parts") or {}
    cells = []
    for f, v in g["ceilings"].items():
        cell = f"{f} {v:.1f}" + (f" ({with_parts[f]:.1f} with the parts)" if f in with_parts else "")
        cells.append(f"**{cell}**" if f == accepted else cell)
    note = " (target above every accepted format's ceiling)" if g.get("above_ceiling") and not g["met"] else ""
    return ", ".join(cells) + note


def _faster(g: dict[str, Any]) -> str:
    failed = [f"{f['backend']} {f['frames_per_s']:.1f} f/s (largest abs d MAE / allowance "
              f"{fmt((f['check'] or {}).get('mae_fraction'), '.2f')}, d IoU {fmt((f['check'] or {}).get('d_iou'), '+.4f')})"
              for f in g.get("faster_failed", [])]
    unchecked = [f"{f['backend']} {f['frames_per_s']:.1f} f/s not checked ({f['why']})" for f in g.get("faster_unchecked", [])]
    return cell("; ".join(failed + unchecked) or "-")


def goal_lines(result: dict[str, Any]) -> list[str]:
    """The goals: the best counted backend's frames/s against each target, its check's numbers,
    the ceilings per format and the faster backends that did not count."""
    head = ["goal", "target frames / s", "best frames / s", "backend", "largest abs d MAE / allowance (joint)",
            "d IoU", "per-frame abs d, max", "per-frame abs d, p95", "ceiling frames / s per format (accepted: bold)",
            "met", "faster, failed the check or not checked"]
    rows = [[g["goal"], fmt(g["target_frames_per_s"], ".0f"), fmt(g["frames_per_s"], ".1f"), g["backend"] or "-",
             *(check_cells(g.get("check")) if g["part"] == "psi" else ["-"] * 4), _ceiling(g), VERDICT[g["met"]],
             _faster(g)] for g in result["goals"]]
    rules = [g["target_rule"] for g in result["goals"] if g.get("target_rule")]
    rule = next((c["check"]["rule"].get("text") for c in result.get("checks", []) if c.get("check")), None)
    return [
        "## Goals",
        "",
        "A psi goal counts a backend only when its accuracy check passed on the trained model at the goal's "
        "size (float32 is the check's reference): the fastest such backend is shown with its check's numbers "
        "(the largest |change of a joint's test MAE| as a fraction of that joint's allowance, the change of "
        "IoU of the largest magnitude, the largest and 95th-percentile per-frame |difference| of the joints to "
        "float32's, per unit); faster backends that failed the check, or were not checked, are named in the "
        "last column and do not count. "
        + (f"The rule: {rule}. " if rule else "")
        + "The ceilings are the frames / s psi's GFLOP per frame allow at this machine's GEMM rate in each "
        "number format (above); the accepted formats are those with a backend that passed: a goal above the "
        "highest accepted ceiling cannot be met on this CPU in those formats. A loop goal is predict's own "
        "frames / s end to end; its ceilings are those of its networks together (psi's and, with the fit "
        "score, the fit score's GFLOP per frame, given below the table), float32 and the formats its "
        "backends ran in accepted: the networks' arithmetic alone, without decoding, drawing or encoding; "
        "\"with the parts\" adds those at their cost alone (given below the table), all parts sharing the "
        "cores with no core idle (src/strasnet/bench/speed_goals.py), and is then the one the goal is held to."
        + (" Overlay target: " + "; ".join(rules) + "." if rules else ""),
        "",
        *md_table(head, rows),
        "",
        *(f"{g['goal']}: end to end {g['frames_per_s']:.1f} frames / s; its parts "
          + ", ".join(f"{part} {fmt(v, '.0f')}" for part, v in g["parts_frames_per_s"].items()) + " frames / s"
          + ("; its networks' GFLOP per frame " + ", ".join(f"{k} {v:.2f}" for k, v in g["gflop_per_frame"].items())
             if g.get("gflop_per_frame") else "")
          + ("; its other parts alone, one thread each, ms a frame "
             + ", ".join(f"{k} {v:.2f}" for k, v in g["parts_alone_ms"].items()) if g.get("parts_alone_ms") else "")
          + "."
          for g in result["goals"] if g.get("parts_frames_per_s")),
        "",
    ]


def check_lines(result: dict[str, Any]) -> list[str]:
    """Each accuracy check: its model, data, frames and seconds, then one row per backend."""
    lines = ["## Accuracy checks of the backends (trained models)", ""]
    for c in result.get("checks", []):
        check = c.get("check")
        where = (f"`{c['model']}` on {c['device']}, the test split of `{c['data']}`"
                 + (f" ({check['frames']} frames)" if check else ""))
        took = ", ".join(s for s in (f"int8 calibration {fmt(c['int8_s'], '.0f')} s" if c["int8_s"] else "",
                                     f"check {fmt(c['seconds'], '.0f')} s" if c["seconds"] else "") if s)
        lines.append(f"**{c['name']}**: {where}" + (f"; {took}" if took else "") + ".")
        if c.get("error"):
            lines.append(f"Not run: {c['error']}.")
        left = "; ".join(f"{b}: {why}" for b, why in c["left_out"].items())
        if left:
            lines.append(f"Left out: {left}.")
        lines.append("")
        if not check:
            continue
        rows = []
        for backend, b in check["backends"].items():
            fractions = {j: abs(v) / b["allowed_d_mae"][j] if b["allowed_d_mae"][j] else float("inf")
                         for j, v in b["d_mae"].items()}
            worst = max(fractions, key=fractions.get) if fractions else None
            rows.append([backend, "passed" if b["passed"] else "**failed**",
                         f"{fmt(fractions.get(worst), '.2f')} ({worst})" if worst else "-",
                         fmt(max(b["d_iou"].values(), key=abs) if b["d_iou"] else None, "+.4f"),
                         cell("; ".join(b.get("failures", [])) or "-"), fmt(b.get("seconds"), ".0f")])
        lines += md_table(["backend", "check", "largest abs d MAE / allowance (joint)", "d IoU", "failures",
                           "seconds"], rows)
        lines.append("")
    return lines


def trained_lines(result: dict[str, Any]) -> list[str]:
    """How the trained models were made (or which files were given), and how long it took."""
    made = result.get("trained") or {}
    models, data = made.get("models") or {}, made.get("dataset") or {}
    if not models:
        return []
    lines = ["## Trained models", ""]
    if data.get("generated"):
        lines.append(f"- dataset `{data['data']}`: {data['frames']} semi-synthetic frames at {data['size'][0]} x "
                     f"{data['size'][1]}, seed {data['seed']}, train / val / test {data['splits']} "
                     + ("(reused)" if data.get("reused") else f"(generated, {fmt(data['data_s'], '.0f')} s)"))
    elif data.get("data"):
        lines.append(f"- dataset of the checks: `{data['data']}` (given)")
    for name, m in models.items():
        if not m.get("made"):
            lines.append(f"- {name}: `{m['model']}` (given)")
        else:
            lines.append(f"- {name}: `{m['model']}`, oracle_k (psi on the true joints) {m['epochs']} epochs at batch "
                         f"{m['batch']}: " + ("reused" if m["reused"] else f"{fmt(m['fit_s'], '.0f')} s"))
    lines += [f"- all of it: {fmt(made.get('seconds'), '.0f')} s", ""]
    return lines
