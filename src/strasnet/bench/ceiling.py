"""The ceiling trained longer: ``oracle_k`` of an accuracy report (psi on the true k) fitted again
for more epochs, on the report's own dataset and training seeds, tested on the same test frames,
and every method of the report measured against it (`strasnet bench ceiling`, ``make bench-ceiling``:
``reports/bench-ceiling.{json,md}``).

An accuracy report's oracle trains to its protocol's patience rule (``protocol.ceiling``,
:mod:`strasnet.pipeline.budget`; reports of earlier protocols: the methods' schedule). This one
asks whether a fixed, longer schedule (``--epochs``, one cosine over all of them) still beats it:
where it does, the report's shares were shares of a ceiling that had not converged. Its checkpoint is
chosen, as the report's oracle's, on the validation loss against k (a ceiling may look at labels);
the test split is read once per seed. A finished seed folder under ``--work`` whose fit was made
with the same overrides is reused.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path

import yaml

from strasnet.bench.accuracy_report import bar_lines
from strasnet.bench.accuracy_results import check_bar, curve_of, instruments_of, mean_results
from strasnet.bench.machine import cpu_model, versions
from strasnet.data.backgrounds import DEFAULT_TISSUE
from strasnet.data.generate import SPLIT_SHARES
from strasnet.errors import InputError, UsageError
from strasnet.evaluation.tables import (LABELS, ORACLE, RAW, fmt, gain_share_markdown, gain_shares, md_table,
                                        results_table, unreachable)
from strasnet.inference.model_file import file_sha256
from strasnet.pipeline.protocol import make_dataset
from strasnet.result_files import write_pair
from strasnet.hydra_app import run_stage

NAME = "bench-ceiling"
SHORT = f"{ORACLE}_short"  # the report's own oracle row, kept beside the longer one


def fit_overrides(report: dict, seed: int, root: Path, epochs: int) -> list[str]:
    """The overrides of the longer oracle's fit: the report's experiment, size, seed and the
    regressors' shared overrides, psi on the true k with tolerance 0, ``epochs`` epochs."""
    proto = report["protocol"]
    h, w = proto["image_size"]
    return [f"experiment={report['experiment']}", f"data.image_size=[{h},{w}]", f"seed={seed}", "stage=baseline",
            "data=semisynthetic", f"data.root={root}", *proto.get("regressors", []), "tolerance=0",
            "stage.task.target=k", f"trainer.max_epochs={epochs}"]


def _finished(run_dir: Path, overrides: list[str]) -> dict | None:
    """The fit.json of a finished fit in ``run_dir`` made with exactly ``overrides``, else None."""
    summary, recorded = run_dir / "fit.json", run_dir / ".hydra" / "overrides.yaml"
    if not (summary.is_file() and recorded.is_file()):
        return None
    fit = json.loads(summary.read_text())
    same = yaml.safe_load(recorded.read_text()) == overrides
    return fit if same and fit.get("status") == "finished" else None


def run_seed(work: Path, report: dict, seed: int, root: Path, epochs: int) -> dict:
    """Fit (or reuse) and test the longer oracle of one seed; its test row, curve and wall time."""
    seed_dir = work / f"seed{seed}"
    overrides = fit_overrides(report, seed, root, epochs)
    t0 = time.perf_counter()
    fit = _finished(seed_dir / "fit", overrides)
    reused = fit is not None
    if not reused:
        fit = run_stage("fit", overrides, seed_dir / "fit")
    fit_s = time.perf_counter() - t0
    shutil.rmtree(seed_dir / "test", ignore_errors=True)  # tested again every time: no stale result
    test = run_stage("test", [*overrides[:3], "stage=evaluate", "data=semisynthetic", f"data.root={root}",
                              f"stage.task.methods.{ORACLE}={fit['best_ckpt']}"], seed_dir / "test")
    curve = curve_of(seed_dir / "fit" / "csv" / "metrics.csv", fit["epochs"], instruments_of(report["results"]))
    return {"oracle": test["methods"][ORACLE], "raw_ks": test["methods"][RAW], "epochs": fit["epochs"],
            "best_ckpt": fit["best_ckpt"], "curve": curve, "reused_fit": reused,
            "wall_s": {"fit": None if reused else round(fit_s, 1), "total": round(time.perf_counter() - t0, 1)}}


