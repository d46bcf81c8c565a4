"""The accuracy benchmark's report: ``bench-accuracy.md`` from the report dict (the mean and each
seed's Table II, the paper's, the bar, the stages, the validation curves, wall times, the machine,
what an image of this size can tell, the protocol), written beside ``bench-accuracy.json`` with
the first seed's figures."""

from __future__ import annotations

import shutil
from pathlib import Path

from strasnet.bench.accuracy_results import REGRESSORS, instruments_of
from strasnet.bench.paper import table_ii
from strasnet.data.backgrounds import DEFAULT_TISSUE
from strasnet.data.generate import SPLIT_SHARES
from strasnet.evaluation.paired import LEVEL, RESAMPLES, paired_cells
from strasnet.evaluation.tables import (LABELS, ORACLE, fmt, gain_share_markdown, mae_key, md_table, metric_columns,
                                        results_table)
from strasnet.pipeline.budget import compute_markdown
from strasnet.pipeline.protocol import write_figures
from strasnet.result_files import write_pair

FIGURES = ("errors.png", "iou.png", "qualitative.png")

# The paper's semi-synthetic training: frames, epochs, image size (Sec. IV).
PAPER_TRAINING = {"frames": 20400, "epochs": 100, "size": (570, 760)}


def protocol_lines(report: dict) -> list[str]:
    """The protocol: an ablation's ``protocol.ablation`` (what it changes) or a generalisation
    check's ``protocol.generalisation`` (its dataset), the experiment's
    ``protocol.description``, and how far its budget is from the paper's training."""
    res, proto = report["results"], report["protocol"]
    run = report["per_seed"][str(report["seeds"][0])].get("epochs") or {}
    # the methods' budget (protocol.budget); else the longest regressor's epochs, not rho's
    epochs = proto.get("budget") or max((run[m] for m in REGRESSORS if run.get(m)), default=0)
    splits = proto.get("splits") or SPLIT_SHARES  # protocol.splits (null: the generator's shares)
    train = proto["frames"] * splits[0] / sum(splits)
    ours = res["image_size"][0] * res["image_size"][1] * train * max(epochs, 1)
    paper = PAPER_TRAINING["size"][0] * PAPER_TRAINING["size"][1] * PAPER_TRAINING["frames"] * PAPER_TRAINING["epochs"]
    # an ablation's own change (conf/experiment/ablation/<name>.yaml: protocol.ablation), or the
    # dataset of a generalisation check (conf/experiment/generalisation/<name>.yaml)
    ablation = [line for key, title in (("ablation", "Ablation"), ("generalisation", "Generalisation check"))
                if proto.get(key) for line in (f"**{title}** (experiment `{report['experiment']}`): "
                                               f"{proto[key].rstrip()}", "")]
    return ["", "## The protocol", "", *ablation, proto["description"].rstrip(), "",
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
        f"seeds {seeds}. One dataset (data seed {first['data_seed']}) of "
        f"{proto['frames']} frames at {res['image_size'][0]} x {res['image_size'][1]} ({split_text(proto)} "
        f"train/val/test) on procedural {first.get('tissue') or proto.get('tissue') or DEFAULT_TISSUE} backgrounds; each seed trains every stage and evaluates once on the "
        f"{res['n_frames']} test frames.",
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
    frames; nothing when no seed has the comparison (no per-frame file)."""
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
        lines += ["", f"No frame-by-frame comparison for seed {', '.join(lacking)}: its results hold none and "
                      "its folder has no runs/test/per_frame.csv."]
    return lines


def paper_lines(paper: dict) -> list[str]:
    """The paper's Table II, laid out like ours."""
    return ["", f"The paper's Table II ({paper['setting']}):", "", *results_table(paper)]


def bar_lines(report: dict) -> list[str]:
    """The targets of the bar, each needed, measured and met."""
    bar = report["bar"]
    met = sum(r["met"] for r in bar)
    reach = [r for r in bar if r["reachable"] is not False]
    words = {True: "yes", False: "no", None: "-"}
    rows = ([r["target"], r["need"], r["got"], words[r["reachable"]], "yes" if r["met"] else "**no**"] for r in bar)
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
        f"rho is trained with `{' '.join(proto['physical'])}` and reaches IoU {fmt(phys['mean'], '.3f')} on its "
        f"test pairs (per seed: {', '.join(fmt(v, '.3f') for v in phys['per_seed'].values())})"
        + _agreement_clause(phys["analytic_vs_reference"]) + ".",
        *_start_lines(per_seed, seeds),
        *(f"- Epochs run / label-free best epoch (0-based), seed {s}: "
          + ", ".join(f"{k} {r['epochs'][k]}/{r['best_epochs'][k]}" for k in r["epochs"])
          for s, r in ((s, per_seed[str(s)]) for s in seeds)),
        *_precision_lines(per_seed, seeds),
        *_compute_lines(per_seed, seeds),
        "",
        *curves_markdown(report),
        "Wall time [s] per stage (`total` includes the dataset and the final test):",
        "",
    ]
    stages = list(per_seed[str(seeds[0])]["wall_s"])
    rows = ([s, per_seed[str(s)]["torch_threads"], *(fmt(per_seed[str(s)]["wall_s"].get(k), ".0f") for k in stages)]
            for s in seeds)
    lines += md_table(["seed", "torch threads", *stages], rows)
    for seed, reruns in report["rerun"].items():
        said = "; ".join(f"{', '.join(r['stages'])} on {r['when']}" for r in reruns)
        lines += ["", f"Seed {seed}: stages re-run (`--rerun`) in its finished folder: {said}; the other stages, and "
                      "their times, are those of the first run, and its `total` is the sum of the stages."]
    if report.get("alongside"):
        lines += ["", f"What else ran on the machine meanwhile: {report['alongside']}"]
    for seed, c in report["carried"].items():
        lines += ["", f"Seed {seed}: carried (`--carry`) from `{c['report']}`, written {c['created']} on "
                      f"{c['machine']}; what else ran then: {c.get('alongside') or 'not said'}"]
    return lines


