"""A joint log: a CSV with a time column and one column per joint, read into log-clock times (s)
and physical joint values in the robot's joint order, optionally through a mapping YAML::

    time: {column: stamp, unit: ms}                               # unit: s | ms | us | ns
    joints:                                                       # every robot joint, exactly once
      left_t: {column: m0, scale: 0.01, offset: -12.0, sign: 1}   # joint = sign * scale * raw + offset

Without a mapping the time column is ``time`` in seconds and the columns are the robot's joint
names in physical units (mm, deg, mm). Every problem is one :class:`InputError` naming the file,
the row (1 = the first row after the header; blank lines are skipped and not counted) and the
column.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from strasnet.data.format.rows import joint_bounds
from strasnet.errors import InputError
from strasnet.robot.config import Robot

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
JOINT_KEYS = ("column", "scale", "offset", "sign")


@dataclass(frozen=True)
class JointColumn:
    """How one robot joint is read: ``sign * scale * raw + offset`` of the log's ``column``."""

    column: str
    scale: float = 1.0
    offset: float = 0.0
    sign: int = 1

    def physical(self, raw: np.ndarray) -> np.ndarray:
        return self.sign * self.scale * raw + self.offset


@dataclass(frozen=True)
class JointMapping:
    """The log's time column and unit, and the column of every robot joint (robot order)."""

    time_column: str
    time_unit: str
    joints: dict[str, JointColumn]
    path: Path | None = None  # the mapping file; None: the identity (no --mapping)

    def as_dict(self) -> dict[str, Any]:
        """The mapping as read (what ``meta.yaml`` records)."""
        return {"time": {"column": self.time_column, "unit": self.time_unit},
                "joints": {n: {"column": j.column, "scale": j.scale, "offset": j.offset, "sign": j.sign}
                           for n, j in self.joints.items()}}


@dataclass(frozen=True)
class JointLog:
    """A read log: ``times`` (M,) strictly increasing seconds on the log's clock, ``values``
    (M, n) physical joints in the robot's order."""

    path: Path
    times: np.ndarray
    values: np.ndarray
    mapping: JointMapping

    @property
    def span(self) -> tuple[float, float]:
        return float(self.times[0]), float(self.times[-1])


