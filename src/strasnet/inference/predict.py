"""`strasnet predict MODEL INPUT --out DIR`: joints of every frame of a video, folder, image or dataset.

The loop is a pipeline of threads (:mod:`strasnet.inference.predict_pipeline`), each stage taking
the previous one's output from a bounded queue, in input order::

    decode (batches of ``batch`` frames; 1 for the lowest latency)
      -> preprocess (resize to the model's size, [0, 1] tensors) + psi (:class:`Predictor`:
         ensemble / augmentation) + fit score, a batch at a time
      -> temporal filter and the CSV rows, frame by frame in order (reset at a new clip or a
         gap), in the calling thread
      -> drawing (the overlay at the frame's own size) -> encoding (mp4 or PNGs)

so decoding, drawing and encoding run while psi works on the next batch. torch (and ONNX
Runtime) use ``threads`` intra-op threads (null: torch's own count, one per core; the other
stages' threads share those cores, which measured faster than a core kept for them:
docs/studies/predict-loop-overlap.md). Each part is timed in its own thread; predictions.json
gives every part's busy seconds and frames per second, and the end-to-end rate over the wall
time. Frames of another size than the model's are resized to it (cv2.INTER_AREA),
and the overlay is drawn with the model's camera scaled to the frame (``Camera.resized``): the
output says so. The first error in any stage (or Ctrl-C) stops them all and is raised here; the
outputs (predictions.csv, predictions.json, the overlay) are written whole or not at all.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from strasnet.data.frames import image_batch
from strasnet.data.ks_table import read_ks_table
from strasnet.errors import UserError
from strasnet.inference.filters import make_filter
from strasnet.inference.fit_score import fit_backend
from strasnet.inference.overlay_output import OverlayOutput
from strasnet.inference.predict_output import PredictionLog
from strasnet.inference.predict_pipeline import Clock as PartClock
from strasnet.inference.predict_pipeline import Pipeline
from strasnet.inference.predictor import Predictor
from strasnet.inference.sources import DEFAULT_FPS, Frame, FrameSource, open_source

PARTS = ("decode", "preprocess", "psi", "fit_score", "filter", "drawing", "encoding")
QUEUE_BATCHES = 2  # decoded batches waiting for psi, and psi's results waiting for the filter
QUEUE_FRAMES = 32  # frames waiting to be drawn, and drawn frames waiting to be encoded
CONCURRENT = ("the parts run concurrently, in threads of their own (decode | preprocess + psi + fit_score | filter "
              "| drawing | encoding): each part's seconds are its busy time in its thread, so they add up to more "
              "than wall_s, and the end-to-end frames_per_s (frames / wall_s) is bounded by the slowest stage "
              "and by the cores they share")


class Clock(PartClock):
    """Seconds spent in each part of the loop, and predictions.json's ``speed`` of them."""

    def report(self, frames: int, wall_s: float, concurrent: bool = False) -> dict[str, Any]:
        parts = {p: {"seconds": round(self.seconds[p], 4),
                     "frames_per_s": round(frames / self.seconds[p], 2) if self.seconds[p] > 0 else None}
                 for p in PARTS if p in self.seconds}
        out = {"parts": parts, "wall_s": round(wall_s, 6), "frames_per_s": round(frames / wall_s, 3) if wall_s else None}
        return {**out, "concurrent": CONCURRENT} if concurrent else out


def _batches(source: FrameSource, size: int, clock: Clock) -> Iterator[list[Frame]]:
    it = iter(source)
    while True:
        batch: list[Frame] = []
        with clock.part("decode"):
            for frame in it:
                batch.append(frame)
                if len(batch) == size:
                    break
        if not batch:
            return
        yield batch


def model_fields(predictor: Predictor) -> dict[str, Any]:
    """predictions.json's head: the model files, what the first one is, its provenance."""
    return {"models": predictor.models,
            "model": {k: predictor.content.get(k) for k in ("method", "tolerance", "image_size", "joints")},
            "provenance": predictor.content.get("provenance", {})}


