"""The accuracy benchmark's numbers: the finished seeds of an experiment, their mean, the bar
(targets from the paper's Table II), how far the tip moves per joint unit at the benchmark's
size, the label-free validation curves, and the whole report dict (``bench-accuracy.json``)."""

from __future__ import annotations

import json
import os
import platform
import re
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path

import torch

from strasnet.bench.machine import cpu_model, versions
from strasnet.bench.paper import table_ii
from strasnet.errors import InputError
from strasnet.evaluation.paired import paired_of_test
from strasnet.evaluation.tables import IOU_KEY, LABELS, ORACLE, gain_shares
from strasnet.inference.runtime import cpu_bf16_flags
from strasnet.pipeline.protocol import protocol_settings
from strasnet.pipeline.sweep import metrics_at_epoch
from strasnet.report.per_frame import read_per_frame
from strasnet.robot.camera import project
from strasnet.robot.config import default_robot
from strasnet.robot.kinematics import tip_positions

EXPERIMENT = "bench_cpu"
NAME = "bench-accuracy"  # the report's file stem and Makefile target for bench_cpu
REGRESSORS = ("bsup_ks", "bsup_soft_ks", "ours", "oracle_k")  # the protocol's trained regressors, as in its runs/


def report_name(experiment: str) -> str:
    """The report's file stem of an experiment: ``bench-accuracy`` for bench_cpu, else
    ``bench-accuracy-<experiment, / as ->`` (``ablation/cold`` -> ``bench-accuracy-ablation-cold``)."""
    return NAME if experiment == EXPERIMENT else f"{NAME}-{experiment.replace('/', '-')}"


def make_command(experiment: str) -> str:
    """The command that writes the report of ``experiment``."""
    return f"make {NAME}" if experiment == EXPERIMENT else f"make {NAME} EXP={experiment}"


def instruments_of(results: dict) -> list[str]:
    """The instruments of a results dict (those of its first method)."""
    return list(next(iter(results["methods"].values())))


def collect(work: Path, experiment: str = EXPERIMENT) -> dict[int, dict]:
    """Every finished seed of ``experiment`` under ``work`` (``seed<n>/results.json``)."""
    found = {}
    for path in sorted(work.glob("seed*/results.json")):
        res = json.loads(path.read_text())
        if res.get("experiment") == experiment:
            found[int(res["seed"])] = res
    return dict(sorted(found.items()))


def carried_seeds(path: Path, experiment: str, have: dict[int, dict]) -> tuple[dict[int, dict], dict[str, dict]]:
    """The seeds of a written report ``path`` (its ``per_seed``) that ``have`` (the seeds at hand)
    lacks, so that one report can hold seeds run in different sessions (outputs/ does not outlive
    one): (their results, what the report says of each: file, when, machine, what else ran,
    validation curves). A seed that report carried itself keeps its first origin. Refused: a
    report of another experiment, or a seed whose dataset (``dataset_frames_sha256``, where both
    record it) is not the dataset of the seeds at hand."""
    try:
        report = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise InputError(f"--carry {path}: not a readable benchmark report ({e})") from e
    if not isinstance(report, dict) or "per_seed" not in report:
        raise InputError(f"--carry {path}: not a benchmark report (it has no per_seed)")
    if report.get("experiment") != experiment:
        raise InputError(f"--carry {path}: a report of experiment={report.get('experiment')}, not of "
                         f"experiment={experiment}")
    results, origin = {}, {}
    ours = {r.get("dataset_frames_sha256") for r in have.values()} - {None}
    for seed, res in report["per_seed"].items():
        if int(seed) in have:
            continue
        theirs = res.get("dataset_frames_sha256")
        if theirs and ours and ours != {theirs}:
            raise InputError(f"--carry {path}: seed {seed} ran on another dataset (frames.csv SHA-256 {theirs[:12]}..., "
                             f"here {', '.join(sorted(h[:12] + '...' for h in ours))})")
        results[int(seed)] = res
        origin[seed] = (report.get("carried") or {}).get(seed) or {
            "report": str(path), "created": report.get("created"),
            "machine": (report.get("machine") or {}).get("cpu"), "alongside": report.get("alongside"),
            "validation_curves": (report.get("validation_curves") or {}).get(seed) or {}}
    return results, origin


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


