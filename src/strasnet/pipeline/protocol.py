"""The semi-synthetic protocol of the paper's Table II, one seed, end to end.

dataset -> physical module (learned rho, reported) -> inpainting (beta) -> BSupK_s, BSupSoftK_s,
ours, and the ceiling oracle_k (the same psi on the true k) -> one evaluation of all of them on
the test split, with each method's share of the gain raw k_s -> oracle_k. Every regressor trains
the same budget of psi epochs, ours' warm start counted in it, and the ceiling to its convergence
(:mod:`strasnet.pipeline.budget`). Shared by `make demo` (experiment=demo)
and `make bench-accuracy` (experiment=bench_cpu): the experiment config holds the model sizes and
epochs, and its ``protocol`` block the dataset size and the schedules of the two frozen stages.

Every stage runs in this process through the same ``run_fit`` / ``run_test`` as `strasnet fit` /
`strasnet test` (:func:`strasnet.hydra_app.run_stage`, its config composed from the overrides below);
run folders sit under ``OUT/runs``. Every checkpoint is chosen by the stage's label-free monitor on the
validation split (the oracle's on its validation loss against k: a ceiling may look at labels);
the test split is read once, by the final evaluation.

``rerun`` fits only the named stages again in a seed folder that holds a finished run, reusing
the others' checkpoints (a changed stage of an hour-long benchmark costs its own minutes); ours
follows inpaint (it trains on beta), and the final evaluation always runs again. The results
record which stages were re-run, and when; the reused stages keep their recorded wall times.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path

import torch
import yaml
from omegaconf import OmegaConf
from rich.console import Console

from strasnet.data.backgrounds import DEFAULT_TISSUE, BackgroundSource
from strasnet.data.generate import SPLIT_SHARES, generate_dataset
from strasnet.data.preview import write_preview
from strasnet.data.validate import check_data_report
from strasnet.errors import UsageError
from strasnet.evaluation.paired import LEVEL, RESAMPLES, paired_cells, paired_of_test
from strasnet.evaluation.tables import LABELS, fmt, md_table, metric_columns
from strasnet.evaluation.renderers import renderer_agreement
from strasnet.inference.model_file import file_sha256
from strasnet.pipeline.budget import WARM, budget_of, ceiling_overrides, compute_markdown, compute_table, epoch_overrides
from strasnet.pipeline.report import write_any_report
from strasnet.report.per_frame import read_per_frame
from strasnet.result_files import write_pair
from strasnet.robot.config import robot_from_dict
from strasnet.hydra_app import compose_config, run_stage
from strasnet.train import build_datamodule

# the protocol's fits, in order; ours_warm only where ours has a warm start (protocol.ours_warm)
FITS = ("physical", "inpaint", "bsup_ks", "bsup_soft_ks", WARM, "ours", "oracle_k")

console = Console(width=150)  # the results table is wide; never fold it
# the fits of a protocol print their progress bars, not a model summary each (the console stays the
# table's); a single `strasnet fit` keeps its summary
QUIET_FIT = ["callbacks.rich_model_summary=null", "++trainer.enable_model_summary=false"]


def protocol_settings(experiment: str) -> dict:
    """The ``protocol`` block of ``conf/experiment/<experiment>.yaml`` (frames, size, schedules)."""
    cfg = compose_config("config", [f"experiment={experiment}", "stage=physical"])
    if "protocol" not in cfg:
        raise UsageError(f"experiment={experiment} has no `protocol` block (frames, physical, inpaint)")
    settings = OmegaConf.to_container(cfg.protocol, resolve=True)
    settings["image_size"] = list(cfg.data.image_size)
    return settings


BASELINES = ("bsup_ks", "bsup_soft_ks")
OURS_INIT = BASELINES  # the fits protocol.ours_init may name


def ours_start(settings: dict) -> str | None:
    """``protocol.ours_init``: null, or the baseline of :data:`OURS_INIT` whose psi ours starts from."""
    init = settings.get("ours_init")
    if init is not None and init not in OURS_INIT:
        raise UsageError(f"protocol.ours_init: expected null or one of {', '.join(OURS_INIT)}, got '{init}'")
    return init


def make_dataset(out: Path, frames: int, size: tuple[int, int], seed: int,
                 splits: Sequence[float] = SPLIT_SHARES, tissue: str = DEFAULT_TISSUE) -> Path:
    """Generate (or reuse, when it validates) the semi-synthetic dataset under ``out/data``;
    ``splits``: the (train, val, test) shares, in any scale (e.g. frame counts); ``tissue``: the
    procedural backgrounds' family (``strasnet.data.backgrounds.procedural.TISSUES``)."""
    root = out / "data"
    source = BackgroundSource(*size, tissue=tissue)
    # Checked once: a matching dataset on disk is reused when it validates, else (re)generated.
    if _matches(root, frames, size, seed, splits, source.describe()) \
            and not check_data_report(root, kind="semisynthetic")[0]:
        console.print(f"[green]reusing the valid dataset in {root}")
    else:
        generate_dataset(root, frames=frames, seed=seed, size=size, days=1, backgrounds=source, splits=splits,
                         overwrite=True)
        if check_data_report(root, kind="semisynthetic")[0]:
            raise SystemExit(f"the generated dataset {root} does not validate")
    write_preview(root, root / "preview.png")
    return root


