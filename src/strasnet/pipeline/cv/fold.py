"""One fold of leave-one-day-out cross-validation: the job ``stage=cv_fold data.fold=<day>`` of
the multirun `strasnet cv` launches, in its folder ``<multirun>/day_<d>/``.

It runs its stages in this process with :func:`strasnet.hydra_app.run_stage` (the same
``run_fit`` / ``run_test`` as `strasnet fit` / `strasnet test`), each in a sub-folder:

- ``inpaint/``: the backgroundizer, trained on the background-only images of the *other* days
  (``backgrounds/`` of the dataset, filtered by frame id with frames.csv, see
  :func:`fold_backgrounds`);
- ``physical/``: the learned rho, only with ``physical=learned`` and no ``stage.physical_ckpt``;
- ``bsup_ks/``, ``bsup_soft_ks/``, ``ours/``: BSupK_s (t = 0), BSupSoftK_s (the tolerance) and the
  bottleneck, on the other days' train frames, selected label-free on their val frames;
- ``test/``: ``stage=evaluate`` on the held-out day's frames that have masks.

The fold's results.json is the evaluation's, plus a ``cv`` block (held-out day, the days the
training data came from, frame counts, sub-runs, backgrounds used).

Overrides given to `strasnet cv` reach every stage, except that the data overrides (``data=``,
``data.*``) go only to the stages that read the dataset; ``experiment=E`` becomes
``experiment=E_<stage>`` for a stage that has such a file (``paper_invivo_bottleneck``), and
``stage.overrides.<stage>=[...]`` adds overrides for one stage only. More than one device per
stage needs processes started outside (torchrun, srun): see :func:`strasnet.train.refuse_child_processes`.
"""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path
from typing import Any, Iterable, Sequence

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from strasnet.data.backgrounds import IMAGE_SUFFIXES
from strasnet.data.format import BACKGROUNDS_DIR, read_dataset
from strasnet.errors import InputError, UsageError
from strasnet.paths import CONF_DIR
from strasnet.pipeline.cv.summary import day_order
from strasnet.pipeline.multirun import override_key
from strasnet.pipeline.report import write_any_report
from strasnet.hydra_app import run_stage
from strasnet.result_files import write_pair
from strasnet.train import build_datamodule

log = logging.getLogger("strasnet")

# The regressors a fold trains, in the order they run; the Table III rows they fill.
REGRESSORS = ("bsup_ks", "bsup_soft_ks", "ours")
_STAGE_OF = {"bsup_ks": "baseline", "bsup_soft_ks": "baseline", "ours": "bottleneck"}
# Overrides that belong to the fold job itself, never passed on to its stages.
_FOLD_KEYS = ("stage", "data.fold", "task_name", "ckpt")
_FOLD_PREFIXES = ("stage.", "hydra.", "hydra/")
# The data keys the frame-free stages (inpaint, physical) share with the dataset's DataModule.
_SHARED_DATA_KEYS = ("data.image_size", "data.num_workers")


def fold_backgrounds(root: Path, held_out_day: Any, out: Path) -> dict:
    """A folder ``out`` of links to the background-only images of ``root/backgrounds`` that do
    not come from the held-out day.

    A background named by a frame id (the generator writes ``<frame:06d>.png`` for each of its
    training frames) belongs to that frame's day in frames.csv and is left out when that is the
    held-out day. Images whose name is no frame id cannot be placed in a day: they are kept and
    counted as ``unattributed`` in the fold's results (real recordings should name them by
    frame, or give ``stage.backgrounds=DIR`` of other-day images).
    """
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
        raise InputError(f"dataset {root}: {BACKGROUNDS_DIR}/ holds no image outside day {held_out_day}")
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
        k = override_key(o)
        if k in _FOLD_KEYS or k.startswith(_FOLD_PREFIXES):
            continue
        (data if k == "data" or k.startswith("data.") else common).append(o)
    return common, data