def run_fields(predictor: Predictor, cfg: DictConfig, filt_cfg: Any) -> dict[str, Any]:
    """predictions.json's description of how psi ran: backend, batch, std, fit score, filter."""
    return {"backend": predictor.backend, "batch": int(cfg.batch), "uncertainty": predictor.uncertainty(),
            "fit_score": ("L_r(x_hat, x) / L_r(x_b, x) under the predicted joints (beta fed them too): lower is "
                          "a better fit") if predictor.scorer else None,
            "fit_score_backend": predictor.scorer.backend if predictor.scorer else None,
            "fit_score_probe": predictor.scorer.probe if predictor.scorer else None,
            "filter": filt_cfg}


def infer_batch(predictor: Predictor, clock: Clock, rgbs: list) -> tuple:
    """psi on a batch of RGB frames, timed by ``clock``'s parts: the joints (B, n) in physical units,
    their std (or None) and the fit score (or None: a model file without the decoder part)."""
    with clock.part("preprocess"):
        x = image_batch(rgbs, predictor.image_size)
    with clock.part("psi"):
        k, std, k_norm = predictor.joints(x)
    fit = None
    if predictor.scorer is not None:
        with clock.part("fit_score"):
            fit = predictor.fit(x, k_norm)
    return k, std, fit


def size_note(frame_size: tuple[int, int], model_size: tuple[int, int]) -> str | None:
    if tuple(frame_size) == tuple(model_size):
        return None
    (fh, fw), (mh, mw) = frame_size, model_size
    aspect = "" if abs(fh / fw - mh / mw) < 1e-3 else " (another aspect ratio: the camera is scaled per axis)"
    return (f"frames are {fh} x {fw}, the model's {mh} x {mw}: frames resized to {mh} x {mw} for psi, the "
            f"camera scaled to {fh} x {fw} for the overlay{aspect}")


def _check_robot(source: FrameSource, predictor: Predictor) -> None:
    if source.robot is not None and tuple(source.robot.joints.names) != tuple(predictor.robot.joints.names):
        raise UserError(f"{source.path}: the dataset's joints {list(source.robot.joints.names)} are not the "
                        f"model's {list(predictor.robot.joints.names)}")


def _progress() -> Progress:
    return Progress(TextColumn("[bold]predict"), BarColumn(), MofNCompleteColumn(),
                    TextColumn("{task.fields[fps]:.1f} frames/s"), TimeRemainingColumn(), transient=False)


def _timed(clock: Clock, part: str, fn, *args):
    with clock.part(part):
        return fn(*args)


def _loop(source: FrameSource, predictor: Predictor, cfg: DictConfig, filt, log: PredictionLog,
          drawer: OverlayOutput | None, table, clock: Clock, advance) -> tuple[int, int] | None:
    """The pipeline of the module's docstring over every frame of ``source``; ``advance(n)`` is
    told of every n frames finished (written to the overlay when there is one). Returns the first
    frame's size (None: no frame)."""
    raw, frame_size, last_clip = cfg.overlay.draw == "raw", None, None

    def infer(batch: list[Frame]):
        return (batch, *infer_batch(predictor, clock, [f.rgb for f in batch]))

    def encode(img) -> None:
        _timed(clock, "encoding", drawer.write, img)
        advance(1)

    with Pipeline() as pipe:
        decoded, inferred = pipe.queue(QUEUE_BATCHES), pipe.queue(QUEUE_BATCHES)
        pipe.source("decode", _batches(source, int(cfg.batch), clock), decoded)
        pipe.stage("psi", infer, decoded, inferred)
        if drawer is not None:
            to_draw, drawn = pipe.queue(QUEUE_FRAMES), pipe.queue(QUEUE_FRAMES)
            pipe.stage("drawing", lambda item: _timed(clock, "drawing", drawer.draw, *item), to_draw, drawn)
            pipe.stage("encoding", encode, drawn)
        for batch, k, std, fit in pipe.items(inferred):
            if frame_size is None:
                frame_size = tuple(batch[0].rgb.shape[:2])
            for i, frame in enumerate(batch):
                frame_ks = frame.ks if frame.ks is not None else (table.lookup(frame.index, frame.name) if table else None)
                with clock.part("filter"):
                    if frame.clip != last_clip:
                        filt.reset()
                    last_clip = frame.clip
                    smooth = filt.update(frame.time_s, k[i], None if std is None else std[i])
                log.add(frame, k[i], smooth, None if std is None else std[i], None if fit is None else float(fit[i]),
                        frame_ks)
                if drawer is not None:
                    pipe.put(to_draw, (frame.rgb, k[i] if raw else smooth, frame_ks))
            if drawer is None:
                advance(len(batch))
        if drawer is not None:
            pipe.end(to_draw)
    return frame_size


