"""The rows of ``frames.csv``: checking every cell of a row and turning it into a record.

Parsing is lenient: every :class:`Problem` met is collected instead of stopping at the first, so
that ``strasnet check-data`` lists them all in one run.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple, Sequence

import numpy as np

from strasnet.data.format.files import UnsafePathError, resolve_inside
from strasnet.data.format.schema import (
    FRAMES_FILE,
    INT_RE,
    SPLITS,
    FrameRecord,
    Problem,
    k_columns,
    ks_columns,
    mask_columns,
)


class RowFacts(NamedTuple):
    """What dataset-wide checks need of a row, known even when other cells of it are bad."""

    row: int
    split: str
    day: int | str
    has_k: bool
    has_masks: bool


class ParsedRow(NamedTuple):
    """A data row of frames.csv: its record when every cell was valid, the files it names
    (kind, relative path, absolute path) whose paths passed :func:`resolve_inside`, and its
    facts when its split and day are valid."""

    row: int
    record: FrameRecord | None
    files: list[tuple[str, str, Path]]
    facts: RowFacts | None = None


def float_cells(cells: Sequence[str], cols: Sequence[str], where: str, problems: list[Problem]):
    """Floats of ``cells``; None (with a problem per bad cell) when any is empty or not finite."""
    values, ok = [], True
    for c, col in zip(cells, cols):
        if c == "":
            problems.append(Problem(where, f"column {col} is empty"))
            ok = False
            continue
        try:
            v = float(c)
        except ValueError:
            problems.append(Problem(where, f"column {col}: '{c}' is not a number"))
            ok = False
            continue
        if not math.isfinite(v):
            problems.append(Problem(where, f"column {col}: {c} is not finite"))
            ok = False
        values.append(v)
    return np.array(values, dtype=np.float64) if ok else None


def optional_group(header: list[str], cols: list[str], what: str, problems: list[Problem]) -> bool:
    """Whether an all-or-nothing column group is in the header (a partial group is a problem)."""
    present = [c for c in cols if c in header]
    if present and len(present) != len(cols):
        missing = [c for c in cols if c not in header]
        problems.append(Problem(FRAMES_FILE, f"{what} columns incomplete: missing {missing}"))
        return False
    return bool(cols) and len(present) == len(cols)


def days_are_int(day_cells: list[str], problems: list[Problem]) -> bool:
    """Day type, decided over every row so that a dataset reads one way: all int or all str."""
    int_days = [bool(INT_RE.match(d)) for d in day_cells if d]
    if any(int_days) and not all(int_days):
        examples = sorted({d for d in day_cells if d}, key=lambda d: (not INT_RE.match(d), d))
        problems.append(
            Problem(
                FRAMES_FILE,
                f"column day mixes integers and strings (e.g. '{examples[0]}' and "
                f"'{examples[-1]}'); use one type",
            )
        )
    return bool(int_days) and all(int_days)


# How far outside the robot's joint ranges (conf/robot) a joint value may lie, in widths of the
# range (docs/dataset-format.md): measured k_s stray beyond the ranges, a unit or sign slip lands
# far away.
RANGE_MARGIN = 10.0
FLOAT32_MAX = float(np.finfo(np.float32).max)


def joint_bounds(robot) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """(lowest, highest, units) a joint value of ``robot`` may have in frames.csv."""
    lower, upper = np.asarray(robot.joints.lower, float), np.asarray(robot.joints.upper, float)
    span = upper - lower
    return lower - RANGE_MARGIN * span, upper + RANGE_MARGIN * span, tuple(robot.joints.units)


def check_bounds(values, cols, bounds, where: str, problems: list[Problem]) -> bool:
    """Whether every joint value is finite in float32 (what the networks see) and within the
    robot's ranges widened by :data:`RANGE_MARGIN`; one problem per value that is not."""
    if values is None:
        return False
    ok = True
    for j, (v, col) in enumerate(zip(values, cols)):
        if abs(v) > FLOAT32_MAX:
            msg = f"column {col}: {v:g} is not finite in float32 (|value| > {FLOAT32_MAX:.3g})"
            problems.append(Problem(where, msg))
            ok = False
        elif bounds is not None and not bounds[0][j] <= v <= bounds[1][j]:
            lo, hi, unit = bounds[0][j], bounds[1][j], bounds[2][j]
            msg = (f"column {col}: {v:g} {unit} is far outside the robot's range (allowed {lo:g} .. {hi:g} {unit}: "
                   f"the range widened by {RANGE_MARGIN:g} times its width on each side)")
            problems.append(Problem(where, msg))
            ok = False
    return ok


