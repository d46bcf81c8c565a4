"""The criterion study (`strasnet bench criteria --runs RUN_DIR ...`, `make bench-criteria RUNS=...`,
:func:`bench`): how well each label-free
checkpoint criterion ranks a fit's epochs by the validation ground truth (docs/criteria.md).

Per run (a regressor's run folder, or a folder of them such as ``outputs/demo/runs``), from its
CSV log ``csv/metrics.csv``: every criterion logged under ``val/crit/<name>`` per epoch (a log
without them: ``val/select``, ``val/loss_a``, ``val/loss_r``), the ``_rise``
variants of ``loss_a`` / ``mse_ks`` computed here when the run did not log them, and the reference
``last_epoch`` (the latest is best). The ground truth, never seen by a criterion: the validation
IoU per instrument and their mean, and the joint MAE normalised by each joint's range (mean over
joints, and per kind t / r / b), all as losses (``1 - IoU``, normalised MAE).

For each criterion and target: Spearman's rho over the epochs (+1: the criterion orders the epochs
exactly as the target does), the epoch it would choose (its first minimum, as a ``mode: min``
checkpoint keeps) and the target there against the best epoch's. Pooled over runs: the mean of the
per-run rho (each run weighs the same whatever its number of epochs) and of the regrets.
:mod:`strasnet.bench.criteria_report` writes ``reports/criteria-study.{json,md}``.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any, Sequence

from strasnet.errors import UsageError, UserError
from strasnet.evaluation.criteria import UntilRise
from strasnet.evaluation.tables import ORACLE
from strasnet.pipeline.sweep import read_yaml, run_joints

CRIT, GT = "val/crit/", "val/gt/"
PLAIN_LOSSES = {"val/select": "select", "val/loss_a": "loss_a", "val/loss_r": "loss_r"}
RISE_OF = {"loss_a_rise": "loss_a", "mse_ks_rise": "mse_ks"}
MIN_EPOCHS = 3  # fewer epochs give no ranking to speak of


def average_ranks(values: Sequence[float]) -> list[float]:
    """Ranks 1..n of ``values``, ties sharing the mean of the ranks they span (inf allowed)."""
    order = sorted(range(len(values)), key=lambda i: values[i])
    ranks = [0.0] * len(values)
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and values[order[j + 1]] == values[order[i]]:
            j += 1
        for k in range(i, j + 1):
            ranks[order[k]] = (i + j) / 2.0 + 1.0
        i = j + 1
    return ranks


def spearman(a: Sequence[float], b: Sequence[float]) -> float | None:
    """Spearman's rho of two equal-length series (Pearson's r of their average ranks); None with
    fewer than 3 pairs or when either series is constant."""
    if len(a) != len(b):
        raise ValueError(f"spearman: series of lengths {len(a)} and {len(b)}")
    if len(a) < 3:
        return None
    ra, rb = average_ranks(a), average_ranks(b)
    ma, mb = sum(ra) / len(ra), sum(rb) / len(rb)
    cov = sum((x - ma) * (y - mb) for x, y in zip(ra, rb))
    va, vb = sum((x - ma) ** 2 for x in ra), sum((y - mb) ** 2 for y in rb)
    return None if va == 0 or vb == 0 else cov / math.sqrt(va * vb)


def read_epochs(csv_path: Path) -> dict[int, dict[str, float]]:
    """``{epoch: {key: value}}`` of the ``val/`` values of a CSVLogger metrics.csv (inf kept)."""
    table: dict[int, dict[str, float]] = {}
    with open(csv_path, newline="") as f:
        for row in csv.DictReader(f):
            try:
                epoch = int(float(row.get("epoch") or ""))
            except ValueError:
                continue
            for key, value in row.items():
                if key and key.startswith("val/") and value not in (None, ""):
                    try:
                        table.setdefault(epoch, {})[key] = float(value)
                    except ValueError:
                        continue
    return {e: v for e, v in sorted(table.items()) if any(k.startswith(GT) for k in v)}


def run_method(run: Path) -> str:
    """The Table II row a run trained: ours, bsup_ks, bsup_soft_ks (or oracle_k), from its hparams."""
    hp = read_yaml(run / "csv" / "hparams.yaml") or {}
    if "inpaint_ckpt" in hp or "alpha_r" in hp:
        return "ours"
    if hp.get("target") == "k":
        return ORACLE
    return "bsup_ks" if float(hp.get("tolerance", 0.0) or 0.0) == 0.0 else "bsup_soft_ks"


def criteria_series(epochs: dict[int, dict[str, float]]) -> dict[str, list[float]]:
    """Every criterion as a list over ``epochs`` (NaN where an epoch lacks it)."""
    rows = list(epochs.values())
    names = {k[len(CRIT):] for r in rows for k in r if k.startswith(CRIT)}
    if names:
        out = {n: [r.get(CRIT + n, math.nan) for r in rows] for n in sorted(names)}
    else:  # a log without val/crit/: its label-free losses
        out = {n: [r.get(k, math.nan) for r in rows] for k, n in PLAIN_LOSSES.items() if any(k in r for r in rows)}
    for rise, base in RISE_OF.items():
        if rise not in out and base in out:
            tracker = UntilRise()
            out[rise] = [tracker.step(v) for v in out[base]]
    out["last_epoch"] = [-float(e) for e in epochs]  # reference: the later, the better
    return out


def gt_series(epochs: dict[int, dict[str, float]], run: Path) -> dict[str, list[float]]:
    """The ground-truth targets as losses over ``epochs``: ``iou_<inst>``, ``iou_mean`` (1 - IoU),
    ``nmae_mean`` and ``nmae_<kind>`` (MAE / the joint's range), NaN where missing."""
    rows = list(epochs.values())
    insts = sorted({k[len(GT) + 4:] for r in rows for k in r if k.startswith(GT + "iou_") and not k.startswith(GT + "iou_ks_")})
    out = {f"iou_{i}": [1.0 - r.get(f"{GT}iou_{i}", math.nan) for r in rows] for i in insts}
    if insts:
        out["iou_mean"] = [sum(out[f"iou_{i}"][e] for i in insts) / len(insts) for e in range(len(rows))]
    joints = run_joints(run)
    if joints is not None and any(f"{GT}mae_{n}" in r for r in rows for n in joints.names):
        span = dict(zip(joints.names, (float(s) for s in joints.span)))
        kinds = dict(zip(joints.names, joints.kinds))
        norm = [{n: r.get(f"{GT}mae_{n}", math.nan) / span[n] for n in joints.names} for r in rows]
        out["nmae_mean"] = [sum(m.values()) / len(m) for m in norm]
        for kind in dict.fromkeys(joints.kinds):
            names = [n for n in joints.names if kinds[n] == kind]
            out[f"nmae_{kind}"] = [sum(m[n] for n in names) / len(names) for m in norm]
    return out


def choose(values: Sequence[float]) -> int | None:
    """Index of the first minimum, NaN left out (what a ``mode: min`` checkpoint keeps)."""
    best = None
    for i, v in enumerate(values):
        if not math.isnan(v) and (best is None or v < values[best]):
            best = i
    return best


def study_run(run: Path) -> dict[str, Any]:
    """One run's series, correlations and choices (see the module docstring)."""
    csv_path = run / "csv" / "metrics.csv"
    if not csv_path.is_file():
        raise UserError(f"{run}: no csv/metrics.csv (fit with logger=csv or logger=many)")
    epochs = read_epochs(csv_path)
    if not epochs:
        raise UserError(f"{csv_path}: no validation epoch with ground-truth metrics (val/gt/...)")
    crits, gts = criteria_series(epochs), gt_series(epochs, run)
    rho, choice = {}, {}
    for name, c in crits.items():
        rho[name] = {}
        for target, g in gts.items():
            pairs = [(x, y) for x, y in zip(c, g) if not (math.isnan(x) or math.isnan(y))]
            rho[name][target] = spearman(*zip(*pairs)) if len(pairs) >= MIN_EPOCHS else None
        i = choose(c)
        choice[name] = None if i is None else {"epoch": list(epochs)[i], "gt": {t: g[i] for t, g in gts.items()}}
    best = {}
    for target, g in gts.items():
        i = choose(g)
        best[target] = None if i is None else {"epoch": list(epochs)[i], "value": g[i]}
    return {"run": run.name, "dir": str(run), "method": run_method(run),
            "epochs": list(epochs), "criteria": crits, "gt": gts, "rho": rho, "choice": choice, "best": best}


def pool(runs: Sequence[dict]) -> dict[str, dict[str, Any]]:
    """Per criterion over ``runs``: mean per-run rho per target, mean regret (target at the chosen
    epoch minus the best epoch's) and how many runs it chose a best epoch in."""
    out: dict[str, dict[str, Any]] = {}
    for name in dict.fromkeys(n for r in runs for n in r["criteria"]):
        have = [r for r in runs if name in r["criteria"]]
        row: dict[str, Any] = {"runs": len(have), "rho": {}, "regret": {}, "best_hits": {}}
        for target in dict.fromkeys(t for r in have for t in r["gt"]):
            rhos = [r["rho"][name].get(target) for r in have]
            rhos = [v for v in rhos if v is not None]
            row["rho"][target] = sum(rhos) / len(rhos) if rhos else None
            regrets = [r["choice"][name]["gt"][target] - r["best"][target]["value"] for r in have
                       if r["choice"][name] and r["best"].get(target) and not math.isnan(r["choice"][name]["gt"][target])]
            row["regret"][target] = sum(regrets) / len(regrets) if regrets else None
            row["best_hits"][target] = sum(1 for v in regrets if v <= 0.0)
        out[name] = row
    return out


def expand_runs(paths: Sequence[Path]) -> list[Path]:
    """Run folders: each path that holds ``csv/metrics.csv``, or its sub-folders that do and
    whose log has label-free criteria (a folder of runs, e.g. ``outputs/demo/runs``)."""
    found: list[Path] = []
    for p in map(Path, paths):
        if (p / "csv" / "metrics.csv").is_file():
            found.append(p)
        elif p.is_dir():
            subs = [s for s in sorted(p.iterdir()) if (s / "csv" / "metrics.csv").is_file() and _has_criteria(s)]
            if not subs:
                raise UserError(f"{p}: neither a run folder (csv/metrics.csv) nor a folder of regressor runs")
            found += subs
        else:
            raise UserError(f"{p}: no such run folder")
    return found


def _has_criteria(run: Path) -> bool:
    with open(run / "csv" / "metrics.csv", newline="") as f:
        header = next(csv.reader(f), [])
    return any(h.startswith(CRIT) or h in PLAIN_LOSSES for h in header)


def short_names(paths: Sequence[Path]) -> list[str]:
    """The shortest trailing parts of each path (at least two) that tell the runs apart."""
    parts = [Path(p).resolve().parts for p in paths]
    for n in range(2, max((len(p) for p in parts), default=2) + 1):
        names = ["/".join(p[-n:]) for p in parts]
        if len(set(names)) == len(names):
            return names
    return [str(p) for p in paths]


def study(paths: Sequence[Path]) -> dict[str, Any]:
    found = expand_runs(paths)
    runs = [study_run(r) for r in found]
    for run, name in zip(runs, short_names(found)):
        run["run"] = name
    methods = sorted({r["method"] for r in runs})
    # The oracle's criteria are losses against the true k (a ceiling may look at labels): pooled on
    # their own, never into "all", which is the label-free choice the study is for.
    label_free = [r for r in runs if r["method"] != ORACLE]
    return {"schema": 1, "command": "make bench-criteria", "inputs": [str(p) for p in paths], "runs": runs,
            "pooled": {"all": pool(label_free), **{m: pool([r for r in runs if r["method"] == m]) for m in methods}}}


def bench(runs: Sequence[Path], out: Path = Path("reports"), name: str | None = None) -> list[Path]:
    """`strasnet bench criteria`: :func:`study` of ``runs``, written as ``OUT/<name>.{json,md}``
    (default ``criteria-study``)."""
    from strasnet.bench.criteria_report import NAME, write_report

    name = name or NAME
    if Path(name).name != name:
        raise UsageError(f"--name {name!r}: a file name without folders (it is written under --out)")
    report = study(runs)
    if name != NAME:
        report["command"] = f"make bench-criteria NAME={name}"
    paths = write_report(report, out, name)
    for path in paths:
        print(f"wrote {path}")
    return paths