def _shares(splits: Sequence[float]) -> list[float]:
    return [round(f / sum(splits), 9) for f in splits]


def _matches(root: Path, frames: int, size: tuple[int, int], seed: int, splits: Sequence[float],
             backgrounds: str) -> bool:
    meta = root / "meta.yaml"
    if not meta.is_file():
        return False
    try:
        source = (yaml.safe_load(meta.read_text()) or {}).get("source", {})
    except (yaml.YAMLError, AttributeError):
        return False  # unreadable: not the dataset asked for
    return (source.get("frames") == frames and list(source.get("size", [])) == list(size) and source.get("seed") == seed
            and _shares(source.get("splits", SPLIT_SHARES)) == _shares(splits) and source.get("backgrounds") == backgrounds)


def run_protocol(
    out: Path,
    experiment: str,
    seed: int = 0,
    frames: int | None = None,
    size: tuple[int, int] | None = None,
    data_dir: Path | None = None,
    rerun: Sequence[str] | None = None,
) -> dict:
    """Run every stage for one seed; writes ``out/results.{json,md}`` and returns the results.

    ``seed`` seeds the training (initialisation, batch order, the physical module's pairs). The
    dataset is generated with the experiment's ``protocol.data_seed`` when it sets one (a fixed
    benchmark dataset, shared by every training seed), else with ``seed``; it lives in
    ``data_dir`` (default ``out``)``/data`` and is reused there when it validates and matches.
    ``rerun``: the stages (of :data:`FITS`) to fit again in ``out``; the others are reused.
    """
    settings = protocol_settings(experiment)
    frames = frames or settings["frames"]
    size = tuple(size or settings["image_size"])
    data_seed = settings.get("data_seed")
    data_seed = seed if data_seed is None else int(data_seed)
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    runs = out / "runs"
    previous = _previous_run(out, experiment, seed, rerun)
    ours_init = ours_start(settings)
    epochs = epoch_overrides(settings)  # the equal budget of every regressor (checked before any fit)
    fits_here = [k for k in FITS if k != WARM or WARM in epochs]
    # ours trains on beta, and starts from its warm start's psi when the protocol says so
    refit = set(fits_here) if previous is None else set(rerun) | ({"ours"} if {"inpaint", WARM} & set(rerun) else set())
    # read (and check) every reused fit before anything is deleted: a folder that cannot be
    # reused is refused while it is still whole
    reused = {key: _reused_fit(runs / key) for key in fits_here if key not in refit}
    if previous is None:
        shutil.rmtree(runs, ignore_errors=True)  # every stage is trained afresh; no stale checkpoints
    else:
        for key in [*refit, "test"] + (["physical_test"] if "physical" in refit else []):
            shutil.rmtree(runs / key, ignore_errors=True)
    (out / "results.json").unlink(missing_ok=True)  # a run that fails leaves no stale result
    wall: dict[str, float] = {}
    t0 = time.perf_counter()
    # protocol.splits: (train, val, test) shares or counts (null: the generator's 80 / 10 / 10)
    splits = settings.get("splits") or SPLIT_SHARES
    # protocol.tissue: the procedural backgrounds' family (null: the generator's mucosa)
    tissue = settings.get("tissue") or DEFAULT_TISSUE
    root = make_dataset(Path(data_dir or out).resolve(), frames, size, data_seed, splits, tissue)
    wall["dataset"] = time.perf_counter() - t0 if previous is None else previous["wall_s"]["dataset"]

    common = [f"experiment={experiment}", f"data.image_size=[{size[0]},{size[1]}]", f"seed={seed}"]

    def stage(key: str, entry: str, overrides: list[str]) -> dict:
        if key in reused:
            console.print(f"[green]reusing {entry} {key} (seed {seed}) from {runs / key}")
            wall[key] = previous["wall_s"][key]
            return reused[key]
        t = time.perf_counter()
        console.rule(f"[bold]{entry} {key} (seed {seed})")
        summary = run_stage(entry, [*common, *(QUIET_FIT if entry == "fit" else []), *overrides], runs / key)
        wall[key] = time.perf_counter() - t
        return summary

    # The learned rho is trained and reported; the bottleneck runs with the exact analytic
    # renderer (physical=analytic), so rho gets a short schedule of its own.
    physical = stage("physical", "fit", ["stage=physical", *settings["physical"]])
    if "physical" in refit:
        test_pairs = [*common, "stage=physical"]
        phys_test = run_stage("test", [*test_pairs, f"ckpt={physical['best_ckpt']}"], runs / "physical_test")
        # the floor under any learned rho: the analytic renderer against VTK on the same test pairs
        phys_test["analytic_vs_reference"] = reference_agreement(test_pairs)
    else:
        phys_test = previous["physical_module"]
    inpaint = stage("inpaint", "fit", ["stage=inpaint", f"data.root={root}", *settings["inpaint"]])
    data = ["data=semisynthetic", f"data.root={root}"]
    # The regressors' fits share one set of overrides (protocol.regressors, e.g.
    # data/augment=photometric), so that the comparison stays fair; the evaluation needs none.
    # protocol.ours: what only the bottleneck has (beta's hole, phi), e.g. stage.task.expansion=sampled.
    fit = [*data, *settings.get("regressors", [])]
    hard = ["tolerance=0"]  # BSupK_s' loss (and the oracle's, on k)
    methods = {
        "bsup_ks": stage("bsup_ks", "fit", ["stage=baseline", *fit, *hard, *epochs["bsup_ks"]]),
        "bsup_soft_ks": stage("bsup_soft_ks", "fit", ["stage=baseline", *fit, *epochs["bsup_soft_ks"]]),
    }
    # protocol.ours_init / ours_warm: ours starts from the chosen psi of a warm-start fit of its
    # own with that baseline's loss, its epochs counted in ours' budget (null: the trunk's weights)
    warm = {}
    if WARM in epochs:
        warm[WARM] = stage(WARM, "fit", ["stage=baseline", *fit, *(hard if ours_init == "bsup_ks" else []),
                                         *epochs[WARM]])
    start = [f"stage.task.psi_init={warm[WARM]['best_ckpt']}"] if warm else []
    methods["ours"] = stage("ours", "fit", ["stage=bottleneck", *fit, *settings.get("ours", []), *start,
                                            *epochs["ours"], f"stage.task.inpaint_ckpt={inpaint['best_ckpt']}"])
    # the ceiling to its convergence (protocol.ceiling), at least as long as the longest method;
    # protocol.oracle: its other overrides
    used = [methods["bsup_ks"].get("epochs"), methods["bsup_soft_ks"].get("epochs"),
            (methods["ours"].get("epochs") or 0) + (warm[WARM].get("epochs") or 0 if warm else 0)]
    longest = max([budget_of(settings), *(n for n in used if n)])
    methods["oracle_k"] = stage("oracle_k", "fit", ["stage=baseline", *fit, *settings.get("oracle", []),
                                                    *hard, "stage.task.target=k", *ceiling_overrides(settings, longest)])
    results = stage(
        "test", "test",
        ["stage=evaluate", *data, *(f"stage.task.methods.{m}={s['best_ckpt']}" for m, s in methods.items())],
    )
    wall["total"] = time.perf_counter() - t0 if previous is None else sum(wall.values())
    results["seed"] = seed
    results["data_seed"] = data_seed
    results["tissue"] = tissue
    results["dataset_frames_sha256"] = file_sha256(root / "frames.csv")  # which dataset (bench --carry checks it)
    results["torch_threads"] = torch.get_num_threads()
    results["experiment"] = experiment
    results["ours_init"] = ours_init
    results["physical_module"] = {k: phys_test.get(k) for k in ("iou", "instruments", "analytic_vs_reference")}
    # ours less each baseline frame by frame, with its bootstrap interval over the test frames
    results["paired"] = paired_of_test(read_per_frame(runs / "test" / "per_frame.csv"), results, BASELINES)
    fits = {"physical": physical, "inpaint": inpaint, **warm, **methods}
    # every regressor's epochs, steps and seconds of psi training: the equal compute, as run
    results["compute"] = compute_table(fits, wall, settings)
    results["epochs"] = {k: s.get("epochs") for k, s in fits.items()}
    results["precision"] = {k: s.get("precision") for k, s in fits.items()}  # trainer.precision=auto varies by CPU
    results["model_files"] = {k: s.get("model_file") for k, s in methods.items()}
    results["best_epochs"] = {k: _best_epoch(s) for k, s in fits.items()}
    results["wall_s"] = {k: round(v, 1) for k, v in wall.items()}
    if previous is not None:
        when = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        results["rerun"] = [*previous.get("rerun", []), {"stages": [k for k in fits_here if k in refit], "when": when}]
    md = (runs / "test" / "results.md").read_text()
    md += f"\nPhysical module (learned rho) IoU on its test pairs: {fmt(phys_test.get('iou'), '.3f')}\n"
    md += paired_markdown(results)
    md += ("\nEqual compute: every regressor's training of psi (ours' row is its warm start and its "
           "bottleneck fit together)\n\n" + "\n".join(compute_markdown(results["compute"], LABELS)) + "\n")
    md += "\nWall time [s]: " + ", ".join(f"{k} {fmt(v, '.0f')}" for k, v in results["wall_s"].items()) + "\n"
    write_pair(out, "results", results, md)
    shutil.copy(runs / "test" / "per_frame.csv", out / "per_frame.csv")
    for figure in write_figures(runs / "test"):
        shutil.copy(figure, out / figure.name)
    return results


