"""The `strasnet` command line: one table of subcommands, each a thin wrapper.

`fit`, `test` and `cv` hand their arguments (typer's extra arguments) to Hydra's own
command-line parser and runner, as ``@hydra.main`` does with ``sys.argv``
(:func:`strasnet.hydra_app.hydra_command`), so every Hydra feature works (`key=value` overrides, `-m`
multirun with sweepers, launchers and the multirun callbacks, `--cfg job`, `hydra.run.dir=...`).
``sys.argv`` stays the real command line: Lightning's DDP launcher re-runs it for ranks > 0
(`strasnet fit ... hydra.run.dir=<run> hydra.output_subdir=null`).

The application and its shared options are in ``strasnet.cli.app``; `export`, `check-backends`,
`predict` and `check-calibration` in ``strasnet.cli.inference``. `fit`, `test`, `cv`, `report`,
`demo` and the inference commands import their modules (torch, Lightning, matplotlib) when they
run: at module level they would make `strasnet --help` take about 5 s instead of 0.3 s.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path
from typing import Optional

import typer

from strasnet.errors import Interrupted, UsageError, UserError, raise_on_sigterm
from strasnet.robot.config import default_robot, load_robot
from strasnet.cli.app import HYDRA_CONTEXT, app, parse_size

@app.command()
def generate(
    out: Path = typer.Argument(..., help="Folder to create (must not exist or be empty)."),
    frames: Optional[int] = typer.Option(None, "--frames", "-n", min=1, help="Number of frames (default 120)."),
    seed: int = typer.Option(0, "--seed", help="Seed: the same seed gives the same bytes."),
    size: str = typer.Option("96x128", "--size", help="Image size HxW."),
    days: Optional[int] = typer.Option(None, "--days", min=1, help="Recording days (for leave-one-day-out CV; default 1)."),
    backgrounds: Optional[Path] = typer.Option(
        None, "--backgrounds", help="Folder of background-only images (default: procedural tissue)."
    ),
    tissue: str = typer.Option("mucosa", "--tissue", help="The family of the procedural backgrounds: mucosa (STRAS-"
                               "like, the default) or serosa (pale fat and serosa with few bluish veins; a family "
                               "the default never makes, for generalisation checks)."),
    robot: Optional[Path] = typer.Option(None, "--robot", help="Robot YAML (default: conf/robot/stras.yaml)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
    preview: bool = typer.Option(True, "--preview/--no-preview", help="Write OUT/preview.png."),
    sequence: bool = typer.Option(False, "--sequence", help="Clips of smooth motion in time order, with "
                                  "time / clip columns and OUT/clips/clip_NNN.mp4 (one day per clip)."),
    clips: int = typer.Option(2, "--clips", help="--sequence: number of clips."),
    seconds: float = typer.Option(4.0, "--seconds", help="--sequence / --recording: length of each clip in s."),
    fps: float = typer.Option(25.0, "--fps", help="--sequence / --recording: frames per second."),
    noise_tau: float = typer.Option(0.0, "--noise-tau", help="--sequence / --recording: correlation time of the "
                                    "k_s noise in s (Ornstein-Uhlenbeck; 0: independent per frame / log sample)."),
    recording: bool = typer.Option(False, "--recording", help="One recording session as a robot writes it: "
                                   "video.mp4, joints.csv (motor units, own clock, delayed), mapping.yaml, "
                                   "backgrounds.mp4, masks/, recording.yaml and the truth (docs/recordings.md)."),
    log_hz: float = typer.Option(200.0, "--log-hz", help="--recording: joint log samples per second."),
    delay: float = typer.Option(0.12, "--delay", help="--recording: the offset S in s (the frame at log time t "
                                "shows the joints logged at t + S)."),
    video_start: float = typer.Option(1000.0, "--video-start", help="--recording: log-clock time of the first "
                                      "frame in s."),
    mask_every: int = typer.Option(10, "--mask-every", help="--recording: masks of every N-th frame."),
    background_frames: Optional[int] = typer.Option(None, "--background-frames", help="--recording: frames of "
                                                    "backgrounds.mp4 (default: the video's)."),
) -> None:
    """Generate a semi-synthetic dataset: sample k, render, blend onto backgrounds, add k_s noise."""
    from strasnet.data.backgrounds import DEFAULT_TISSUE, BackgroundSource
    from strasnet.data.generate import generate_dataset  # VTK and torch: only when generating
    from strasnet.data.preview import write_preview

    h, w = parse_size(size)
    rob = load_robot(robot) if robot else default_robot()
    if tissue != DEFAULT_TISSUE:
        if backgrounds is not None:
            raise UsageError(f"--tissue {tissue} draws procedural backgrounds; --backgrounds {backgrounds} brings "
                             "images of its own: give one or the other")
        backgrounds = BackgroundSource(h, w, tissue=tissue)  # an unknown family is refused here, by name
    if recording:
        _generate_recording(out, sequence, frames, days, seconds=seconds, fps=fps, log_hz=log_hz, delay=delay,
                            video_start=video_start, size=(h, w), mask_every=mask_every, noise_tau=noise_tau,
                            seed=seed, backgrounds=backgrounds, background_frames=background_frames,
                            robot=rob if robot else None, overwrite=overwrite)
        return
    if sequence:
        from strasnet.data.sequence import generate_sequence  # PyAV: only when asked for

        if frames is not None or days is not None:
            raise UsageError("--sequence makes --clips x --seconds x --fps frames, one day per clip: "
                             "drop --frames / --days")
        root = generate_sequence(out, clips=clips, seconds=seconds, fps=fps, noise_tau=noise_tau, seed=seed,
                                 size=(h, w), backgrounds=backgrounds, robot=rob, overwrite=overwrite)
        frames = clips * int(round(seconds * fps))
    else:
        frames = 120 if frames is None else frames
        root = generate_dataset(
            out, frames=frames, seed=seed, size=(h, w), days=days or 1, backgrounds=backgrounds,
            robot=rob, overwrite=overwrite,
        )
    if preview:
        write_preview(root, root / "preview.png")
    typer.echo(f"wrote {frames} frames to {root}")


def _generate_recording(out: Path, sequence: bool, frames, days, **options) -> None:
    """`generate --recording`: one session (strasnet.data.recording.synth), what was written printed."""
    import yaml

    from strasnet.data.recording.synth import TRUTH_META_FILE, generate_recording  # VTK, PyAV: when asked for

    if sequence:
        raise UsageError("--recording and --sequence: choose one")
    if frames is not None or days is not None:
        raise UsageError("--recording makes --seconds x --fps frames of one session: drop --frames / --days")
    root = generate_recording(out, **options)
    t = yaml.safe_load((root / TRUTH_META_FILE).read_text(encoding="utf-8"))
    typer.echo(f"wrote a recording to {root}: video.mp4 ({t['frames']} frames at {t['fps']:g} frames/s from "
               f"{t['video_start_s']:g} s), joints.csv ({t['log_samples']} samples at {t['log_hz']:g} Hz, "
               f"delay {t['delay_s']:g} s), {t['masked_frames']} masked frames, backgrounds.mp4 "
               f"({t['background_frames']} frames), recording.yaml, truth.csv / truth.yaml")


@app.command("check-data")
def check_data(
    root: Path = typer.Argument(..., help="Dataset folder (meta.yaml, frames.csv, ...)."),
    kind: Optional[str] = typer.Option(
        None, "--kind", help="Also check what a kind of dataset needs: semisynthetic, phantom or invivo."
    ),
) -> None:
    """Validate a dataset folder; list every problem with its file or row; exit 1 if any."""
    from strasnet.data.validate import KIND_REQUIREMENTS, check_data_report  # torch: only when checking

    if kind is not None and kind not in KIND_REQUIREMENTS:
        raise typer.BadParameter(f"--kind must be one of {', '.join(KIND_REQUIREMENTS)}, got '{kind}'")
    problems, _ = check_data_report(root, kind=kind)
    raise typer.Exit(code=1 if problems else 0)


@app.command(context_settings=HYDRA_CONTEXT)
def fit(ctx: typer.Context) -> None:
    """Train a stage: `strasnet fit stage=physical|inpaint|bottleneck|baseline KEY=VALUE ...`.

    Hydra overrides follow, e.g. `data.root=DIR trainer.max_epochs=5 experiment=smoke`;
    `-m` sweeps (`-m stage=bottleneck tolerance=0.05,0.1`), `--cfg job` prints the composed config.

    Resume: `resume=RUN_DIR` (or its checkpoints/last.ckpt) with the same arguments continues a
    stopped fit in its run folder and ends as the uninterrupted fit would; `resume=auto` does it
    when this run's folder (a fixed `hydra.run.dir=...`) holds a last.ckpt, else starts afresh.
    SIGTERM / SIGINT stop at the next step (exit 143 / 130, fit.json "status": "interrupted").
    """
    from strasnet.hydra_app import CONFIG_NAMES, fit_main, hydra_command

    hydra_command(fit_main, CONFIG_NAMES["fit"], resume_in_place(ctx.args))


def resume_in_place(args: list[str]) -> list[str]:
    """`resume=PATH` without `hydra.run.dir=`: run in PATH's run folder (the history continues)."""
    value = next((a.split("=", 1)[1] for a in args if a.startswith("resume=")), None)
    if value in (None, "", "auto", "null") or "," in value or any(a.startswith("hydra.run.dir=") for a in args):
        return list(args)
    path = Path(value).expanduser()
    folder = path if path.is_dir() else path.parent
    if folder.name == "checkpoints":
        folder = folder.parent
    if not folder.is_dir():
        raise UserError(f"resume={value}: no such run folder or checkpoint")
    return [*args, f"hydra.run.dir={folder.resolve()}"]


