"""The whole `strasnet predict` loop in `make bench-speed`: decode -> resize -> psi -> filter ->
(fit score, drawing, encoding), on generated clips, as rows of the report's "Whole loops" table.

:func:`predict_loops` makes, for a model file, one clip at the model's own size and one at
570 x 760 (``strasnet generate --sequence``: the sequence's mp4, decoded by PyAV as a user's video
would be), and returns the loops to time (``bench_loop`` arguments): the default settings
(``auto`` backend, batch 16, One-Euro filter, no overlay; the row named ``predict`` at the model's
size is the one held against the 100 frames/s goal), batch 1, float32, with the fit score (when
the model file carries the decoder) and with the overlay video; at 570 x 760 the default, the
overlay, and the overlay with the fit score (``predict + overlay + fit score``: the overlay goal's
row when the model is at 128 x 160). Each row also carries the loop's own per-part frames per
second (predictions.json's ``speed``), the model's size, the fit score's backend and its networks'
GFLOP per frame (:func:`network_gflop`: the goals' ceilings); the 570 x 760 rows also carry what
their parts other than the networks cost alone (:func:`parts_alone`: the ceilings with those parts).
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from strasnet.bench.speed_goals import FULL, OVERLAY_LOOP
from strasnet.bench.speed_psi import gflop_per_frame
from strasnet.data.frames import image_batch
from strasnet.data.sequence import generate_sequence
from strasnet.data.video import VideoWriter, read_video, video_info
from strasnet.inference.fit_score import FitScorer
from strasnet.inference.model_file import load_model
from strasnet.inference.overlay_output import OverlayOutput
from strasnet.inference.predict import run_predict
from strasnet.hydra_app import compose_config
from strasnet.robot.config import robot_from_dict

FPS = 25.0


def _clip(folder: Path, size: tuple[int, int], frames: int) -> Path:
    """An mp4 of ``frames`` generated frames at ``size`` (H, W)."""
    root = generate_sequence(folder / f"seq_{size[0]}x{size[1]}", clips=1, seconds=frames / FPS, fps=FPS,
                             size=size, seed=7, progress=False)
    return root / "clips" / "clip_000.mp4"


def _head(video: Path, frames: int, out: Path) -> Path:
    """The first ``frames`` frames of ``video`` as another mp4 (the loop's warm-up input)."""
    with VideoWriter(out, FPS, size=video_info(video)[2]) as writer:
        for i, _, rgb in read_video(video):
            if i >= frames:
                break
            writer.write(rgb)
    return out


def _runner(model: Path, inputs: dict[int, Path], work: Path, overrides: list[str], overlay: bool,
            last: dict[str, Any]) -> Callable[[int], Any]:
    cfg = compose_config("predict", overrides)

    def run(frames: int) -> None:
        out = work / f"run_{frames}"
        summary = run_predict([model], inputs[frames], out, cfg, overlay=(out / "overlay.mp4") if overlay else None,
                              quiet=True)
        last["summary"] = summary

    return run


def network_gflop(psi: torch.nn.Module, content: dict[str, Any]) -> dict[str, float]:
    """GFLOP per frame of the loop's networks at the model's size (FlopCounterMode, 2 per
    multiply-add): ``psi`` and, for a model file with the decoder, ``fit_score`` (beta's inpainter,
    phi and Gamma's three passes: :class:`~strasnet.inference.fit_graph.RelativeGraph`; the renders
    are element-wise and not counted)."""
    size = tuple(int(v) for v in content["image_size"])
    out = {"psi": gflop_per_frame(psi, size)}
    if "decoder" in content:
        scorer = FitScorer.from_model(content)
        x, masks = torch.rand(1, 3, *size), torch.rand(1, len(scorer.robot.instruments), *size)
        with torch.inference_mode(), FlopCounterMode(display=False) as counter:
            scorer.graph(x, masks, (masks > 0.5).float().amax(1, keepdim=True))
        out["fit_score"] = counter.get_total_flops() / 1e9
    return out


def parts_alone(content: dict[str, Any], video: Path, work: Path) -> dict[str, float]:
    """Milliseconds a frame of each part of predict's loop other than the networks, each run alone
    over the whole ``video``, one after the other, on one OpenCV and one torch thread: decode (PyAV,
    as predict reads), preprocess (resize to the model's size in predict's batches), drawing (the
    overlay of a different joint vector every frame: nothing comes from the geometry cache) and
    encoding (the overlay's H.264 at its preset). Each is CPU-bound, so its wall time alone is at
    least the core-seconds it takes inside the loop (the loop goals' ceilings with the parts)."""
    size = tuple(int(v) for v in content["image_size"])
    robot = robot_from_dict(content["robot"])
    cfg = compose_config("predict", [])
    threads, cv_threads = torch.get_num_threads(), cv2.getNumThreads()
    seconds: dict[str, float] = {}

    def timed(name: str, fn: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        value = fn()
        seconds[name] = time.perf_counter() - t0
        return value

    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    try:
        frames = timed("decode", lambda: [rgb for _, _, rgb in read_video(video)])
        batch = int(cfg.batch)
        timed("preprocess", lambda: [image_batch(frames[i:i + batch], size) for i in range(0, len(frames), batch)])
        drawer = OverlayOutput(work / "parts_alone.mp4", robot, cfg.overlay, fps=FPS)  # draws; encode() writes
        mid = robot.joints.denormalise(torch.full((len(frames), robot.n_joints), 0.5)).numpy()
        k = mid + 0.01 * np.arange(len(frames))[:, None]  # a new joint vector each frame
        drawn = timed("drawing", lambda: [drawer.draw(rgb, k[i], None) for i, rgb in enumerate(frames)])

        def encode() -> None:
            with VideoWriter(work / "parts_alone.mp4", FPS, size=drawn[0].shape[:2], preset=cfg.overlay.preset) as writer:
                for img in drawn:
                    writer.write(img)

        timed("encoding", encode)
    finally:
        torch.set_num_threads(threads)
        cv2.setNumThreads(cv_threads)
    return {name: 1e3 * s / len(frames) for name, s in seconds.items()}


def predict_loops(model: str | Path, work: str | Path | None = None, frames_small: int = 200,
                  frames_full: int = 100, log: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """``bench_loop`` arguments for the predict loop of ``model`` (see the module's docstring);
    ``work``: a folder for the clips and outputs (default: a temporary one, kept while the process
    lives)."""
    model = Path(model)
    psi, _, content = load_model(model)
    size = tuple(int(v) for v in content["image_size"])
    work = Path(work) if work is not None else Path(tempfile.mkdtemp(prefix="strasnet-bench-predict-"))
    log = log or (lambda _m: None)
    loops = []
    has_decoder = "decoder" in content
    gflop = network_gflop(psi, content)
    for frame_size, frames in ((size, frames_small), (FULL, frames_full)):
        log(f"predict loop: generating a {frames}-frame clip at {frame_size[0]}x{frame_size[1]}")
        video = _clip(work, frame_size, frames)
        inputs = {frames: video, 2: _head(video, 2, work / f"head_{frame_size[0]}x{frame_size[1]}.mp4")}
        alone = parts_alone(content, video, work) if frame_size == FULL else None
        if alone:
            log("predict loop: the other parts alone, ms a frame: " + ", ".join(f"{k} {v:.2f}" for k, v in alone.items()))
        variants = [("predict", ["fit_score=off"], False),
                    ("predict batch 1", ["fit_score=off", "batch=1"], False),
                    ("predict float32", ["fit_score=off", "backend=float32"], False),
                    ("predict + overlay", ["fit_score=off"], True)]
        if has_decoder:
            variants += [("predict + fit score", ["fit_score=on"], False), (OVERLAY_LOOP, ["fit_score=on"], True)]
        keep = ("predict", "predict + overlay", OVERLAY_LOOP) if frame_size == FULL else \
            ("predict", "predict batch 1", "predict float32", "predict + overlay", "predict + fit score")
        variants = [v for v in variants if v[0] in keep]
        for name, overrides, overlay in variants:
            last: dict[str, Any] = {}
            tag = f"{name.replace(' ', '_').replace('+', '')}_{frame_size[0]}x{frame_size[1]}"
            others = None if alone is None else {k: v for k, v in alone.items()
                                                 if overlay or k not in ("drawing", "encoding")}
            loops.append({"name": name, "run": _runner(model, inputs, work / tag, overrides, overlay, last),
                          "frames": frames, "size": frame_size, "model_size": size, "warmup_frames": 2,
                          "detail": last, "gflop_per_frame": gflop, "parts_alone_ms": others})
    return loops
