"""Projection against OpenCV: ``cv2.projectPoints`` for the maths, ``cv2.resize`` for pixel
centres."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
import torch

from strasnet.robot.camera import distort_normalised, project
from strasnet.robot.config import Camera, default_robot

CAMERA = default_robot().camera
STRAS_DIST = (-0.392, 0.171, 0.001, 0.0002, -0.038)


def points_in_front(n: int = 500, seed: int = 0, max_tan: float = 1.2) -> np.ndarray:
    """Random camera-frame points [mm] between the near plane and 200 mm, within a cone."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(CAMERA.near, 200.0, n)
    xy = rng.uniform(-max_tan, max_tan, (n, 2)) * z[:, None]
    return np.column_stack([xy, z])


def cv2_project(p: np.ndarray, camera: Camera, dist=None) -> np.ndarray:
    d = np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64)
    uv, _ = cv2.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.matrix, d)
    return uv.reshape(-1, 2)


def test_stras_camera_values():
    assert (CAMERA.width, CAMERA.height) == (760, 570)
    assert CAMERA.dist == pytest.approx(STRAS_DIST)
    np.testing.assert_array_equal(
        CAMERA.matrix, [[428.42, 0.0, 393.85], [0.0, 417.50, 274.88], [0.0, 0.0, 1.0]]
    )


def test_matrix_is_the_pinhole_of_project():
    p = points_in_front()
    hom = p @ CAMERA.matrix.T
    uv = project(torch.from_numpy(p), CAMERA).numpy()
    np.testing.assert_allclose(uv, hom[:, :2] / hom[:, 2:], atol=1e-9)
    # The optical axis hits the principal point.
    on_axis = project(torch.tensor([0.0, 0.0, 50.0], dtype=torch.float64), CAMERA)
    np.testing.assert_allclose(on_axis.numpy(), [CAMERA.cx, CAMERA.cy])


def test_project_matches_opencv_without_distortion():
    p = points_in_front(seed=1)
    uv = project(torch.from_numpy(p), CAMERA, distortion=False).numpy()
    np.testing.assert_allclose(uv, cv2_project(p, CAMERA), atol=1e-8)


@pytest.mark.parametrize(
    "dist",
    [
        STRAS_DIST,
        (-0.392, 0.171, 0.001, 0.0002),  # 4 coefficients: k3 = 0
        (0.1, -0.05, -0.002, 0.003, 0.01, 0.02, -0.01, 0.005),  # rational model
    ],
)
def test_project_matches_opencv_with_distortion(dist):
    cam = replace(CAMERA, dist=tuple(dist))
    p = points_in_front(seed=2)
    uv = project(torch.from_numpy(p), cam, distortion=True).numpy()
    np.testing.assert_allclose(uv, cv2_project(p, cam, dist), atol=1e-7)


def test_default_distortion_of_project_is_off():
    p = torch.from_numpy(points_in_front(seed=3))
    assert torch.equal(project(p, CAMERA), project(p, CAMERA, distortion=False))
    assert not torch.allclose(project(p, CAMERA), project(p, CAMERA, distortion=True))


def test_project_batches_and_float32():
    p = torch.from_numpy(points_in_front(24, seed=4)).reshape(2, 3, 4, 3)
    uv = project(p, CAMERA, distortion=True)
    assert uv.shape == (2, 3, 4, 2)
    torch.testing.assert_close(uv.reshape(-1, 2), project(p.reshape(-1, 3), CAMERA, True))
    uv32 = project(p.float(), CAMERA, distortion=True)
    assert uv32.dtype == torch.float32
    torch.testing.assert_close(uv32.double(), uv, atol=1e-3, rtol=0)


@pytest.mark.parametrize("size", [(570, 760), (285, 380), (96, 128), (64, 80), (100, 100)])
@pytest.mark.parametrize("distortion", [False, True])
def test_resized_camera_is_the_pixel_map_of_the_native_one(size, distortion):
    h, w = size
    small = CAMERA.resized(h, w)
    assert (small.height, small.width) == (h, w)
    assert small.dist == CAMERA.dist and small.near == CAMERA.near
    p = torch.from_numpy(points_in_front(seed=5))
    uv = project(p, CAMERA, distortion).numpy()
    scale = np.array([w / CAMERA.width, h / CAMERA.height])
    mapped = (uv + 0.5) * scale - 0.5
    np.testing.assert_allclose(project(p, small, distortion).numpy(), mapped, atol=1e-9)
    # The image borders map onto each other: edge -0.5 -> -0.5 and W - 0.5 -> w - 0.5.
    native_edges = np.array([[-0.5, -0.5], [CAMERA.width - 0.5, CAMERA.height - 0.5]])
    edges = (native_edges + 0.5) * scale - 0.5
    np.testing.assert_allclose(edges, [[-0.5, -0.5], [w - 0.5, h - 0.5]])


def test_pixel_centre_convention_agrees_with_cv2_resize():
    """A 2 x 2 block of native pixels centred at u = 2j + 0.5 becomes pixel j after halving;
    the resized camera puts the point that projected there at u' = j too."""
    img = np.zeros((CAMERA.height, CAMERA.width), np.float32)
    j, i = 123, 77
    img[2 * i : 2 * i + 2, 2 * j : 2 * j + 2] = 1.0
    half = cv2.resize(img, (CAMERA.width // 2, CAMERA.height // 2), interpolation=cv2.INTER_AREA)
    assert np.unravel_index(np.argmax(half), half.shape) == (i, j) and half[i, j] == 1.0
    # The camera ray through the native block centre (2j + 0.5, 2i + 0.5).
    z = 80.0
    x = (2 * j + 0.5 - CAMERA.cx) / CAMERA.fx * z
    y = (2 * i + 0.5 - CAMERA.cy) / CAMERA.fy * z
    uv = project(torch.tensor([x, y, z], dtype=torch.float64), CAMERA.resized(285, 380))
    np.testing.assert_allclose(uv.numpy(), [j, i], atol=1e-9)


def test_distort_normalised_identity_and_gradients():
    xn = torch.linspace(-0.8, 0.8, 7, dtype=torch.float64)
    yn = torch.linspace(0.5, -0.5, 7, dtype=torch.float64)
    xd, yd = distort_normalised(xn, yn, (0.0,) * 5)
    assert torch.equal(xd, xn) and torch.equal(yd, yn)
    p = torch.from_numpy(points_in_front(6, seed=6)).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda q: project(q, CAMERA, distortion=True), (p,))