@app.command(context_settings=HYDRA_CONTEXT)
def test(ctx: typer.Context) -> None:
    """Evaluate on a dataset's test split: `strasnet test stage=... ckpt=PATH KEY=VALUE ...`.

    Writes results.json and results.md into the run folder.
    """
    from strasnet.hydra_app import CONFIG_NAMES, hydra_command, test_main

    hydra_command(test_main, CONFIG_NAMES["test"], ctx.args)


@app.command(context_settings=HYDRA_CONTEXT)
def cv(ctx: typer.Context) -> None:
    """Leave-one-day-out cross-validation: `strasnet cv data=invivo data.root=DIR KEY=VALUE ...`.

    A multirun of one fold per day of the dataset (`data.fold=d1,d2,...`, read from frames.csv;
    give `data.fold=...` to choose), each training inpainting, both baselines and the bottleneck
    on the other days and testing on its day; then cv.json / cv.md in the multirun folder.
    `hydra/launcher=slurm` runs the folds as cluster jobs.
    """
    from strasnet.pipeline.cv.fold import run_fold
    from strasnet.pipeline.cv.launch import cv_args
    from strasnet.hydra_app import hydra_command

    hydra_command(run_fold, "config", cv_args(ctx.args))


@app.command()
def report(
    results_dir: Path = typer.Argument(..., help="A test run (results.json), a sweep or a cv multirun folder."),
    ckpt: Optional[Path] = typer.Option(
        None, "--ckpt", help="Bottleneck checkpoint for qualitative.png (default: results.json's `ours`)."
    ),
    data: Optional[Path] = typer.Option(None, "--data", help="Dataset of the test frames (default: results.json's)."),
    frames: int = typer.Option(4, "--frames", "-n", min=1, help="Test frames in qualitative.png."),
) -> None:
    """Figures next to results: errors.png, iou.png, qualitative.png (sweep.png, cv_iou.png)."""
    from strasnet.pipeline.report import write_any_report

    for path in write_any_report(results_dir, ckpt=ckpt, data=data, frames=frames):
        typer.echo(f"wrote {path}")


