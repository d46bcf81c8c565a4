"""How much of the instruments each hole-mask expansion misses (`make bench-mask-leak`).

`strasnet bench mask-leak --data DATASET [--split test] [--expansions grid --expansions sampled ...]`
(:func:`bench`) writes ``reports/mask-leak.{json,md}`` (``--name``: another file name).

beta inpaints the hole grown from m_s, the mask rendered at the measured joints k_s
(:mod:`strasnet.models.backgroundizer`). Where k_s is wrong the real instrument can lie partly
outside the hole and stays in x_b: the decoder phi is then shown an instrument that psi's joints
do not explain. For every frame of the split and every expansion this measures, with beta's own
:meth:`~strasnet.models.backgroundizer.Backgroundizer.hole_mask` at beta's image size (the
dataset's, unless ``--size``):

- the **leak**: the share of the frame's true instrument pixels outside the hole (the union of the
  instruments, and per instrument over its own pixels); frames without instrument pixels have
  none and are left out of the leak statistics;
- the **area**: the share of the image inside the hole (what beta must invent).

True masks are the dataset's masks where a frame has them (resized with nearest neighbour, as
training reads them), else the analytic renderer's at the true joints k (as the regression
tasks' ``gt_masks``); frames with neither are skipped. A reference row ``m(k)`` is the hole
rendered at the true k with no expansion: its leak is the renderer's own disagreement with the
dataset's masks, the floor no expansion of k_s can go below at zero area cost.

An expansion is named as ``stage.task.expansion`` names it, optionally with options:
``sampled:n=64`` (draws), ``box:t=0.2:levels=3`` (half-width in normalised joint units, lattice
points per joint); ``t=2sigma`` is twice the k_s noise model's sigma of each joint, normalised.
Draws are seeded (``--seed``). The statistics and the Markdown are
:mod:`strasnet.bench.mask_leak_report`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader

from strasnet.bench.mask_leak_report import NAME, summarise, write_report
from strasnet.data.format.reader import read_dataset
from strasnet.data.frames import FrameDataset, collate_frames
from strasnet.errors import InputError, UsageError
from strasnet.models.backgroundizer import EXPANSION_DEFAULTS, Backgroundizer, canonical_expansion
from strasnet.render.soft import SoftRenderer
from strasnet.robot.config import Robot

DEFAULT_EXPANSIONS = ("none", "grid", "sampled", "both", "box", "box+grid")
ORACLE = "m(k)"  # the reference row: the mask at the true joints, not expanded
OPTION_KEYS = {"n": "uncertainty_samples", "t": "box_tolerance", "levels": "box_levels"}


def parse_expansion(spec: str, robot: Robot) -> dict[str, Any]:
    """``'box:t=0.2:levels=3'`` -> the Backgroundizer's expansion keyword arguments."""
    name, *options = spec.split(":")
    out: dict[str, Any] = {**EXPANSION_DEFAULTS, "expansion": canonical_expansion(name)}
    for option in options:
        key, sep, value = option.partition("=")
        if not sep or key not in OPTION_KEYS:
            raise UsageError(f"--expansions {spec}: options are {', '.join(k + '=' for k in OPTION_KEYS)}; got '{option}'")
        try:
            if key == "t" and value.endswith("sigma"):
                scale = float(value.removesuffix("sigma") or 1.0)
                out["box_tolerance"] = (scale * robot.joints.noise_sigma / robot.joints.span).tolist()
            else:
                out[OPTION_KEYS[key]] = float(value) if key == "t" else int(value)
        except ValueError:
            raise UsageError(f"--expansions {spec}: '{value}' is not a number for {key}=") from None
    return out


def true_masks(batch: dict, renderer: SoftRenderer) -> tuple[torch.Tensor, list[str]]:
    """The frames' true instrument masks (B, I, H, W) bool and their source per frame: ``masks``
    (the dataset's) or ``k`` (rendered at the true joints; zeros for a frame with neither)."""
    has_m, has_k = batch["has_masks"].bool(), batch["has_k"].bool()
    masks = batch["masks"] > 0.5  # (B, I, H, W)
    if bool((has_k & ~has_m).any()):
        masks = torch.where(has_m[:, None, None, None], masks, renderer.hard(batch["k"]))
    return masks, ["masks" if m else "k" if k else "none" for m, k in zip(has_m.tolist(), has_k.tolist())]


