"""The inference commands of `strasnet`: `export` (the model file, ONNX), `check-backends` (the
accuracy check of the faster number formats, stored in the model file), `predict` (joints of a
video, folder, image or dataset) and `check-calibration` (your robot and camera against your
frames). Each is a thin wrapper; the work lives in :mod:`strasnet.inference`."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from strasnet.cli.app import HYDRA_CONTEXT, app
from strasnet.robot.config import default_robot, load_robot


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
    int8: Optional[Path] = typer.Option(
        None, "--int8", help="Also write psi as int8 ONNX (static quantisation; predict --backend onnx-int8 onnx=FILE)."
    ),
    calibration: Optional[Path] = typer.Option(
        None, "--calibration", help="Frames for --int8's activation ranges (default: the training dataset's train split)."
    ),
) -> None:
    """One self-contained model file for inference: psi, robot, camera, joints, method, provenance.

    It loads with torch.load(..., weights_only=True) and nothing else; every regressor's fit also
    writes one as <run>/model.pt. --with-decoder adds what the per-frame fit score needs."""
    from strasnet.inference.model_file import export_model, load_model
    from strasnet.inference.onnx_export import export_onnx

    if calibration is not None and int8 is None:
        raise typer.BadParameter("--calibration goes with --int8")
    typer.echo(f"wrote {export_model(ckpt, out, with_decoder=with_decoder)}")
    if onnx is not None or int8 is not None:
        psi, _, content = load_model(out)
    if onnx is not None:
        typer.echo(f"wrote {export_onnx(psi, content, onnx)}")
    if int8 is not None:
        from strasnet.inference.quantize import calibration_images, export_int8

        images = calibration_images(content, calibration)
        typer.echo(f"wrote {export_int8(psi, content, int8, images)} (int8, calibrated on {len(images)} frames)")


@app.command("check-backends")
def check_backends(
    model: Path = typer.Argument(..., help="A model file; the check is written into it (backend_check)."),
    data: Path = typer.Argument(..., help="A dataset folder with the true joints k (masks for the IoU)."),
    split: str = typer.Option("test", "--split", help="The split to check on: train, val or test."),
    backends: Optional[str] = typer.Option(
        None, "--backends", help="Comma-separated (default: float32-cl, bf16, bf16-cl, bf16-model-cl, onnx, onnx-int8)."
    ),
    int8: Optional[Path] = typer.Option(
        None, "--int8", help="The int8 ONNX to check and carry (default: the model file's, else one made here)."
    ),
    frames: Optional[int] = typer.Option(None, "--frames", min=1, help="Only the first N frames of the split."),
    batch: int = typer.Option(8, "--batch", min=1, help="Frames per psi call."),
) -> None:
    """Whether each faster number format keeps the model's accuracy: MAE per joint and IoU per
    instrument against float32's on a dataset split (strasnet.inference.acceptance.RULE).

    The result travels in MODEL, and `predict --backend auto` then takes a bf16 or int8 path only
    where it passed; the int8 ONNX that was checked is carried in MODEL too."""
    import tempfile

    from strasnet.inference.acceptance import check_backends as run_check, describe_check, writable_model, write_check

    writable_model(model)  # before minutes of work: the check is stored in it
    asked = [b.strip() for b in backends.split(",") if b.strip()] if backends is not None else None
    with tempfile.TemporaryDirectory(prefix="strasnet-check-") as tmp:
        made = Path(tmp) / "int8.onnx"
        check = run_check(model, data, split=split, backends=asked, int8=int8, frames=frames, batch=batch,
                          log=typer.echo, int8_out=made)
        for line in describe_check(check):
            typer.echo(line)
        carried = int8 if int8 is not None else (made if made.is_file() else None)
        write_check(model, check, int8=carried if "onnx-int8" in check["backends"] else None)
    typer.echo(f"wrote the check into {model}" + (" (with its int8 ONNX)" if "onnx-int8" in check["backends"] else ""))


FILTERS = {"none": "none", "one-euro": "one_euro", "kalman": "kalman"}


@app.command(context_settings=HYDRA_CONTEXT)
def predict(
    ctx: typer.Context,
    model: Path = typer.Argument(..., help="A model file (strasnet export, or <run>/model.pt of a fit)."),
    source: str = typer.Argument(
        ..., metavar="INPUT", help="An image, a folder of images, a video or a dataset folder; or a live source: "
        "a camera (/dev/videoN, camera:N), a stream URL (rtsp://, udp://, tcp://, http(s)://, srt://, ...) or - "
        "(a stream on standard input)."
    ),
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
    backend: Optional[str] = typer.Option(
        None, "--backend", help="auto (default: the fastest the model file's accuracy check allows), float32, "
        "float32-cl, bf16, bf16-cl, bf16-model-cl, onnx or onnx-int8."
    ),
    float32: bool = typer.Option(False, "--float32", help="Run psi in float32 (the same as --backend float32)."),
    batch: Optional[int] = typer.Option(
        None, "--batch", min=1, help="Frames per psi call (default 16; 1: lowest latency, a live source's default; "
        "live: up to B frames already queued)."
    ),
    fps: Optional[float] = typer.Option(None, "--fps", help="Frame rate of image folders (default 25)."),
    split: Optional[str] = typer.Option(None, "--split", help="Only this split of a dataset folder."),
    tta: Optional[bool] = typer.Option(
        None, "--tta/--no-tta", help="Photometric test-time augmentation: the std of 8 views (or of the ensemble's)."
    ),
    max_latency: Optional[float] = typer.Option(
        None, "--max-latency", help="Live: drop (and count) a frame older than S seconds when psi would take it "
        "(default: drop none; the reader then waits, and the stream backs up upstream)."
    ),
    duration: Optional[float] = typer.Option(None, "--duration", help="Live: stop after S seconds of reading."),
    frames: Optional[int] = typer.Option(
        None, "--frames", min=1, help="Live: stop after N frames read from the source."
    ),
    timeout: Optional[float] = typer.Option(
        None, "--timeout", help="Live: seconds to wait for the source to open and for its next data (default 10)."
    ),
) -> None:
    """Joints of every frame, physical units: `strasnet predict MODEL INPUT --out DIR [KEY=VALUE ...]`.

    Writes DIR/predictions.csv (raw, filtered, std, fit score per frame) and DIR/predictions.json
    (provenance, frames per second of each part, errors against k / k_s on a dataset). On a live
    source (batch 1 unless --batch) each row is written as its frame finishes, with its latency,
    until the stream ends, --duration / --frames, or Ctrl+C / SIGTERM. Options of
    conf/predict.yaml and the filter follow as KEY=VALUE, e.g. `filter.min_cutoff=0.5`."""
    from strasnet.inference.live import is_live
    from strasnet.inference.predict import run_predict
    from strasnet.hydra_app import compose_config

    live = is_live(source)
    live_options = {"max_latency_s": max_latency, "duration_s": duration, "frames": frames, "timeout_s": timeout}
    flags = dict(zip(live_options, ("--max-latency", "--duration", "--frames", "--timeout")))
    given = [flags[k] for k, v in live_options.items() if v is not None]
    if given and not live:
        raise typer.BadParameter(f"{', '.join(given)} {'go' if len(given) > 1 else 'goes'} with a live source "
                                 f"(a camera, a stream URL or -), not {source}")

    if filter_name is not None and filter_name not in FILTERS:
        raise typer.BadParameter(f"--filter must be one of {', '.join(FILTERS)}, got '{filter_name}'")
    if split is not None and split not in ("train", "val", "test"):
        raise typer.BadParameter(f"--split must be train, val or test, got '{split}'")
    if float32 and backend not in (None, "float32"):
        raise typer.BadParameter(f"--float32 and --backend {backend} contradict each other")
    if live and batch is None:
        batch = 1
    options = {"backend": "float32" if float32 else backend, "batch": batch, "fps": fps, "split": split, "tta": tta,
               **{f"live.{k}": v for k, v in live_options.items()}}
    overrides = [f"filter={FILTERS[filter_name]}"] if filter_name else []
    overrides += [f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in options.items() if v is not None]
    cfg = compose_config("predict", [*overrides, *ctx.args])
    if live:
        from strasnet.inference.predict_live import run_live_predict

        summary = run_live_predict([model, *ensemble], source, out, cfg, overlay=overlay, ks=ks)
    else:
        summary = run_predict([model, *ensemble], Path(source), out, cfg, overlay=overlay, ks=ks)
    for note in summary["notes"]:
        typer.echo(f"note: {note}")
    if live:
        lat = summary["latency_ms"]
        typer.echo(f"{summary['frames']} frames predicted, {summary['frames_dropped']} dropped "
                   f"({summary['end']}); latency median {lat['median']:.1f} ms, p99 {lat['p99']:.1f} ms; "
                   f"wrote {out / 'predictions.csv'} and {out / 'predictions.json'}")
        return
    speed = summary["speed"]
    typer.echo(f"{summary['frames']} frames, {speed['frames_per_s']} frames/s overall ({summary['backend']}); "
               f"wrote {out / 'predictions.csv'} and {out / 'predictions.json'}"
               + (f" and {summary['outputs']['overlay']}" if summary["outputs"]["overlay"] else ""))


@app.command("check-calibration")
def check_calibration(
    frames: Path = typer.Option(..., "--frames", help="Folder of frames (by name, digits as numbers: frame 0, 1, ...)."),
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