@app.command()
def demo(
    out: Path = typer.Argument(Path("outputs/demo"), help="Folder for the demo's dataset and results."),
    frames: Optional[int] = typer.Option(None, "--frames", "-n", min=8, help="Frames of the demo dataset (default: experiment=demo's protocol.frames, 1600: 1200 train, 100 val, 300 test)."),
    size: Optional[str] = typer.Option(None, "--size", help="Image size HxW (default: the demo's 128x160)."),
    seed: int = typer.Option(0, "--seed"),
) -> None:
    """The main job on the embedded default: dataset, every stage, the Table II-style result."""
    from strasnet.pipeline.demo import run_demo

    run_demo(out, frames=frames, size=parse_size(size) if size else None, seed=seed)


# The inference commands register after these (the order of `strasnet --help`).
from strasnet.cli import inference  # noqa: E402, F401 (registers export, check-backends, predict, check-calibration)
from strasnet.cli import recording  # noqa: E402, F401 (registers import)
from strasnet.cli import bench  # noqa: E402, F401 (registers the `bench` sub-app)

# OSErrors that describe the user's files and disks, not the code: one line, exit 1.
USER_ERRNOS = {errno.ENOENT, errno.EEXIST, errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT,
               errno.EISDIR, errno.ENOTDIR, errno.ENOTEMPTY, errno.ENAMETOOLONG}