class RowParser:
    """Checks the cells of one row after another; knows the header and the frame ids seen.

    A column missing from the header was reported once; rows are still checked on the columns
    they have (their records are dropped), so that one run lists every problem.
    """

    def __init__(self, root, header, names, days_are_int, complete, problems, bounds=None):
        self.root, self.problems, self.days_are_int, self.bounds = root, problems, days_are_int, bounds
        self.index = {c: header.index(c) for c in header}
        self.complete = complete
        self.ks_cols = ks_columns(names[0]) if names else []
        self.k_cols = k_columns(names[0]) if names else []
        self.m_cols = mask_columns(names[1]) if names else []
        self.has_k_cols = optional_group(header, self.k_cols, "ground-truth", problems)
        self.has_m_cols = optional_group(header, self.m_cols, "mask", problems)
        self.seen_frames: dict[int, int] = {}

    def _problem(self, where: str, message: str) -> bool:
        self.problems.append(Problem(where, message))
        return False

    def parse(self, i: int, cells: list[str]) -> ParsedRow:
        where = f"{FRAMES_FILE} row {i}"
        cell = {c: cells[j].strip() for c, j in self.index.items()}
        ok = self.complete
        frame = self._frame(cell.get("frame"), i, where)
        ok &= frame is not None or "frame" not in cell
        split = cell.get("split")
        split_ok = split in SPLITS
        if split is not None and not split_ok:
            ok = self._problem(where, f"split '{split}' is not one of {list(SPLITS)}")
        day: int | str | None = cell.get("day")
        day_ok = bool(day)
        if day == "":
            ok = self._problem(where, "column day is empty")
        elif day is not None and self.days_are_int:
            day = int(day)
        files: list[tuple[str, str, Path]] = []
        if "image" in cell:
            ok &= check_path(self.root, cell["image"], "image", where, files, self.problems)
        present_ks = [c for c in self.ks_cols if c in cell]
        ks = float_cells([cell[c] for c in present_ks], present_ks, where, self.problems)
        ok &= check_bounds(ks, present_ks, self.bounds if present_ks == self.ks_cols else None, where, self.problems)
        k_ok, k = self._k(cell, where)
        m_ok, masks = self._masks(cell, where, files)
        ok &= k_ok and m_ok
        record = None
        if ok:
            record = FrameRecord(frame, cell["image"], day, split, ks, k, masks, row=i)
        facts = None
        if split_ok and day_ok:
            # A partly given k or mask set counts as given: it was reported once already.
            any_k = self.has_k_cols and any(cell[c] for c in self.k_cols)
            any_m = self.has_m_cols and any(cell[c] for c in self.m_cols)
            facts = RowFacts(i, split, day, bool(any_k), bool(any_m))
        return ParsedRow(i, record, files, facts)

    def _frame(self, value: str | None, i: int, where: str) -> int | None:
        if value is None:
            return None
        if not INT_RE.match(value) or int(value) < 0:
            return self._problem(where, f"frame '{value}' is not an integer >= 0") or None
        frame = int(value)
        if frame in self.seen_frames:
            msg = f"frame id {frame} already used in row {self.seen_frames[frame]}"
            return self._problem(where, msg) or None
        self.seen_frames[frame] = i
        return frame

    def _k(self, cell: dict[str, str], where: str) -> tuple[bool, np.ndarray | None]:
        if not self.has_k_cols:
            return True, None
        k_cells = [cell[c] for c in self.k_cols]
        if all(c == "" for c in k_cells):
            return True, None
        if any(c == "" for c in k_cells):
            empty = [c for c, v in zip(self.k_cols, k_cells) if v == ""]
            msg = f"ground truth k is partly empty ({empty}); give all or none"
            return self._problem(where, msg), None
        k = float_cells(k_cells, self.k_cols, where, self.problems)
        return check_bounds(k, self.k_cols, self.bounds, where, self.problems), k

    def _masks(self, cell, where, files) -> tuple[bool, tuple[str, ...] | None]:
        if not self.has_m_cols:
            return True, None
        m_cells = [cell[c] for c in self.m_cols]
        if not any(m_cells):
            return True, None
        if not all(m_cells):
            empty = [c for c, v in zip(self.m_cols, m_cells) if v == ""]
            return self._problem(where, f"masks are partly empty ({empty}); give all or none"), None
        ok = True
        for col, m in zip(self.m_cols, m_cells):
            ok &= check_path(self.root, m, col, where, files, self.problems)
        return ok, tuple(m_cells)


def check_path(root, rel, col, where, files, problems) -> bool:
    if rel == "":
        problems.append(Problem(where, f"column {col} is empty"))
        return False
    try:
        full = resolve_inside(root, rel)
    except UnsafePathError as e:
        problems.append(Problem(where, f"column {col}: {e}"))
        return False
    files.append((col, rel, full))
    return True
