"""`strasnet cv ARGS`: the days of the dataset and the Hydra command line of the multirun of
``stage=cv_fold`` over them (one job per day; :func:`strasnet.pipeline.cv.fold.run_fold` runs each).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from strasnet.data.format import read_dataset
from strasnet.errors import InputError, UsageError
from strasnet.pipeline.multirun import override_key, split_override
from strasnet.hydra_app import compose_config, hydra_overrides

# hydra.job.name of the fold jobs: their log is <fold>/cv.log (docs/results.md).
JOB_NAME = "cv"


def _value(overrides: Sequence[str], key: str) -> str | None:
    found = [split_override(o)[1] for o in overrides if "=" in o and override_key(o) == key]
    return found[-1] if found else None


def resolve_data_root(overrides: Sequence[str]) -> Path:
    """``data.root`` as the fold jobs will see it: the config composed with ``overrides``."""
    keep = [o for o in overrides if not override_key(o).startswith(("hydra.", "hydra/"))]
    keep = [o for o in keep if override_key(o) not in ("stage", "data.fold")]
    return Path(str(compose_config("config", [*keep, "stage=cv_fold"]).data.root))


def fold_days(root: str | Path) -> list:
    """The days of a dataset (frames.csv), one fold each."""
    days = read_dataset(root).days
    if len(days) < 2:
        raise InputError(f"dataset {root}: leave-one-day-out cross-validation needs 2 or more days, it has {days}")
    return days


def cv_args(args: Sequence[str]) -> list[str]:
    """The Hydra command line of `strasnet cv ARGS`: a multirun of ``stage=cv_fold`` over the days.

    ``data.fold=a,b`` given by the user limits the folds; ``hydra.sweep.subdir`` defaults to
    ``day_<d>``; Hydra's flags in ``args`` (``--cfg job``, ...) are kept."""
    args = [a for a in args if a not in ("-m", "--multirun")]
    overrides = hydra_overrides(args)
    if any(override_key(o) == "stage" for o in overrides):
        raise UsageError("strasnet cv runs stage=cv_fold itself; give no stage= override")
    out = ["-m", "stage=cv_fold", *args]
    if _value(overrides, "data.fold") is None:
        days = fold_days(resolve_data_root(overrides))
        out.append("data.fold=" + ",".join(str(d) for d in days))
    if _value(overrides, "hydra.sweep.subdir") is None:
        out.append("hydra.sweep.subdir=day_${data.fold}")
    if _value(overrides, "hydra.job.name") is None:
        out.append(f"hydra.job.name={JOB_NAME}")
    return out