def run_predict(models: list[str | Path], input_path: str | Path, out: str | Path, cfg: DictConfig,
                overlay: str | Path | None = None, ks: str | Path | None = None,
                quiet: bool = False) -> dict[str, Any]:
    """Predict every frame of ``input_path``; writes ``out``/predictions.csv and predictions.json
    (and the overlay) and returns the JSON's content."""
    out = Path(out)
    if cfg.batch < 1:
        raise UserError(f"batch must be >= 1, got {cfg.batch}")
    if cfg.overlay.draw not in ("raw", "filtered"):
        raise UserError(f"overlay.draw must be raw or filtered, got {cfg.overlay.draw!r}")
    threads = cfg.get("threads")
    if threads is not None and int(threads) < 1:
        raise UserError(f"threads must be >= 1 or null, got {threads}")
    source = open_source(input_path, fps=cfg.fps, split=cfg.split)
    torch_threads = torch.get_num_threads()
    try:
        torch.set_num_threads(int(threads) if threads is not None else torch_threads)
        return _predict(models, source, out, cfg, overlay, ks, quiet)
    finally:
        torch.set_num_threads(torch_threads)


def _predict(models, source: FrameSource, out: Path, cfg: DictConfig, overlay, ks, quiet: bool) -> dict[str, Any]:
    predictor = Predictor(list(models), backend=cfg.backend, tta=cfg.tta, fit_score=cfg.fit_score, onnx=cfg.onnx,
                          batch=int(cfg.batch), fit_backend=fit_backend(cfg.get("fit_backend", "auto"), cfg.backend))
    _check_robot(source, predictor)
    robot, names = predictor.robot, list(predictor.robot.joints.names)
    table = read_ks_table(ks, robot) if ks is not None else None
    filt_cfg = OmegaConf.to_container(cfg.filter, resolve=True)
    notes = []
    if source.kind == "dataset" and source.fps is not None and filt_cfg["name"] != "none":
        notes.append(f"{source.path} has no time column: its frames are not a sequence, so no temporal filter "
                     f"(the filtered columns repeat the raw ones)")
        filt_cfg = {"name": "none"}
    filt = make_filter(filt_cfg["name"], filt_cfg, len(names), kinds=robot.joints.kinds)
    log = PredictionLog(robot, has_std=predictor.has_std)
    drawer = OverlayOutput(overlay, robot, cfg.overlay, fps=source.fps or DEFAULT_FPS) if overlay else None
    clock = Clock()
    start, done = time.perf_counter(), [0]
    progress = _progress()
    task = progress.add_task("predict", total=source.count, fps=0.0)

    def advance(n: int) -> None:
        done[0] += n
        progress.update(task, advance=n, fps=done[0] / max(time.perf_counter() - start, 1e-9))

    try:
        with progress if not quiet else nullcontext():
            frame_size = _loop(source, predictor, cfg, filt, log, drawer, table, clock, advance)
        if log.count == 0:
            raise UserError(f"{source.path}: no frames could be read")
        notes += [n for n in [size_note(frame_size, predictor.image_size)] if n]
        written = drawer.close() if drawer is not None else None
    except BaseException:
        if drawer is not None:
            drawer.abort()
        raise
    wall = time.perf_counter() - start
    summary = {
        **model_fields(predictor),
        "input": {**source.describe(), "frame_size": list(frame_size)},
        "frames": log.count,
        "notes": notes,
        **run_fields(predictor, cfg, filt_cfg),
        "filter_metrics": log.filter_metrics(),
        "speed": {**clock.report(log.count, wall, concurrent=True), "threads": {"torch": torch.get_num_threads()}},
        "errors": log.errors(),
        "outputs": {"csv": str(out / "predictions.csv"), "json": str(out / "predictions.json"),
                    "overlay": str(written) if written else None},
    }
    log.write(out, summary)
    return summary