def against(methods: dict, ceiling: dict) -> dict:
    """The report's rows with its oracle as :data:`SHORT` and ``ceiling`` as the oracle."""
    rows = {m: v for m, v in methods.items() if m != ORACLE}
    return {**rows, SHORT: methods[ORACLE], ORACLE: ceiling}


def build(report: dict, seeds: dict[int, dict], epochs: int, source: str) -> dict:
    """The ceiling report: per seed and on the mean, the report's methods against the longer oracle."""
    per_seed = {}
    for s, run in seeds.items():
        rec = report["per_seed"][str(s)]["methods"]
        per_seed[str(s)] = {**run, "methods": against(rec, run["oracle"])}
    ceiling = mean_results({s: {"methods": {ORACLE: r["oracle"]}} for s, r in seeds.items()})["methods"][ORACLE]
    mean = {"methods": against(report["results"]["methods"], ceiling)}
    without_short = {"methods": {m: v for m, v in mean["methods"].items() if m != SHORT}}
    return {
        "schema": 1, "name": NAME, "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "source": source, "experiment": report["experiment"], "epochs": epochs,
        "short_epochs": report["per_seed"][str(next(iter(seeds)))]["epochs"][ORACLE],
        "seeds": sorted(seeds), "results": mean, "per_seed": per_seed,
        "gain_share": gain_shares(without_short), "gain_share_short": report.get("gain_share"),
        "unreachable": unreachable(without_short),
        "bar": check_bar(without_short),  # the report's bar, reachable and shares read against this ceiling
        "short_curves": {str(s): report.get("validation_curves", {}).get(str(s), {}).get(ORACLE) for s in seeds},
        "machine": {"cpu": cpu_model()}, "versions": versions(),
    }


def _epoch(ckpt: str) -> int | None:
    """The epoch of a ``best-<epoch>.ckpt``."""
    stem = Path(ckpt).stem
    return int(stem.split("-")[1]) if stem.startswith("best-") else None


def to_markdown(rep: dict) -> str:
    n, short = rep["epochs"], rep["short_epochs"]
    label = {SHORT: f"{LABELS[ORACLE]}, {short} epochs (the report's)", ORACLE: f"{LABELS[ORACLE]}, {n} epochs"}

    def table(methods):  # the two oracle rows by their schedules; the rest by results_table's labels
        return results_table({"methods": {label.get(m, m): v for m, v in methods.items()}})

    mean = rep["results"]["methods"]
    lines = [f"# The ceiling trained longer: {LABELS[ORACLE]} for {n} epochs", "",
             f"`{rep['command']}`, {rep['created']}. The report `{rep['source']}` (experiment "
             f"`{rep['experiment']}`, seeds {rep['seeds']}) with its {LABELS[ORACLE]} trained {short} epochs; here "
             f"the same psi on the true k, the same dataset (frames.csv hash checked) and training seeds, trained "
             f"{n} epochs, its checkpoint chosen on the validation loss against k, tested once on the same test frames. "
             "Every other row is the report's.", "", f"## Mean over {len(rep['seeds'])} seed(s)", "", *table(mean), "",
             f"Against the {n}-epoch ceiling. ", *gain_share_markdown({"methods": {m: v for m, v in mean.items() if m != SHORT}})]
    for s in rep["seeds"]:
        run = rep["per_seed"][str(s)]
        last = " (the last)" if _epoch(run["best_ckpt"]) == run["epochs"] - 1 else ""
        lines += ["", f"Seed {s}, the longer oracle's checkpoint of epoch {_epoch(run['best_ckpt'])}{last}:", "",
                  *table(run["methods"])]
    lines += ["", f"The report's bar read against the {n}-epoch ceiling (its `reachable` and its shares):", *bar_lines(rep)]
    lines += ["", "Validation per epoch of the longer fit (val/select: the loss against k; the validation ground "
                  "truth's IoU left / right), beside the report's short fit:", ""]
    rows = []
    for s in rep["seeds"]:
        short_curve = {c["epoch"]: c for c in rep["short_curves"].get(str(s)) or []}
        for c in rep["per_seed"][str(s)]["curve"]:
            o = short_curve.get(c["epoch"])
            rows.append([s, c["epoch"], fmt(c["select"], ".4f"), " / ".join(fmt(v, ".3f") for v in c["gt_iou"]),
                         "" if o is None else fmt(o["select"], ".4f"),
                         "" if o is None else " / ".join(fmt(v, ".3f") for v in o["gt_iou"])])
    lines += md_table(["seed", "epoch", f"{n} epochs: select", "IoU L / R", f"{short} epochs: select", "IoU L / R"],
                      rows)
    walls = ", ".join(f"seed {s} {fmt(rep['per_seed'][str(s)]['wall_s']['total'], '.0f')} s"
                      + (" (fit reused)" if rep["per_seed"][str(s)]["reused_fit"] else "") for s in rep["seeds"])
    lines += ["", f"Wall time (fit and test): {walls}. Machine: {rep['machine']['cpu']}."]
    if rep.get("alongside"):
        lines += ["", f"What else ran on the machine meanwhile: {rep['alongside']}"]
    return "\n".join(lines) + "\n"


