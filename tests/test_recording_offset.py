"""The label-free delay search (``strasnet.data.recording.offset``) on clips of known motion.

The frames are the project's own sequence generator's; their joints k(t) are its
``smooth_trajectories`` evaluated at any time (the same random draws), so a log delayed by d,
joints_at(t) = k(t - d), is known exactly and the search must give S = d back.
"""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest

from strasnet.data.recording.offset import LOG_WINDOW_S, OffsetSearch, find_offset, write_offset_curve
from strasnet.data.sequence import correlated_noise, generate_sequence, smooth_trajectories
from strasnet.errors import InputError
from strasnet.robot.config import default_robot

ROBOT = default_robot()
SEED = 0
COARSE = np.round(np.arange(-40, 41, 2) * 0.01, 2)  # every 20 ms: a cheaper curve where precision is not asked


def k_at(t: np.ndarray) -> np.ndarray:
    """The generator's k of clip 0 at times t (s from the clip's start): its trajectory stream's draws."""
    traj_seq = np.random.SeedSequence(SEED).spawn(4)[0]
    return smooth_trajectories(np.random.default_rng(traj_seq), ROBOT, np.asarray(t, dtype=np.float64))


def _clip(root, fps: float, seconds: float, size: tuple[int, int]):
    generate_sequence(root, clips=1, seconds=seconds, fps=fps, noise_tau=0.0, seed=SEED, size=size, progress=False)
    with open(root / "frames.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    frames = [cv2.cvtColor(cv2.imread(str(root / r["image"])), cv2.COLOR_BGR2RGB) for r in rows]
    times = np.array([float(r["time"]) for r in rows])
    k = np.array([[float(r[f"k_{n}"]) for n in ROBOT.joints.names] for r in rows])
    np.testing.assert_allclose(k_at(times), k, rtol=0, atol=1e-9)  # the trajectory is the generator's
    return frames, times


@pytest.fixture(scope="module")
def clip25(tmp_path_factory):
    return _clip(tmp_path_factory.mktemp("offset") / "seq25", 25.0, 3.0, (96, 128))


@pytest.fixture(scope="module")
def clip30(tmp_path_factory):
    return _clip(tmp_path_factory.mktemp("offset") / "seq30", 30.0, 2.5, (96, 128))


def delayed(d: float):
    return lambda t: k_at(t - d)


@pytest.mark.parametrize("clip, d", [("clip25", 0.12), ("clip25", -0.2), ("clip30", 0.12)])
def test_recovers_the_delay_of_an_exact_log(request, clip, d):
    frames, times = request.getfixturevalue(clip)
    fps = 1 / np.diff(times).mean()
    search = find_offset(frames, times, delayed(d), ROBOT)
    assert isinstance(search, OffsetSearch)
    assert abs(search.offset_s - d) < min(0.02, 1 / fps)
    assert search.frames_used == len(frames)
    assert search.candidates.shape == search.scores.shape == (101,)


def test_recovers_the_delay_of_a_noisy_log(clip25):
    """A log at 200 Hz of k_s = k + white noise: a quarter of conf/robot/stras.yaml's noise_sigma
    (at the full sigma, 8 mm on left_t, the frames of this clip do not tell the delay)."""
    d, hz = 0.12, 200.0
    frames, times = clip25
    t_log = np.arange(-1.0, times[-1] + 1.0, 1 / hz)
    sigma = 0.25 * np.asarray(ROBOT.joints.noise_sigma)
    ks = k_at(t_log - d) + correlated_noise(np.random.default_rng(1), len(t_log), sigma, 1 / hz, 0.0)

    def joints_at(t):
        return np.stack([np.interp(t, t_log, ks[:, j]) for j in range(ks.shape[1])], axis=1)

    assert abs(find_offset(frames, times, joints_at, ROBOT).offset_s - d) < 1 / 25


def test_the_true_delay_scores_above_delays_200_ms_away(clip25):
    frames, times = clip25
    d = 0.0
    search = find_offset(frames, times, delayed(d), ROBOT, candidates=COARSE)
    at = {round(float(c), 2): s for c, s in zip(search.candidates, search.scores)}
    assert at[0.0] > at[0.2] and at[0.0] > at[-0.2]


def test_frames_outside_the_log_are_skipped(clip25):
    frames, times = clip25
    d, end = -0.2, 2.0  # the log stops at 2.0 s: a third of the frames (+ S) are not covered

    def joints_at(t):
        k = k_at(t - d)
        k[t > end] = np.nan
        return k

    search = find_offset(frames, times, joints_at, ROBOT)
    assert abs(search.offset_s - d) < 0.02
    covered = int((times + d + LOG_WINDOW_S / 2 <= end).sum())  # the log read through its box filter
    assert search.frames_used == covered < len(frames)


def test_blank_frames_have_no_signal(clip25):
    frames, times = clip25
    blank = [np.full_like(frames[0], (200, 120, 110)) for _ in frames]
    with pytest.raises(InputError, match="--find-offset"):
        find_offset(blank, times, delayed(0.1), ROBOT, candidates=COARSE)


def test_joints_that_never_move_have_no_signal(clip25):
    frames, times = clip25
    still = k_at(times[:1])
    with pytest.raises(InputError, match="--find-offset: no delay stands out"):
        find_offset(frames, times, lambda t: np.repeat(still, len(t), axis=0), ROBOT, candidates=COARSE)


def test_a_delay_outside_the_candidates_is_refused(clip25):
    frames, times = clip25
    with pytest.raises(InputError, match="--find-offset: the best delay .* edge"):
        find_offset(frames, times, delayed(0.3), ROBOT, candidates=np.round(np.arange(-10, 11, 2) * 0.01, 2))


def test_the_curve_reads_back(tmp_path):
    scores = np.array([0.1, np.nan, -0.25, 1.0 / 3.0])
    search = OffsetSearch(offset_s=0.01, candidates=np.array([-0.02, -0.01, 0.0, 0.01]), scores=scores,
                          frames_used=7)
    path = write_offset_curve(tmp_path / "out" / "offset_curve.csv", search)
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["offset_s", "score"]
    np.testing.assert_array_equal([float(r["offset_s"]) for r in rows], search.candidates)
    np.testing.assert_array_equal([float(r["score"]) if r["score"] else np.nan for r in rows], scores)
    assert [p.name for p in path.parent.iterdir()] == ["offset_curve.csv"]  # no temporary file left