def paired_markdown(results: dict) -> str:
    """The ``paired`` comparison of ``results`` as a section of results.md ("" without one)."""
    paired = results.get("paired")
    if not paired:
        return ""
    methods = results["methods"]
    instruments, keys = list(methods["ours"]), [k for k, _, _ in metric_columns(methods)]
    frames = next(c["frames"] for per in paired.values() for cells in per.values() for c in cells.values())
    head = ["against"] + [f"{inst} {label}" for inst in instruments for _, label, _ in metric_columns(methods)]
    rows = [[LABELS.get(b, b), *paired_cells(per, instruments, keys)] for b, per in paired.items()]
    lines = ["", "Ours less each baseline on each test frame: the mean and, in brackets, its "
             f"{100 * LEVEL:.0f} % bootstrap interval ({RESAMPLES} resamples of the {frames} frames). **Bold**: ours "
             "ahead beyond the interval; *italic*: behind beyond it; plain: not told apart by these frames.", "",
             *md_table(head, rows)]
    return "\n".join(lines) + "\n"


def reference_agreement(overrides: list[str]) -> dict:
    """:func:`renderer_agreement` on the test pairs of the physical stage composed from ``overrides``."""
    cfg = compose_config("config", overrides)
    pairs = build_datamodule(cfg)
    pairs.setup("test")
    robot = robot_from_dict(OmegaConf.to_container(cfg.robot, resolve=True))
    return renderer_agreement(robot, cfg.data.image_size, pairs.test_set.k.numpy())