def dataset_of(work: Path, report: dict, seed: int, source: Path) -> Path:
    """The dataset seed ``seed`` of the report trained on, generated again as the protocol did (one
    in ``work``/data for a fixed data seed, else in the seed's folder) and checked by its hash."""
    proto, run = report["protocol"], report["per_seed"][str(seed)]
    fixed = proto.get("data_seed") is not None
    root = make_dataset(work if fixed else work / f"seed{seed}", proto["frames"], tuple(proto["image_size"]),
                        run.get("data_seed", seed), proto.get("splits") or SPLIT_SHARES,
                        run.get("tissue") or proto.get("tissue") or DEFAULT_TISSUE)
    if run.get("dataset_frames_sha256") not in (None, file_sha256(root / "frames.csv")):
        raise InputError(f"bench ceiling: {root / 'frames.csv'} is not the dataset seed {seed} of {source} ran on")
    return root


def bench(report_path: Path = Path("reports/bench-accuracy.json"), epochs: int = 66, seeds: Sequence[int] | None = None,
        work: Path = Path(f"outputs/{NAME}"), out: Path = Path("reports"), name: str = NAME,
        alongside: str | None = None, command: str | None = None) -> tuple[Path, Path]:
    """Fit and test the longer oracle for ``seeds`` (default: the report's) of the accuracy report
    at ``report_path``; writes ``out/<name>.{json,md}`` (``command``: what the report says ran) and
    returns their paths."""
    report_path = Path(report_path)
    if not report_path.is_file():
        raise InputError(f"bench ceiling: --report {report_path}: no such file (run `make bench-accuracy` first)")
    if epochs < 1:
        raise UsageError(f"bench ceiling: --epochs {epochs}: need at least 1")
    report = json.loads(report_path.read_text())
    seeds = list(seeds or report["seeds"])
    missing = [s for s in seeds if str(s) not in report["per_seed"]]
    if missing:
        raise UsageError(f"bench ceiling: seeds {missing} are not in {report_path}")
    work = Path(work).resolve()
    runs = {s: run_seed(work, report, s, dataset_of(work, report, s, report_path), epochs) for s in seeds}
    rep = build(report, runs, epochs, str(report_path))
    rep["command"] = command or f"strasnet bench ceiling --report {report_path} --epochs {epochs}"
    if alongside:
        rep["alongside"] = alongside
    paths = write_pair(out, name, rep, to_markdown(rep))
    for path in paths:
        print(f"wrote {path}")
    return paths
