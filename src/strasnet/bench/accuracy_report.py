"""The accuracy benchmark's report: ``bench-accuracy.md`` from the report dict (the mean and each
seed's Table II, the paper's, the bar, the stages, the validation curves, wall times, the machine,
what an image of this size can tell, why this budget), written beside ``bench-accuracy.json``
with the first seed's figures."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from strasnet.bench.accuracy_results import NAME, REGRESSORS, instruments_of
from strasnet.bench.paper import table_ii
from strasnet.data.generate import SPLIT_SHARES
from strasnet.evaluation.paired import LEVEL, RESAMPLES, paired_cells
from strasnet.evaluation.tables import (LABELS, ORACLE, gain_share_markdown, mae_key, md_head, md_row, md_table,
                                        metric_columns, results_table)
from strasnet.paths import write_texts
from strasnet.pipeline.protocol import write_figures

FIGURES = ("errors.png", "iou.png", "qualitative.png")

# The paper's semi-synthetic training: frames, epochs, image size (Sec. IV).
PAPER_TRAINING = {"frames": 20400, "epochs": 100, "size": (570, 760)}


def why_lines(report: dict) -> list[str]:
    """Why this budget: the experiment config's own header (kept in the report as ``why``), and
    how far this is from the paper's training."""
    res, proto = report["results"], report["protocol"]
    run = report["per_seed"][str(report["seeds"][0])].get("epochs") or {}
    epochs = max((run[m] for m in REGRESSORS if run.get(m)), default=0)  # the regressors', not rho's
    splits = proto.get("splits") or SPLIT_SHARES  # protocol.splits (null: the generator's shares)
    train = proto["frames"] * splits[0] / sum(splits)
    ours = res["image_size"][0] * res["image_size"][1] * train * max(epochs, 1)
    paper = PAPER_TRAINING["size"][0] * PAPER_TRAINING["size"][1] * PAPER_TRAINING["frames"] * PAPER_TRAINING["epochs"]
    return ["", "## Why this budget", "", report.get("why", "").rstrip(), "",
            f"The paper trains on {PAPER_TRAINING['frames']} frames at {PAPER_TRAINING['size'][0]} x "
            f"{PAPER_TRAINING['size'][1]} for {PAPER_TRAINING['epochs']} epochs on a GPU: about "
            f"{paper / ours:.0f} times the pixels times training samples of this benchmark."]


def split_text(proto: dict) -> str:
    """The protocol's (train, val, test) shares in per cent, e.g. ``80/10/10``."""
    splits = proto.get("splits") or SPLIT_SHARES
    return "/".join(f"{100 * f / sum(splits):.0f}" for f in splits)


def results_lines(report: dict) -> list[str]:
    """The title, what was run, and Table II of the mean over seeds and of each seed."""
    res, per_seed, seeds, proto = report["results"], report["per_seed"], report["seeds"], report["protocol"]
    first = per_seed[str(seeds[0])]
    lines = [
        "# Semi-synthetic accuracy benchmark (Table II)",
        "",
        f"`{report['command']}` (experiment `{report['experiment']}`), {report['created']}; training "
        f"seeds {seeds}. One dataset (data seed {first.get('data_seed', proto.get('data_seed'))}) of "
        f"{proto['frames']} frames at {res['image_size'][0]} x {res['image_size'][1]} ({split_text(proto)} "
        f"train/val/test); each seed trains every stage and evaluates once on the "
        f"{res.get('n_frames', '?')} test frames.",
        "",
        "MAE in physical units (lower is better); IoU of the re-projected masks, rendered by the "
        "reference renderer (higher is better).",
        "",
        f"## Mean over {len(seeds)} seed(s)",
        "",
        *results_table(res),
    ]
    if ORACLE in res["methods"]:
        lines += ["", *gain_share_markdown(res)]
    for s in seeds:
        lines += ["", f"Seed {s}:", "", *results_table(per_seed[str(s)])]
    return lines


