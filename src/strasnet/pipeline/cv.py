"""Leave-one-day-out cross-validation (paper, section V): `strasnet cv data=invivo data.root=DIR`.

`strasnet cv` reads the days of the dataset and launches a Hydra multirun of ``stage=cv_fold``
with ``data.fold=<day>`` for every day, one job (and run folder) per fold, so a launcher
(``hydra/launcher=slurm``) can run the folds in parallel. A fold job (:func:`run_fold`), in its
folder ``<multirun>/day_<d>/``, runs the stages through the CLI's own entry points
(:func:`strasnet.pipeline.runner.run_stage`), each in a sub-folder:

- ``inpaint/``: the backgroundizer, trained on the background-only images of the *other* days
  (``backgrounds/`` of the dataset, filtered by frame id with frames.csv, see
  :func:`fold_backgrounds`);
- ``physical/``: the learned rho, only with ``physical=learned`` and no ``stage.physical_ckpt``;
- ``bsup_ks/``, ``bsup_soft_ks/``, ``ours/``: BSupK_s (t = 0), BSupSoftK_s (the tolerance) and the
  bottleneck, on the other days' train frames, selected label-free on their val frames;
- ``test/``: ``stage=evaluate`` on the held-out day's frames that have masks.

The fold's results.json is the evaluation's, plus a ``cv`` block (held-out day, the days the
training data came from, frame counts, sub-runs, backgrounds used). When every fold has returned,
:class:`CVSummary` (a Hydra callback, ``conf/hydra/default.yaml``) writes cv.json and cv.md into
the multirun folder: per-day and mean values per method and instrument, laid out like Table III.

Overrides given to `strasnet cv` reach every stage, except that the data overrides (``data=``,
``data.*``) go only to the stages that read the dataset; ``experiment=E`` becomes
``experiment=E_<stage>`` for a stage that has such a file (``paper_invivo_bottleneck``), and
``stage.overrides.<stage>=[...]`` adds overrides for one stage only.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import statistics
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterable, Sequence

import hydra
from omegaconf import DictConfig, OmegaConf

from strasnet.paths import CONF_DIR
from strasnet.pipeline.sweep import MultirunSummary, job_dirs, multirun_dir_of

log = logging.getLogger("strasnet")

CV_JSON, CV_MD = "cv.json", "cv.md"
# Sub-stages of a fold, in the order they run; the Table III rows they fill.
REGRESSORS = ("bsup_ks", "bsup_soft_ks", "ours")
_STAGE_OF = {"bsup_ks": "baseline", "bsup_soft_ks": "baseline", "ours": "bottleneck"}
# Overrides that belong to the fold job itself, never passed on to its stages.
_FOLD_KEYS = ("stage", "data.fold", "task_name", "ckpt")
_FOLD_PREFIXES = ("stage.", "hydra.", "hydra/")
# The data keys the frame-free stages (inpaint, physical) share with the dataset's DataModule.
_SHARED_DATA_KEYS = ("data.image_size", "data.num_workers")


# --------------------------------------------------------------------------- the command line


def day_order(day: Any) -> tuple:
    """Sort key of days: numbers by value (2 before 10), then names."""
    text = str(day)
    return (0, int(text), "") if text.lstrip("-").isdigit() else (1, 0, text)


def _key(override: str) -> str:
    return override.split("=", 1)[0].lstrip("+~")


def _value(args: Sequence[str], key: str) -> str | None:
    found = [a.split("=", 1)[1] for a in args if "=" in a and _key(a) == key]
    return found[-1] if found else None


def resolve_data_root(args: Sequence[str]) -> Path:
    """``data.root`` as the fold jobs will see it: the config composed with ``args``."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig

    overrides = [a for a in args if not a.startswith("-") and not _key(a).startswith(("hydra.", "hydra/"))]
    overrides = [a for a in overrides if _key(a) not in ("stage", "data.fold")]
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose("config", overrides=[*overrides, "stage=cv_fold"], return_hydra_config=True)
            HydraConfig.instance().set_config(cfg)  # ${hydra:runtime.cwd} in paths
            return Path(str(cfg.data.root))
    finally:
        GlobalHydra.instance().clear()


def fold_days(root: str | Path) -> list:
    """The days of a dataset (frames.csv), one fold each."""
    from strasnet.data.format import read_dataset

    days = read_dataset(root).days
    if len(days) < 2:
        raise ValueError(f"dataset {root}: leave-one-day-out cross-validation needs 2 or more days, it has {days}")
    return days