def _previous_run(out: Path, experiment: str, seed: int, rerun: Sequence[str] | None) -> dict | None:
    """The finished results of ``out`` that ``rerun`` builds on (None when everything is fitted)."""
    if rerun is None:
        return None
    unknown = sorted(set(rerun) - set(FITS))
    if unknown or not rerun:
        raise UsageError(f"rerun: expected stages among {', '.join(FITS)}, got {', '.join(unknown) or 'none'}")
    path = out / "results.json"
    if not path.is_file():
        raise UsageError(f"rerun {' '.join(rerun)}: {path} is missing; run the whole seed first")
    previous = json.loads(path.read_text())
    if previous.get("experiment") != experiment or previous.get("seed") != seed:
        raise UsageError(f"rerun: {path} holds experiment={previous.get('experiment')} seed={previous.get('seed')}, "
                         f"not experiment={experiment} seed={seed}")
    return previous


def _reused_fit(run_dir: Path) -> dict:
    """The summary (``fit.json``) of a finished fit, its file paths moved to where ``run_dir`` is now."""
    path = run_dir / "fit.json"
    summary = json.loads(path.read_text()) if path.is_file() else {}
    if summary.get("status") != "finished":
        raise UsageError(f"rerun: {path} is not a finished fit; re-run that stage too")
    recorded = Path(summary["output_dir"])
    for key in ("best_ckpt", "last_ckpt", "model_file"):
        if summary.get(key):
            try:
                summary[key] = str(run_dir / Path(summary[key]).relative_to(recorded))
            except ValueError:
                pass  # recorded outside its run folder: keep it as it is
    summary["output_dir"] = str(run_dir)
    return summary


def write_figures(test_dir: Path) -> list[Path]:
    """errors.png, iou.png and qualitative.png of a test run (see `strasnet report`)."""
    return write_any_report(test_dir)


def _best_epoch(summary: dict) -> int | None:
    """The epoch of the label-free best checkpoint (its file is named best-<epoch>.ckpt)."""
    name = Path(summary.get("best_ckpt") or "").stem
    return int(name.split("-")[1]) if name.startswith("best-") and name.split("-")[1].isdigit() else None
