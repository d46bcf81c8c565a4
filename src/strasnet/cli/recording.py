"""`strasnet import`: a robot's recordings (videos or folders of frames, joint logs) into a
dataset, without writing code. A thin wrapper; the work lives in :mod:`strasnet.data.recording`."""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Tuple

import typer

from strasnet.cli.app import app, parse_size
from strasnet.errors import UsageError
from strasnet.robot.config import default_robot, load_robot


def _per_session(name: str, values: list, n: int, once_for_all: bool = False) -> list:
    """A per-session option: absent, one per --recording (in their order), or (``once_for_all``) once."""
    if not values:
        return [None] * n
    if len(values) == n:
        return list(values)
    if once_for_all and len(values) == 1:
        return list(values) * n
    raise UsageError(f"{name} given {len(values)} time(s) for {n} --recording(s): give it once per --recording, "
                     "in their order" + (" (or once for all)" if once_for_all else ""))


@app.command("import")
def import_command(
    out: Path = typer.Argument(..., help="The dataset folder to create (must not exist or be empty)."),
    manifest: Optional[Path] = typer.Option(None, "--manifest", help="A YAML listing the sessions (docs/own-robot.md)."),
    robot: Optional[Path] = typer.Option(None, "--robot", help="Robot YAML (default: conf/robot/stras.yaml)."),
    recording: list[Path] = typer.Option([], "--recording", help="A video or a folder of frames (repeat: one day each)."),
    joints: list[Path] = typer.Option([], "--joints", help="The joint log CSV of each --recording, in their order."),
    mapping: list[Path] = typer.Option([], "--mapping", help="Log columns -> robot joints YAML (once, or per --recording)."),
    frame_times: list[Path] = typer.Option([], "--frame-times", help="CSV frame,time (s, log clock) per --recording."),
    video_start: list[float] = typer.Option([], "--video-start", help="Log-clock time of the video's timestamp 0 (s)."),
    masks: list[Path] = typer.Option([], "--masks", help="Folder of <frame:06d>_<instrument>.png per --recording."),
    offset: Optional[float] = typer.Option(None, "--offset", help="S: the frame at time t shows the log at t + S (s)."),
    find_offset: bool = typer.Option(False, "--find-offset", help="Estimate S from the frames (no annotation needed)."),
    offset_range: Tuple[float, float] = typer.Option((-0.5, 0.5), "--offset-range", help="--find-offset: MIN MAX (s)."),
    offset_step: float = typer.Option(0.01, "--offset-step", help="--find-offset: step of the candidates (s)."),
    backgrounds: Optional[Path] = typer.Option(None, "--backgrounds", help="Clip or folder, instruments retracted."),
    max_gap: float = typer.Option(0.1, "--max-gap", help="Leave out frames between log samples further apart (s)."),
    size: Optional[str] = typer.Option(None, "--size", help="Resize images and masks to HxW (default: the video's)."),
    fps: Optional[float] = typer.Option(None, "--fps", help="Frame rate of a folder of frames."),
    val_share: float = typer.Option(0.1, "--val-share", help="Last share of each session's unannotated frames -> val."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
) -> None:
    """Recordings -> a dataset: k_s at each frame's time, splits per session, provenance in meta.yaml."""
    from strasnet.data.recording.importer import ImportOptions, import_recordings
    from strasnet.data.recording.manifest import Session, read_manifest

    n = len(recording)
    per = {"--mapping": mapping, "--frame-times": frame_times, "--video-start": video_start, "--masks": masks}
    if manifest is not None:
        given = [k for k, v in {"--recording": recording, "--joints": joints, **per}.items() if v]
        if given:
            raise UsageError(f"{given[0]} goes in the manifest's sessions, not beside --manifest")
        m = read_manifest(manifest)
        sessions, robot = list(m.sessions), robot or m.robot
        backgrounds = backgrounds or m.backgrounds
        if offset is None and not find_offset:
            offset, find_offset = m.offset, m.find_offset
    else:
        if n == 0:
            raise UsageError("--recording: give at least one (with its --joints), or --manifest")
        if len(joints) != n:
            raise UsageError(f"--joints given {len(joints)} time(s) for {n} --recording(s): one log per recording")
        maps = _per_session("--mapping", mapping, n, once_for_all=True)
        times = _per_session("--frame-times", frame_times, n)
        starts = _per_session("--video-start", video_start, n)
        folders = _per_session("--masks", masks, n)
        sessions = [Session(r, j, mapping=mp, frame_times=t, video_start=s or 0.0, masks=f)
                    for r, j, mp, t, s, f in zip(recording, joints, maps, times, starts, folders)]
    if offset is not None and find_offset:
        raise UsageError("--offset and --find-offset: give one of them")
    rob = load_robot(robot) if robot else default_robot()
    options = ImportOptions(offset=offset, find_offset=find_offset, offset_range=tuple(offset_range),
                            offset_step=offset_step, max_gap=max_gap, size=parse_size(size) if size else None,
                            fps=fps, val_share=val_share, overwrite=overwrite)
    result = import_recordings(out, sessions, rob, robot_file=robot, backgrounds=backgrounds, options=options)
    how = {"given": "given", "found": "found by --find-offset", "none": "none given: 0"}[result.offset_how]
    for k, s in enumerate(result.sessions, start=1):
        splits = ", ".join(f"{name} {c}" for name, c in s.splits.items())
        left = s.left_out
        typer.echo(f"session {k} ({s.recording}): {s.imported} of {s.frames} frames imported ({splits}); left out: "
                   f"{left['outside_log']} outside the log, {left['gap']} in gaps over --max-gap; "
                   f"offset {result.offset_s:g} s ({how})"
                   + (f"; masks of {s.masks_unused} left-out frame(s) unused" if s.masks_unused else ""))
    bare = [str(k) for k, s in enumerate(result.sessions, start=1) if not s.splits["test"]]
    if bare:
        typer.echo(f"note: session(s) {', '.join(bare)} have no annotated frame, so their day has no test frame: "
                   "check-data --kind invivo (leave-one-day-out) needs masks on every day")
    if result.offset_how == "found":
        typer.echo(f"delay search: score curve in {result.root / 'offset_search.csv'}")
    typer.echo(f"wrote {result.root}")
