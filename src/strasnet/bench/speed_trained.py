"""The trained models of the speed benchmark: psi fitted briefly on the true joints at the goals'
size, for the accuracy check of each backend (:mod:`strasnet.bench.speed_check`).

A faster number format counts for a goal only when it keeps a *trained* psi's test accuracy:
a random psi's activation statistics are not a trained one's, and rounding shows on them
differently. A short fit is enough to have a trained network's statistics; what is measured is
the change of accuracy, not the accuracy. For each regressor that is given no model file
(``--trained NAME=PATH``), :func:`trained_models` makes one:

- the dataset: semi-synthetic at 570 x 760 (:data:`FRAMES` frames, generator seed :data:`SEED`,
  train / val / test shares :data:`SPLITS`: the test split is the check's, 30 frames), written once
  to ``<work>/data_<H>x<W>_<frames>f_seed<seed>/data`` and reused while it validates
  (:func:`strasnet.pipeline.protocol.make_dataset`);
- the fit: oracle_k, ``stage=baseline stage.task.target=k tolerance=0 regressor=<name>
  trainer=cpu``, :data:`EPOCHS` epochs at batch :data:`BATCH`, in this process
  (:func:`strasnet.hydra_app.run_stage`) into ``<work>/fit_<name>_<H>x<W>_e<epochs>_b<batch>``; a
  finished fit there made with the same overrides is reused. Its ``model.pt`` is checked and timed.

How long each step took on the project's 2-core CPU: docs/benchmarks.md ("The speed benchmark").
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from strasnet.errors import UsageError
from strasnet.hydra_app import run_stage
from strasnet.pipeline.protocol import QUIET_FIT, make_dataset

SIZE = (570, 760)  # (height, width): the psi goals' size
FRAMES = 300
SPLITS = (0.8, 0.1, 0.1)  # (train, val, test): 240 / 30 / 30 frames
SEED = 3
EPOCHS = 2
BATCH = 4


def fit_overrides(name: str, root: Path, size: tuple[int, int] = SIZE, epochs: int = EPOCHS,
                  batch: int = BATCH) -> list[str]:
    """The overrides of the oracle_k fit of regressor ``name`` on the dataset ``root``."""
    h, w = size
    return ["stage=baseline", "stage.task.target=k", "tolerance=0", f"regressor={name}", "data=semisynthetic",
            f"data.root={root}", f"data.image_size=[{h},{w}]", "trainer=cpu", f"trainer.max_epochs={epochs}",
            f"data.batch_size={batch}", "seed=0", *QUIET_FIT]


def finished_fit(run_dir: Path, overrides: Sequence[str]) -> dict | None:
    """The fit.json of a finished fit in ``run_dir`` made with exactly ``overrides`` and whose model
    file is there, else None."""
    summary, recorded = run_dir / "fit.json", run_dir / ".hydra" / "overrides.yaml"
    if not (summary.is_file() and recorded.is_file()):
        return None
    fit = json.loads(summary.read_text())
    same = yaml.safe_load(recorded.read_text()) == list(overrides)
    model = fit.get("model_file")
    return fit if same and fit.get("status") == "finished" and model and Path(model).is_file() else None


def parse_trained(text: str | None, known: Sequence[str]) -> dict[str, Path]:
    """``--trained resnet50=a.pt,efficientnet_lite0=b.pt`` -> {name: path}; each name one of
    ``known`` and each file present."""
    out: dict[str, Path] = {}
    for item in (v.strip() for v in (text or "").split(",")):
        if not item:
            continue
        name, sep, path = item.partition("=")
        if not sep or not name.strip() or not path.strip():
            raise UsageError(f"--trained: '{item}' is not NAME=MODEL_FILE (e.g. resnet50=outputs/r50/model.pt)")
        name, path = name.strip(), Path(path.strip())
        if name not in known:
            raise UsageError(f"--trained: '{name}' is not among the regressors timed ({', '.join(known)})")
        if not path.is_file():
            raise UsageError(f"--trained {name}={path}: no such model file")
        out[name] = path
    return out


def dataset_root(work: Path, size: tuple[int, int] = SIZE, frames: int = FRAMES, seed: int = SEED) -> Path:
    """The folder of the benchmark's dataset for these settings (its ``data`` inside)."""
    return Path(work) / f"data_{size[0]}x{size[1]}_{frames}f_seed{seed}"