def paired_lines(report: dict) -> list[str]:
    """Ours less each baseline frame by frame, per seed, with its bootstrap interval over the test
    frames; nothing when no seed has the comparison (reports written before it)."""
    per_seed, seeds = report["per_seed"], report["seeds"]
    have = [s for s in seeds if per_seed[str(s)].get("paired")]
    if not have:
        return []
    methods = report["results"]["methods"]
    instruments, columns = instruments_of(report["results"]), metric_columns(methods)
    frames = next(c["frames"] for s in have for b in per_seed[str(s)]["paired"].values()
                  for inst in b.values() for c in inst.values())
    lines = ["", "## Ours against each baseline, frame by frame", "",
             f"Ours less the baseline on each test frame: the mean over the frames and, in brackets, its "
             f"{100 * LEVEL:.0f} % bootstrap interval ({RESAMPLES} resamples of the {frames} frames; "
             "`strasnet.evaluation.paired`). **Bold**: ours ahead beyond the interval (a lower error, a "
             "higher IoU); *italic*: behind beyond it. The interval covers the test frames, not the training "
             "seed: a gap is clear where it holds in every seed.", ""]
    head = ["seed", "against"] + [f"{inst} {label}" for inst in instruments for _, label, _ in columns]
    rows = []
    for s in have:
        for base, per_inst in per_seed[str(s)]["paired"].items():
            rows.append([s, LABELS.get(base, base), *paired_cells(per_inst, instruments, [k for k, _, _ in columns])])
    lines += md_table(head, rows)
    lacking = [str(s) for s in seeds if s not in have]
    if lacking:
        lines += ["", f"No frame-by-frame comparison for seed {', '.join(lacking)}: no per-frame file was at hand "
                      "when this report was written (a seed carried from a report that predates the comparison, "
                      "or a folder without runs/test/per_frame.csv)."]
    return lines


def paper_lines(paper: dict) -> list[str]:
    """The paper's Table II, laid out like ours."""
    return ["", f"The paper's Table II ({paper['setting']}):", "", *results_table(paper)]


def bar_lines(report: dict) -> list[str]:
    """The targets of the bar, each needed, measured and met."""
    bar = report["bar"]
    met = sum(r["met"] for r in bar)
    reach = [r for r in bar if r.get("reachable") is not False]
    words = {True: "yes", False: "no", None: "-"}
    rows = ([r["target"], r["need"], r["got"], words[r.get("reachable")], "yes" if r["met"] else "**no**"] for r in bar)
    return ["", f"## The bar: {met} of {len(bar)} targets met (on the mean over seeds); "
            f"{sum(r['met'] for r in reach)} of the {len(reach)} not shown unreachable", "",
            "`reachable`: whether the oracle_k row (psi on the true k at this size) meets the target "
            "itself; `-`: a comparison between methods, or no oracle.", "",
            *md_table(["target", "needed", "measured", "reachable", "met"], rows)]


def stages_lines(report: dict) -> list[str]:
    """The physical module, the epochs of each seed, the validation curves, the wall times."""
    per_seed, seeds, proto, phys = report["per_seed"], report["seeds"], report["protocol"], report["physical_iou"]
    lines = [
        "",
        "## Stages",
        "",
        f"- Physical module: the bottleneck uses the analytic renderer (`physical=analytic`); the learned "
        f"rho is trained with `{' '.join(proto['physical'])}` and reaches IoU {phys['mean']:.3f} on its "
        f"test pairs (per seed: {', '.join(f'{v:.3f}' for v in phys['per_seed'].values())})"
        + _agreement_clause(phys.get("analytic_vs_reference") or {}) + ".",
        *_start_lines(per_seed, seeds),
        *(f"- Epochs run / label-free best epoch (0-based), seed {s}: "
          + ", ".join(f"{k} {r['epochs'][k]}/{r['best_epochs'][k]}" for k in r["epochs"])
          for s, r in ((s, per_seed[str(s)]) for s in seeds)),
        *_precision_lines(per_seed, seeds),
        "",
        *curves_markdown(report),
        "Wall time [s] per stage (`total` includes the dataset and the final test):",
        "",
    ]
    stages = list(per_seed[str(seeds[0])]["wall_s"])
    rows = ([s, per_seed[str(s)].get("torch_threads", "?"),
             *(f"{per_seed[str(s)]['wall_s'].get(k, float('nan')):.0f}" for k in stages)] for s in seeds)
    lines += md_table(["seed", "torch threads", *stages], rows)
    for seed, reruns in (report.get("rerun") or {}).items():
        said = "; ".join(f"{', '.join(r['stages'])} on {r['when']}" for r in reruns)
        lines += ["", f"Seed {seed}: stages re-run (`--rerun`) in its finished folder: {said}; the other stages, and "
                      "their times, are those of the first run, and its `total` is the sum of the stages."]
    if report.get("alongside"):
        lines += ["", f"What else ran on the machine meanwhile: {report['alongside']}"]
    for seed, c in (report.get("carried") or {}).items():
        lines += ["", f"Seed {seed}: carried (`--carry`) from `{c['report']}`, written {c['created']} on "
                      f"{c['machine']}; what else ran then: {c.get('alongside') or 'not said'}"]
    return lines


