"""`strasnet predict MODEL SOURCE --out DIR` on a live source: each frame predicted as it arrives.

The loop, in the main thread, while :class:`~strasnet.inference.live.LiveSource`'s reader thread
decodes into its queue::

    take (the next frame, and up to ``batch`` - 1 more already queued; any older than
    ``live.max_latency_s`` dropped and counted) -> preprocess -> psi (:class:`Predictor`, the fit
    score) -> temporal filter -> the row of predictions.csv, written and flushed

``latency_ms`` of a row is the time from the frame's arrival (decoded) to its joints being ready
(filtered, before the row is written). The run ends at the end of the stream, after
``live.frames`` frames or ``live.duration_s`` seconds of reading, when nothing arrives for
``live.timeout_s`` (a URL), or at SIGINT / SIGTERM, which end it like the stream's end: every
finished row is in the CSV and predictions.json is written (``end`` says why it stopped).
predictions.json, written last and whole, holds the latency's median / 99th percentile / max
(of the column as written), the frames received, dropped and left unread, and the source.
"""

from __future__ import annotations

import signal
import time
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf
from rich.progress import Progress, TextColumn

from strasnet.errors import InputError, Interrupted, UsageError
from strasnet.inference.filters import make_filter
from strasnet.inference.fit_score import fit_backend
from strasnet.inference.live import LiveSource
from strasnet.inference.predict import Clock, infer_batch, model_fields, run_fields, size_note
from strasnet.inference.predict_output import PredictionLog
from strasnet.inference.predictor import Predictor
from strasnet.result_files import write_json

LIVE_COLUMNS = ("arrival_s", "latency_ms")


def _positive(value, name: str, kind=float):
    if value is None:
        return None
    if kind(value) <= 0:
        raise UsageError(f"{name} must be > 0, got {value}")
    return kind(value)


def latency_stats(ms: list[float]) -> dict[str, float] | None:
    """median, 99th percentile (numpy's linear interpolation) and max of latencies in ms."""
    if not ms:
        return None
    a = np.asarray(ms, dtype=float)
    return {"median": round(float(np.median(a)), 4), "p99": round(float(np.percentile(a, 99)), 4),
            "max": round(float(a.max()), 4)}


def _progress() -> Progress:
    return Progress(TextColumn("[bold]predict live[/] {task.completed} frames, {task.fields[fps]:.1f} frames/s, "
                               "{task.fields[dropped]} dropped"), transient=False)