def benchmark_dataset(work: Path, size: tuple[int, int] = SIZE, frames: int = FRAMES, seed: int = SEED,
                      log: Callable[[str], None] | None = None) -> tuple[Path, float]:
    """The benchmark's dataset (generated, or reused when it validates) and the seconds it took."""
    t0 = time.perf_counter()
    (log or print)(f"trained models: the {frames}-frame dataset at {size[0]}x{size[1]} (seed {seed})")
    root = make_dataset(dataset_root(work, size, frames, seed), frames, size, seed, splits=SPLITS)
    return root, time.perf_counter() - t0


def _written(root: Path) -> float | None:
    """When the dataset at ``root`` was last written (its meta.yaml's time), None where there is none."""
    meta = root / "meta.yaml"
    return meta.stat().st_mtime if meta.is_file() else None


def fit_model(name: str, root: Path, work: Path, size: tuple[int, int] = SIZE, epochs: int = EPOCHS,
              batch: int = BATCH, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The trained model of regressor ``name`` (fitted, or reused), with how it was made."""
    log = log or print
    run_dir = Path(work) / f"fit_{name}_{size[0]}x{size[1]}_e{epochs}_b{batch}"
    overrides = fit_overrides(name, root, size, epochs, batch)
    fit = finished_fit(run_dir, overrides)
    reused = fit is not None
    t0 = time.perf_counter()
    if not reused:
        log(f"trained models: fitting {name} at {size[0]}x{size[1]} (oracle_k, {epochs} epochs, batch {batch}) "
            f"into {run_dir}")
        fit = run_stage("fit", overrides, run_dir)
        if not fit.get("model_file"):
            raise RuntimeError(f"bench-speed: the fit of {name} in {run_dir} wrote no model file")
    seconds = time.perf_counter() - t0
    log(f"trained models: {name} {'reused' if reused else 'fitted'}: {fit['model_file']} ({seconds:.0f} s)")
    return {"model": fit["model_file"], "made": True, "reused": reused, "run_dir": str(run_dir),
            "overrides": overrides, "epochs": epochs, "batch": batch, "fit_s": None if reused else round(seconds, 1),
            "data": str(root)}


def trained_models(names: Sequence[str], given: Mapping[str, str | Path], work: str | Path,
                   data: str | Path | None = None, size: tuple[int, int] = SIZE, frames: int = FRAMES,
                   epochs: int = EPOCHS, batch: int = BATCH,
                   log: Callable[[str], None] | None = None) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    """Per regressor of ``names``: its model file (``given``, else fitted here) and how it was made;
    and the check's dataset (``data``, else the benchmark's, generated when first needed) with the
    seconds each step took."""
    work = Path(work)
    out: dict[str, dict[str, Any]] = {name: {"model": str(given[name]), "made": False} for name in names if name in given}
    info: dict[str, Any] = {"data": str(data) if data is not None else None, "generated": False, "data_s": None,
                            "size": list(size), "frames": frames, "splits": list(SPLITS), "seed": SEED}
    missing = [name for name in names if name not in given]
    if data is None and (missing or out):
        before = _written(dataset_root(work, size, frames) / "data")
        root, seconds = benchmark_dataset(work, size, frames, log=log)
        info.update(data=str(root), generated=True, reused=before is not None and _written(root) == before,
                    data_s=round(seconds, 1))
    for name in missing:
        out[name] = fit_model(name, Path(info["data"]), work, size, epochs, batch, log)
    return out, info
