"""The joint log of a generated recording: the robot's time grid, its motor units, the written rows.

The robot samples its state every ``1 / log_hz`` s of true time, on the grid ``T_j = j / log_hz``
(j an integer, T = 0 the video's first frame), and stamps the sample of true time T with
``stamp = (video_start + T + delay) * 1000`` ms on the log's clock, rounded to 1e-6 ms. The grid
is drawn on ``[-(0.5 + seconds), span + 0.5 + seconds]`` whatever the delay (``|delay| < seconds``)
and the rows of ``[-(0.5 + |delay|), span + 0.5 + |delay|]`` are written, so two delays give
the same motor values under stamps shifted by the difference.

Motor units per joint kind (:data:`MOTOR_UNITS`): translation in counts of 1 um, rotation in
radians, bending in counts of 0.2 um; the sign is -1 for every second joint (``left_r``,
``right_t``, ``right_b`` of the STRAS robot), the offset (the motor's zero) drawn per joint.
A motor reading is ``raw = (k_s - offset) / (sign * scale)``, rounded to whole counts where the
unit is a count, so the joint the log describes, ``sign * scale * raw + offset``, is k_s to
half a count.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from strasnet.robot.config import Robot

MARGIN_S = 0.5  # log beyond the video's span on each side, besides |delay|
STAMP_COLUMN, STAMP_UNIT = "stamp", "ms"
# kind -> (scale: joint units per raw unit, whether raw is a whole count)
MOTOR_UNITS = {"t": (0.001, True), "r": (180.0 / math.pi, False), "b": (0.0002, True)}


class MotorMapping(NamedTuple):
    """Per joint (robot order): raw column, scale, offset and sign; joint = sign * scale * raw + offset."""

    columns: tuple[str, ...]
    scale: np.ndarray  # (J,)
    offset: np.ndarray  # (J,)
    sign: np.ndarray  # (J,) +-1
    counts: np.ndarray  # (J,) bool: raw written as whole counts

    def to_raw(self, joints: np.ndarray) -> np.ndarray:
        raw = (joints - self.offset) / (self.sign * self.scale)
        return np.where(self.counts, np.round(raw), raw)

    def to_joints(self, raw: np.ndarray) -> np.ndarray:
        return self.sign * self.scale * raw + self.offset

    def to_yaml(self, robot: Robot) -> dict:
        """The contract's mapping file."""
        joints = {name: {"column": c, "scale": float(s), "offset": float(o), "sign": int(g)}
                  for name, c, s, o, g in zip(robot.joints.names, self.columns, self.scale, self.offset, self.sign)}
        return {"time": {"column": STAMP_COLUMN, "unit": STAMP_UNIT}, "joints": joints}


def draw_mapping(rng: np.random.Generator, robot: Robot) -> MotorMapping:
    """Motor units of :data:`MOTOR_UNITS`, a sign flip on every second joint, offsets uniform in
    +- half the joint's range (rounded to 1e-3 of its unit)."""
    kinds = robot.joints.kinds
    n = len(kinds)
    scale = np.array([MOTOR_UNITS[k][0] for k in kinds])
    counts = np.array([MOTOR_UNITS[k][1] for k in kinds])
    sign = np.where(np.arange(n) % 2 == 1, -1, 1)
    offset = np.round(rng.uniform(-0.5, 0.5, n) * np.asarray(robot.joints.span, float), 3)
    return MotorMapping(tuple(f"m{j}" for j in range(n)), scale, offset, sign, counts)


class LogGrid(NamedTuple):
    """The robot's sampling grid: ``index`` (n,) integers j of T_j = j / log_hz, and the slice of
    the written rows."""

    index: np.ndarray
    written: slice

    def times(self, log_hz: float) -> np.ndarray:
        return self.index / log_hz


def log_grid(span: float, seconds: float, delay: float, log_hz: float) -> LogGrid:
    """The grid of the module docstring for a video of true times [0, ``span``] s."""
    full = MARGIN_S + seconds
    j0, j1 = -math.ceil(full * log_hz), math.ceil((span + full) * log_hz)
    w0, w1 = -math.ceil((MARGIN_S + abs(delay)) * log_hz), math.ceil((span + MARGIN_S + abs(delay)) * log_hz)
    return LogGrid(np.arange(j0, j1 + 1), slice(w0 - j0, w1 - j0 + 1))


def stamps_ms(index: np.ndarray, log_hz: float, video_start: float, delay: float) -> np.ndarray:
    """Stamps in ms of the samples ``index`` (T = index / log_hz): (video_start + T + delay) * 1000."""
    return np.round((video_start + delay) * 1000.0 + index * (1000.0 / log_hz), 6)


def cell(value: float, count: bool) -> str:
    """A log cell: a whole count as an integer, else the shortest text that reads back exactly."""
    return str(int(value)) if count else repr(float(value))


def log_rows(stamps: np.ndarray, raw: np.ndarray, mapping: MotorMapping) -> list[list[str]]:
    """joints.csv: the header and one row per sample."""
    rows = [[STAMP_COLUMN, *mapping.columns]]
    for s, r in zip(stamps, raw):
        rows.append([repr(float(s)), *(cell(v, c) for v, c in zip(r, mapping.counts))])
    return rows


def log_at(query_s: np.ndarray, stamps: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """The joints (Q, J) the log describes at log-clock times ``query_s`` (Q,) s: linear in time
    between the samples at ``stamps`` (n,) ms of ``joints`` (n, J)."""
    t = stamps / 1000.0
    return np.stack([np.interp(query_s, t, joints[:, j]) for j in range(joints.shape[1])], axis=1)
