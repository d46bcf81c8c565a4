"""What makes a resumed fit end where the uninterrupted one ends (docs/reliability.md).

- :class:`RandomState`: the global random generators (python, numpy, torch, CUDA) go into every
  checkpoint and are put back when training starts again, so dropout, fresh kinematics and
  augmentations draw what the uninterrupted fit drew (the frame order itself is a function of
  (seed, epoch): :mod:`strasnet.data.order`).
- :class:`AtomicCheckpointIO`: a checkpoint is written to a temporary file beside it, flushed to
  disk and renamed over the old one, so a kill during a save never leaves a file that does not
  load.
- :func:`resume_checkpoint`: ``resume=PATH|auto`` -> the checkpoint to resume from.
- :func:`prepare_checkpoint_dir`: the checkpoint folder holds no ``best-*`` file of another fit.
- :func:`keep_csv_history`: the metric history of the epochs before the checkpoint stays in
  ``csv/metrics.csv`` (Lightning's CSVLogger would start it again).
"""

from __future__ import annotations

import csv
import random
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.loggers import CSVLogger
from lightning.pytorch.plugins.io import TorchCheckpointIO

from strasnet.paths import TMP_MARK, write_atomically
from strasnet.tasks.checkpoint import CheckpointError, expect_task, info, read_checkpoint

LAST = "last.ckpt"


class RandomState(L.Callback):
    """Saves the global random states with every checkpoint; restores them when a resumed fit
    starts training (after the restore and any sanity check, before the first batch)."""

    KEY = "strasnet_random_state"

    def __init__(self) -> None:
        self._pending: dict | None = None

    def on_save_checkpoint(self, trainer, pl_module, checkpoint: dict) -> None:
        kind, keys, pos, has_gauss, gauss = np.random.get_state()
        numpy_state = {"keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos), "has_gauss": int(has_gauss),
                       "gauss": float(gauss)}  # plain tensors and numbers: checkpoints load with weights_only
        state = {"python": random.getstate(), "numpy": numpy_state, "torch": torch.get_rng_state()}
        if torch.cuda.is_available() and torch.cuda.is_initialized():
            state["cuda"] = torch.cuda.get_rng_state_all()
        checkpoint[self.KEY] = state

    def on_load_checkpoint(self, trainer, pl_module, checkpoint: dict) -> None:
        self._pending = checkpoint.get(self.KEY)

    def on_train_start(self, trainer, pl_module) -> None:
        state, self._pending = self._pending, None
        if state is None:
            return
        random.setstate(_python_state(state["python"]))
        n = state["numpy"]
        np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"]))
        torch.set_rng_state(state["torch"])
        if "cuda" in state and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(state["cuda"])


def _python_state(state) -> tuple:
    version, internal, gauss = state  # lists after a round trip through torch.load
    return int(version), tuple(int(v) for v in internal), gauss


class AtomicCheckpointIO(TorchCheckpointIO):
    """Write to a temporary file in the same folder, fsync, rename over the checkpoint's name."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path, storage_options=None) -> None:
        def write(tmp: Path) -> None:
            with open(tmp, "wb") as f:  # an open file, as Lightning's own TorchCheckpointIO hands torch.save
                torch.save(checkpoint, f)

        write_atomically(path, write)


def resume_checkpoint(resume: str | None, ckpt_dir: Path, task: str = "", asked: str = "resume") -> Path | None:
    """``resume=auto``: ``<ckpt_dir>/last.ckpt`` if there is one (else a fresh fit);
    ``resume=PATH``: that checkpoint, or a run folder's ``checkpoints/last.ckpt`` (none for a
    run folder whose fit stopped before its first epoch ended). The file must load (a
    :class:`CheckpointError` names it otherwise) and be one of ``task`` (a class name)."""
    if resume in (None, "", "null"):
        return None
    if str(resume) == "auto":
        path = ckpt_dir / LAST
        if not path.exists():
            return None
    else:
        path = Path(str(resume))
        if path.is_dir():
            if not (path / "checkpoints" / LAST).exists() and (path / "fit.json").is_file():
                return None  # a run stopped in its first epoch: nothing to resume, start it again
            path = path / "checkpoints" / LAST if (path / "checkpoints").is_dir() else path / LAST
    ckpt = read_checkpoint(path)  # missing, empty, truncated, text: one line naming the file
    if task:  # a checkpoint of another stage
        expect_task(info(ckpt), task, path, asked)
    return path


def prepare_checkpoint_dir(ckpt_dir: Path, resume_from: Path | None, resuming: bool = False) -> None:
    """Remove what a killed fit left: temporary files of an interrupted save, and, when resuming,
    the ``best-*`` files written after the checkpoint resumed from (that fit's future). A fresh
    fit refuses a folder that already holds checkpoints of another fit (``resuming``: the fit
    asked for a resume and found no last.ckpt, so it starts its own run again)."""
    if not ckpt_dir.is_dir():
        return
    for tmp in ckpt_dir.glob(f"*{TMP_MARK}*"):
        tmp.unlink(missing_ok=True)
    ckpts = sorted(ckpt_dir.glob("*.ckpt"))
    if resume_from is None:
        if resuming:  # resume= of a run stopped in its first epoch: what it saved is stale
            for p in ckpts:
                p.unlink()
        elif ckpts:
            raise CheckpointError(
                f"{ckpt_dir} already holds checkpoints of another fit ({', '.join(p.name for p in ckpts[:3])}); "
                "continue it with resume=auto, or choose another hydra.run.dir")
        return
    state = torch.load(resume_from, map_location="cpu", weights_only=True)
    kept = {Path(p).name for p in _recorded_paths(state)} | {resume_from.name}
    for p in ckpts:
        if p.name.startswith("best-") and p.name not in kept:
            p.unlink()


def _recorded_paths(state: dict) -> list[str]:
    """Checkpoint files a ModelCheckpoint state inside a checkpoint knows about."""
    out = []
    for key, cb in (state.get("callbacks") or {}).items():
        if str(key).startswith("ModelCheckpoint") and isinstance(cb, dict):
            out += [cb.get("best_model_path") or "", cb.get("last_model_path") or ""]
            out += list((cb.get("best_k_models") or {}).keys())
    return [p for p in out if p]


def keep_csv_history(trainer: L.Trainer, resume_from: Path | None) -> None:
    """Before a resumed fit logs: put back the CSV rows of the epochs up to the checkpoint's."""
    if resume_from is None:
        return
    state = torch.load(resume_from, map_location="cpu", weights_only=True)
    epoch, step = int(state.get("epoch", -1)), int(state.get("global_step", -1))
    for logger in trainer.loggers:
        if not isinstance(logger, CSVLogger):
            continue
        path = Path(logger.log_dir) / "metrics.csv"
        rows, header = [], []
        if path.is_file():
            with open(path, newline="") as f:
                reader = csv.DictReader(f)
                header = list(reader.fieldnames or [])
                rows = [r for r in reader if _before(r, epoch, step)]
        writer = logger.experiment  # created now: it deletes metrics.csv
        if not header:
            continue
        with open(path, "w", newline="") as f:
            out = csv.DictWriter(f, fieldnames=header)
            out.writeheader()
            out.writerows(rows)
        writer.metrics_keys = sorted(header)


def _before(row: dict, epoch: int, step: int) -> bool:
    """A row logged before the checkpoint: of its epoch or an earlier one; a row without an epoch
    (the learning rate, logged when an epoch starts) before its step."""
    try:
        if row.get("epoch"):
            return float(row["epoch"]) <= epoch
        return float(row.get("step") or "nan") < step
    except ValueError:
        return False