def identity_mapping(robot: Robot) -> JointMapping:
    """The mapping of a log without one: column ``time`` in s, the robot's joint names as columns."""
    return JointMapping("time", "s", {n: JointColumn(n) for n in robot.joints.names})


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def read_mapping(path: str | Path, robot: Robot) -> JointMapping:
    """Read a mapping YAML for ``robot``; every robot joint must be given exactly once."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise InputError(f"{path}: cannot read the mapping ({' '.join(str(e).split())})") from None
    if not isinstance(data, dict) or set(data) - {"time", "joints"} or "joints" not in data:
        extra = sorted(set(data) - {"time", "joints"}) if isinstance(data, dict) else []
        what = f"unknown key(s) {extra}" if extra else "must be a mapping with 'joints' (and 'time')"
        raise InputError(f"{path}: {what}")
    time = data.get("time") or {"column": "time", "unit": "s"}
    if not isinstance(time, dict) or set(time) - {"column", "unit"}:
        raise InputError(f"{path}: time must be {{column: NAME, unit: s|ms|us|ns}}, got {time!r}")
    unit = str(time.get("unit", "s"))
    if unit not in TIME_UNITS:
        raise InputError(f"{path}: time.unit '{unit}' is not one of {', '.join(TIME_UNITS)}")
    joints = data["joints"]
    if not isinstance(joints, dict):
        raise InputError(f"{path}: joints must map each robot joint to {{column, scale, offset, sign}}")
    names = list(robot.joints.names)
    for name in joints:
        if name not in names:
            raise InputError(f"{path}: joints.{name}: the robot '{robot.name}' has no joint '{name}' "
                             f"(its joints: {', '.join(names)})")
    missing = [n for n in names if n not in joints]
    if missing:
        raise InputError(f"{path}: joints: missing robot joint(s) {', '.join(missing)} "
                         "(give every robot joint exactly once)")
    out = {}
    for name in names:
        entry = joints[name]
        where = f"{path}: joints.{name}"
        if isinstance(entry, str):
            entry = {"column": entry}
        if not isinstance(entry, dict) or "column" not in entry or set(entry) - set(JOINT_KEYS):
            extra = sorted(set(entry) - set(JOINT_KEYS)) if isinstance(entry, dict) else []
            raise InputError(f"{where}: " + (f"unknown key(s) {extra}" if extra else
                             "must be {column: NAME, scale: 1, offset: 0, sign: 1}"))
        sign = entry.get("sign", 1)
        if sign not in (1, -1) or isinstance(sign, bool):
            raise InputError(f"{where}.sign must be 1 or -1, got {sign!r}")
        scale = _number(entry.get("scale", 1.0), f"{where}.scale")
        if scale == 0:
            raise InputError(f"{where}.scale must not be 0")
        out[name] = JointColumn(str(entry["column"]), scale, _number(entry.get("offset", 0.0), f"{where}.offset"),
                                int(sign))
    return JointMapping(str(time.get("column", "time")), unit, out, path)


def _column(cells: list[str], col: str, path: Path) -> np.ndarray:
    """The float values of one column; an empty, non-numeric or non-finite cell names its row."""
    try:
        values = np.array(cells, dtype=np.float64)
    except ValueError:
        values = None
    if values is not None and np.all(np.isfinite(values)):
        return values
    for i, c in enumerate(cells, start=1):
        if c.strip() == "":
            raise InputError(f"{path} row {i} column {col}: empty cell")
        try:
            v = float(c)
        except ValueError:
            raise InputError(f"{path} row {i} column {col}: '{c.strip()}' is not a number") from None
        if not math.isfinite(v):
            raise InputError(f"{path} row {i} column {col}: {c.strip()} is not a finite number")
    raise AssertionError("unreachable")


def _table(path: Path) -> tuple[list[str], list[list[str]]]:
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:
            rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise InputError(f"{path}: cannot read the joint log ({' '.join(str(e).split())})") from None
    if not rows:
        raise InputError(f"{path}: the joint log is empty (no header row)")
    header = [c.strip() for c in rows[0]]
    for i, r in enumerate(rows[1:], start=1):
        if len(r) != len(header):
            raise InputError(f"{path} row {i}: has {len(r)} field(s), the header has {len(header)}")
    return header, rows[1:]


def read_joint_log(path: str | Path, robot: Robot, mapping: JointMapping | None = None) -> JointLog:
    """Read the joint log ``path`` of ``robot`` (``mapping`` None: :func:`identity_mapping`)."""
    path = Path(path)
    mapping = mapping or identity_mapping(robot)
    header, rows = _table(path)
    via = f" (named by {mapping.path})" if mapping.path else ""
    if mapping.time_column not in header:
        raise InputError(f"{path}: no time column '{mapping.time_column}'{via}; the header has "
                         f"{', '.join(header)}")
    missing = [(n, j.column) for n, j in mapping.joints.items() if j.column not in header]
    if missing:
        cols = ", ".join(c if c == n else f"{c} (joint {n})" for n, c in missing)
        hint = "" if mapping.path else " (name the columns after the robot's joints, or give --mapping)"
        raise InputError(f"{path}: missing joint column(s) {cols}{via}{hint}")
    if len(rows) < 2:
        raise InputError(f"{path}: holds {len(rows)} row(s); a joint log needs at least 2 to interpolate")
    idx = {c: header.index(c) for c in header}
    raw_t = _column([r[idx[mapping.time_column]] for r in rows], mapping.time_column, path)
    times = raw_t * TIME_UNITS[mapping.time_unit]
    step = np.diff(times)
    if np.any(step <= 0):
        i = int(np.argmax(step <= 0)) + 2
        what = "duplicates" if step[i - 2] == 0 else "goes back from"
        raise InputError(f"{path} row {i} column {mapping.time_column}: time {raw_t[i - 1]:g} {what} row {i - 1}'s "
                         f"{raw_t[i - 2]:g} (times must increase strictly)")
    values = np.stack([j.physical(_column([r[idx[j.column]] for r in rows], j.column, path))
                       for j in mapping.joints.values()], axis=1)
    _check_ranges(values, robot, mapping, path)
    return JointLog(path, times, values, mapping)


def _check_ranges(values: np.ndarray, robot: Robot, mapping: JointMapping, path: Path) -> None:
    """Refuse a joint far outside the robot's range (what check-data refuses in frames.csv): a
    wrong scale, unit or offset in the mapping, or a column of another joint."""
    lo, hi, units = joint_bounds(robot)
    bad = (values < lo) | (values > hi)
    if np.any(bad):
        i, j = (int(v) for v in np.argwhere(bad)[0])
        name = robot.joints.names[j]
        col = mapping.joints[name].column
        raise InputError(f"{path} row {i + 1} column {col}: joint {name} = {values[i, j]:g} {units[j]} is far outside "
                         f"the robot's range (allowed {lo[j]:g} .. {hi[j]:g} {units[j]}); check the mapping's "
                         "scale, offset and unit")