def stage_experiment(overrides: list[str], stage: str) -> list[str]:
    """``experiment=E`` -> ``experiment=E_<stage>`` where that file exists."""
    out = []
    for o in overrides:
        if override_key(o) == "experiment" and "=" in o:
            name = o.split("=", 1)[1]
            if (CONF_DIR / "experiment" / f"{name}_{stage}.yaml").is_file():
                o = f"{o.split('=', 1)[0]}={name}_{stage}"
        out.append(o)
    return out


def _without(overrides: list[str], *keys: str) -> list[str]:
    return [o for o in overrides if override_key(o) not in keys]


def _stage(entry: str, overrides: list[str], run_dir: Path) -> dict:
    """`strasnet <entry> <overrides>` into ``run_dir``, in this process."""
    log.info("cv fold stage: strasnet %s %s", entry, " ".join(overrides))
    return run_stage(entry, overrides, run_dir)


def _run_record(summary: dict, run_dir: Path) -> dict:
    return {k: summary.get(k) for k in ("best_ckpt", "best_score", "monitor", "epochs")} | {"dir": str(run_dir)}


def _check_fold(run_dir: Path, day: Any) -> None:
    """Refuse a sub-run whose composed config did not hold out ``day`` (what it trained on)."""
    saved = OmegaConf.load(run_dir / ".hydra" / "config.yaml")
    fold = OmegaConf.select(saved, "data.fold")
    if str(fold) != str(day):
        raise RuntimeError(f"{run_dir}: trained with data.fold={fold!r}, the fold holds out day {day!r}")


def data_days(cfg: DictConfig) -> dict:
    """What the fold's DataModule reads: the days and sizes of its train, val and test frames."""
    dm = build_datamodule(cfg)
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
    day = cfg.data.get("fold")
    if day is None:
        raise UsageError("stage=cv_fold needs data.fold=<day> (strasnet cv sets it for every day)")
    out = Path(cfg.paths.output_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    root = Path(str(cfg.data.root)).resolve()
    spec = cfg.stage
    per_stage = {k: list(v or []) for k, v in (spec.get("overrides") or {}).items()}
    hydra_cfg = HydraConfig.get()
    common, data = split_overrides(hydra_cfg.overrides.task)
    choice = hydra_cfg.runtime.choices.get("data")  # cv_fold's default (invivo) is no override
    data = [f"data={choice}", *_without(data, "data", "data.root"), f"data.root={root}", f"data.fold={day}"]
    facts = data_days(cfg)
    # The frozen stages make their own data (backgrounds, pairs): same image size as the dataset's.
    h, w = facts.pop("image_size")
    frame_free = [o for o in data if override_key(o) in _SHARED_DATA_KEYS and override_key(o) != "data.image_size"]
    frame_free.append(f"data.image_size=[{h},{w}]")
    runs: dict[str, dict] = {}

    def stage_args(stage: str, extra: list[str], with_data: bool, drop: Sequence[str] = ()) -> list[str]:
        base = [*stage_experiment(common, stage), *(data if with_data else frame_free)]
        return [*_without(base, *drop), f"stage={stage}", *extra, *per_stage.get(stage, [])]

    methods = list(spec.get("methods") or REGRESSORS)
    unknown = [m for m in methods if m not in REGRESSORS]
    if unknown:
        raise UsageError(f"stage.methods: {unknown} unknown; choose among {list(REGRESSORS)}")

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
    write_pair(out, "results", results, (out / "test" / "results.md").read_text())
    shutil.copy(out / "test" / "per_frame.csv", out / "per_frame.csv")
    if spec.get("report", True):
        try:
            write_any_report(out, ckpt=runs.get("ours", {}).get("best_ckpt"), data=root)
        except Exception as e:  # figures are a convenience; the fold's numbers stand without them
            log.warning("figures of fold %s failed: %s", day, e)
    return results
