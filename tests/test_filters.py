"""Temporal filters (strasnet.inference.filters) and their metrics, against hand computations and
analytic responses: One-Euro's first steps, an exponential smoother's phase delay, a Kalman
filter on a noisy constant velocity, gating, re-initialisation and the reset after a gap."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from strasnet.errors import UserError
from strasnet.inference.filter_metrics import FILTER_CONF, filter_metrics, lag_frames, load_filter_config
from strasnet.inference.filters import KalmanFilter, NoFilter, OneEuroFilter, apply_filter, make_filter
from strasnet.robot.config import default_robot

FPS = 25.0


def test_one_euro_first_steps_by_hand():
    f = OneEuroFilter(1, min_cutoff=1.0, beta=0.5, d_cutoff=1.0)
    assert f.update(0.0, [0.0])[0] == 0.0  # the first sample passes through
    # t = 0.1 s, z = 1: dx = 10 /s; alpha_d = 0.1 / (0.1 + 1 / (2 pi)) = 0.385870; dx_hat = 3.85870;
    # f_c = 1 + 0.5 * 3.85870 = 2.92935 Hz; alpha = 0.1 / (0.1 + 1 / (2 pi 2.92935)) = 0.647957
    assert f.update(0.1, [1.0])[0] == pytest.approx(0.647957, abs=1e-5)
    # t = 0.2 s, z = 1: dx = (1 - 0.647957) / 0.1 = 3.52043; dx_hat = 0.385870 * 3.52043 +
    # 0.614130 * 3.85870 = 3.72817; f_c = 2.86408 Hz; alpha = 0.642801; x = 0.642801 + 0.357199 * 0.647957
    assert f.update(0.2, [1.0])[0] == pytest.approx(0.874251, abs=1e-5)


def test_one_euro_without_beta_lags_a_sinusoid_by_the_smoothers_phase_delay():
    """beta = 0: x_t = a z_t + (1 - a) x_(t-1), whose phase at w rad/frame is
    atan((1 - a) sin w / (1 - (1 - a) cos w)); the measured lag must be that delay."""
    hz, dt = 0.5, 1 / FPS
    t = np.arange(int(20 * FPS)) * dt
    z = 10 * np.sin(2 * np.pi * hz * t)[:, None]
    y = apply_filter(OneEuroFilter(1, min_cutoff=1.0, beta=0.0), t, z)
    a = dt / (dt + 1 / (2 * np.pi * 1.0))
    w = 2 * np.pi * hz * dt
    delay_s = np.arctan2((1 - a) * np.sin(w), 1 - (1 - a) * np.cos(w)) / (2 * np.pi * hz)
    keep = t > 2.0  # past the start-up transient
    m = filter_metrics(t[keep], z[keep], z[keep], y[keep])["j0"]
    assert m["lag_s"] == pytest.approx(delay_s, abs=0.003)  # 0.143 s
    assert m["mae_raw"] == 0.0


def test_filter_metrics_on_a_known_shift_and_offset():
    dt = 1 / FPS
    t = np.arange(200) * dt
    truth = np.sin(2 * np.pi * 0.3 * t)
    late = np.sin(2 * np.pi * 0.3 * (t - 3 * dt))  # exactly 3 frames late
    m = filter_metrics(t, np.c_[truth, truth], np.c_[truth + 0.5, truth - 0.25], np.c_[late, truth], ["a", "b"])
    assert m["a"]["lag_s"] == pytest.approx(3 * dt, abs=1e-3)
    assert m["b"]["lag_s"] == pytest.approx(0.0, abs=1e-9)
    assert m["a"]["mae_raw"] == pytest.approx(0.5) and m["b"]["mae_raw"] == pytest.approx(0.25)
    assert m["b"]["mae_filtered"] == 0.0
    early = np.sin(2 * np.pi * 0.3 * (t + 2 * dt))
    assert lag_frames(truth, early, 5) == pytest.approx(-2.0, abs=0.01)


def _constant_velocity(rng, frames=250, sigma=1.0):
    t = np.arange(frames) / FPS
    truth = np.c_[2 + 3 * t, -1 - 0.5 * t]  # (T, 2) two joints, units/s 3 and -0.5
    return t, truth, truth + rng.normal(0, sigma, truth.shape)


def test_kalman_reduces_the_error_of_a_noisy_constant_velocity():
    t, truth, z = _constant_velocity(np.random.default_rng(0))
    f = KalmanFilter(2, measurement_std=1.0, accel_noise=0.1, velocity_std0=10.0)
    y = apply_filter(f, t, z)
    settled = t > 1.0
    raw_mae = np.abs(z - truth)[settled].mean()
    assert raw_mae == pytest.approx(np.sqrt(2 / np.pi), rel=0.1)  # E|N(0, 1)|
    assert np.abs(y - truth)[settled].mean() < 0.3 * raw_mae
    assert f.v == pytest.approx([3.0, -0.5], abs=0.3)
    assert f.rejected.sum() == 0 and f.resets == 0


def test_a_20_sigma_outlier_is_gated_and_a_real_jump_is_followed():
    t, truth, z = _constant_velocity(np.random.default_rng(1))
    z[100, 0] += 20.0
    f = KalmanFilter(2, measurement_std=1.0, accel_noise=0.1, gate=4.0, max_rejections=5)
    y = apply_filter(f, t, z)
    assert abs(y[100, 0] - truth[100, 0]) < 1.0  # the prediction stood
    assert f.rejected.tolist() == [1, 0] and f.reinitialised.tolist() == [0, 0]

    t, truth, z = _constant_velocity(np.random.default_rng(2))
    z[100:, 0] += 50.0  # the joint really moved
    f = KalmanFilter(2, measurement_std=1.0, accel_noise=0.1, gate=4.0, max_rejections=5)
    y = apply_filter(f, t, z)
    assert np.all(np.abs(y[100:104, 0] - truth[100:104, 0]) < 1.5)  # 4 rejections: still coasting
    assert y[104, 0] == z[104, 0]  # the 5th in a row: restarted on the measurement
    assert f.reinitialised.tolist() == [1, 0] and f.rejected.tolist() == [5, 0]
    assert np.abs(y[130:, 0] - truth[130:, 0] - 50).mean() < 0.6  # and tracks the new level


def test_a_gap_resets_every_filter_and_time_must_increase():
    for f in (KalmanFilter(1, max_gap_s=0.5), OneEuroFilter(1, max_gap_s=0.5), NoFilter(1, max_gap_s=0.5)):
        for i in range(10):
            f.update(i / FPS, [float(i)])
        assert f.update(9 / FPS + 1.0, [100.0])[0] == 100.0  # 1 s gap: starts afresh
        assert f.resets == 1
        with pytest.raises(ValueError, match="must increase"):
            f.update(9 / FPS + 1.0, [100.0])


def test_kalman_uses_the_per_frame_std():
    """Frames alternately precise (std 0.05) and poor (std 2): told each frame's std, the filter
    leans on the precise ones and beats the same filter told one std for all."""
    rng = np.random.default_rng(3)
    t, truth, _ = _constant_velocity(rng, frames=200)
    std = np.where((np.arange(200) % 2 == 0)[:, None], 0.05, 2.0) * np.ones((1, 2))  # (T, 2)
    z = truth + rng.normal(size=truth.shape) * std
    told = apply_filter(KalmanFilter(2, accel_noise=1.0), t, z, std=std)
    rms = float(np.sqrt(np.mean(std ** 2)))
    untold = apply_filter(KalmanFilter(2, measurement_std=rms, accel_noise=1.0), t, z)
    settled = t > 1.0
    assert np.abs(told - truth)[settled].mean() < 0.5 * np.abs(untold - truth)[settled].mean()
    assert np.abs(told - truth)[settled].mean() < 0.1


def test_make_filter_resolves_kinds_and_refuses_mistakes():
    robot = default_robot()
    kinds, n = robot.joints.kinds, robot.n_joints
    built = {p.stem: make_filter(load_filter_config(p.stem)["name"], load_filter_config(p.stem), n, kinds)
             for p in sorted(FILTER_CONF.glob("*.yaml"))}
    assert set(built) == {"none", "one_euro", "kalman"}
    assert isinstance(built["none"], NoFilter) and isinstance(built["one_euro"], OneEuroFilter)
    cfg = yaml.safe_load((FILTER_CONF / "kalman.yaml").read_text())
    expected = [cfg["measurement_std"][k] for k in kinds]  # stras: t r b t r b
    assert built["kalman"].measurement_std.tolist() == expected == [2.0, 5.0, 0.3, 2.0, 5.0, 0.3]
    assert make_filter("one_euro", {"beta": [0.1] * n}, n).beta.tolist() == [0.1] * n
    for name, params, kk, match in [
        ("median", {}, kinds, "unknown; choose one of none, one-euro, kalman"),
        ("kalman", {"gain": 1.0}, kinds, r"unknown parameter\(s\) \['gain'\]"),
        ("kalman", {"measurement_std": {"t": 1.0}}, kinds, r"no value for joint kind\(s\) \['b', 'r'\]"),
        ("one-euro", {"beta": {"t": 1, "r": 1, "b": 1}}, None, "joint kinds are unknown"),
        ("one-euro", {"beta": [1.0, 2.0]}, kinds, "6 values needed"),
        ("one-euro", {"min_cutoff": 0.0}, kinds, "must be > 0"),
    ]:
        with pytest.raises(UserError, match=match):
            make_filter(name, params, n, kk)


def test_no_filter_is_the_identity():
    z = np.random.default_rng(4).normal(size=(20, 3))
    assert np.array_equal(apply_filter(make_filter("none", None, 3), np.arange(20) / FPS, z), z)
