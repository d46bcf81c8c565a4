"""Generated sequences (strasnet.data.sequence): the noise process, the trajectories, and a tiny
written sequence (2 clips x 0.4 s at 25 fps, 48 x 64) that check-data accepts, in time order,
with its time / clip columns and one decodable mp4 per clip."""

from __future__ import annotations

import csv
import cv2
import numpy as np
import pytest

from strasnet.data.format.reader import read_dataset
from strasnet.data.format.writer import DatasetWriter
from strasnet.data.format.meta import make_meta
from strasnet.data.sequence import (
    check_sequence_options,
    correlated_noise,
    generate_sequence,
    read_sequence_columns,
    smooth_trajectories,
)
from strasnet.data.validate import validate_dataset
from strasnet.data.video import read_video, video_info
from strasnet.errors import UsageError, UserError
from strasnet.inference.filter_metrics import measure_filters
from strasnet.robot.config import default_robot

FPS, PER_CLIP, SIZE = 25.0, 10, (48, 64)


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    root = tmp_path_factory.mktemp("seq") / "seq"
    return generate_sequence(root, clips=2, seconds=0.4, fps=FPS, noise_tau=0.0, seed=3, size=SIZE, progress=False)


def _lag1(x: np.ndarray) -> np.ndarray:
    x = x - x.mean(axis=0)
    return (x[1:] * x[:-1]).mean(axis=0) / (x * x).mean(axis=0)


def test_ornstein_uhlenbeck_noise_has_its_std_and_lag1_correlation():
    sigma, dt, tau = np.array([8.0, 20.6, 1.09]), 0.04, 0.2
    e = correlated_noise(np.random.default_rng(0), 40_000, sigma, dt, tau)
    assert e.std(axis=0) == pytest.approx(sigma, rel=0.05)
    assert _lag1(e) == pytest.approx(np.full(3, np.exp(-dt / tau)), abs=0.015)  # 0.819
    assert np.abs(e[0]).max() < 5 * sigma.max()  # started in the stationary law, not at 0 or huge
    white = correlated_noise(np.random.default_rng(1), 40_000, sigma, dt, 0.0)
    assert white.std(axis=0) == pytest.approx(sigma, rel=0.03)
    assert np.abs(_lag1(white)).max() < 0.015


def test_trajectories_stay_inside_the_ranges_and_are_smooth():
    robot = default_robot()
    lo, hi = np.asarray(robot.joints.lower), np.asarray(robot.joints.upper)
    dt, max_hz = 1 / FPS, 0.4
    t = np.arange(2000) * dt
    rng = np.random.default_rng(5)
    for _ in range(20):
        k = smooth_trajectories(rng, robot, t, max_hz)
        assert np.all(k >= lo) and np.all(k <= hi)
        # |k''| <= 0.9 * half range * (2 pi max_hz)^2 for a weighted sum of sinusoids below max_hz
        accel = np.abs(np.diff(k, 2, axis=0)).max(axis=0) / dt ** 2
        assert np.all(accel <= 0.9 * (hi - lo) / 2 * (2 * np.pi * max_hz) ** 2 * 1.01)
    assert (k.max(0) - k.min(0) > 0.3 * (hi - lo)).all()  # and they do move