def cv_argv(args: Sequence[str]) -> list[str]:
    """The Hydra command line of `strasnet cv ARGS`: a multirun of ``stage=cv_fold`` over the days.

    ``data.fold=a,b`` given by the user limits the folds; ``hydra.sweep.subdir`` defaults to
    ``day_<d>``."""
    args = [a for a in args if a not in ("-m", "--multirun")]
    if any(_key(a) == "stage" for a in args):
        raise ValueError("strasnet cv runs stage=cv_fold itself; give no stage= override")
    out = ["-m", "stage=cv_fold", *args]
    if _value(args, "data.fold") is None:
        days = fold_days(resolve_data_root(args))
        out.append("data.fold=" + ",".join(str(d) for d in days))
    if _value(args, "hydra.sweep.subdir") is None:
        out.append("hydra.sweep.subdir=day_${data.fold}")
    return out


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="config")
def cv_main(cfg: DictConfig) -> None:
    run_fold(cfg)


# --------------------------------------------------------------------------- one fold


def fold_backgrounds(root: Path, held_out_day: Any, out: Path) -> dict:
    """A folder ``out`` of links to the background-only images of ``root/backgrounds`` that do
    not come from the held-out day.

    A background named by a frame id (the generator writes ``<frame:06d>.png`` for each of its
    training frames) belongs to that frame's day in frames.csv and is left out when that is the
    held-out day. Images whose name is no frame id cannot be placed in a day: they are kept and
    counted as ``unattributed`` in the fold's results (real recordings should name them by
    frame, or give ``stage.backgrounds=DIR`` of other-day images).
    """
    from strasnet.data.backgrounds import IMAGE_SUFFIXES
    from strasnet.data.format import BACKGROUNDS_DIR, read_dataset

    source = root / BACKGROUNDS_DIR
    if not source.is_dir():
        raise FileNotFoundError(
            f"dataset {root}: no {BACKGROUNDS_DIR}/ folder for the inpainting stage; give "
            "stage.backgrounds=DIR (background-only images of the training days)"
        )
    day_of = {r.frame: r.day for r in read_dataset(root).records}
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    used, excluded, unattributed, days = 0, 0, 0, set()
    for f in sorted(source.iterdir()):
        if not (f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES):
            continue
        day = day_of.get(int(f.stem)) if f.stem.isdigit() else None
        if day is not None and str(day) == str(held_out_day):
            excluded += 1
            continue
        if day is None:
            unattributed += 1
        else:
            days.add(day)
        try:
            os.symlink(f.resolve(), out / f.name)
        except OSError:  # no symlinks on this file system
            shutil.copy2(f, out / f.name)
        used += 1
    if used == 0:
        raise ValueError(f"dataset {root}: {BACKGROUNDS_DIR}/ holds no image outside day {held_out_day}")
    return {
        "source": str(source),
        "folder": str(out),
        "policy": "frames.csv day of each image named by frame id; held-out day left out",
        "used": used,
        "excluded_held_out_day": excluded,
        "unattributed": unattributed,
        "days": sorted(days, key=day_order),
    }


def split_overrides(job_overrides: Iterable[str]) -> tuple[list[str], list[str]]:
    """(common, data) overrides of a fold job for its stages; the fold's own keys dropped."""
    common, data = [], []
    for o in job_overrides:
        k = _key(o)
        if k in _FOLD_KEYS or k.startswith(_FOLD_PREFIXES):
            continue
        (data if k == "data" or k.startswith("data.") else common).append(o)
    return common, data


def stage_experiment(overrides: list[str], stage: str) -> list[str]:
    """``experiment=E`` -> ``experiment=E_<stage>`` where that file exists."""
    out = []
    for o in overrides:
        if _key(o) == "experiment" and "=" in o:
            name = o.split("=", 1)[1]
            if (CONF_DIR / "experiment" / f"{name}_{stage}.yaml").is_file():
                o = f"{o.split('=', 1)[0]}={name}_{stage}"
        out.append(o)
    return out


def _without(overrides: list[str], *keys: str) -> list[str]:
    return [o for o in overrides if _key(o) not in keys]