def _precision_lines(per_seed: dict, seeds) -> list[str]:
    """The precision each seed's fits ran in (``trainer.precision=auto`` resolves per CPU), where recorded."""
    lines = []
    for s in seeds:
        known = {k: v for k, v in per_seed[str(s)]["precision"].items() if v}
        if known:
            groups: dict[str, list[str]] = {}
            for fit, value in known.items():
                groups.setdefault(value, []).append(fit)
            said = "; ".join(f"{v}: {', '.join(fits)}" for v, fits in groups.items())
            lines.append(f"- Precision of the fits, seed {s} (the final test runs in float32): {said}")
    return lines


def _compute_lines(per_seed: dict, seeds) -> list[str]:
    """Each seed's equal-compute table (``compute`` of its results, where recorded)."""
    lines = []
    for s in seeds:
        if per_seed[str(s)].get("compute"):
            lines += ["", f"Equal compute, seed {s}: each regressor's training of psi (ours' row is its warm start "
                          "and its bottleneck fit together):", "",
                      *compute_markdown(per_seed[str(s)]["compute"], LABELS)]
    return lines


def _start_lines(per_seed: dict, seeds) -> list[str]:
    """Where ours' psi started, when not from the trunk's weights (``protocol.ours_init``)."""
    starts = {s: per_seed[str(s)]["ours_init"] for s in seeds}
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
            f"{', '.join(fmt(v, '.4f') for v in known.values())} (seed {', '.join(known)})")


def machine_lines(report: dict) -> list[str]:
    """The machine, the library versions, the figures."""
    mach, ver, seeds, name = report["machine"], report["versions"], report["seeds"], report["name"]
    return [
        "",
        f"Machine: {mach['cpu']}, {mach['cpu_count']} cores, native bf16: {', '.join(mach['cpu_bf16']) or 'none'}; "
        f"{mach['platform']}.",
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
        rows.append([name, fmt(px), fmt(mae), fmt(px * mae, ".1f")])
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
        *protocol_lines(report),
    ]
    return "\n".join(lines) + "\n"


def curves_markdown(report: dict) -> list[str]:
    """Per epoch of the first seed: each regressor's val/select, headed by the criterion it is
    (bold: the chosen epoch), its label-free mse_ks and the validation ground truth's IoU beside
    them, to show how the label-free choice fares."""
    seed = str(report["seeds"][0])
    curves = report["validation_curves"].get(seed) or {}
    if not any(curves.values()):
        return []
    best = report["per_seed"][seed]["best_epochs"]
    methods = [m for m in REGRESSORS if curves.get(m)]
    instruments = instruments_of(report["per_seed"][seed])
    short = " / ".join(inst[:1].upper() for inst in instruments)
    lines = ["Validation per epoch, seed " + seed + ": the label-free `val/select` (bold: the chosen checkpoint; its "
             "column names the criterion it is, the fit's `stage.task.select`), the label-free `mse_ks` (k_hat "
             "against k_s, the same for every t and loss weight) and, never used for a choice, the validation ground "
             f"truth's IoU {' / '.join(instruments)}:", ""]

    def criterion(m: str) -> str:
        return next((r["criterion"] for r in curves[m] if r.get("criterion")), "select")

    head = ["epoch", *(h for m in methods for h in (f"{LABELS[m]} `{criterion(m)}`", f"{LABELS[m]} mse_ks",
                                                     f"{LABELS[m]} IoU {short}"))]
    rows = []
    for epoch in range(max(len(curves[m]) for m in methods)):
        cells = [epoch]
        for m in methods:
            row = next((r for r in curves[m] if r["epoch"] == epoch), None)
            if row is None:
                cells += ["", "", ""]
                continue
            sel = fmt(row["select"], ".4f")
            cells += [f"**{sel}**" if best.get(m) == epoch else sel, fmt(row.get("mse_ks"), ".5f"),
                      " / ".join(fmt(v, ".3f") for v in row["gt_iou"])]
        rows.append(cells)
    return [*lines, *md_table(head, rows), ""]


def write_report(report: dict, out_dir: Path, work: Path | None = None) -> tuple[Path, Path]:
    """Write ``<name>.json`` and ``.md`` (:func:`strasnet.result_files.write_pair`), and copy the
    first seed's figures (made from its test run if missing) as ``<name>-<figure>``."""
    name = report["name"]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if work is not None:
        test_dir = work / f"seed{report['seeds'][0]}" / "runs" / "test"
        if test_dir.is_dir():
            missing = [f for f in FIGURES if not (test_dir / f).is_file()]
            made = write_figures(test_dir) if missing else [test_dir / f for f in FIGURES]
            for figure in made:
                shutil.copy(figure, out_dir / f"{name}-{figure.name}")
    return write_pair(out_dir, name, report, to_markdown(report))
