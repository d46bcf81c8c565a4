"""Soft MSE L_a (paper eq. 1): hand values, MSE at t = 0, the flat band, gradients, per-joint t, t in
multiples of the noise."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from strasnet.losses.soft_mse import SoftMSELoss, soft_mse, tolerance_per_joint, tolerance_physical
from strasnet.robot.config import default_robot


def test_hand_computed_value():
    k_hat = torch.tensor([[0.1, 0.5, 0.9]])
    k_s = torch.tensor([[0.3, 0.5, 0.5]])
    # squared errors 0.04, 0, 0.16; minus t^2 = 0.01 -> 0.03, -0.01 -> 0, 0.15; mean over 3 = 0.06
    torch.testing.assert_close(soft_mse(k_hat, k_s, 0.1), torch.tensor(0.06))


def test_zero_tolerance_is_mse():
    k_hat, k_s = torch.rand(5, 6), torch.rand(5, 6)
    torch.testing.assert_close(soft_mse(k_hat, k_s, 0.0), F.mse_loss(k_hat, k_s))
    torch.testing.assert_close(SoftMSELoss()(k_hat, k_s), F.mse_loss(k_hat, k_s))


def test_zero_inside_the_band_with_zero_gradient():
    k_s = torch.rand(4, 6)
    k_hat = (k_s + 0.09 * (2 * torch.rand(4, 6) - 1)).requires_grad_(True)  # |error| < 0.09 < t
    loss = soft_mse(k_hat, k_s, 0.1)
    loss.backward()
    assert loss.item() == 0.0
    assert torch.equal(k_hat.grad, torch.zeros_like(k_hat))


def test_gradient_on_the_band_edge_is_zero():
    k_s = torch.zeros(1, 2, dtype=torch.float64)
    k_hat = torch.tensor([[0.25, -0.25]], dtype=torch.float64, requires_grad=True)  # exactly |e| = t
    soft_mse(k_hat, k_s, 0.25).backward()
    assert torch.equal(k_hat.grad, torch.zeros_like(k_hat))


def test_gradient_outside_the_band_is_analytic():
    t = 0.05
    k_s = torch.rand(3, 6, dtype=torch.float64)
    sign = torch.where(torch.rand(3, 6) > 0.5, 1.0, -1.0).double()
    k_hat = (k_s + sign * (t + 0.1 + torch.rand(3, 6, dtype=torch.float64))).requires_grad_(True)
    soft_mse(k_hat, k_s, t).backward()
    n = k_hat.numel()
    torch.testing.assert_close(k_hat.grad, 2 * (k_hat.detach() - k_s) / n)


def test_mixed_gradient_and_gradcheck():
    """Inside the band: 0; outside: 2 (k_hat - k_s) / n; and autograd agrees with finite differences."""
    t = torch.tensor(0.2, dtype=torch.float64)
    k_s = torch.zeros(1, 4, dtype=torch.float64)
    k_hat = torch.tensor([[0.1, -0.15, 0.5, -0.7]], dtype=torch.float64, requires_grad=True)
    soft_mse(k_hat, k_s, t).backward()
    expected = torch.tensor([[0.0, 0.0, 2 * 0.5 / 4, 2 * -0.7 / 4]], dtype=torch.float64)
    torch.testing.assert_close(k_hat.grad, expected)
    assert torch.autograd.gradcheck(lambda k: soft_mse(k, k_s, t), (k_hat.detach().requires_grad_(True),))


def test_per_joint_tolerance_broadcasts():
    rng = np.random.default_rng(0)
    k_hat_np, k_s_np = rng.random((7, 6)), rng.random((7, 6))
    t_np = np.array([0.05, 0.1, 0.2, 0.3, 0.0, 0.15])
    expected = np.mean(np.maximum((k_s_np - k_hat_np) ** 2 - t_np[None, :] ** 2, 0.0))  # numpy, by hand
    k_hat, k_s = torch.from_numpy(k_hat_np), torch.from_numpy(k_s_np)
    for t in (t_np, t_np.tolist(), torch.from_numpy(t_np)):
        torch.testing.assert_close(soft_mse(k_hat, k_s, t), torch.tensor(expected, dtype=torch.float64))
    module_value = SoftMSELoss(t_np).double()(k_hat, k_s)
    torch.testing.assert_close(module_value, torch.tensor(expected, dtype=torch.float64))
    per = soft_mse(k_hat, k_s, t_np, reduction="none")
    assert per.shape == (7, 6)
    torch.testing.assert_close(per[:, 4], (k_s[:, 4] - k_hat[:, 4]) ** 2)  # t = 0 on that joint


def test_module_tolerance_follows_dtype_and_is_in_state_dict():
    loss = SoftMSELoss([0.1] * 6)
    assert loss.double().tolerance.dtype == torch.float64
    assert "tolerance" in loss.state_dict()


def test_bad_arguments_are_refused():
    k = torch.rand(2, 6)
    with pytest.raises(ValueError, match="tolerance"):
        soft_mse(k, k, [0.1, 0.2])  # neither scalar nor per joint
    with pytest.raises(ValueError, match=">= 0"):
        soft_mse(k, k, -0.1)
    with pytest.raises(ValueError, match="differ"):
        soft_mse(k, torch.rand(2, 5))
    with pytest.raises(ValueError, match="reduction"):
        soft_mse(k, k, 0.1, reduction="max")
    with pytest.raises(ValueError, match="tolerance"):
        SoftMSELoss(-1.0)
    with pytest.raises(ValueError, match="SoftMSELoss: tolerance of shape"):
        SoftMSELoss([0.1] * 6)(torch.rand(2, 4), torch.rand(2, 4))


def test_tolerance_physical_is_t_times_span():
    joints = default_robot().joints
    span = np.asarray(joints.upper) - np.asarray(joints.lower)
    np.testing.assert_allclose(tolerance_physical(0.1, joints), 0.1 * span)
    t = np.linspace(0.05, 0.3, 6)
    np.testing.assert_allclose(tolerance_physical(torch.from_numpy(t), joints), t * span)
    # a normalised tolerance back through denormalise: lower + t * span - lower
    shift = joints.denormalise(t) - joints.denormalise(np.zeros(6))
    np.testing.assert_allclose(tolerance_physical(t, joints), shift)
    with pytest.raises(ValueError, match="tolerance"):
        tolerance_physical([0.1, 0.2], joints)


def test_a_tolerance_in_noise_units_is_t_sigma_over_the_range():
    joints = default_robot().joints
    np.testing.assert_allclose(tolerance_per_joint(0.1, "range", joints), np.full(6, 0.1))
    t = tolerance_per_joint(0.49, "noise", joints)
    # conf/robot/stras.yaml by hand: right_t sigma 4 mm over its range -1..47 mm; left_t 8 mm over -15..24
    assert t[joints.names.index("right_t")] == pytest.approx(0.49 * 4.0 / 48.0)
    assert t[joints.names.index("left_t")] == pytest.approx(0.49 * 8.0 / 39.0)
    # back in physical units it is t * sigma on every joint
    np.testing.assert_allclose(tolerance_physical(t, joints), 0.49 * joints.noise_sigma)
    np.testing.assert_array_equal(tolerance_per_joint(0.0, "noise", joints), np.zeros(6))


def test_a_tolerance_in_noise_units_needs_every_sigma_and_a_known_unit():
    from dataclasses import replace

    joints = default_robot().joints
    no_noise = replace(joints, noise_sigma=np.where(np.arange(6) == 3, 0.0, joints.noise_sigma))
    with pytest.raises(ValueError, match="noise_sigma > 0 for every joint; missing or 0: right_t"):
        tolerance_per_joint(0.5, "noise", no_noise)
    with pytest.raises(ValueError, match="tolerance_unit: expected one of range, noise, got 'sigma'"):
        tolerance_per_joint(0.5, "sigma", joints)
    with pytest.raises(ValueError, match="tolerance: must be >= 0"):
        tolerance_per_joint(-0.1, "range", joints)


def test_a_task_in_noise_units_lets_each_joint_off_by_its_own_band():
    """L_a of a BaselineTask with tolerance_unit=noise: an offset of 0.45 sigma on every joint is
    free, 0.55 sigma costs on every joint; with the same t in range units the right joints
    (whose sigma is a smaller share of their range) would be free at far larger offsets."""
    from strasnet.tasks.baseline import BaselineTask
    from strasnet.tasks.checkpoint import describe

    robot = default_robot()
    task = BaselineTask(robot.to_dict(), (32, 40), tolerance=0.49, tolerance_unit="noise",
                        regressor={"backbone": "resnet18", "cut": "layer1", "head_channels": 8, "head_hidden": [8, 8]})
    sigma_norm = torch.tensor(robot.joints.noise_sigma / robot.joints.span, dtype=torch.float32)
    k_s = torch.full((1, 6), 0.5)
    for j in range(6):
        inside, outside = k_s.clone(), k_s.clone()
        inside[0, j] += 0.45 * sigma_norm[j]
        outside[0, j] += 0.55 * sigma_norm[j]
        assert task.loss_a(inside, k_s).item() == 0.0
        assert task.loss_a(outside, k_s).item() > 0.0
    info = task.describe()
    assert info["method"] == "bsup_soft_ks" and info["tolerance_unit"] == "noise"
    np.testing.assert_allclose(info["tolerance_joints"], 0.49 * sigma_norm.numpy(), rtol=1e-6)
    assert describe(info) == "a BSupSoftK_s checkpoint (BaselineTask, t=0.49 sigma)"
    assert BaselineTask(robot.to_dict(), (32, 40), tolerance=0.0, tolerance_unit="noise",
                        regressor={"backbone": "resnet18", "cut": "layer1", "head_channels": 8, "head_hidden": [8, 8]}).method == "bsup_ks"
