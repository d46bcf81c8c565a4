"""The manifest of ``strasnet import OUT --manifest M.yaml``: the sessions of a dataset and what
they share, with every path relative to the manifest's folder::

    robot: robot.yaml              # optional (default: the STRAS robot)
    backgrounds: backgrounds.mp4   # optional: a clip or a folder of images
    sessions:
      - recording: video.mp4       # or a folder of frames
        joints: joints.csv
        mapping: mapping.yaml      # optional
        frame_times: frame_times.csv   # optional
        video_start: 0.0           # optional
        masks: masks               # optional
    offset: 0.12                   # optional; or find_offset: true

An unknown key is refused with its name (a misspelt ``mask:`` would otherwise drop the masks).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from strasnet.errors import InputError

TOP_KEYS = ("robot", "backgrounds", "sessions", "offset", "find_offset")
SESSION_KEYS = ("recording", "joints", "mapping", "frame_times", "video_start", "masks")


@dataclass(frozen=True)
class Session:
    """One recording session (one day of the dataset)."""

    recording: Path
    joints: Path
    mapping: Path | None = None
    frame_times: Path | None = None
    video_start: float = 0.0
    masks: Path | None = None


@dataclass(frozen=True)
class Manifest:
    sessions: tuple[Session, ...]
    robot: Path | None = None
    backgrounds: Path | None = None
    offset: float | None = None
    find_offset: bool = False


def _unknown(keys, known, where: str) -> None:
    extra = [k for k in keys if k not in known]
    if extra:
        raise InputError(f"{where}: unknown key '{extra[0]}' (known: {', '.join(known)})")


def _path(value: Any, where: str, base: Path) -> Path:
    if not isinstance(value, str) or not value.strip():
        raise InputError(f"{where} must be a path (relative to the manifest's folder), got {value!r}")
    return base / value


def _float(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{where} must be a number of seconds, got {value!r}")
    return float(value)


def read_manifest(path: str | Path) -> Manifest:
    """Read and check a manifest; paths come back joined to its folder."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise InputError(f"{path}: cannot read the manifest ({' '.join(str(e).split())})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: must be a mapping with 'sessions'")
    _unknown(data, TOP_KEYS, str(path))
    base = path.parent
    sessions = data.get("sessions")
    if not isinstance(sessions, list) or not sessions:
        raise InputError(f"{path}: sessions must be a non-empty list of {{recording, joints, ...}}")
    out = []
    for i, s in enumerate(sessions):
        where = f"{path}: sessions[{i}]"
        if not isinstance(s, dict):
            raise InputError(f"{where} must be a mapping {{recording, joints, ...}}")
        _unknown(s, SESSION_KEYS, where)
        for key in ("recording", "joints"):
            if key not in s:
                raise InputError(f"{where}: missing key '{key}'")
        opt = {k: _path(s[k], f"{where}.{k}", base) for k in ("mapping", "frame_times", "masks") if s.get(k) is not None}
        start = _float(s["video_start"], f"{where}.video_start") if s.get("video_start") is not None else 0.0
        out.append(Session(_path(s["recording"], f"{where}.recording", base),
                           _path(s["joints"], f"{where}.joints", base), video_start=start, **opt))
    find = data.get("find_offset", False)
    if not isinstance(find, bool):
        raise InputError(f"{path}: find_offset must be true or false, got {find!r}")
    offset = _float(data["offset"], f"{path}: offset") if data.get("offset") is not None else None
    if find and offset is not None:
        raise InputError(f"{path}: give offset or find_offset: true, not both")
    return Manifest(
        tuple(out),
        robot=_path(data["robot"], f"{path}: robot", base) if data.get("robot") is not None else None,
        backgrounds=_path(data["backgrounds"], f"{path}: backgrounds", base) if data.get("backgrounds") is not None else None,
        offset=offset, find_offset=find,
    )