def _hydra_usage(e: BaseException) -> str | None:
    """The one-line message of a Hydra / OmegaConf error that is a bad override or option."""
    # Hydra: imported only when an exception reaches main()
    from hydra.errors import HydraException, InstantiationException
    from omegaconf.errors import OmegaConfBaseException

    if isinstance(e, InstantiationException):
        cause = e.__cause__
        key = next((ln.split(":", 1)[1].strip() for ln in str(e).splitlines() if ln.startswith("full_key:")), "")
        if isinstance(cause, (ValueError, UserError)):
            return f"{key}: {cause}" if key else str(cause)
        return None
    if isinstance(e, (HydraException, OmegaConfBaseException)):
        return " ".join(str(e).split())
    return None


def describe_error(e: BaseException) -> tuple[str, int] | None:
    """(one-line message, exit code) of an exception a user caused; None for a programming error."""
    if isinstance(e, (Interrupted, UserError)):
        return str(e), e.exit_code
    if isinstance(e, KeyboardInterrupt):
        return "interrupted by SIGINT", 130
    if isinstance(e, OSError) and (e.errno in USER_ERRNOS or isinstance(e, (FileExistsError, FileNotFoundError))):
        if e.errno is None or e.strerror is None:  # raised by strasnet with its own message
            return str(e), 1
        where = f"{e.filename}: " if e.filename else ""
        return f"{where}{e.strerror}", 1
    if isinstance(e, MemoryError):
        return "out of memory (choose a smaller size, batch or dataset)", 1
    usage = _hydra_usage(e) if type(e).__module__.split(".")[0] in ("hydra", "omegaconf") else None
    return (usage, 2) if usage else None


def debugging() -> bool:
    return os.environ.get("STRASNET_DEBUG", "") not in ("", "0")


def main() -> None:
    """The `strasnet` command: a user's mistake is one line on stderr and exit 1 (2: an option
    that cannot work; 143 / 130: SIGTERM / SIGINT), never a traceback unless debugging."""
    raise_on_sigterm()
    try:
        app()
    except BaseException as e:  # not SystemExit (every click command ends with one)
        found = None if isinstance(e, SystemExit) or debugging() else describe_error(e)
        if found is None:
            raise
        message, code = found
        typer.echo(f"error: {message}", err=True)
        raise SystemExit(code)
