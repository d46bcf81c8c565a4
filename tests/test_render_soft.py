"""The soft rasteriser: shapes and range, gradients (gradcheck in float64), the 0.5 level set, and
agreement with the VTK reference renderer (mean IoU over configurations sampled uniformly in the
robot's joint ranges)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from strasnet.render.distortion import fold_radius, undistortion_grid
from strasnet.render.soft import SoftRenderer
from strasnet.robot.camera import distort_normalised
from strasnet.robot.config import default_robot, robot_from_dict


@pytest.fixture(scope="module")
def robot():
    return default_robot()


def random_joints(robot, n: int, seed: int) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    return torch.from_numpy(robot.joints.lower + rng.random((n, robot.n_joints)) * robot.joints.span)


def mid_joints(robot) -> torch.Tensor:
    k = torch.from_numpy((robot.joints.lower + robot.joints.upper) / 2)
    k[0::3] = torch.where(k[0::3].abs() < 1, k[0::3] + 2, k[0::3])  # keep t off the kink at 0
    return k


def mean_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Mean IoU over (config, instrument) pairs where either mask is non-empty."""
    inter = (a & b).sum((-2, -1))
    union = (a | b).sum((-2, -1))
    return float((inter[union > 0] / union[union > 0]).mean())


def test_shapes_range_and_dtype(robot):
    soft = SoftRenderer(robot, 24, 32)
    k = random_joints(robot, 3, seed=0).float()
    m = soft(k)
    assert m.shape == (3, 2, 24, 32) and m.dtype == torch.float32
    assert m.min() >= 0 and m.max() <= 1 and torch.isfinite(m).all()
    assert soft(k.double()).dtype == torch.float64
    with pytest.raises(ValueError, match="left_t"):
        soft(k[:, :5])
    with pytest.raises(ValueError, match=r"\(B, 6\)"):
        soft(k[0])


def test_hard_masks_are_the_half_level_and_ignore_sharpness(robot):
    k = random_joints(robot, 4, seed=1).float()
    blunt, sharp = SoftRenderer(robot, 48, 64, sharpness=0.5), SoftRenderer(robot, 48, 64, sharpness=20)
    assert torch.equal(blunt.hard(k), sharp.hard(k))
    assert torch.equal(sharp.hard(k), sharp(k) > 0.5)
    # a higher sharpness is closer to binary
    assert (sharp(k) - sharp.hard(k).float()).abs().mean() < (blunt(k) - blunt.hard(k).float()).abs().mean()


def test_gradcheck_float64(robot):
    soft = SoftRenderer(robot, 12, 16, sharpness=0.7)
    k = mid_joints(robot)[None].clone().requires_grad_(True)
    assert soft(k).detach().amax() > 0.5  # something is drawn
    assert torch.autograd.gradcheck(soft, (k,), eps=1e-6, atol=1e-5, rtol=1e-3)


def test_every_joint_of_a_visible_instrument_gets_a_gradient(robot):
    soft = SoftRenderer(robot, 48, 64)
    k = random_joints(robot, 8, seed=2).float().requires_grad_(True)
    m = soft(k)
    target = soft(random_joints(robot, 8, seed=3).float()).detach()
    ((m - target) ** 2).mean().backward()
    assert torch.isfinite(k.grad).all()
    assert (k.grad.abs().sum(0) > 0).all()


def test_retracted_instrument_is_empty(robot):
    soft = SoftRenderer(robot, 24, 32)
    k = mid_joints(robot)[None].float()
    k[0, 0] = -500.0
    m = soft(k)
    assert m[0, 0].max() < 1e-6 and m[0, 1].max() > 0.5


def test_undistortion_inverts_the_lens_model(robot):
    cam = robot.camera.resized(48, 64)
    x, y, ok = undistortion_grid(cam)
    assert 0.5 < ok.mean() < 1  # the STRAS model folds: the corners have no preimage
    xd, yd = distort_normalised(x[ok], y[ok], cam.dist)
    v, u = np.nonzero(ok)
    np.testing.assert_allclose(xd * cam.fx + cam.cx, u, atol=1e-6)
    np.testing.assert_allclose(yd * cam.fy + cam.cy, v, atol=1e-6)
    assert np.hypot(x[ok], y[ok]).max() < fold_radius(cam.dist)
    assert fold_radius([0.0, 0.0, 0.0, 0.0, 0.0]) == np.inf


# Agreement with the VTK reference (both draw the same capsules; the reference's polygons are
# within +-0.24 % of the radius, its pixels sampled at centres like the soft renderer's rays).
# Mean IoU measured with the seeds below: 64 x 80, 24 configs: 0.9989 (96 x 128: 0.9988);
# 570 x 760, 3 configs: 0.9986; 570 x 760, 20 configs (slow): 0.9984; with distortion, where the
# reference remaps an undistorted render: 96 x 128, 12 configs: 0.9879 (570 x 760: 0.9931).


def _agreement(robot, size, n, seed, distortion=False):
    from strasnet.render.reference import ReferenceRenderer

    k = random_joints(robot, n, seed)
    with ReferenceRenderer(robot, *size, distortion=distortion, supersample=1) as ref:
        expected = ref.render_batch(k.numpy()).masks
    got = SoftRenderer(robot, *size, distortion=distortion).hard(k.float()).numpy()
    return mean_iou(expected, got)


def test_agrees_with_reference_at_64x80(robot):
    assert _agreement(robot, (64, 80), 24, seed=10) >= 0.98  # measured 0.9989


def test_agrees_with_reference_at_570x760(robot):
    assert _agreement(robot, (570, 760), 3, seed=11) >= 0.98  # measured 0.9986


@pytest.mark.slow
def test_agrees_with_reference_at_570x760_many(robot):
    assert _agreement(robot, (570, 760), 20, seed=12) >= 0.98  # measured 0.9984


def test_agrees_with_reference_with_distortion(robot):
    assert _agreement(robot, (96, 128), 12, seed=13, distortion=True) >= 0.97  # measured 0.9879


def test_near_plane_clipping_matches_reference(robot):
    """An instrument whose channel starts behind the camera, in view: both renderers cut the
    capsules at z = near (the soft one by using only the visible part of each ray), and nothing
    is NaN. Measured IoU 0.998 (the tube fills 58 % of the view)."""
    cfg = robot.to_dict()
    cfg["instruments"][0]["exit"] = {"axis": [0.0, 1.0, 0.0], "angle_deg": 0.0, "translation": [0.0, 1.0, -30.0]}
    near_robot = robot_from_dict(cfg)
    k = mid_joints(near_robot)[None]
    k[0, 0:3] = torch.tensor([10.0, 0.0, 0.0])  # straight along the optical axis, through z = 0
    soft = SoftRenderer(near_robot, 48, 64)
    sd = soft.signed_distance(k.float())
    assert torch.isfinite(sd).all()
    from strasnet.render.reference import ReferenceRenderer

    with ReferenceRenderer(near_robot, 48, 64, supersample=1) as ref:
        expected = ref.render(k[0].numpy()).masks
    got = soft.hard(k.float())[0].numpy()
    assert expected[0].mean() > 0.5  # the tube fills the view from behind the near plane
    assert mean_iou(expected[None], got[None]) > 0.99
