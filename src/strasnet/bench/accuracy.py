"""The semi-synthetic accuracy benchmark (`make bench-accuracy`): Table II on a fixed-seed dataset.

``python -m strasnet.bench.accuracy --seeds 0 1`` runs the protocol of
:mod:`strasnet.pipeline.protocol` with ``experiment=bench_cpu`` once per training seed (the
initialisations, the batch order, the physical module's pairs), each seed in ``WORK/seed<n>/``, all
on one dataset generated once with the experiment's fixed ``protocol.data_seed`` in ``WORK/data``;
then writes ``reports/bench-accuracy.json`` and ``.md`` from every seed folder there:

- ``results``: the mean over seeds, in the layout of ``results.json``;
- ``per_seed``: each seed's ``results.json`` (also its epochs, label-free best epochs, wall times);
- ``physical_iou``: the learned rho's IoU on its test pairs (mean, and per seed);
- ``wall_s``: seconds per stage and ``total`` for one seed (the slowest seed's figures);
- ``bar``: the targets of the benchmark and whether each was reached (see :data:`BAR`).

Seeds run one after the other with torch's default threads (``--threads`` to set them).
``--parallel`` runs them side by side instead, one process and ``cpu_count // seeds`` threads each;
on a 2-core machine that saves nothing (the bottleneck's step is memory-bound and took twice as
long with two seeds side by side). ``--report-only`` rewrites the report from the seed folders.

Nothing here looks at test labels before the final evaluation of each seed: checkpoints are
chosen by each stage's label-free validation monitor, epochs and t are fixed by the experiment
config.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from strasnet.evaluation.tables import COLUMNS, LABELS, md_head, md_row, results_table

EXPERIMENT = "bench_cpu"
# The paper's Table II, semi-synthetic (t mm, r deg, b mm, IoU).
PAPER = {
    "raw_ks": {"left": (6.40, 16.40, 0.87, 0.244), "right": (3.21, 13.07, 0.77, 0.422)},
    "bsup_ks": {"left": (4.00, 10.30, 0.73, 0.646), "right": (1.85, 7.05, 0.49, 0.646)},
    "bsup_soft_ks": {"left": (4.27, 11.00, 0.62, 0.355), "right": (2.13, 6.97, 0.50, 0.620)},
    "ours": {"left": (1.75, 6.02, 0.47, 0.738), "right": (1.17, 3.61, 0.30, 0.854)},
}
# The targets: ours better than raw k_s on every joint of both instruments by at least the
# paper's left-instrument ratios, better than both baselines on every joint, IoU above the paper's.
BAR = {"ratio": {"t_mae_mm": 3.6, "r_mae_deg": 2.7, "b_mae_mm": 1.8}, "iou": {"left": 0.738, "right": 0.854}}
KEY_OF = {"t": "t_mae_mm", "r": "r_mae_deg", "b": "b_mae_mm"}
PACKAGES = ("torch", "torchvision", "lightning", "torchmetrics", "hydra-core", "opencv-python-headless", "vtk", "pyvista", "numpy")


# --------------------------------------------------------------------------- running
def run_seed(work: Path, seed: int, experiment: str = EXPERIMENT) -> dict:
    from strasnet.pipeline.protocol import protocol_settings, run_protocol

    # A fixed data seed: one dataset in WORK/data for every seed; else each seed's own.
    shared = protocol_settings(experiment).get("data_seed") is not None
    return run_protocol(work / f"seed{seed}", experiment, seed=seed, data_dir=work if shared else None)


def run_parallel(work: Path, seeds: Sequence[int], experiment: str, threads: int) -> None:
    """One child process per seed, ``threads`` torch threads each; waits for all, fails if any did."""
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    procs = {}
    for seed in seeds:
        (work / f"seed{seed}").mkdir(parents=True, exist_ok=True)
        log = open(work / f"seed{seed}" / "bench.log", "w")
        cmd = [sys.executable, "-m", "strasnet.bench.accuracy", "--seeds", str(seed), "--work", str(work),
               "--experiment", experiment, "--threads", str(threads), "--no-report"]
        procs[seed] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env), log)
        print(f"seed {seed}: pid {procs[seed][0].pid}, log {log.name}", flush=True)
    failed = []
    for seed, (proc, log) in procs.items():
        if proc.wait() != 0:
            failed.append(seed)
        log.close()
    if failed:
        raise SystemExit(f"bench-accuracy: seed(s) {failed} failed; see {work}/seed<n>/bench.log")


# --------------------------------------------------------------------------- the report
def collect(work: Path, experiment: str = EXPERIMENT) -> dict[int, dict]:
    """Every finished seed of ``experiment`` under ``work`` (``seed<n>/results.json``)."""
    found = {}
    for path in sorted(work.glob("seed*/results.json")):
        res = json.loads(path.read_text())
        if res.get("experiment") == experiment:
            found[int(res["seed"])] = res
    return dict(sorted(found.items()))


def mean_results(per_seed: dict[int, dict]) -> dict:
    """The mean over seeds of every metric, in the layout of ``results.json``."""
    runs = list(per_seed.values())
    first = runs[0]
    methods = {}
    for m, per_inst in first["methods"].items():
        methods[m] = {
            inst: {k: sum(r["methods"][m][inst][k] for r in runs) / len(runs) for k in metrics}
            for inst, metrics in per_inst.items()
        }
    keep = ("split", "image_size", "iou_renderer", "n_frames")
    return {**{k: first[k] for k in keep if k in first}, "seeds": list(per_seed), "methods": methods}


def check_bar(results: dict) -> list[dict]:
    """Each target of :data:`BAR` on the mean results: what was needed, what was measured, met?"""
    methods, rows = results["methods"], []
    ours, raw = methods["ours"], methods["raw_ks"]
    for inst in ours:
        for key, ratio in BAR["ratio"].items():
            need = raw[inst][key] / ratio
            rows.append({"target": f"{inst} {key}: raw k_s / {ratio}", "need": f"<= {need:.2f}",
                         "got": round(ours[inst][key], 3), "met": ours[inst][key] <= need})
            for base in ("bsup_ks", "bsup_soft_ks"):
                b = methods[base][inst][key]
                rows.append({"target": f"{inst} {key}: below {LABELS[base]}", "need": f"< {b:.2f}",
                             "got": round(ours[inst][key], 3), "met": ours[inst][key] < b})
        need = BAR["iou"][inst]
        rows.append({"target": f"{inst} IoU above the paper's", "need": f"> {need:.3f}",
                     "got": round(ours[inst]["iou"], 3), "met": ours[inst]["iou"] > need})
    return rows


def tip_sensitivity(size: Sequence[int], samples: int = 20000, seed: int = 0) -> dict[str, float]:
    """Median pixels the instrument tip moves per unit of each joint (mm, deg, mm) at ``size``.

    k uniform in the robot's ranges, each joint moved alone by a small step, tips in view only
    (undistorted projection). What an image of this size can tell about a joint: a joint whose
    unit moves the tip a fraction of a pixel is read from the image no better than to a few units.
    """
    import torch

    from strasnet.robot.camera import project
    from strasnet.robot.config import default_robot
    from strasnet.robot.kinematics import tip_positions

    robot = default_robot()
    cam = robot.camera.resized(int(size[0]), int(size[1]))
    gen = torch.Generator().manual_seed(seed)
    k = robot.joints.denormalise(torch.rand(samples, len(robot.joints.names), generator=gen)).float()
    tip = tip_positions(k, robot)  # (N, I, 3)
    uv = project(tip, cam)
    seen = (tip[..., 2] > cam.near) & (uv[..., 0] >= 0) & (uv[..., 0] < cam.width) & (uv[..., 1] >= 0) & (uv[..., 1] < cam.height)
    per_inst = len(robot.joints.names) // len(robot.instruments)
    out = {}
    for j, name in enumerate(robot.joints.names):
        step = 0.01 * float(robot.joints.span[j])
        moved = k.clone()
        moved[:, j] += step
        i = j // per_inst
        shift = (project(tip_positions(moved, robot), cam)[:, i] - uv[:, i]).norm(dim=-1) / step
        out[name] = float(shift[seen[:, i]].median())
    return out


def validation_curves(seed_dir: Path, epochs: int) -> dict[str, list[dict]]:
    """Per regressor run of one seed, per epoch: the label-free ``val/select`` and, beside it, the
    validation split's ground-truth mean IoU (left, right); read from the runs' metrics.csv."""
    from strasnet.pipeline.sweep import metrics_at_epoch

    curves = {}
    for method in ("bsup_ks", "bsup_soft_ks", "ours"):
        rows = []
        for epoch in range(epochs):
            m = metrics_at_epoch(seed_dir / "runs" / method / "csv" / "metrics.csv", epoch, "val/") or {}
            if "val/select" in m:
                rows.append({"epoch": epoch, "select": m["val/select"],
                             "gt_iou": [m.get("val/gt/iou_left"), m.get("val/gt/iou_right")]})
        curves[method] = rows
    return curves


def versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def build_report(per_seed: dict[int, dict], experiment: str = EXPERIMENT, work: Path | None = None) -> dict:
    from strasnet.bench.speed import cpu_model
    from strasnet.pipeline.protocol import protocol_settings

    results = mean_results(per_seed)
    slowest = max(per_seed.values(), key=lambda r: r["wall_s"]["total"])
    iou = {s: r["physical_module"]["iou"] for s, r in per_seed.items()}
    return {
        "schema": 1,
        "experiment": experiment,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "command": "make bench-accuracy",
        "protocol": protocol_settings(experiment),
        "seeds": list(per_seed),
        "results": results,
        "per_seed": {str(s): r for s, r in per_seed.items()},
        "physical_iou": {"mean": sum(iou.values()) / len(iou), "per_seed": {str(s): v for s, v in iou.items()}},
        "wall_s": slowest["wall_s"],
        "bar": check_bar(results),
        "tip_px_per_unit": tip_sensitivity(results["image_size"]),
        "validation_curves": {
            str(s): validation_curves(work / f"seed{s}", max((r.get("epochs") or {}).values(), default=0))
            for s, r in per_seed.items()
        } if work is not None else {},
        "machine": {"cpu": cpu_model(), "cpu_count": os.cpu_count(), "torch_threads": {str(s): r.get("torch_threads") for s, r in per_seed.items()},
                    "platform": platform.platform()},
        "versions": versions(),
    }


def to_markdown(report: dict) -> str:
    res, per_seed = report["results"], report["per_seed"]
    seeds = report["seeds"]
    first = per_seed[str(seeds[0])]
    proto = report["protocol"]
    n = len(seeds)
    lines = [
        "# Semi-synthetic accuracy benchmark (Table II)",
        "",
        f"`{report['command']}` (experiment `{report['experiment']}`), {report['created']}; training "
        f"seeds {seeds}. One dataset (data seed {first.get('data_seed', proto.get('data_seed'))}) of "
        f"{proto['frames']} frames at {res['image_size'][0]} x {res['image_size'][1]} (80/10/10 "
        f"train/val/test); each seed trains every stage and evaluates once on the "
        f"{res.get('n_frames', '?')} test frames.",
        "",
        "MAE in physical units (lower is better); IoU of the re-projected masks, rendered by the "
        "reference renderer (higher is better).",
        "",
        f"## Mean over {n} seed(s)",
        "",
        *results_table(res),
    ]
    for s in seeds:
        lines += ["", f"Seed {s}:", "", *results_table(per_seed[str(s)])]
    lines += ["", "The paper's Table II (570 x 760, 20400 training frames, ResNet-50, 100 epochs):", ""]
    head = ["method"] + [f"{i} {label}" for i in ("left", "right") for _, label, _ in COLUMNS]
    lines += md_head(head)
    for m, per in PAPER.items():
        lines.append(md_row([LABELS[m], *(f"{v:.{d}f}" for i in ("left", "right") for v, (_, _, d) in zip(per[i], COLUMNS))]))
    met = sum(r["met"] for r in report["bar"])
    lines += ["", f"## The bar: {met} of {len(report['bar'])} targets met (on the mean over seeds)", ""]
    lines += md_head(["target", "needed", "measured", "met"])
    lines += [md_row([r["target"], r["need"], r["got"], "yes" if r["met"] else "**no**"]) for r in report["bar"]]
    phys = report["physical_iou"]
    lines += [
        "",
        "## Stages",
        "",
        f"- Physical module: the bottleneck uses the analytic renderer (`physical=analytic`); the learned "
        f"rho is trained with `{' '.join(proto['physical'])}` and reaches IoU {phys['mean']:.3f} on its "
        f"test pairs (per seed: {', '.join(f'{v:.3f}' for v in phys['per_seed'].values())}).",
        *(f"- Epochs run / label-free best epoch (0-based), seed {s}: "
          + ", ".join(f"{k} {r['epochs'][k]}/{r['best_epochs'][k]}" for k in r["epochs"])
          for s, r in ((s, per_seed[str(s)]) for s in seeds)),
        "",
        *curves_markdown(report),
        "Wall time [s] per stage (`total` includes the dataset and the final test):",
        "",
    ]
    stages = list(first["wall_s"])
    lines += md_head(["seed", "torch threads", *stages])
    lines += [md_row([s, per_seed[str(s)].get("torch_threads", "?"),
                      *(f"{per_seed[str(s)]['wall_s'].get(k, float('nan')):.0f}" for k in stages)]) for s in seeds]
    mach, ver = report["machine"], report["versions"]
    lines += [
        "",
        f"Machine: {mach['cpu']}, {mach['cpu_count']} cores; {mach['platform']}.",
        "",
        "Versions: " + ", ".join(f"{k} {v}" for k, v in ver.items()) + ".",
        "",
        f"Figures of seed {seeds[0]}'s test split: `bench-accuracy-errors.png` (per-joint errors), "
        "`bench-accuracy-iou.png`, `bench-accuracy-qualitative.png` (image with k_s, predicted and true "
        "silhouettes; reconstruction; backgroundized image).",
        "",
        "## What an image of this size can tell",
        "",
        f"Median pixels the tip moves per mm (t, b) or degree (r) of one joint at "
        f"{res['image_size'][0]} x {res['image_size'][1]} (uniform k, tip in view; raw k_s MAE for scale):",
        "",
        *md_head(["joint", "px per unit", "raw k_s MAE", "raw k_s error in px"]),
        *(md_row([name, f"{px:.2f}", f"{res['methods']['raw_ks'][name.split('_')[0]][KEY_OF[name.split('_')[1]]]:.2f}",
                  f"{px * res['methods']['raw_ks'][name.split('_')[0]][KEY_OF[name.split('_')[1]]]:.1f}"])
          for name, px in report["tip_px_per_unit"].items()),
        "",
        "## Why this budget",
        "",
        WHY,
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
    methods = [m for m in ("bsup_ks", "bsup_soft_ks", "ours") if curves.get(m)]
    lines = [f"Validation per epoch, seed {seed}: the label-free `val/select` (bold: the chosen checkpoint) "
             "and, never used for a choice, the validation ground truth's IoU left / right:", ""]
    lines += md_head(["epoch", *(f"{LABELS[m]} {c}" for m in methods for c in ("select", "IoU L / R"))])
    for epoch in range(max(len(curves[m]) for m in methods)):
        cells = [epoch]
        for m in methods:
            row = next((r for r in curves[m] if r["epoch"] == epoch), None)
            if row is None:
                cells += ["", ""]
                continue
            sel = f"{row['select']:.4f}"
            cells.append(f"**{sel}**" if best.get(m) == epoch else sel)
            cells.append(" / ".join("-" if v is None else f"{v:.3f}" for v in row["gt_iou"]))
        lines.append(md_row(cells))
    return [*lines, ""]


WHY = """\
One seed must finish within 60 minutes on this 2-core CPU. Seeds run one after the other, each
with both cores: two seeds side by side, one core each, ran the bottleneck's steps at half speed
each (the step is memory-bound), so that saves nothing.
- Image size 64 x 80: one bottleneck batch of 16 (psi, rho, phi, the perceptual loss, both
  optimiser steps) costs about 0.73 s on two threads; 96 x 128 costs about 2.4 times as much.