@contextmanager
def _inner_hydra():
    """Room for a nested ``@hydra.main`` run inside this Hydra job (run_stage of a stage): Hydra
    keeps one global instance, so the job's own is set aside and put back afterwards."""
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig

    gh = GlobalHydra.instance()
    saved, saved_cfg = gh.hydra, HydraConfig.instance().cfg
    gh.clear()
    try:
        yield
    finally:
        gh.clear()
        if saved is not None:
            gh.initialize(saved)
        HydraConfig.instance().cfg = saved_cfg


def _stage(entry: str, overrides: list[str], run_dir: Path) -> dict:
    """`strasnet <entry> <overrides>` into ``run_dir``, from inside the fold's Hydra job."""
    from strasnet.pipeline.runner import run_stage

    log.info("cv fold stage: strasnet %s %s", entry, " ".join(overrides))
    with _inner_hydra():
        return run_stage(entry, overrides, run_dir)


def _run_record(summary: dict, run_dir: Path) -> dict:
    return {k: summary.get(k) for k in ("best_ckpt", "best_score", "monitor", "epochs")} | {"dir": str(run_dir)}


def _check_fold(run_dir: Path, day: Any) -> None:
    """Refuse a sub-run whose composed config did not hold out ``day`` (what it trained on)."""
    saved = OmegaConf.load(run_dir / ".hydra" / "config.yaml")
    fold = OmegaConf.select(saved, "data.fold")
    if str(fold) != str(day):
        raise RuntimeError(f"{run_dir}: trained with data.fold={fold!r}, the fold holds out day {day!r}")


def data_days(data_cfg: DictConfig) -> dict:
    """What the fold's DataModule reads: the days and sizes of its train, val and test frames."""
    dm = hydra.utils.instantiate(data_cfg, _convert_="all")
    splits = dm.split_records()
    return {
        "training_days": sorted({r.day for s in ("train", "val") for r in splits[s]}, key=day_order),
        "test_days": sorted({r.day for r in splits["test"]}, key=day_order),
        "n_train_frames": len(splits["train"]),
        "n_val_frames": len(splits["val"]),
        "n_test_frames": len(splits["test"]),
        "image_size": list(dm.image_size),
    }