def run_live_predict(models: list[str | Path], spec: str, out: str | Path, cfg: DictConfig,
                     overlay: str | Path | None = None, ks: str | Path | None = None,
                     quiet: bool = False) -> dict[str, Any]:
    """Predict the frames of the live source ``spec`` as they arrive; streams ``out``/predictions.csv,
    writes predictions.json at the end and returns its content."""
    out = Path(out)
    if overlay is not None:
        raise UsageError(f"--overlay is for a video, folder, image or dataset input, not the live source {spec} "
                         "(record the stream to a file and predict that file to draw one)")
    if ks is not None:
        raise UsageError(f"--ks is for a video, folder or dataset input, not the live source {spec}")
    if cfg.batch < 1:
        raise UsageError(f"batch must be >= 1, got {cfg.batch}")
    lv = cfg.live
    max_latency = _positive(lv.max_latency_s, "--max-latency")
    duration = _positive(lv.duration_s, "--duration")
    frames_limit = _positive(lv.frames, "--frames", int)
    timeout = _positive(lv.timeout_s, "--timeout")
    queue_size = _positive(32 if lv.queue is None else lv.queue, "live.queue", int)
    predictor = Predictor(list(models), backend=cfg.backend, tta=cfg.tta, fit_score=cfg.fit_score, onnx=cfg.onnx,
                          batch=int(cfg.batch), fit_backend=fit_backend(cfg.get("fit_backend", "auto"), cfg.backend))
    robot, names = predictor.robot, list(predictor.robot.joints.names)
    filt_cfg = OmegaConf.to_container(cfg.filter, resolve=True)
    filt = make_filter(filt_cfg["name"], filt_cfg, len(names), kinds=robot.joints.kinds)
    log = PredictionLog(robot, has_std=predictor.has_std, extra=LIVE_COLUMNS)
    log.stream_to(out / "predictions.csv")
    source = LiveSource(spec, timeout_s=timeout, queue_size=queue_size, fmt=lv.format,
                        options=OmegaConf.to_container(lv.options, resolve=True) if lv.options else None,
                        frames=frames_limit, drop_when_full=max_latency is not None)
    clock, latencies, late, notes, frame_size, stopped = Clock(), [], 0, [], None, None
    progress = _progress()
    task = progress.add_task("live", total=None, fps=0.0, dropped=0)
    start = time.perf_counter()
    deadline = start + duration if duration else None
    source.start()
    try:
        with progress if not quiet else nullcontext():
            while True:
                batch, dropped = source.take(int(cfg.batch), max_latency, deadline)
                late += dropped
                if not batch:
                    break
                if frame_size is None:
                    frame_size = tuple(batch[0].frame.rgb.shape[:2])
                    notes += [n for n in [size_note(frame_size, predictor.image_size)] if n]
                k, std, fit = infer_batch(predictor, clock, [f.frame.rgb for f in batch])
                for i, live in enumerate(batch):
                    with clock.part("filter"):
                        smooth = filt.update(live.frame.time_s, k[i], None if std is None else std[i])
                    ms = round((time.perf_counter() - live.arrival) * 1000.0, 3)
                    latencies.append(ms)
                    log.add(live.frame, k[i], smooth, None if std is None else std[i],
                            None if fit is None else float(fit[i]), None,
                            extra={"arrival_s": f"{live.arrival_unix:.6f}", "latency_ms": f"{ms:.3f}"})
                progress.update(task, advance=len(batch), dropped=late + source.dropped_queue_full,
                                fps=log.count / max(time.perf_counter() - start, 1e-9))
    except KeyboardInterrupt:
        stopped = signal.SIGINT
    except Interrupted as e:
        stopped = e.signum
    finally:
        source.stop()
        log.close()
    wall = time.perf_counter() - start
    if stopped is not None:
        end = f"stopped by {signal.Signals(stopped).name}"
    elif deadline is not None and source.end is None:
        end = f"{duration:g} s of reading (--duration)"
    else:
        end = source.end or "end of stream"
    if log.count == 0:
        if stopped is not None:
            raise Interrupted(stopped)
        raise InputError(f"{spec}: no frame was predicted ({end}; {source.received} received, "
                         f"{late + source.dropped_queue_full} dropped)")
    if stopped is None and source.end and source.end.startswith(("the stream stopped", "reader failed")):
        notes.append(source.end)
    dropped_total = late + source.dropped_queue_full
    left = source.received - log.count - dropped_total  # decoded, neither predicted nor dropped: the run ended
    described = {**source.describe(), "frame_size": list(frame_size)}
    summary = {
        **model_fields(predictor),
        "source": described,
        "input": described,
        "frames": log.count,
        "frames_received": source.received,
        "frames_dropped": dropped_total,
        "dropped": {"late": late, "queue_full": source.dropped_queue_full, "max_latency_s": max_latency},
        "frames_left": left,
        "end": end,
        "latency_ms": latency_stats(latencies),
        "limits": {"duration_s": duration, "frames": frames_limit, "timeout_s": timeout, "queue": queue_size},
        "notes": notes,
        **run_fields(predictor, cfg, filt_cfg),
        "filter_metrics": None,
        "speed": clock.report(log.count, wall),
        "errors": None,
        "outputs": {"csv": str(out / "predictions.csv"), "json": str(out / "predictions.json"), "overlay": None},
    }
    write_json(out / "predictions.json", summary)
    return summary