def test_a_generated_sequence_passes_check_data_in_time_order(sequence):
    assert validate_dataset(sequence) == []
    with open(sequence / "frames.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[-2:] == ["time", "clip"]
    seq = read_sequence_columns(sequence)
    assert seq.frame.tolist() == list(range(2 * PER_CLIP))
    assert seq.clip.tolist() == [0] * PER_CLIP + [1] * PER_CLIP
    assert np.allclose(seq.time, np.tile(np.arange(PER_CLIP) / FPS, 2))
    assert [int(r["day"]) for r in rows] == [c + 1 for c in seq.clip]
    data = read_dataset(sequence)
    assert {r.split for r in data.records} == {"train", "val", "test"}
    k = np.stack([r.k for r in data.records])  # (20, 6)
    robot = data.robot
    assert np.all(k >= robot.joints.lower) and np.all(k <= robot.joints.upper)
    # one frame apart the joints move far less than between independent draws
    step = np.abs(np.diff(k[:PER_CLIP], axis=0)).max(axis=0)
    assert np.all(step < 0.1 * (np.asarray(robot.joints.upper) - robot.joints.lower))
    assert data.meta["source"]["generator"] == "strasnet.data.sequence"


def test_each_clip_is_an_mp4_of_its_frames(sequence):
    data = read_dataset(sequence)
    for c in range(2):
        path = sequence / "clips" / f"clip_{c:03d}.mp4"
        assert video_info(path) == (PER_CLIP, FPS, SIZE)
        for i, t, rgb in read_video(path):
            png = data.read_image(data.records[c * PER_CLIP + i])
            assert t == pytest.approx(i / FPS)
            assert np.abs(rgb.astype(int) - png).mean() < 6.0  # H.264 of the same frame


def test_the_background_is_coherent_within_a_clip(sequence):
    data = read_dataset(sequence)
    img = [data.read_image(r).astype(float) for r in data.records]
    free = [~data.read_masks(r).any(axis=0) for r in data.records]
    def diff(a, b):
        keep = free[a] & free[b]
        return np.abs(img[a] - img[b])[keep].mean()
    within = np.mean([diff(i, i + 1) for i in range(PER_CLIP - 1)])
    across = diff(0, PER_CLIP)
    assert within < 8.0 and across > 2 * within


def test_filters_reduce_the_white_ks_noise_of_a_sequence(sequence):
    res = measure_filters(sequence)
    assert set(res) == {"none", "one_euro", "kalman"}
    for joint, m in res["none"].items():
        assert m["mae_filtered"] == m["mae_raw"] and m["lag_noise_free_s"] == 0.0
    assert all(m["lag_noise_free_s"] > 0 for m in res["one_euro"].values())  # a causal smoother runs late
    ratio = np.mean([m["mae_filtered"] / m["mae_raw"] for m in res["kalman"].values()])
    assert ratio < 0.95


def test_sequence_options_and_columns_are_checked(tmp_path):
    assert check_sequence_options(1, 0.4, 25, 0.0) == 10
    for args, match in [((0, 1, 25, 0), "--clips"), ((1, 0.08, 25, 0), "at least 3"),
                        ((1, 1, 0, 0), "--fps"), ((1, 1, 25, -1), "--noise-tau")]:
        with pytest.raises(UsageError, match=match):
            check_sequence_options(*args)
    robot = default_robot()
    plain = tmp_path / "plain"
    with DatasetWriter(plain, make_meta("plain", robot)) as w:
        w.add(np.zeros((8, 8, 3), np.uint8), np.zeros(robot.n_joints), day=1, split="train")
        with pytest.raises(ValueError, match="standard column"):
            w.add(np.zeros((8, 8, 3), np.uint8), np.zeros(robot.n_joints), day=1, split="train",
                  extra={"split": "x"})
    with pytest.raises(UserError, match="not a sequence"):
        read_sequence_columns(plain)


def test_generate_sequence_through_the_cli(tmp_path):
    from typer.testing import CliRunner

    from strasnet.cli import app, describe_error

    runner = CliRunner()
    out = tmp_path / "cli"
    res = runner.invoke(app, ["generate", str(out), "--sequence", "--clips", "1", "--seconds", "0.12",
                              "--size", "32x40", "--noise-tau", "0.5", "--no-preview"], catch_exceptions=False)
    assert res.exit_code == 0 and "wrote 3 frames" in res.output
    assert video_info(out / "clips" / "clip_000.mp4") == (3, 25.0, (32, 40))
    assert read_dataset(out).meta["source"]["noise_tau_s"] == 0.5
    assert cv2.imread(str(out / "images" / "000002.png")).shape == (32, 40, 3)
    res = runner.invoke(app, ["generate", str(tmp_path / "x"), "--sequence", "--frames", "5"])
    message, code = describe_error(res.exception)
    assert code == 2 and "drop --frames" in message and not (tmp_path / "x").exists()


def test_the_same_arguments_give_the_same_frames(tmp_path):
    roots = [generate_sequence(tmp_path / name / "seq", clips=1, seconds=0.12, fps=FPS, noise_tau=0.3, seed=7,
                               size=(32, 40), progress=False) for name in ("a", "b")]
    assert (roots[0] / "frames.csv").read_bytes() == (roots[1] / "frames.csv").read_bytes()
    for png in sorted((roots[0] / "images").glob("*.png")):
        assert png.read_bytes() == (roots[1] / "images" / png.name).read_bytes()
    other = generate_sequence(tmp_path / "c" / "seq", clips=1, seconds=0.12, fps=FPS, noise_tau=0.3, seed=8,
                              size=(32, 40), progress=False)
    assert (other / "frames.csv").read_bytes() != (roots[0] / "frames.csv").read_bytes()
