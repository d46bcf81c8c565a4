"""How well each uncertainty score ranks frames by their true error (`make bench-uncertainty`).

`strasnet bench uncertainty --models A.pt [--models B.pt ...] --data DATASET [--split test]`
(:func:`bench`) runs the model files on the dataset's frames of ``split`` that have ground-truth joints k (a
semi-synthetic test split) and writes ``reports/bench-uncertainty.{json,md}``.

The true per-frame error is the mean over joints of |k_hat - k| in normalised units (each joint
divided by its range, so translations in mm and rotations in deg weigh alike); per instrument,
the mean over its joints. The scores, each beside the prediction it qualifies:

- ``ensemble_std`` (two or more model files): the mean over joints of the normalised std of the
  members' predictions; it qualifies the ensemble mean;
- ``tta_std``: the same over the first model's photometric variants
  (:class:`~strasnet.inference.uncertainty.PhotometricTTA`); it qualifies the first model;
- ``fit_score_ks`` / ``fit_score`` (the first model file that carries the decoder): the frame's
  reconstruction loss under the first model's joints, beta fed the dataset's measured k_s / the
  prediction itself (as on a video without k_s); ``fit_score_relative``: the latter over the loss of
  x_b alone (:meth:`~strasnet.inference.fit_score.FitScorer.relative`, what predict writes); they
  qualify the first model.

For each: the Spearman rank correlation (torchmetrics) between score and error over the frames
(and per instrument for the std scores, against that instrument's error), and the mean error of
the 80 % of frames the score trusts most (lowest score) against the mean error of all frames,
with the oracle (the 80 % of lowest true error) as the bound. Here: running the models; the
statistics and the Markdown are :mod:`strasnet.bench.uncertainty_report`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader

from strasnet.bench.uncertainty_report import score_rows, write_report
from strasnet.data.format.reader import read_dataset
from strasnet.data.frames import FrameDataset, collate_frames
from strasnet.errors import InputError
from strasnet.inference.fit_score import FitScorer
from strasnet.inference.uncertainty import Ensemble, PhotometricTTA, load_members


def _check_data(members, ds, data: Path, split: str):
    names = list(members[0].content["joints"]["names"])
    if list(ds.robot.joints.names) != names:
        raise InputError(f"{data}: joints {list(ds.robot.joints.names)}, but {members[0].path} predicts {names}")
    records = ds.select(split=split, has_k=True)
    if len(records) < 3:
        raise InputError(f"{data}: {len(records)} '{split}' frames with ground-truth joints k; the measurement "
                         "needs at least 3 (a semi-synthetic dataset has k)")
    return records


def collect(models: Sequence[str | Path], data: str | Path, split: str = "test", tta: bool = True,
            batch_size: int = 16, device: str = "cpu", max_frames: int | None = None) -> dict[str, Any]:
    """Per-frame errors and scores (lists, frame order of frames.csv) and what produced them."""
    members = load_members(models)
    data = Path(data)
    ds = read_dataset(data)
    records = _check_data(members, ds, data, split)[:max_frames]
    size = tuple(int(v) for v in members[0].content["image_size"])
    robot = members[0].robot
    inst = [robot.joints.of_instrument(name) for name in robot.instrument_names]
    ensemble = Ensemble(members, device=device) if len(members) > 1 else None
    single_tta = Ensemble(members[:1], tta=PhotometricTTA(), device=device) if tta else None
    with_decoder = next((m for m in members if m.content.get("decoder")), None)
    scorer = FitScorer.from_model(with_decoder.content, with_decoder.path).to(device) if with_decoder else None
    loader = DataLoader(FrameDataset(ds, records, size), batch_size=batch_size, collate_fn=collate_frames)
    cols: dict[str, list[torch.Tensor]] = {}

    def add(name: str, value: torch.Tensor) -> None:
        cols.setdefault(name, []).append(value.detach().float().cpu())

    for batch in loader:
        x, k = batch["image"].to(device), batch["k_norm"].to(device)  # (B, 3, H, W), (B, n)
        with torch.inference_mode():
            single = members[0].psi.to(device)(x).float()  # (B, n) normalised
        add("frame", batch["frame"])
        add("error_single", (single - k).abs())  # (B, n)
        if ensemble is not None:
            mean, std = ensemble.predict_norm(x)
            add("error_ensemble", (mean - k).abs())
            add("ensemble_std", std)
        if single_tta is not None:
            add("tta_std", single_tta.predict_norm(x)[1])
        if scorer is not None:
            add("fit_score_ks", scorer.score(x, single, batch["ks"].to(device)))
            add("fit_score", scorer.score(x, single, None))
            add("fit_score_relative", scorer.relative(x, single, None))
    per_frame = {name: torch.cat(v).tolist() for name, v in cols.items()}
    return {
        "data": str(data), "split": split, "frames": len(records), "image_size": list(size),
        "models": [m.path for m in members], "methods": [m.content["method"] for m in members],
        "fit_score_model": with_decoder.path if with_decoder else None,
        "fit_score_loss": None if scorer is None else scorer.loss.backbone,
        "fit_score_gamma_weights": None if scorer is None else scorer.loss.weights,
        "tta_variants": [list(v) for v in PhotometricTTA().variants] if tta else None,
        "joints": list(robot.joints.names), "instruments": list(robot.instrument_names),
        "instrument_joints": inst, "per_frame": per_frame,
    }


def measure(models: Sequence[str | Path], data: str | Path, split: str = "test", tta: bool = True,
            batch_size: int = 16, device: str = "cpu", keep: float = 0.8, max_frames: int | None = None) -> dict:
    """The report dict: :func:`collect`'s per-frame values and, per score, the statistics."""
    raw = collect(models, data, split, tta, batch_size, device, max_frames)
    return {**raw, "keep": keep, "scores": score_rows(raw, keep)}


def bench(models: Sequence[str | Path], data: str | Path, split: str = "test", tta: bool = True,
          batch_size: int = 16, device: str = "cpu", max_frames: int | None = None,
          out: str | Path = "reports") -> list[Path]:
    """`strasnet bench uncertainty`: :func:`measure`, then ``OUT/bench-uncertainty.{json,md}``."""
    paths = write_report(measure(models, data, split, tta, batch_size, device, max_frames=max_frames), out)
    for path in paths:
        print(f"wrote {path}")
    return paths
