"""Paired differences between two methods on the same test frames.

For one metric column of a test run's per_frame.csv (an absolute joint error, or an IoU), the mean
over the frames of ``method - baseline`` on each frame, with a bootstrap interval over the frames
(torchmetrics' ``BootStrapper`` around a ``MeanMetric``: the frames resampled with replacement, the
same frames for both methods). Pairing by frame takes out what both methods share on a frame (how
hard it is), so a small gap that holds on most frames stands out from the frames' own spread. What
it does not cover is the training seed: a benchmark shows that spread by its seeds, so a gap is
clear when it has one sign, beyond its interval, in every seed.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence

import torch
from torchmetrics import MeanMetric
from torchmetrics.wrappers import BootStrapper

from strasnet.evaluation.metrics import ERR_PREFIX, IOU_PREFIX
from strasnet.evaluation.tables import IOU_KEY, fmt, mae_kind_unit

RESAMPLES, LEVEL = 2000, 0.95


class PairedBootstrap:
    """Mean and bootstrap interval of per-frame differences; one BootStrapper reused for every call
    (building one copies its metric ``resamples`` times). ``seed`` fixes the resampling, so a report
    written twice from the same frames says the same."""

    def __init__(self, resamples: int = RESAMPLES, level: float = LEVEL, seed: int = 0):
        if resamples < 2 or not 0.0 < level < 1.0:
            raise ValueError(f"PairedBootstrap: resamples >= 2 and 0 < level < 1 needed, got {resamples}, {level}")
        tails = (1.0 - level) / 2.0
        self.seed = seed
        self.boot = BootStrapper(MeanMetric(), num_bootstraps=resamples, mean=False, std=False,
                                 quantile=torch.tensor([tails, 1.0 - tails]), sampling_strategy="multinomial")

    def __call__(self, diff: Sequence[float] | torch.Tensor) -> dict[str, float]:
        """``{"mean", "lo", "hi", "frames"}`` of the differences ``diff`` (one per frame)."""
        d = torch.as_tensor(diff, dtype=torch.float32).flatten()
        if d.numel() == 0:
            raise ValueError("PairedBootstrap: no frames to compare")
        self.boot.reset()
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            self.boot.update(d)
        lo, hi = (float(q) for q in self.boot.compute()["quantile"])
        return {"mean": float(d.mean()), "lo": lo, "hi": hi, "frames": int(d.numel())}


def column_of(instrument: str, key: str) -> str:
    """The per_frame.csv column of a results key: ``iou`` -> ``iou_<instrument>``, a MAE
    ``<kind>_mae_<unit>`` -> ``abs_err_<instrument>_<kind>``."""
    if key == IOU_KEY:
        return f"{IOU_PREFIX}{instrument}"
    parts = mae_kind_unit(key)
    if parts is None:
        raise KeyError(f"{key!r} is neither an IoU nor a MAE key")
    return f"{ERR_PREFIX}{instrument}_{parts[0]}"


def differences(rows: Iterable[Mapping], method: str, baseline: str, column: str) -> list[float]:
    """``method - baseline`` of ``column`` on every frame where both have a value, by frame id."""
    by_frame: dict[str, dict[int, float]] = {method: {}, baseline: {}}
    for r in rows:
        if r["method"] in by_frame and r.get(column) is not None:
            by_frame[r["method"]][r["frame"]] = float(r[column])
    a, b = by_frame[method], by_frame[baseline]
    return [a[f] - b[f] for f in sorted(a.keys() & b.keys())]


def paired_table(rows: Sequence[Mapping], method: str, baselines: Sequence[str],
                 keys: Mapping[str, Sequence[str]], boot: PairedBootstrap | None = None) -> dict:
    """``{baseline: {instrument: {key: {"mean", "lo", "hi", "frames"}}}}`` of ``method - baseline``
    for each instrument's results ``keys`` (``{"left": ["t_mae_mm", ..., "iou"], ...}``); a key
    without frames in common is left out."""
    boot = boot or PairedBootstrap()
    present = {r["method"] for r in rows}
    out: dict = {}
    for base in baselines:
        if method not in present or base not in present:
            continue
        out[base] = {}
        for inst, inst_keys in keys.items():
            cells = {}
            for key in inst_keys:
                diff = differences(rows, method, base, column_of(inst, key))
                if diff:
                    cells[key] = boot(diff)
            out[base][inst] = cells
    return out


def verdict(cell: Mapping[str, float], higher_is_better: bool) -> str:
    """``better`` / ``worse`` where the interval lies wholly on one side of 0, else ``even``."""
    if cell["hi"] < 0.0 or cell["lo"] > 0.0:
        ahead = cell["lo"] > 0.0 if higher_is_better else cell["hi"] < 0.0
        return "better" if ahead else "worse"
    return "even"


def paired_of_test(rows: Sequence[Mapping], results: Mapping, baselines: Sequence[str],
                   method: str = "ours") -> dict | None:
    """:func:`paired_table` of ``method`` against ``baselines`` on a test run's per-frame
    ``rows`` (its per_frame.csv, read by ``strasnet.report.per_frame.read_per_frame``), for every
    instrument and metric of ``results``' row of ``method``; None without that row."""
    if method not in results.get("methods", {}):
        return None
    keys = {inst: list(entry) for inst, entry in results["methods"][method].items()}
    return paired_table(rows, method, baselines, keys, PairedBootstrap())


DIGITS = 3  # a b joint's gaps are hundredths of a mm


def markdown_mark(text: str, verdict_: str) -> str:
    """Markdown: bold where ours is ahead beyond the interval, italic where behind."""
    mark = {"better": "**", "worse": "*", "even": ""}[verdict_]
    return f"{mark}{text}{mark}"


def paired_cells(per_instrument: Mapping, instruments: Sequence[str], keys: Sequence[str],
                 mark: Callable[[str, str], str] = markdown_mark) -> list[str]:
    """One baseline's row of a paired table: per instrument and key, ``mean [lo, hi]`` passed with
    its :func:`verdict` through ``mark`` (``""`` where the comparison has no such cell)."""
    cells = []
    for inst in instruments:
        for key in keys:
            c = per_instrument.get(inst, {}).get(key)
            if c is None:
                cells.append("")
                continue
            spec = f"+.{DIGITS}f"
            text = f"{fmt(c['mean'], spec)} [{fmt(c['lo'], spec)}, {fmt(c['hi'], spec)}]"
            cells.append(mark(text, verdict(c, key == IOU_KEY)))
    return cells


def verdict_counts(paired: Mapping) -> dict[str, int]:
    """How many cells of a paired table are ``better`` / ``worse`` / ``even`` (all baselines)."""
    counts = {"better": 0, "worse": 0, "even": 0}
    for per_instrument in paired.values():
        for cells in per_instrument.values():
            for key, c in cells.items():
                counts[verdict(c, key == IOU_KEY)] += 1
    return counts
