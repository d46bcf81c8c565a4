"""`strasnet predict`'s loop as a pipeline of threads: the same rows and overlay frames as the
stages run one after the other by hand, in input order for any batch size; a failure in any stage
(Ctrl-C in the calling thread too) reaches the caller, stops every thread and leaves no output."""

from __future__ import annotations

import csv
import itertools
import random
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from omegaconf import OmegaConf

import strasnet.inference.predict as predict
from helpers.overlay_reference import overlay_frame
from strasnet.data.frames import image_batch
from strasnet.data.video import VideoWriter, read_video
from strasnet.evaluation.tables import fmt
from strasnet.hydra_app import compose_config
from strasnet.inference.filters import make_filter
from strasnet.inference.overlay_output import OverlayOutput
from strasnet.inference.predict_pipeline import Pipeline
from strasnet.inference.predictor import Predictor

pytestmark = [pytest.mark.filterwarnings("ignore"), pytest.mark.timeout(300)]
FRAMES = 7
SIZE = (48, 60)  # not the model's 32 x 40: resized for psi, drawn at its own size


class Boom(RuntimeError):
    pass


@pytest.fixture(scope="module")
def model(tiny_runs) -> Path:
    return Path(tiny_runs["ours"]["model_file"])  # a bottleneck's: it carries the decoder (fit score)


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("clip") / "clip.mp4"
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, (*SIZE, 3), dtype=np.uint8)
    with VideoWriter(path, 25.0, size=SIZE) as w:
        for i in range(FRAMES):  # a drifting picture: psi's joints differ from frame to frame
            w.write(np.roll(base, 3 * i, axis=1))
    return path


def _cfg(*overrides: str):
    return compose_config("predict", ["backend=float32", "fit_score=on", "overlay.draw=filtered", *overrides])


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _by_hand(model: Path, clip: Path, cfg, batch: int):
    """The stages one after the other, in the calling thread, without the pipeline."""
    predictor = Predictor([model], backend="float32", fit_score="on", batch=batch)
    robot = predictor.robot
    params = OmegaConf.to_container(cfg.filter, resolve=True)
    filt = make_filter(params["name"], params, robot.n_joints, kinds=robot.joints.kinds)
    frames = list(read_video(clip))
    raw, smooth, fit, drawn = [], [], [], []
    camera = robot.camera.resized(*SIZE)
    for start in range(0, len(frames), batch):
        chunk = frames[start: start + batch]
        x = image_batch([rgb for _, _, rgb in chunk], predictor.image_size)
        k, _, k_norm = predictor.joints(x)
        scores = predictor.fit(x, k_norm)
        for (_, t, rgb), ki, si in zip(chunk, k, scores):
            s = filt.update(t, ki, None)
            raw.append(ki)
            smooth.append(s)
            fit.append(float(si))
            drawn.append(overlay_frame(rgb, s, None, robot, camera, float(cfg.overlay.alpha)))
    return robot, raw, smooth, fit, drawn


@pytest.mark.parametrize("batch", [1, 3])
def test_pipelined_loop_gives_the_rows_and_frames_of_the_stages_in_sequence(model, clip, tmp_path, batch):
    cfg = _cfg(f"batch={batch}")
    summary = predict.run_predict([model], clip, tmp_path / "p", cfg, overlay=tmp_path / "ov", quiet=True)
    robot, raw, smooth, fit, drawn = _by_hand(model, clip, cfg, batch)
    rows = _rows(tmp_path / "p" / "predictions.csv")
    assert [int(r["frame"]) for r in rows] == list(range(FRAMES))  # input order, 7 frames in batches of 3
    names, units = robot.joints.names, robot.joints.units
    for r, k, s, f in zip(rows, raw, smooth, fit):
        assert [r[f"{n}_{u}"] for n, u in zip(names, units)] == [fmt(v, ".7g") for v in k]
        assert [r[f"{n}_filtered_{u}"] for n, u in zip(names, units)] == [fmt(v, ".7g") for v in s]
        assert r["fit_score"] == fmt(f, ".7g")
    pngs = sorted((tmp_path / "ov").glob("*.png"))
    assert len(pngs) == FRAMES
    for png, want in zip(pngs, drawn):
        np.testing.assert_array_equal(cv2.cvtColor(cv2.imread(str(png)), cv2.COLOR_BGR2RGB), want, err_msg=png.name)
    speed = summary["speed"]
    assert set(speed["parts"]) == {"decode", "preprocess", "psi", "fit_score", "filter", "drawing", "encoding"}
    assert all(p["seconds"] > 0 for p in speed["parts"].values()) and speed["wall_s"] > 0
    assert "concurrently" in speed["concurrent"]