def check_bar(results: dict, paper: dict | None = None) -> list[dict]:
    """Each target of the bar (``conf/paper_table_ii.yaml``) on the mean results: what was
    needed, what was measured, met? and, with an ``oracle_k`` row, reachable? (the oracle meets
    it: what perfect labels give at this size). Per instrument of the results: ours below raw k_s
    divided by each ratio, below every baseline on each joint and above them on IoU, its IoU above
    the paper's, and its share of the achievable gain (raw k_s -> oracle) at least ``gain_share``
    wherever the oracle beats raw k_s."""
    paper = paper or table_ii()
    bar, paper_ours = paper["bar"], paper["methods"]["ours"]
    methods, rows = results["methods"], []
    ours, raw, oracle = methods["ours"], methods["raw_ks"], methods.get(ORACLE)
    shares = gain_shares(results).get("ours", {})

    def target(name: str, need: float, got: float, oracle_v: float | None, lower: bool, digits: int = 2) -> None:
        met = got <= need if lower else got > need
        reach = None if oracle_v is None else (oracle_v <= need if lower else oracle_v > need)
        rows.append({"target": name, "need": f"{'<=' if lower else '>'} {need:.{digits}f}", "got": round(got, 3),
                     "met": met, "reachable": reach})

    for inst in ours:
        for key, ratio in bar["ratio"].items():
            target(f"{inst} {key}: raw k_s / {ratio}", raw[inst][key] / ratio, ours[inst][key],
                   None if oracle is None else oracle[inst][key], lower=True)
            for base in bar["baselines"]:
                b = methods[base][inst][key]
                rows.append({"target": f"{inst} {key}: below {LABELS[base]}", "need": f"< {b:.2f}",
                             "got": round(ours[inst][key], 3), "met": ours[inst][key] < b, "reachable": None})
        if IOU_KEY in ours[inst]:
            for base in bar["baselines"]:
                b = methods[base][inst][IOU_KEY]
                rows.append({"target": f"{inst} IoU: above {LABELS[base]}", "need": f"> {b:.3f}",
                             "got": round(ours[inst][IOU_KEY], 3), "met": ours[inst][IOU_KEY] > b, "reachable": None})
            need = paper_ours.get(inst, {}).get(IOU_KEY)
            if need is not None:
                target(f"{inst} IoU above the paper's", need, ours[inst][IOU_KEY],
                       None if oracle is None else oracle[inst][IOU_KEY], lower=False, digits=3)
        for key, share in shares.get(inst, {}).items():
            if share is not None:  # None: the oracle is no better than raw k_s there
                rows.append({"target": f"{inst} {key}: share of the achievable gain", "need": f">= {100 * bar['gain_share']:.0f} %",
                             "got": f"{100 * share:.0f} %", "met": share >= bar["gain_share"], "reachable": True})
    return rows


def tip_sensitivity(size: Sequence[int], samples: int = 20000, seed: int = 0) -> dict[str, float]:
    """Median pixels the instrument tip moves per unit of each joint (its physical unit) at ``size``.

    k uniform in the robot's ranges, each joint moved alone by a small step, tips in view only
    (undistorted projection). What an image of this size can tell about a joint: a joint whose
    unit moves the tip a fraction of a pixel is read from the image no better than to a few units.
    """
    robot = default_robot()
    cam = robot.camera.resized(int(size[0]), int(size[1]))
    gen = torch.Generator().manual_seed(seed)
    k = robot.joints.denormalise(torch.rand(samples, len(robot.joints.names), generator=gen)).float()
    tip = tip_positions(k, robot)  # (N, I, 3)
    uv = project(tip, cam)
    seen = (tip[..., 2] > cam.near) & (uv[..., 0] >= 0) & (uv[..., 0] < cam.width) & (uv[..., 1] >= 0) & (uv[..., 1] < cam.height)
    out = {}
    for j, name in enumerate(robot.joints.names):
        step = 0.01 * float(robot.joints.span[j])
        moved = k.clone()
        moved[:, j] += step
        i = robot.instrument_names.index(robot.joints.instruments[j])
        shift = (project(tip_positions(moved, robot), cam)[:, i] - uv[:, i]).norm(dim=-1) / step
        out[name] = float(shift[seen[:, i]].median())
    return out


def validation_curves(seed_dir: Path, epochs: int, instruments: Sequence[str]) -> dict[str, list[dict]]:
    """Per regressor run of one seed, per epoch: the label-free ``val/select``, ``mse_ks`` (MSE of
    k_hat against k_s, which depends on neither t nor the losses' weights, so it compares settings;
    docs/criteria.md) and ours' val L_r (``loss_r``), and beside them the validation split's
    ground-truth mean IoU of each instrument; read from the runs' metrics.csv."""
    return {method: curve_of(seed_dir / "runs" / method / "csv" / "metrics.csv", epochs, instruments)
            for method in REGRESSORS}


