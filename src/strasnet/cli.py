"""The `strasnet` command line: one table of subcommands, each a thin wrapper.

`fit`, `test` and `cv` hand their arguments (typer's extra arguments) to Hydra's own
command-line parser and runner, as ``@hydra.main`` does with ``sys.argv``
(:func:`strasnet.train.hydra_command`), so every Hydra feature works (`key=value` overrides, `-m`
multirun with sweepers, launchers and the multirun callbacks, `--cfg job`, `hydra.run.dir=...`).
``sys.argv`` stays the real command line: Lightning's DDP launcher re-runs it for ranks > 0
(`strasnet fit ... hydra.run.dir=<run> hydra.output_subdir=null`).

`fit`, `test`, `cv`, `report`, `demo` and `check-calibration` import their modules (torch,
Lightning, matplotlib) when they run: at module level they would make `strasnet --help` take about 5 s instead of 0.3 s.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path
from typing import Optional

import typer

from strasnet.data.generate import generate_dataset
from strasnet.data.preview import write_preview
from strasnet.data.validate import KIND_REQUIREMENTS, check_data_report
from strasnet.errors import Interrupted, UsageError, UserError, raise_on_sigterm
from strasnet.robot.config import default_robot, load_robot

app = typer.Typer(
    name="strasnet",
    help="Self-supervised 3-D pose regression of flexible surgical instruments "
    "(the kinematic bottleneck of Sestini et al., RA-L 2021).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# Hydra parses these itself: typer must pass unknown options and extra arguments through.
HYDRA_CONTEXT = {"allow_extra_args": True, "ignore_unknown_options": True}


def _parse_size(size: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in size.lower().split("x"))
    except ValueError:
        raise typer.BadParameter(f"--size must look like HxW (e.g. 96x128), got '{size}'")
    if h <= 0 or w <= 0:
        raise typer.BadParameter(f"--size must be positive, got '{size}'")
    return h, w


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
    robot: Optional[Path] = typer.Option(None, "--robot", help="Robot YAML (default: conf/robot/stras.yaml)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
    preview: bool = typer.Option(True, "--preview/--no-preview", help="Write OUT/preview.png."),
    sequence: bool = typer.Option(False, "--sequence", help="Clips of smooth motion in time order, with "
                                  "time / clip columns and OUT/clips/clip_NNN.mp4 (one day per clip)."),
    clips: int = typer.Option(2, "--clips", help="--sequence: number of clips."),
    seconds: float = typer.Option(4.0, "--seconds", help="--sequence: length of each clip in s."),
    fps: float = typer.Option(25.0, "--fps", help="--sequence: frames per second."),
    noise_tau: float = typer.Option(0.0, "--noise-tau", help="--sequence: correlation time of the k_s noise "
                                    "in s (Ornstein-Uhlenbeck; 0: independent per frame)."),
) -> None:
    """Generate a semi-synthetic dataset: sample k, render, blend onto backgrounds, add k_s noise."""
    h, w = _parse_size(size)
    rob = load_robot(robot) if robot else default_robot()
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


@app.command("check-data")
def check_data(
    root: Path = typer.Argument(..., help="Dataset folder (meta.yaml, frames.csv, ...)."),
    kind: Optional[str] = typer.Option(
        None, "--kind", help="Also check what a kind of dataset needs: semisynthetic, phantom or invivo."
    ),
) -> None:
    """Validate a dataset folder; list every problem with its file or row; exit 1 if any."""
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
    from strasnet.train import CONFIG_NAMES, fit_main, hydra_command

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
    from strasnet.train import CONFIG_NAMES, hydra_command, test_main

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
    from strasnet.train import hydra_command

    hydra_command(run_fold, "config", cv_args(ctx.args))


@app.command()
def export(
    ckpt: Path = typer.Argument(..., help="A regressor's checkpoint (BaselineTask or BottleneckTask)."),
    out: Path = typer.Argument(..., help="The model file to write (e.g. model.pt)."),
    onnx: Optional[Path] = typer.Option(
        None, "--onnx", help="Also write psi as ONNX (dynamic batch; needs pip install -e '.[onnx]')."
    ),
    with_decoder: bool = typer.Option(
        False, "--with-decoder", help="Also carry rho, beta, phi and L_r's network (bottleneck only), for the fit score."
    ),
) -> None:
    """One self-contained model file for inference: psi, robot, camera, joints, method, provenance.

    It loads with torch.load(..., weights_only=True) and nothing else; every regressor's fit also
    writes one as <run>/model.pt. --with-decoder adds what the per-frame fit score needs."""
    from strasnet.inference.model_file import export_model, load_model
    from strasnet.inference.onnx_export import export_onnx

    typer.echo(f"wrote {export_model(ckpt, out, with_decoder=with_decoder)}")
    if onnx is not None:
        psi, _, content = load_model(out)
        typer.echo(f"wrote {export_onnx(psi, content, onnx)}")


FILTERS = {"none": "none", "one-euro": "one_euro", "kalman": "kalman"}


@app.command(context_settings=HYDRA_CONTEXT)
def predict(
    ctx: typer.Context,
    model: Path = typer.Argument(..., help="A model file (strasnet export, or <run>/model.pt of a fit)."),
    source: Path = typer.Argument(..., metavar="INPUT", help="An image, a folder of images, a video or a dataset folder."),
    out: Path = typer.Option(..., "--out", help="Folder for predictions.csv and predictions.json."),
    overlay: Optional[Path] = typer.Option(
        None, "--overlay", help="Also draw the predictions over every frame: a video (.mp4) or a folder of PNGs."
    ),
    ks: Optional[Path] = typer.Option(
        None, "--ks", help="Measured joints (CSV: frame or image, ks_<joint>...) drawn and logged beside the predictions."
    ),
    ensemble: list[Path] = typer.Option(
        [], "--ensemble", help="More model files of the same robot and size (repeat): the std is their spread."
    ),
    filter_name: Optional[str] = typer.Option(None, "--filter", help="Temporal filter: none, one-euro (default), kalman."),
    backend: Optional[str] = typer.Option(None, "--backend", help="auto (default), float32, bf16, bf16-cl or onnx."),
    float32: bool = typer.Option(False, "--float32", help="Run psi in float32 (the same as --backend float32)."),
    batch: Optional[int] = typer.Option(None, "--batch", min=1, help="Frames per psi call (default 16; 1: lowest latency)."),
    fps: Optional[float] = typer.Option(None, "--fps", help="Frame rate of image folders (default 25)."),
    split: Optional[str] = typer.Option(None, "--split", help="Only this split of a dataset folder."),
    tta: Optional[bool] = typer.Option(
        None, "--tta/--no-tta", help="Photometric test-time augmentation: the std of 8 views (or of the ensemble's)."
    ),
) -> None:
    """Joints of every frame, physical units: `strasnet predict MODEL INPUT --out DIR [KEY=VALUE ...]`.

    Writes DIR/predictions.csv (raw, filtered, std, fit score per frame) and DIR/predictions.json
    (provenance, frames per second of each part, errors against k / k_s on a dataset). Options of
    conf/predict.yaml and the filter follow as KEY=VALUE, e.g. `filter.min_cutoff=0.5`."""
    from strasnet.inference.predict import run_predict
    from strasnet.train import compose_config

    if filter_name is not None and filter_name not in FILTERS:
        raise typer.BadParameter(f"--filter must be one of {', '.join(FILTERS)}, got '{filter_name}'")
    if split is not None and split not in ("train", "val", "test"):
        raise typer.BadParameter(f"--split must be train, val or test, got '{split}'")
    if float32 and backend not in (None, "float32"):
        raise typer.BadParameter(f"--float32 and --backend {backend} contradict each other")
    options = {"backend": "float32" if float32 else backend, "batch": batch, "fps": fps, "split": split, "tta": tta}
    overrides = [f"filter={FILTERS[filter_name]}"] if filter_name else []
    overrides += [f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in options.items() if v is not None]
    cfg = compose_config("predict", [*overrides, *ctx.args])
    summary = run_predict([model, *ensemble], source, out, cfg, overlay=overlay, ks=ks)
    for note in summary["notes"]:
        typer.echo(f"note: {note}")
    speed = summary["speed"]
    typer.echo(f"{summary['frames']} frames, {speed['frames_per_s']} frames/s overall ({summary['backend']}); "
               f"wrote {out / 'predictions.csv'} and {out / 'predictions.json'}"
               + (f" and {summary['outputs']['overlay']}" if summary["outputs"]["overlay"] else ""))


@app.command("check-calibration")
def check_calibration(
    frames: Path = typer.Option(..., "--frames", help="Folder of frames (sorted file names: frame 0, 1, ...)."),
    ks: Path = typer.Option(..., "--ks", help="CSV of recorded joints: frame or image, ks_<joint> (a frames.csv too)."),
    robot: Optional[Path] = typer.Option(None, "--robot", help="Robot YAML to check (default: conf/robot/stras.yaml)."),
    masks: Optional[Path] = typer.Option(None, "--masks", help="Masks: <stem>_<instrument>.png or <stem>.png."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write overlays/<stem>.png and calibration.json here."),
    columns: str = typer.Option("ks", "--columns", help="Joint columns: ks (measured) or k (exact, a dataset's truth)."),
    distortion: bool = typer.Option(False, "--distortion/--no-distortion", help="Project through the lens model."),
    max_offset: Optional[float] = typer.Option(None, "--max-offset", help="Warn above this mean edge offset [px]."),
    limit: Optional[int] = typer.Option(None, "--limit", min=1, help="Only the first N frames."),
) -> None:
    """Project the instruments from recorded joints onto your frames: outside fraction, edge offset
    against masks, overlays. Exit 0 when the numbers agree, 3 with a warning when they say the
    camera, an exit or a joint sign is wrong (docs/own-robot.md)."""
    from strasnet.data.ks_table import read_ks_table
    from strasnet.inference.calibration import check_calibration as run_check
    from strasnet.inference.calibration_report import describe

    if columns not in ("ks", "k"):
        raise typer.BadParameter(f"--columns must be ks or k, got '{columns}'")
    rob = load_robot(robot) if robot else default_robot()
    table = read_ks_table(ks, rob, prefix=f"{columns}_")
    report = run_check(rob, frames, table, masks_dir=masks, out_dir=out, distortion=distortion,
                       max_offset_px=max_offset, limit=limit, noisy=columns == "ks")
    for line in describe(report, frames, table, out):
        typer.echo(line)
    raise typer.Exit(code=3 if report.warnings else 0)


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
    frames: Optional[int] = typer.Option(None, "--frames", "-n", min=8, help="Frames of the demo dataset (default: experiment=demo's protocol.frames, 600)."),
    size: Optional[str] = typer.Option(None, "--size", help="Image size HxW (default: the demo's 64x80)."),
    seed: int = typer.Option(0, "--seed"),
) -> None:
    """The main job on the embedded default: dataset, every stage, the Table II-style result."""
    from strasnet.pipeline.demo import run_demo

    run_demo(out, frames=frames, size=_parse_size(size) if size else None, seed=seed)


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


@app.callback()
def _options(
    debug: bool = typer.Option(False, "--debug", help="Show the traceback of every error (or STRASNET_DEBUG=1)."),
) -> None:
    if debug:
        os.environ["STRASNET_DEBUG"] = "1"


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


if __name__ == "__main__":  # pragma: no cover
    main()
