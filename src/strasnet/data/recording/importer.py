"""Recording sessions -> a dataset (``strasnet import``): one day per session (day = index + 1),
``time`` (the frame's log-clock time), ``clip`` (the session index) and ``video_frame`` (its index
in the recording) columns, k_s interpolated at time + offset, masks where given, backgrounds.

Splits, per session: annotated frames (with masks) -> test; of the others in time order, the last
``val_share`` (rounded, at least one train frame left) -> val, a contiguous block, and the rest ->
train. ``meta.yaml``'s ``source`` holds the provenance: every source file with its sha256, the
mapping as read, the offset and how it was obtained, and the frames left out by reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from strasnet.data.format import BACKGROUNDS_DIR, DatasetWriter, encode_png, make_meta
from strasnet.data.recording.assets import background_images, describe, index_masks, read_masks, resize
from strasnet.data.recording.log import JointLog, read_joint_log, read_mapping
from strasnet.data.recording.manifest import Session
from strasnet.data.recording.sync import (FrameSource, Synced, check_overlap, frame_times, iter_frames,
                                          open_recording, synchronise)
from strasnet.data.recording.search import OFFSET_CURVE, search_offset
from strasnet.errors import InputError, UsageError
from strasnet.robot.config import Robot


@dataclass(frozen=True)
class ImportOptions:
    offset: float | None = None          # S; None and not find_offset: 0
    find_offset: bool = False
    offset_range: tuple[float, float] = (-0.5, 0.5)
    offset_step: float = 0.01
    max_gap: float = 0.1
    size: tuple[int, int] | None = None  # (H, W); None: the recordings' size
    fps: float | None = None             # a folder of frames
    val_share: float = 0.1
    overwrite: bool = False

    def check(self) -> None:
        if not (math.isfinite(self.max_gap) and self.max_gap > 0):
            raise UsageError(f"--max-gap {self.max_gap:g}: must be a positive number of seconds")
        if not 0 <= self.val_share < 1:
            raise UsageError(f"--val-share {self.val_share:g}: must be in [0, 1)")
        if self.fps is not None and not (math.isfinite(self.fps) and self.fps > 0):
            raise UsageError(f"--fps {self.fps:g}: must be positive")
        if self.offset is not None and (self.find_offset or not math.isfinite(self.offset)):
            raise UsageError("--offset: a finite number of seconds, and not with --find-offset")
        lo, hi = self.offset_range
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise UsageError(f"--offset-range {lo:g} {hi:g}: MIN must be below MAX")
        if not (math.isfinite(self.offset_step) and 0 < self.offset_step <= hi - lo):
            raise UsageError(f"--offset-step {self.offset_step:g}: must be positive and at most MAX - MIN")


@dataclass
class Prepared:
    """A session read and checked, before any frame is written."""

    index: int
    session: Session
    log: JointLog
    source: FrameSource
    times: np.ndarray
    masks: dict[int, list[Path]]
    synced: Synced | None = None
    splits: dict[int, str] = field(default_factory=dict)


@dataclass(frozen=True)
class SessionResult:
    recording: Path
    frames: int
    imported: int
    left_out: dict[str, int]
    splits: dict[str, int]
    masks_unused: int  # masks of frames left out


@dataclass(frozen=True)
class ImportResult:
    root: Path
    offset_s: float
    offset_how: str  # given | found | none (0)
    sessions: list[SessionResult]


def prepare(index: int, session: Session, robot: Robot, options: ImportOptions) -> Prepared:
    mapping = read_mapping(session.mapping, robot) if session.mapping is not None else None
    log = read_joint_log(session.joints, robot, mapping)
    source = open_recording(session.recording, options.fps)
    times = frame_times(source, session.frame_times, session.video_start, options.fps)
    masks = index_masks(session.masks, robot, source.count) if session.masks is not None else {}
    span = options.offset_range if options.find_offset else (options.offset or 0.0,) * 2
    check_overlap(times, log, span, session.recording)
    return Prepared(index, session, log, source, times, masks)


def assign_splits(kept: Sequence[int], annotated: set[int], val_share: float) -> dict[int, str]:
    """Split of each kept frame index (time order): annotated -> test, the last ``val_share`` of
    the others -> val (contiguous), the rest -> train (at least one when there are others)."""
    others = [i for i in kept if i not in annotated]
    n_val = min(int(math.floor(val_share * len(others) + 0.5)), max(len(others) - 1, 0))
    out = {i: "test" for i in kept if i in annotated}
    out |= {i: ("val" if j >= len(others) - n_val else "train") for j, i in enumerate(others)}
    return out


def import_recordings(out: str | Path, sessions: Sequence[Session], robot: Robot, *,
                      robot_file: Path | None = None, backgrounds: Path | None = None,
                      options: ImportOptions = ImportOptions(), name: str | None = None) -> ImportResult:
    """Write the dataset ``out`` from ``sessions``; nothing is left at ``out`` on an error."""
    options.check()
    if not sessions:
        raise UsageError("give at least one recording session (--recording VIDEO --joints LOG.csv)")
    out = Path(out)
    if backgrounds is not None and not Path(backgrounds).exists():
        raise InputError(f"{backgrounds}: no such background clip or folder (--backgrounds)")
    meta = make_meta(name or out.name, robot, options.size, source={})
    try:
        writer = DatasetWriter(out, meta, overwrite=options.overwrite)  # refuses a non-empty OUT now
    except FileExistsError:
        raise InputError(f"{out} exists and is not empty; pass --overwrite to replace it") from None
    prepared = [prepare(i, s, robot, options) for i, s in enumerate(sessions)]
    sizes = {p.source.size for p in prepared}
    if options.size is None and len(sizes) > 1:
        raise UsageError(f"the recordings have different sizes ({', '.join(f'{h}x{w}' for h, w in sorted(sizes))}): "
                         "give --size HxW")
    size = options.size or prepared[0].source.size
    with writer:
        offset, how, search = options.offset or 0.0, "given" if options.offset is not None else "none", None
        if options.find_offset:
            offset, search = search_offset(prepared, robot, options, writer.file_path(OFFSET_CURVE))
            how = "found"
        for p in prepared:
            _sync(p, robot, offset, options)
        if not any(s == "train" for p in prepared for s in p.splits.values()):
            raise InputError("no train frame: every imported frame has masks (test); leave some frames unannotated")
        results = [_write_session(writer, p, robot, size) for p in prepared]
        bg = _write_backgrounds(writer, backgrounds, size) if backgrounds is not None else None
        writer.meta["source"] = _provenance(prepared, results, robot_file, bg, options, size,
                                            {"s": float(offset), "how": how, **(search or {})})
    return ImportResult(writer.root, float(offset), how, results)


def _sync(p: Prepared, robot: Robot, offset: float, options: ImportOptions) -> None:
    check_overlap(p.times, p.log, (offset, offset), p.session.recording)
    p.synced = synchronise(p.times, p.log, offset, robot.joints.kinds, options.max_gap)
    kept = [int(i) for i in np.flatnonzero(p.synced.kept)]
    if not kept:
        lo = p.synced.left_out()
        raise InputError(f"{p.session.recording}: no frame is covered by {p.log.path} at offset {offset:g} s "
                         f"({lo['outside_log']} outside the log, {lo['gap']} in gaps over --max-gap {options.max_gap:g} s)")
    p.splits = assign_splits(kept, set(p.masks), options.val_share)


def _write_session(writer: DatasetWriter, p: Prepared, robot: Robot, size: tuple[int, int]) -> SessionResult:
    for i, rgb in iter_frames(p.source, set(p.splits)):
        masks = read_masks(p.masks[i], p.source.size, size) if i in p.masks else None
        writer.add(resize(rgb, size), p.synced.ks[i], day=p.index + 1, split=p.splits[i], masks=masks,
                   extra={"time": float(p.times[i]), "clip": p.index, "video_frame": i})
    counts = {s: sum(v == s for v in p.splits.values()) for s in ("train", "val", "test")}
    unused = sum(1 for i in p.masks if i not in p.splits)
    return SessionResult(p.session.recording, p.source.count, len(p.splits), p.synced.left_out(), counts, unused)


def _write_backgrounds(writer: DatasetWriter, path: Path, size: tuple[int, int]) -> dict[str, Any]:
    images, files = background_images(path)
    n = 0
    for n, rgb in enumerate(images, start=1):
        writer.add_file(f"{BACKGROUNDS_DIR}/{n - 1:06d}.png", encode_png(cv2.cvtColor(resize(rgb, size), cv2.COLOR_RGB2BGR)))
    return {**describe(path, files), "images": n}


def _provenance(prepared, results, robot_file, backgrounds, options, size, offset) -> dict[str, Any]:
    sessions = []
    for p, r in zip(prepared, results):
        s = p.session
        frames = list(p.source.files) if p.source.files is not None else None
        mask_files = sorted(f for fs in p.masks.values() for f in fs)
        mapping = p.log.mapping
        sessions.append({
            "day": p.index + 1, "clip": p.index,
            "recording": describe(s.recording, frames),
            "joints": describe(s.joints),
            "mapping": {**(describe(s.mapping) or {"file": None}), "as_read": mapping.as_dict()},
            "frame_times": describe(s.frame_times),
            "video_start_s": None if s.frame_times is not None else float(s.video_start),
            "masks": describe(s.masks, mask_files) if s.masks is not None else None,
            "log_span_s": [float(v) for v in p.log.span],
            "frames": r.frames, "imported": r.imported, "left_out": r.left_out,
            "masks_unused": r.masks_unused, "splits": r.splits,
        })
    total = {k: sum(r.left_out[k] for r in results) for k in results[0].left_out}
    return {
        "made_by": "strasnet import",
        "robot": describe(robot_file) if robot_file is not None else "default (conf/robot/stras.yaml)",
        "offset": offset,
        "max_gap_s": float(options.max_gap),
        "val_share": float(options.val_share),
        "size": list(size),
        "left_out": total,
        "sessions": sessions,
        "backgrounds": backgrounds,
    }


__all__ = ["ImportOptions", "ImportResult", "SessionResult", "assign_splits",
           "import_recordings", "prepare"]
