"""Check a dataset folder completely and list every problem (``strasnet check-data DIR``).

:func:`validate_dataset` reuses the lenient readers of :mod:`strasnet.data.format` (meta.yaml,
frames.csv, path safety) and adds what they leave out: every image and mask is decoded (in a
thread pool, since cv2 releases the GIL while decoding) and checked for size, channels and mask
values, and the splits and days are checked as a whole. It never stops at the first problem, so
a user fixing a converted recording sees everything in one run.
"""

from __future__ import annotations

import os
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Iterable

import numpy as np
from rich.console import Console
from rich.markup import escape

from strasnet.data.format.files import decode_png
from strasnet.data.format.meta import load_meta, parse_image_size
from strasnet.data.format.reader import load_frames
from strasnet.data.format.rows import ParsedRow, RowFacts
from strasnet.data.format.schema import FRAMES_FILE, SPLITS, FrameRecord, Problem
from strasnet.errors import UsageError

__all__ = [
    "KIND_REQUIREMENTS",
    "Problem",
    "check_data_report",
    "inspect_dataset",
    "validate_dataset",
]

# What each dataset kind (the DataModule family) needs beyond the format itself.
KIND_REQUIREMENTS: dict[str, dict[str, bool]] = {
    "semisynthetic": {"require_k": True},
    "phantom": {"require_masks": True},
    "invivo": {"require_masks": True, "cv_days": True},
}


def _check_file(
    kind: str, rel: str, full: Path, row: int, size: tuple[int, int] | None
) -> list[Problem]:
    """Problems of one image (``kind == 'image'``) or mask file."""
    where = f"{rel} ({FRAMES_FILE} row {row}, {kind})"
    try:
        data = full.read_bytes()
    except FileNotFoundError:
        return [Problem(where, "file not found")]
    except OSError as e:
        return [Problem(where, f"cannot be read ({e.strerror or e})")]
    arr = decode_png(data)
    if arr is None:
        return [Problem(where, "not a readable PNG file")]
    out = []
    if arr.dtype != np.uint8:
        out.append(Problem(where, f"must be 8-bit, got {arr.dtype}"))
    if kind == "image":
        if arr.ndim != 3 or arr.shape[2] != 3:
            ch = 1 if arr.ndim == 2 else arr.shape[2]
            out.append(Problem(where, f"image must be RGB (3 channels), got {ch}"))
    else:
        if arr.ndim != 2:
            out.append(Problem(where, f"mask must be single channel, got {arr.shape[2]} channels"))
        else:
            bad = np.unique(arr[(arr != 0) & (arr != 255)])
            if bad.size:
                shown = ", ".join(str(v) for v in bad[:5]) + (" ..." if bad.size > 5 else "")
                out.append(Problem(where, f"mask values must be 0 or 255, found {shown}"))
    if size is not None and tuple(arr.shape[:2]) != size:
        out.append(
            Problem(
                where,
                f"size {arr.shape[0]} x {arr.shape[1]} differs from image_size "
                f"{size[0]} x {size[1]}",
            )
        )
    return out


def _check_files(
    rows: list[ParsedRow], size: tuple[int, int] | None, workers: int | None
) -> list[Problem]:
    jobs = [(kind, rel, full, r.row) for r in rows for kind, rel, full in r.files]
    if not jobs:
        return []
    workers = workers or min(8, (os.cpu_count() or 1) + 2)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        results = pool.map(lambda j: _check_file(*j, size), jobs)
        return [p for probs in results for p in probs]


def _check_splits_and_days(
    records: list[RowFacts], require_k: bool, require_masks: bool, cv_days: bool
) -> list[Problem]:
    """Problems of the dataset as a whole, over every row whose split and day are valid."""
    out: list[Problem] = []
    if not any(r.split == "train" for r in records):
        out.append(Problem(FRAMES_FILE, "no frame in split 'train'"))
    if require_k:
        missing = [r for r in records if not r.has_k]
        if missing:
            out.append(
                Problem(
                    FRAMES_FILE,
                    f"{len(missing)} frame(s) lack ground truth k (needed here), "
                    f"first at row {missing[0].row}",
                )
            )
    if require_masks:
        test = [r for r in records if r.split == "test"]
        if not test:
            out.append(Problem(FRAMES_FILE, "no frame in split 'test'"))
        unmasked = [r for r in test if not r.has_masks]
        if unmasked:
            out.append(
                Problem(
                    FRAMES_FILE,
                    f"{len(unmasked)} test frame(s) lack masks (needed for IoU), "
                    f"first at row {unmasked[0].row}",
                )
            )
    if cv_days:
        days = sorted({r.day for r in records})
        if len(days) < 2:
            out.append(
                Problem(FRAMES_FILE, f"leave-one-day-out needs 2 or more days, found {days}")
            )
        for d in days:
            if not any(r.day == d and r.split == "test" and r.has_masks for r in records):
                out.append(Problem(FRAMES_FILE, f"day {d!r} has no test frame with masks"))
            if len(days) >= 2 and not any(r.day != d and r.split == "train" for r in records):
                out.append(
                    Problem(FRAMES_FILE, f"holding out day {d!r} leaves no train frame")
                )
    return out


