"""The `strasnet` command line: one table of subcommands, each a thin wrapper.

`fit`, `test` and `cv` hand their arguments (typer's extra arguments) to Hydra's own
command-line parser and runner, as ``@hydra.main`` does with ``sys.argv``
(:func:`strasnet.train.hydra_command`), so every Hydra feature works (`key=value` overrides, `-m`
multirun with sweepers, launchers and the multirun callbacks, `--cfg job`, `hydra.run.dir=...`).
``sys.argv`` stays the real command line: Lightning's DDP launcher re-runs it for ranks > 0
(`strasnet fit ... hydra.run.dir=<run> hydra.output_subdir=null`).

`fit`, `test`, `cv`, `report` and `demo` import their modules (torch, Lightning, matplotlib) when
they run: at module level they would make `strasnet --help` take about 5 s instead of 0.3 s.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from strasnet.data.backgrounds import BackgroundError
from strasnet.data.format import DatasetError
from strasnet.data.generate import generate_dataset
from strasnet.data.preview import write_preview
from strasnet.data.validate import KIND_REQUIREMENTS, check_data_report
from strasnet.robot.config import RobotConfigError, default_robot, load_robot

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
    frames: int = typer.Option(120, "--frames", "-n", min=1, help="Number of frames."),
    seed: int = typer.Option(0, "--seed", help="Seed: the same seed gives the same bytes."),
    size: str = typer.Option("96x128", "--size", help="Image size HxW."),
    days: int = typer.Option(1, "--days", min=1, help="Recording days (for leave-one-day-out CV)."),
    backgrounds: Optional[Path] = typer.Option(
        None, "--backgrounds", help="Folder of background-only images (default: procedural tissue)."
    ),
    robot: Optional[Path] = typer.Option(None, "--robot", help="Robot YAML (default: conf/robot/stras.yaml)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
    preview: bool = typer.Option(True, "--preview/--no-preview", help="Write OUT/preview.png."),
) -> None:
    """Generate a semi-synthetic dataset: sample k, render, blend onto backgrounds, add k_s noise."""
    h, w = _parse_size(size)
    rob = load_robot(robot) if robot else default_robot()
    root = generate_dataset(
        out, frames=frames, seed=seed, size=(h, w), days=days, backgrounds=backgrounds,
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
    """
    from strasnet.train import CONFIG_NAMES, fit_main, hydra_command

    hydra_command(fit_main, CONFIG_NAMES["fit"], ctx.args)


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
) -> None:
    """One self-contained model file for inference: psi, robot, camera, joints, method, provenance.

    It loads with torch.load(..., weights_only=True) and nothing else; every regressor's fit also
    writes one as <run>/model.pt."""
    from strasnet.inference.model_file import export_model, load_model
    from strasnet.inference.onnx_export import export_onnx

    typer.echo(f"wrote {export_model(ckpt, out)}")
    if onnx is not None:
        psi, _, content = load_model(out)
        typer.echo(f"wrote {export_onnx(psi, content, onnx)}")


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


def _user_errors() -> tuple[type[BaseException], ...]:
    """Errors that describe bad input (a file, row or option); shown without a traceback."""
    # torch and Lightning: imported only when an exception reaches main()
    from strasnet.models.pretrained import PretrainedWeightsNotFound
    from strasnet.inference.onnx_export import OnnxUnavailable
    from strasnet.tasks.checkpoint import CheckpointError
    from strasnet.train import InProcessDevicesError

    return (RobotConfigError, DatasetError, BackgroundError, PretrainedWeightsNotFound, InProcessDevicesError,
            CheckpointError, OnnxUnavailable, FileExistsError, FileNotFoundError)


def main() -> None:
    try:
        app()
    except Exception as e:  # not SystemExit (every click command ends with one): `--help` imports no torch
        if not isinstance(e, _user_errors()):
            raise
        typer.echo(f"error: {e}", err=True)
        raise SystemExit(1)


if __name__ == "__main__":  # pragma: no cover
    main()