def curve_of(metrics_csv: Path, epochs: int, instruments: Sequence[str]) -> list[dict]:
    """One run's validation curve from its metrics.csv: per epoch ``select``, ``gt_iou`` per
    instrument, and ``mse_ks`` and (ours) ``loss_r`` where the run logged them, and ``criterion``,
    the name of the criterion its ``val/select`` is (``stage.task.select``, from the hparams.yaml
    beside it, where it has one); epochs without a validation are left out."""
    named = criterion_of(metrics_csv.parent / "hparams.yaml")
    rows = []
    for epoch in range(epochs):
        m = metrics_at_epoch(metrics_csv, epoch, "val/") or {}
        if "val/select" in m:
            extra = {key: m[col] for key, col in (("mse_ks", "val/crit/mse_ks"), ("loss_r", "val/loss_r")) if col in m}
            rows.append({"epoch": epoch, "select": m["val/select"],
                         "gt_iou": [m.get(f"val/gt/iou_{inst}") for inst in instruments], **extra,
                         **({"criterion": named} if named else {})})
    return rows


def criterion_of(hparams_yaml: Path) -> str | None:
    """The top-level ``select`` of a fit's hparams.yaml (the criterion its val/select logs), or None."""
    if not hparams_yaml.is_file():
        return None
    found = re.search(r"^select: *([A-Za-z0-9_]+) *$", hparams_yaml.read_text(), flags=re.MULTILINE)
    return found.group(1) if found else None


def paired_of_seed(seed_dir: Path, results: dict, baselines: Sequence[str]) -> dict | None:
    """Ours less each baseline, frame by frame on the seed's test split, with a bootstrap interval
    (:mod:`strasnet.evaluation.paired`), from ``runs/test/per_frame.csv``; None without that file."""
    path = seed_dir / "runs" / "test" / "per_frame.csv"
    return paired_of_test(read_per_frame(path), results, baselines) if path.is_file() else None


def with_paired(per_seed: dict[int, dict], work: Path | None, carried: dict[str, dict]) -> dict[int, dict]:
    """Each seed's results with its ``paired`` comparison: the one its results.json holds (the
    protocol writes it), else computed from ``runs/test/per_frame.csv`` of the seed's folder under
    ``work`` where that file is, else the one it was carried with."""
    baselines = table_ii()["bar"]["baselines"]
    out = {}
    for s, r in per_seed.items():
        fresh = r.get("paired") is None and work is not None and str(s) not in carried
        paired = paired_of_seed(work / f"seed{s}", r, baselines) if fresh else r.get("paired")
        out[s] = {**r, "paired": paired} if paired is not None else r
    return out


def build_report(per_seed: dict[int, dict], experiment: str = EXPERIMENT, work: Path | None = None,
                 name: str | None = None, carried: dict[str, dict] | None = None) -> dict:
    """The report dict of the finished seeds (``<name>.json``, default :func:`report_name`);
    ``work``: their folders, for the validation curves; ``carried``: the seeds taken from another
    report (:func:`carried_seeds`), whose curves come with them. The protocol's description is its
    ``protocol.description``."""
    carried = carried or {}
    per_seed = with_paired(per_seed, work, carried)
    results = mean_results(per_seed)
    slowest = max(per_seed.values(), key=lambda r: r["wall_s"]["total"])
    iou = {s: r["physical_module"]["iou"] for s, r in per_seed.items()}
    floor = {s: (r["physical_module"].get("analytic_vs_reference") or {}).get("iou") for s, r in per_seed.items()}
    return {
        "schema": 1,
        "experiment": experiment,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "name": name or report_name(experiment),
        "command": make_command(experiment),
        "protocol": protocol_settings(experiment),
        "seeds": list(per_seed),
        "results": results,
        "per_seed": {str(s): r for s, r in per_seed.items()},
        "physical_iou": {"mean": sum(iou.values()) / len(iou), "per_seed": {str(s): v for s, v in iou.items()},
                         # the analytic renderer (rho's teacher) against VTK on the same pairs
                         "analytic_vs_reference": {str(s): v for s, v in floor.items()}},
        "rerun": {str(s): r["rerun"] for s, r in per_seed.items() if r.get("rerun")},
        "wall_s": slowest["wall_s"],
        "bar": check_bar(results),
        "gain_share": gain_shares(results),
        "tip_px_per_unit": tip_sensitivity(results["image_size"]),
        "validation_curves": {
            str(s): carried[str(s)]["validation_curves"] if str(s) in carried else
            validation_curves(work / f"seed{s}", max((r.get("epochs") or {}).values(), default=0),
                              instruments_of(r))
            for s, r in per_seed.items()
        } if work is not None else {},
        "carried": carried,
        "machine": {"cpu": cpu_model(), "cpu_count": os.cpu_count(), "torch_threads": {str(s): r.get("torch_threads") for s, r in per_seed.items()},
                    "platform": platform.platform(), "cpu_bf16": cpu_bf16_flags()},
        "versions": versions(),
    }