def leak_of(hole: torch.Tensor, truth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per frame: leaked and true instrument pixels of the union and of every instrument.

    hole (B, 1, H, W) in {0, 1}, truth (B, I, H, W) bool -> leaked, total (B, 1 + I) float64
    counts (column 0 the union of the instruments); leak = leaked / total where total > 0."""
    outside = hole[:, 0] < 0.5  # (B, H, W)
    regions = torch.cat([truth.any(1, keepdim=True), truth], 1)  # (B, 1 + I, H, W)
    leaked = (regions & outside[:, None]).flatten(2).sum(-1).double()  # (B, 1 + I)
    return leaked, regions.flatten(2).sum(-1).double()


def collect(data: str | Path, split: str = "test", expansions: Sequence[str] = DEFAULT_EXPANSIONS,
            size: Sequence[int] | None = None, seed: int = 0, batch_size: int = 32,
            max_frames: int | None = None) -> dict[str, Any]:
    """Per frame and per expansion: leaked and true pixel counts, and the hole's area."""
    data = Path(data)
    ds = read_dataset(data)
    robot = ds.robot
    size = tuple(int(v) for v in (size or ds.image_size))
    records = [r for r in ds.select(split=split) if r.has_masks or r.has_k][:max_frames]
    if not records:
        raise InputError(f"{data}: no '{split}' frame has true masks or true joints k; the leak needs one of them")
    specs = {spec: parse_expansion(spec, robot) for spec in expansions}
    betas = {spec: Backgroundizer(robot, size, None, **kw) for spec, kw in specs.items()}  # hole_mask needs no inpainter
    renderer = SoftRenderer(robot, *size)
    generator = torch.Generator().manual_seed(seed)
    loader = DataLoader(FrameDataset(ds, records, size), batch_size=batch_size, collate_fn=collate_frames)
    rows = ([ORACLE] if all(r.has_k for r in records) else []) + list(specs)
    counts: dict[str, dict[str, list]] = {r: {"leaked": [], "total": [], "area": []} for r in rows}
    seconds = dict.fromkeys(rows, 0.0)
    frames, sources = [], []
    for batch in loader:
        truth, source = true_masks(batch, renderer)  # (B, I, H, W)
        frames += batch["frame"].tolist()
        sources += source
        for row in rows:
            start = time.perf_counter()
            if row == ORACLE:
                hole = renderer.hard(batch["k"]).any(1, keepdim=True).float()  # (B, 1, H, W)
            else:
                hole = betas[row].hole_mask(batch["ks"], generator=generator)  # (B, 1, H, W)
            seconds[row] += time.perf_counter() - start
            leaked, total = leak_of(hole, truth)
            counts[row]["leaked"].append(leaked)
            counts[row]["total"].append(total)
            counts[row]["area"].append(hole.flatten(1).mean(1).double())
    per_row = {row: {k: torch.cat(v).tolist() for k, v in c.items()} for row, c in counts.items()}
    return {
        "data": str(data), "split": split, "image_size": list(size), "seed": seed, "frames": frames,
        "truth_source": sources, "instruments": list(robot.instrument_names), "renderer": "analytic (SoftRenderer.hard)",
        "expansions": specs,
        "torch_threads": torch.get_num_threads(),
        "ms_per_frame": {row: 1000.0 * s / max(1, len(frames)) for row, s in seconds.items()},
        "per_frame": per_row,
    }


def measure(data: str | Path, split: str = "test", expansions: Sequence[str] = DEFAULT_EXPANSIONS,
            size: Sequence[int] | None = None, seed: int = 0, batch_size: int = 32,
            max_frames: int | None = None, worst: int = 5) -> dict[str, Any]:
    """The report dict: :func:`collect`'s per-frame values and, per expansion, the statistics."""
    raw = collect(data, split, expansions, size, seed, batch_size, max_frames)
    return {**raw, "summary": summarise(raw, worst)}


def bench(data: str | Path, split: str = "test", expansions: Sequence[str] = DEFAULT_EXPANSIONS,
          size: Sequence[int] | None = None, seed: int = 0, batch_size: int = 32, max_frames: int | None = None,
          out: str | Path = "reports", name: str = NAME) -> list[Path]:
    """`strasnet bench mask-leak`: :func:`measure`, then ``OUT/<name>.{json,md}``."""
    paths = write_report(measure(data, split, expansions, size, seed, batch_size, max_frames), out, name)
    for path in paths:
        print(f"wrote {path}")
    return paths