def _inject(monkeypatch, stage: str) -> type[BaseException]:
    """Make ``stage`` fail on its third item (the decoder after its first batch); the exception's type."""
    calls = {"n": 0}

    def third(what=Boom):
        calls["n"] += 1
        if calls["n"] == 3:
            raise what(f"{stage} failed")

    if stage == "decode":
        real = predict._batches

        def batches(source, size, clock):
            yield next(real(source, size, clock))
            raise Boom("decode failed")

        monkeypatch.setattr(predict, "_batches", batches)
    elif stage == "psi":
        real_joints = Predictor.joints
        monkeypatch.setattr(Predictor, "joints", lambda self, x: third() or real_joints(self, x))
    elif stage == "filter":  # Ctrl-C arrives in the calling thread, which runs the filter
        real_make = predict.make_filter

        def make(*args, **kwargs):
            filt = real_make(*args, **kwargs)
            update = filt.update
            filt.update = lambda *a: third(KeyboardInterrupt) or update(*a)
            return filt

        monkeypatch.setattr(predict, "make_filter", make)
        return KeyboardInterrupt
    else:
        method = "draw" if stage == "drawing" else "write"
        real_method = getattr(OverlayOutput, method)
        monkeypatch.setattr(OverlayOutput, method, lambda self, *a: third() or real_method(self, *a))
    return Boom


@pytest.mark.parametrize("stage", ["decode", "psi", "filter", "drawing", "encoding"])
@pytest.mark.parametrize("overlay", ["ov.mp4", "ov"])
def test_a_failing_stage_stops_all_and_leaves_nothing(model, clip, tmp_path, monkeypatch, stage, overlay):
    expected = _inject(monkeypatch, stage)
    work = tmp_path / "work"
    work.mkdir()
    with pytest.raises(expected, match=f"{stage} failed"):
        predict.run_predict([model], clip, work / "p", _cfg("batch=1"), overlay=work / overlay, quiet=True)
    assert list(work.iterdir()) == []  # no csv, json, overlay, nor a temporary file of any
    assert not [t for t in threading.enumerate() if t.name.startswith("predict-")]


def test_pipeline_keeps_order_and_raises_the_first_failure_without_hanging():
    rng = random.Random(0)
    delays = [rng.random() * 0.003 for _ in range(200)]

    def slow(x):
        time.sleep(delays[x % len(delays)])
        return x

    with Pipeline() as pipe:
        a, b, c = pipe.queue(2), pipe.queue(3), pipe.queue(1)
        pipe.source("numbers", range(200), a)
        pipe.stage("square", lambda x: slow(x) ** 2, a, b)
        pipe.stage("negate", lambda x: -slow(int(round(x ** 0.5))) ** 2, b, c)
        got = list(pipe.items(c))
    assert got == [-(x ** 2) for x in range(200)]

    def fail_at_50(x):
        if x == 50:
            raise Boom("stage two")
        return x

    t0 = time.perf_counter()
    with pytest.raises(Boom, match="stage two"):
        with Pipeline() as pipe:
            a, b = pipe.queue(2), pipe.queue(2)
            pipe.source("endless", itertools.count(), a)  # never ends by itself: only the failure stops it
            pipe.stage("fail", fail_at_50, a, b)
            for _ in pipe.items(b):
                pass
    assert time.perf_counter() - t0 < 30
    assert not any(t.is_alive() for t in pipe.threads)


def test_threads_sets_torchs_intra_op_threads_for_the_run_only(model, clip, tmp_path):
    import torch

    from strasnet.errors import UserError

    before = torch.get_num_threads()
    summary = predict.run_predict([model], clip, tmp_path / "p", _cfg("threads=1", "fit_score=off"), quiet=True)
    assert summary["speed"]["threads"] == {"torch": 1} and torch.get_num_threads() == before
    summary = predict.run_predict([model], clip, tmp_path / "n", _cfg("fit_score=off"), quiet=True)
    assert summary["speed"]["threads"] == {"torch": before}  # null: every core torch sees
    with pytest.raises(UserError, match="threads must be >= 1"):
        predict.run_predict([model], clip, tmp_path / "q", _cfg("threads=0"), quiet=True)
    assert not (tmp_path / "q").exists()