def _precision_lines(per_seed: dict, seeds) -> list[str]:
    """The precision each seed's fits ran in (``trainer.precision=auto`` resolves per CPU), where recorded."""
    lines = []
    for s in seeds:
        known = {k: v for k, v in (per_seed[str(s)].get("precision") or {}).items() if v}
        if known:
            groups: dict[str, list[str]] = {}
            for fit, value in known.items():
                groups.setdefault(value, []).append(fit)
            said = "; ".join(f"{v}: {', '.join(fits)}" for v, fits in groups.items())
            lines.append(f"- Precision of the fits, seed {s} (the final test runs in float32): {said}")
    return lines


def _start_lines(per_seed: dict, seeds) -> list[str]:
    """Where ours' psi started, when not from the trunk's weights (``protocol.ours_init``)."""
    starts = {s: per_seed[str(s)].get("ours_init") for s in seeds}
    if not any(starts.values()):
        return []
    said = ", ".join(f"seed {s}: {LABELS.get(v, v) if v else 'the trunk'}" for s, v in starts.items())
    return [f"- Ours' psi starts from a baseline's psi, the checkpoint its label-free criterion chose "
            f"(`protocol.ours_init`), not from the trunk's ImageNet weights and random heads ({said}); "
            "its own epochs are the ones above."]


def _agreement_clause(floor: dict) -> str:
    """", the analytic renderer ... agrees with VTK at IoU x" where the seeds measured it."""
    known = {s: v for s, v in floor.items() if v is not None}
    if not known:
        return ""
    return (f"; on the same pairs the analytic renderer it learns from agrees with the VTK reference at IoU "
            f"{', '.join(f'{v:.4f}' for v in known.values())} (seed {', '.join(known)})")


def machine_lines(report: dict) -> list[str]:
    """The machine, the library versions, the figures."""
    mach, ver, seeds, name = report["machine"], report["versions"], report["seeds"], report_name(report)
    return [
        "",
        f"Machine: {mach['cpu']}, {mach['cpu_count']} cores"
        + (f", native bf16: {', '.join(mach['cpu_bf16']) or 'none'}" if "cpu_bf16" in mach else "")
        + f"; {mach['platform']}.",
        "",
        "Versions: " + ", ".join(f"{k} {v}" for k, v in ver.items()) + ".",
        "",
        f"Figures of seed {seeds[0]}'s test split: `{name}-errors.png` (per-joint errors), "
        f"`{name}-iou.png`, `{name}-qualitative.png` (image with k_s, predicted and true "
        "silhouettes; reconstruction; backgroundized image).",
    ]


def tip_lines(report: dict) -> list[str]:
    """Pixels per joint unit at the benchmark's size, beside raw k_s's MAE of that joint."""
    res = report["results"]
    raw = res["methods"]["raw_ks"]
    rows = []
    for name, px in report["tip_px_per_unit"].items():
        inst, kind = name.rsplit("_", 1)
        mae = raw[inst][mae_key(raw[inst], kind)]
        rows.append([name, f"{px:.2f}", f"{mae:.2f}", f"{px * mae:.1f}"])
    return [
        "",
        "## What an image of this size can tell",
        "",
        f"Median pixels the tip moves per mm (t, b) or degree (r) of one joint at "
        f"{res['image_size'][0]} x {res['image_size'][1]} (uniform k, tip in view; raw k_s MAE for scale):",
        "",
        *md_table(["joint", "px per unit", "raw k_s MAE", "raw k_s error in px"], rows),
    ]