def _inspect(root, check_images, require_k, require_masks, cv_days, workers):
    root = Path(root)
    if not root.is_dir():
        return [Problem(str(root), "is not a folder")], None, [], []
    problems: list[Problem] = []
    meta, robot = load_meta(root, problems)
    rows = load_frames(root, meta, robot, problems)
    if check_images:
        size = parse_image_size(meta.get("image_size")) if meta else None
        problems += _check_files(rows, size, workers)
    records = [r.record for r in rows if r.record is not None]
    facts = [r.facts for r in rows if r.facts is not None]
    if facts:
        problems += _check_splits_and_days(facts, require_k, require_masks, cv_days)
    elif not rows and not any(p.where.startswith(FRAMES_FILE) for p in problems):
        problems.append(Problem(FRAMES_FILE, "has a header but no frame row"))
    return problems, meta, records, facts


def inspect_dataset(
    root: str | Path,
    check_images: bool = True,
    require_k: bool = False,
    require_masks: bool = False,
    cv_days: bool = False,
    workers: int | None = None,
) -> tuple[list[Problem], dict | None, list[FrameRecord]]:
    """:func:`validate_dataset`, also returning meta.yaml and the records that parsed."""
    return _inspect(root, check_images, require_k, require_masks, cv_days, workers)[:3]


def validate_dataset(
    root: str | Path,
    check_images: bool = True,
    require_k: bool = False,
    require_masks: bool = False,
    cv_days: bool = False,
    workers: int | None = None,
) -> list[Problem]:
    """Every problem of the dataset at ``root`` (empty list: the dataset is usable).

    Always checked: meta.yaml (present, YAML, keys, format version, image size, robot config,
    joint order and units), frames.csv (present, parsable, no truncated row, required columns,
    unique integer frame ids, splits, day type, finite ks, k all-or-none and finite, masks
    all-or-none, every path inside the root), at least one train frame. ``check_images``: every
    image and mask decodes as an 8-bit PNG of ``image_size``, images RGB, masks single channel
    with values 0 / 255. ``require_k``: every frame has ground truth k. ``require_masks``: a
    test split exists and all its frames have masks. ``cv_days``: leave-one-day-out is possible
    (2+ days, every day has test frames with masks, every held-out day leaves train frames).
    """
    return inspect_dataset(root, check_images, require_k, require_masks, cv_days, workers)[0]


def _summary(meta: dict | None, records: list[FrameRecord], facts: list[RowFacts]) -> list[str]:
    lines = []
    if meta:
        robot = meta.get("robot")
        robot_name = robot.get("name", "?") if isinstance(robot, dict) else "?"
        lines.append(
            f"name: {meta.get('name')!s}   image_size: {meta.get('image_size')}   "
            f"robot: {robot_name}"
        )
    counts = Counter((r.day, r.split) for r in facts)
    days = sorted({r.day for r in facts}, key=lambda d: (isinstance(d, str), d))
    lines.append(
        f"{len(facts)} frame(s), {len(records)} without problems; "
        f"with k: {sum(r.has_k for r in facts)}; with masks: {sum(r.has_masks for r in facts)}"
    )
    for d in days:
        per = ", ".join(f"{s} {counts[(d, s)]}" for s in SPLITS)
        lines.append(f"  day {d}: {per}")
    return lines


def check_data_report(
    root: str | Path,
    kind: str | None = None,
    check_images: bool = True,
    require_k: bool = False,
    require_masks: bool = False,
    cv_days: bool = False,
    console=None,
) -> tuple[list[Problem], str]:
    """Validate ``root``, print a summary and every problem with rich; return (problems, text).

    ``kind`` (a key of :data:`KIND_REQUIREMENTS`) adds that dataset kind's requirements to the
    flags. ``text`` is the report as plain text. The CLI exits non-zero when problems is
    non-empty.
    """
    if kind is not None:
        if kind not in KIND_REQUIREMENTS:
            raise UsageError(f"kind {kind!r}: expected one of {sorted(KIND_REQUIREMENTS)}")
        req = KIND_REQUIREMENTS[kind]
        require_k = require_k or req.get("require_k", False)
        require_masks = require_masks or req.get("require_masks", False)
        cv_days = cv_days or req.get("cv_days", False)
    console = console or Console()
    problems, meta, records, facts = _inspect(
        root, check_images, require_k, require_masks, cv_days, None
    )
    lines = [f"dataset {root}"] + _summary(meta, records, facts)
    console.print(f"[bold]dataset[/bold] {escape(str(root))}")
    for line in lines[1:]:
        console.print(escape(line))
    if problems:
        head = f"{len(problems)} problem(s):"
        console.print(f"[bold red]{head}[/bold red]")
        lines.append(head)
        for p in problems:
            console.print(f"  [red]x[/red] [cyan]{escape(p.where)}[/cyan]: {escape(p.message)}")
            lines.append(f"  x {p}")
    else:
        ok = "OK: no problem found" + ("" if check_images else " (images not read)")
        console.print(f"[bold green]{ok}[/bold green]")
        lines.append(ok)
    return problems, "\n".join(lines) + "\n"


def format_problems(problems: Iterable[Problem]) -> str:
    """One problem per line."""
    return "\n".join(str(p) for p in problems)