- 3000 frames (2400 for training): distinct images rather than more passes over few.
- psi is EfficientNet-Lite0 with its offline ImageNet weights, the stand-in for the paper's
  ImageNet ResNet-50 (whose weights this machine does not have), for all three regressors;
  10 epochs each (150 batches of 16 per epoch), the checkpoint chosen by each run's label-free
  `val/select` (validation L_a on k_s, plus alpha_r L_r for ours): no ground truth enters a choice.
- t = 0.1 (normalised), the nominal tolerance; the bottleneck's alpha_r = 0.015 and decoder
  learning rate 1e-4 are the CPU defaults of conf/stage/bottleneck.yaml (both chosen label-free).
- The paper trains on 20400 frames at 570 x 760 for 100 epochs on a GPU: about 7000 times the
  pixels times training samples of this benchmark."""


FIGURES = ("errors.png", "iou.png", "qualitative.png")


def write_report(report: dict, out_dir: Path, work: Path | None = None) -> tuple[Path, Path]:
    """Write ``bench-accuracy.json`` and ``.md`` atomically (temp file, then rename), and copy the
    first seed's figures (made from its test run if missing) as ``bench-accuracy-<figure>``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    if work is not None:
        test_dir = work / f"seed{report['seeds'][0]}" / "runs" / "test"
        if test_dir.is_dir():
            from strasnet.pipeline.protocol import write_figures

            missing = [f for f in FIGURES if not (test_dir / f).is_file()]
            made = write_figures(test_dir) if missing else [test_dir / f for f in FIGURES]
            for figure in made:
                shutil.copy(figure, out_dir / f"bench-accuracy-{figure.name}")
    paths = out_dir / "bench-accuracy.json", out_dir / "bench-accuracy.md"
    for path, text in zip(paths, (json.dumps(report, indent=2), to_markdown(report))):
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(text)
        tmp.replace(path)
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m strasnet.bench.accuracy", description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--experiment", default=EXPERIMENT)
    p.add_argument("--work", type=Path, default=Path("outputs/bench-accuracy"), help="seed folders")
    p.add_argument("--out", type=Path, default=Path("reports"), help="where the report goes")
    p.add_argument("--parallel", action="store_true", help="run the seeds side by side")
    p.add_argument("--threads", type=int, default=None, help="torch threads per seed")
    p.add_argument("--no-report", action="store_true", help="run, write no report")
    p.add_argument("--report-only", action="store_true", help="rewrite the report from the seed folders")
    args = p.parse_args(argv)
    work = args.work.resolve()
    threads = args.threads
    if not args.report_only:
        t0 = time.perf_counter()
        if args.parallel and len(args.seeds) > 1:
            threads = threads or max(1, (os.cpu_count() or 1) // len(args.seeds))
            run_parallel(work, args.seeds, args.experiment, threads)
        else:
            if threads:
                import torch

                torch.set_num_threads(threads)
            for seed in args.seeds:
                run_seed(work, seed, args.experiment)
        print(f"bench-accuracy: seeds {args.seeds} in {time.perf_counter() - t0:.0f} s", flush=True)
    if args.no_report:
        return 0
    per_seed = collect(work, args.experiment)
    if not per_seed:
        raise SystemExit(f"bench-accuracy: no finished seed of experiment={args.experiment} under {work}")
    report = build_report(per_seed, args.experiment, work)
    json_path, md_path = write_report(report, args.out, work)
    print(md_path.read_text())
    print(f"wrote {json_path} and {md_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
