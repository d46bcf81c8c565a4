"""Overlays (render/overlay.py, render/outline.py): the masks against both renderers (IoU), the
projected centre line and tip against cv2.projectPoints, the blending arithmetic, the legend."""

from __future__ import annotations


import cv2
import numpy as np
import pytest
import torch

from strasnet.render.outline import instrument_outlines, project_pixels
from strasnet.render.overlay import (
    MEASURED_COLOR,
    PREDICTED_COLOR,
    draw_instruments,
    draw_legend,
    instrument_masks,
    rasterise,
)
from strasnet.render.soft import SoftRenderer
from strasnet.robot.config import default_robot
from strasnet.robot.kinematics import forward_kinematics


@pytest.fixture(scope="module")
def robot():
    return default_robot()


def joints(robot, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return robot.joints.lower + rng.random((n, robot.n_joints)) * robot.joints.span


def ious(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU per (frame, instrument) where either mask is non-empty."""
    inter, union = (a & b).sum((-2, -1)), (a | b).sum((-2, -1))
    return inter[union > 0] / union[union > 0]


@pytest.mark.parametrize("distortion, least", [(False, 0.995), (True, 0.98)])
def test_masks_match_the_soft_renderer(robot, distortion, least):
    h, w = 96, 128
    k = joints(robot, 6, seed=0)
    ref = SoftRenderer(robot, h, w, distortion=distortion).hard(torch.from_numpy(k)).numpy()
    cam = robot.camera.resized(h, w)
    ours = np.stack([instrument_masks(kk, robot, cam, distortion=distortion) for kk in k])
    iou = ious(ours, ref)
    assert len(iou) >= 8 and iou.mean() >= least and iou.min() >= least - 0.05, iou


def test_masks_match_the_reference_renderer(robot):
    from strasnet.render.reference import ReferenceRenderer  # VTK: only where asked for

    h, w = 96, 128
    k = joints(robot, 4, seed=1)
    with ReferenceRenderer(robot, h, w, supersample=1) as ref:
        masks = ref.render_batch(k).masks
    cam = robot.camera.resized(h, w)
    ours = np.stack([instrument_masks(kk, robot, cam) for kk in k])
    assert ious(ours, masks).mean() >= 0.97


def test_rasterise_keeps_the_pixel_centres_inside():
    # a square with corners off the pixel grid: centres (u, v) with 2.3 <= u <= 5.7, 1.5 < v < 4.2
    square = np.array([[[2.3, 1.5001], [5.7, 1.5001], [5.7, 4.2], [2.3, 4.2]]])
    m = rasterise([square], 8, 8)
    expect = np.zeros((8, 8), bool)
    expect[2:5, 3:6] = True
    assert np.array_equal(m, expect)
    # clipped at the image and outside it
    assert rasterise([square - 100.0], 8, 8).sum() == 0
    assert rasterise([square + [[4.0, 0.0]]], 8, 8)[2:5].sum(1).tolist() == [1, 1, 1]  # u = 7 only


@pytest.mark.parametrize("distortion", [False, True])
def test_centreline_and_tip_are_cv2_projections(robot, distortion):
    cam = robot.camera
    dist = np.array(cam.dist) if distortion else np.zeros(5)
    for k in joints(robot, 5, seed=2):
        cl = forward_kinematics(torch.from_numpy(k), robot)
        outlines = instrument_outlines(k, robot, cam, distortion=distortion)
        for i, o in enumerate(outlines):
            pts = cl.points[i].numpy()[cl.valid[i].numpy()]
            _, seen = project_pixels(pts, cam, distortion)
            if not seen.any():
                continue
            truth, _ = cv2.projectPoints(pts[seen], np.zeros(3), np.zeros(3), cam.matrix, dist)
            vertices = np.concatenate(o.centreline)
            gap = np.linalg.norm(truth[:, 0, None, :] - vertices[None], axis=-1).min(1)
            assert gap.max() < 1e-6  # every seen knot is a vertex of the drawn centre line
            if seen[-1]:
                assert np.allclose(o.tip, truth[-1, 0], atol=1e-6)


def test_project_pixels_is_cv2_inside_the_fold(robot):
    cam = robot.camera
    rng = np.random.default_rng(3)
    pts = np.concatenate([rng.uniform(-30, 30, (200, 2)), rng.uniform(20, 80, (200, 1))], axis=1)
    uv, seen = project_pixels(pts, cam, distortion=True)
    truth, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.matrix, np.array(cam.dist))
    assert seen.sum() > 150
    assert np.abs(uv[seen] - truth[seen, 0]).max() < 1e-6


def test_draw_blends_the_silhouette_and_leaves_the_rest(robot):
    h, w = 192, 256
    cam = robot.camera.resized(h, w)
    k = joints(robot, 1, seed=4)[0]
    rng = np.random.default_rng(5)
    image = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    before = image.copy()
    out = draw_instruments(image, k, robot, cam, color=(10, 200, 30), alpha=0.25, outline=False,
                           centreline=False, tip=False)
    assert np.array_equal(image, before) and out.shape == image.shape and out.dtype == np.uint8
    union = instrument_masks(k, robot, cam).any(0)
    assert union.sum() > 100
    expect = np.round(0.75 * image[union].astype(np.float32) + 0.25 * np.float32([10, 200, 30]))
    assert np.abs(out[union].astype(int) - expect).max() <= 1
    assert np.array_equal(out[~union], image[~union])


def test_draw_centreline_tip_and_outline(robot):
    h, w = 192, 256
    cam = robot.camera.resized(h, w)
    k = joints(robot, 1, seed=6)[0]
    black = np.zeros((h, w, 3), np.uint8)
    lines = draw_instruments(black, k, robot, cam, color=(0, 255, 0), silhouette=False, outline=False,
                             tip=False, thickness=1)
    o = instrument_outlines(k, robot, cam)
    inside = [p for line in (c for oi in o for c in oi.centreline) for p in line
              if 1 <= p[0] < w - 1 and 1 <= p[1] < h - 1]
    assert inside, "the sample joints should show a centre line"
    for u, v in inside:
        assert lines[int(round(v)), int(round(u)), 1] > 100  # every vertex is drawn on
    assert lines[..., [0, 2]].max() == 0  # in the colour asked for
    edges = draw_instruments(black, k, robot, cam, color=(255, 0, 0), silhouette=False, centreline=False,
                             tip=False, thickness=1)[..., 0] > 0
    masks = instrument_masks(k, robot, cam)
    border = masks.any(0) & ~cv2.erode(masks.any(0).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    assert (edges & border).sum() >= 0.8 * border.sum()  # the outline follows the silhouette's edge
    with pytest.raises(ValueError, match="camera is"):
        draw_instruments(black, k, robot, robot.camera)
    with pytest.raises(ValueError, match="RGB uint8"):
        draw_instruments(black[..., 0], k, robot)


def test_legend_draws_a_key_in_its_corner():
    image = np.full((300, 400, 3), 200, np.uint8)
    out = draw_legend(image, [("predicted", PREDICTED_COLOR), ("measured k_s", MEASURED_COLOR)])
    changed = (out != image).any(-1)
    rows, cols = np.nonzero(changed)
    assert rows.max() < 150 and cols.max() < 200  # top-left only
    assert (out.reshape(-1, 3) == PREDICTED_COLOR).all(-1).any()
    assert (out.reshape(-1, 3) == MEASURED_COLOR).all(-1).any()
    right = draw_legend(image, corner="bottom-right")
    assert (right != image).any(-1)[150:, 200:].sum() == (right != image).any(-1).sum()