def run_fold(cfg: DictConfig) -> dict:
    """Train every stage for the fold ``cfg.data.fold`` and evaluate on the held-out day."""
    from hydra.core.hydra_config import HydraConfig

    day = cfg.data.get("fold")
    if day is None:
        raise ValueError("stage=cv_fold needs data.fold=<day> (strasnet cv sets it for every day)")
    out = Path(cfg.paths.output_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    root = Path(str(cfg.data.root)).resolve()
    spec = cfg.stage
    per_stage = {k: list(v or []) for k, v in (spec.get("overrides") or {}).items()}
    hydra_cfg = HydraConfig.get()
    common, data = split_overrides(hydra_cfg.overrides.task)
    choice = hydra_cfg.runtime.choices.get("data")  # cv_fold's default (invivo) is no override
    data = [f"data={choice}", *_without(data, "data", "data.root"), f"data.root={root}", f"data.fold={day}"]
    facts = data_days(cfg.data)
    # The frozen stages make their own data (backgrounds, pairs): same image size as the dataset's.
    h, w = facts.pop("image_size")
    frame_free = [o for o in data if _key(o) in _SHARED_DATA_KEYS and _key(o) != "data.image_size"]
    frame_free.append(f"data.image_size=[{h},{w}]")
    runs: dict[str, dict] = {}

    def stage_args(stage: str, extra: list[str], with_data: bool, drop: Sequence[str] = ()) -> list[str]:
        base = [*stage_experiment(common, stage), *(data if with_data else frame_free)]
        return [*_without(base, *drop), f"stage={stage}", *extra, *per_stage.get(stage, [])]

    methods = list(spec.get("methods") or REGRESSORS)
    unknown = [m for m in methods if m not in REGRESSORS]
    if unknown:
        raise ValueError(f"stage.methods: {unknown} unknown; choose among {list(REGRESSORS)}")

    # 1. the frozen stages (only the bottleneck needs them)
    backgrounds = None
    bottleneck_extra: list[str] = []
    if "ours" in methods:
        if spec.get("backgrounds") in (None, "auto"):
            backgrounds = fold_backgrounds(root, day, out / "backgrounds")
        else:
            backgrounds = {"source": str(spec.backgrounds), "folder": str(spec.backgrounds),
                           "policy": "stage.backgrounds given: every image of the folder"}
        inpaint_args = stage_args("inpaint", [f"data.images={backgrounds['folder']}", "data.root=null"], False)
        inpaint = _stage("fit", inpaint_args, out / "inpaint")
        runs["inpaint"] = _run_record(inpaint, out / "inpaint")
        bottleneck_extra.append(f"stage.task.inpaint_ckpt={inpaint['best_ckpt']}")
    if "ours" in methods and str(cfg.get("physical")) == "learned":
        physical_ckpt = spec.get("physical_ckpt")
        if not physical_ckpt:
            physical = _stage("fit", stage_args("physical", [], False), out / "physical")
            runs["physical"] = _run_record(physical, out / "physical")
            physical_ckpt = physical["best_ckpt"]
        bottleneck_extra.append(f"stage.task.physical_ckpt={physical_ckpt}")

    # 2. the regressors, on the other days
    extra = {"bsup_ks": ["tolerance=0"], "bsup_soft_ks": [], "ours": bottleneck_extra}
    for method in methods:
        stage = _STAGE_OF[method]
        drop = ("tolerance",) if method == "bsup_ks" else ()
        summary = _stage("fit", stage_args(stage, extra[method], True, drop), out / method)
        _check_fold(out / method, day)
        runs[method] = _run_record(summary, out / method)

    # 3. the held-out day
    trained = [f"stage.task.methods.{m}={runs[m]['best_ckpt']}" for m in REGRESSORS if m in runs]
    results = _stage("test", stage_args("evaluate", trained, True), out / "test")
    _check_fold(out / "test", day)
    results["cv"] = {"held_out_day": day, **facts, "dataset": str(root), "runs": runs, "backgrounds": backgrounds}
    (out / "results.json").write_text(json.dumps(results, indent=2))
    for name in ("results.md", "per_frame.csv"):
        shutil.copy(out / "test" / name, out / name)
    if spec.get("report", True):
        try:
            from strasnet.evaluation.figures import write_report

            write_report(out, ckpt=runs.get("ours", {}).get("best_ckpt"), data=root)
        except Exception as e:  # figures are a convenience; the fold's numbers stand without them
            log.warning("figures of fold %s failed: %s", day, e)
    return results


# --------------------------------------------------------------------------- the aggregate


def fold_results(multirun_dir: str | Path) -> list[tuple[Path, dict]]:
    """(job folder, results.json) of every finished fold of a cv multirun, in job order."""
    found = []
    for job in job_dirs(multirun_dir):
        path = job / "results.json"
        if path.is_file():
            res = json.loads(path.read_text())
            if isinstance(res.get("cv"), dict) and "methods" in res:
                found.append((job, res))
    return found


def _stats(values: list[float]) -> dict[str, float]:
    return {"mean": statistics.fmean(values), "std": statistics.pstdev(values) if len(values) > 1 else 0.0,
            "n_days": len(values)}


def aggregate_cv(multirun_dir: str | Path) -> dict | None:
    """Per-day and mean metrics of a cv multirun; None when no fold result is there.

    The mean of a metric is the plain mean of the per-day values (the paper: "the average of
    the results obtained for each day"); ``std`` is their population standard deviation.
    """
    folds = fold_results(multirun_dir)
    if not folds:
        return None
    per_day: dict[str, dict] = {}
    for job, res in folds:
        day = str(res["cv"]["held_out_day"])
        if day in per_day:
            raise ValueError(f"{multirun_dir}: two folds hold out day {day} ({per_day[day]['dir']}, {job})")
        per_day[day] = {
            "dir": str(job),
            "training_days": res["cv"].get("training_days"),
            "n_test_frames": res["cv"].get("n_test_frames", res.get("n_frames")),
            "backgrounds": res["cv"].get("backgrounds"),
            "methods": res["methods"],
        }
    days = sorted(per_day, key=day_order)
    values: dict[str, dict[str, dict[str, list[float]]]] = {}
    for d in days:
        for method, per_inst in per_day[d]["methods"].items():
            for inst, entry in per_inst.items():
                for key, v in entry.items():
                    if v is not None and math.isfinite(float(v)):
                        values.setdefault(method, {}).setdefault(inst, {}).setdefault(key, []).append(float(v))
    mean = {m: {i: {k: _stats(v)["mean"] for k, v in e.items()} for i, e in pi.items()} for m, pi in values.items()}
    std = {m: {i: {k: _stats(v)["std"] for k, v in e.items()} for i, e in pi.items()} for m, pi in values.items()}
    n_days = {m: {i: {k: len(v) for k, v in e.items()} for i, e in pi.items()} for m, pi in values.items()}
    first = folds[0][1]
    return {
        "protocol": "leave-one-day-out cross-validation: train on the other days, test on the held-out day",
        "multirun_dir": str(multirun_dir),
        "dataset": first["cv"].get("dataset") or first.get("dataset"),
        "image_size": first.get("image_size"),
        "iou_renderer": first.get("iou_renderer"),
        "days": days,
        "folds": {d: per_day[d] for d in days},
        "mean": mean,
        "std": std,
        "n_days": n_days,
    }


def cv_markdown(summary: dict) -> str:
    from strasnet.evaluation.tables import COLUMNS, LABELS, md_head

    days = summary["days"]
    mean = summary["mean"]
    instruments = list(next(iter(mean.values())))
    methods = list(mean)
    head = ["method"] + [f"{inst} day {d}" for inst in instruments for d in [*days, "mean"]]
    head = [h.replace("day mean", "mean") for h in head]
    lines = [
        "# Leave-one-day-out cross-validation (Table III layout)",
        "",
        f"Dataset {summary.get('dataset') or '-'}, days {', '.join(days)}; each column `day d` is the fold "
        f"trained on the other days and tested on day d's frames with masks; `mean` is the mean of the "
        f"per-day values. IoU of the re-projected masks ({summary.get('iou_renderer') or 'reference'} "
        f"renderer), higher is better.",
        "",
        *md_head(head),
    ]

    def cell(m: str, inst: str, d: str | None, key: str, digits: int) -> str:
        if d is None:
            v = mean.get(m, {}).get(inst, {}).get(key)
        else:
            v = summary["folds"][d]["methods"].get(m, {}).get(inst, {}).get(key)
        return "" if v is None else f"{v:.{digits}f}"

    for m in methods:
        cells = [cell(m, i, d, "iou", 3) for i in instruments for d in [*days, None]]
        lines.append("| " + " | ".join([LABELS.get(m, m), *cells]) + " |")
    mae = [c for c in COLUMNS if c[0] != "iou" and any(c[0] in mean[m][i] for m in methods for i in instruments)]
    if mae:
        head = ["method"] + [f"{inst} {label}" for inst in instruments for _, label, _ in mae]
        lines += ["", "Mean absolute joint errors, mean over the days (the data has ground-truth k):", "",
                  *md_head(head)]
        for m in methods:
            lines.append("| " + " | ".join([LABELS.get(m, m), *(cell(m, i, None, k, d) for i in instruments for k, _, d in mae)]) + " |")
    lines += ["", "| fold | training days | test frames | backgroundizer images | folder |",
              "| --- | --- | --- | --- | --- |"]
    for d in days:
        f = summary["folds"][d]
        lines.append(f"| day {d} | {', '.join(map(str, f['training_days'] or []))} | {f['n_test_frames']} | "
                     f"{_backgrounds_text(f.get('backgrounds'), d)} | `{f['dir']}` |")
    return "\n".join(lines) + "\n"


def _backgrounds_text(bg: dict | None, day: str) -> str:
    """What a fold's inpainting network trained on, for the fold table."""
    if not bg:
        return "-"
    if "used" not in bg:
        return f"all of {bg.get('source')}"
    text = f"{bg['used']} of days {', '.join(map(str, bg.get('days') or []))}"
    if bg.get("unattributed"):
        text += f" ({bg['unattributed']} of unknown day)"
    return text + f"; {bg.get('excluded_held_out_day', 0)} of day {day} left out"


def write_cv_summary(multirun_dir: str | Path) -> dict | None:
    """cv.json and cv.md in ``multirun_dir``; None (nothing written) without fold results."""
    summary = aggregate_cv(multirun_dir)
    if summary is None:
        return None
    root = Path(multirun_dir)
    (root / CV_JSON).write_text(json.dumps(summary, indent=2))
    (root / CV_MD).write_text(cv_markdown(summary))
    return summary


class CVSummary(MultirunSummary):
    """cv.json / cv.md (and cv_iou.png) once every fold of a cv multirun returned."""

    what, summary_file = "cross-validation summary", CV_MD

    def write(self, root: Path) -> dict | None:
        return write_cv_summary(root)

    def draw(self, summary: dict, root: Path) -> None:
        from strasnet.evaluation.figures import cv_figure

        cv_figure(summary, root / "cv_iou.png")
