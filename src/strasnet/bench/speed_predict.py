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
GFLOP per frame (:func:`network_gflop`: the goals' ceilings).
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch.utils.flop_counter import FlopCounterMode

from strasnet.bench.speed_goals import FULL, OVERLAY_LOOP
from strasnet.bench.speed_psi import gflop_per_frame
from strasnet.data.sequence import generate_sequence
from strasnet.data.video import VideoWriter, read_video, video_info
from strasnet.inference.fit_score import FitScorer
from strasnet.inference.model_file import load_model
from strasnet.inference.predict import run_predict
from strasnet.hydra_app import compose_config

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
            loops.append({"name": name, "run": _runner(model, inputs, work / tag, overrides, overlay, last),
                          "frames": frames, "size": frame_size, "model_size": size, "warmup_frames": 2,
                          "detail": last, "gflop_per_frame": gflop})
    return loops