def to_markdown(report: dict, paper: dict | None = None) -> str:
    """bench-accuracy.md of the report dict; ``paper``: Table II (default conf/paper_table_ii.yaml)."""
    lines = [
        *results_lines(report),
        *paired_lines(report),
        *paper_lines(paper or table_ii()),
        *bar_lines(report),
        *stages_lines(report),
        *machine_lines(report),
        *tip_lines(report),
        *why_lines(report),
    ]
    return "\n".join(lines) + "\n"


def curves_markdown(report: dict) -> list[str]:
    """Per epoch of the first seed: each regressor's val/select (bold: the chosen epoch) and the
    validation ground truth's IoU beside it, to show how the label-free choice fares."""
    seed = str(report["seeds"][0])
    curves = report.get("validation_curves", {}).get(seed) or {}
    if not any(curves.values()):
        return []
    best = report["per_seed"][seed].get("best_epochs", {})
    methods = [m for m in REGRESSORS if curves.get(m)]
    instruments = instruments_of(report["per_seed"][seed])
    short = " / ".join(inst[:1].upper() for inst in instruments)
    mse = any("mse_ks" in r for m in methods for r in curves[m])  # reports from before it was kept lack it
    named = any(r.get("criterion") for m in methods for r in curves[m])  # curves from before 2026-12-24 lack it
    lines = [f"Validation per epoch, seed {seed}: the label-free `val/select` (bold: the chosen checkpoint"
             + ("; its column names the criterion it is, the fit's `stage.task.select`)" if named else ")")
             + (", the label-free `mse_ks` (k_hat against k_s, the same for every t and loss weight)" if mse else "")
             + f" and, never used for a choice, the validation ground truth's IoU {' / '.join(instruments)}:", ""]
    cols = ("select", *(("mse_ks",) if mse else ()), f"IoU {short}")
    def header(m: str, c: str) -> str:  # val/select by the criterion's name, where the curve has it
        crit = next((r["criterion"] for r in curves[m] if r.get("criterion")), None) if c == "select" else None
        return f"{LABELS[m]} {'`' + crit + '`' if crit else c}"

    lines += md_head(["epoch", *(header(m, c) for m in methods for c in cols)])
    for epoch in range(max(len(curves[m]) for m in methods)):
        cells = [epoch]
        for m in methods:
            row = next((r for r in curves[m] if r["epoch"] == epoch), None)
            if row is None:
                cells += [""] * len(cols)
                continue
            sel = f"{row['select']:.4f}"
            cells.append(f"**{sel}**" if best.get(m) == epoch else sel)
            if mse:
                cells.append("-" if row.get("mse_ks") is None else f"{row['mse_ks']:.5f}")
            cells.append(" / ".join("-" if v is None else f"{v:.3f}" for v in row["gt_iou"]))
        lines.append(md_row(cells))
    return [*lines, ""]


def report_name(report: dict) -> str:
    """The report's file stem, which is also its Makefile target (``bench-accuracy``, ``bench-accuracy-64x80``)."""
    return report.get("name", NAME)


def write_report(report: dict, out_dir: Path, work: Path | None = None) -> tuple[Path, Path]:
    """Write ``<name>.json`` and ``.md`` atomically (temp file, then rename), and copy the first
    seed's figures (made from its test run if missing) as ``<name>-<figure>``; the name is the
    report's (default ``bench-accuracy``)."""
    name = report_name(report)
    out_dir.mkdir(parents=True, exist_ok=True)
    if work is not None:
        test_dir = work / f"seed{report['seeds'][0]}" / "runs" / "test"
        if test_dir.is_dir():
            missing = [f for f in FIGURES if not (test_dir / f).is_file()]
            made = write_figures(test_dir) if missing else [test_dir / f for f in FIGURES]
            for figure in made:
                shutil.copy(figure, out_dir / f"{name}-{figure.name}")
    json_path, md_path = write_texts({out_dir / f"{name}.json": json.dumps(report, indent=2),
                                      out_dir / f"{name}.md": to_markdown(report)})
    return json_path, md_path
