"""The VTK reference renderer against independent truth: the camera model (``project``), the
analytic silhouette of a cylinder, and simple properties (retraction, determinism, appearance)."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from strasnet.render.appearance import Appearance
from strasnet.render.reference import ReferenceRenderer, opengl_projection
from strasnet.robot.camera import project
from strasnet.robot.config import default_robot
from strasnet.robot.kinematics import forward_kinematics

H, W = 144, 192  # small, but tubes are several pixels wide


@pytest.fixture(scope="module")
def robot():
    return default_robot()


@pytest.fixture(scope="module")
def renderer(robot):
    r = ReferenceRenderer(robot, H, W, supersample=2)
    yield r
    r.close()


def random_joints(robot, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return robot.joints.lower + rng.random((n, robot.n_joints)) * robot.joints.span


def mid_joints(robot) -> np.ndarray:
    return (robot.joints.lower + robot.joints.upper) / 2


def centreline(robot, k: np.ndarray):
    cl = forward_kinematics(torch.as_tensor(k, dtype=torch.float64), robot)
    return cl.points.numpy(), cl.section.numpy(), cl.valid.numpy()


def test_projection_matrix_lands_points_on_project_pixels(robot):
    """The OpenGL matrix (VTK eye frame x, -y, -z) + viewport mapping reproduce ``project``."""
    cam = robot.camera.resized(57, 76)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-30, 30, 50), rng.uniform(-20, 20, 50), rng.uniform(5, 90, 50)])
    eye = np.column_stack([pts[:, 0], -pts[:, 1], -pts[:, 2], np.ones(50)])
    clip = eye @ opengl_projection(cam, cam.near).T
    ndc = clip[:, :3] / clip[:, 3:]
    # window pixel coordinates of OpenGL: x_w = (ndc + 1) / 2 * W, pixel centres at +0.5
    u = (ndc[:, 0] + 1) / 2 * cam.width - 0.5
    v = (1 - ndc[:, 1]) / 2 * cam.height - 0.5  # rows counted from the top
    expected = project(torch.from_numpy(pts), cam).numpy()
    np.testing.assert_allclose(np.column_stack([u, v]), expected, atol=1e-9)
    assert np.all((ndc[:, 2] > -1) & (ndc[:, 2] < 1))  # between near and far


def test_outputs_have_documented_shapes_and_types(renderer, robot):
    out = renderer.render(mid_joints(robot))
    assert out.rgb.shape == (H, W, 3) and out.rgb.dtype == np.uint8
    assert out.masks.shape == (2, H, W) and out.masks.dtype == bool
    assert out.alpha.shape == (H, W) and out.alpha.dtype == np.float32
    assert 0 <= out.alpha.min() and out.alpha.max() <= 1
    union = out.masks.any(0)
    assert union.any()
    # premultiplied on black: no colour without coverage, full coverage inside the masks
    assert not out.rgb[out.alpha == 0].any()
    assert np.mean(out.alpha[union] > 0) > 0.99
    batch = renderer.render_batch(np.stack([mid_joints(robot)] * 2))
    assert batch.rgb.shape == (2, H, W, 3) and batch.masks.shape == (2, 2, H, W)
    assert np.array_equal(batch.masks[1], out.masks) and np.array_equal(batch.rgb[0], out.rgb)


@pytest.mark.parametrize("size", [(H, W), (570, 760)])
def test_centreline_points_are_inside_their_mask(robot, renderer, size):
    r = renderer if size == (H, W) else ReferenceRenderer(robot, *size, supersample=1)
    try:
        checked = 0
        for k in random_joints(robot, 4, seed=1):
            masks = r.render(k).masks
            pts, sec, valid = centreline(robot, k)
            for i in range(len(robot.instruments)):
                keep = valid[i] & (sec[i] <= 2) & (pts[i, :, 2] > robot.camera.near + 1)  # thick parts
                uv = project(torch.from_numpy(pts[i, keep]), r.camera).numpy()
                px = np.rint(uv).astype(int)
                inside = (px[:, 0] >= 0) & (px[:, 0] < r.width) & (px[:, 1] >= 0) & (px[:, 1] < r.height)
                assert masks[i, px[inside, 1], px[inside, 0]].all()
                checked += inside.sum()
        assert checked > 20
    finally:
        if r is not renderer:
            r.close()


def _in_image(px, cam) -> bool:
    return 0 <= px[0] < cam.width and 0 <= px[1] < cam.height


def _ray_distance(pixel_uv, cam, pts, valid):
    """Distance [mm] from the ray through a pixel centre to points densely sampled on a centre line."""
    ray = np.array([(pixel_uv[0] - cam.cx) / cam.fx, (pixel_uv[1] - cam.cy) / cam.fy, 1.0])
    ray /= np.linalg.norm(ray)
    a, b = pts[:-1][valid[:-1] & valid[1:]], pts[1:][valid[:-1] & valid[1:]]
    s = np.linspace(0, 1, 50)[:, None, None]
    samples = (a + s * (b - a)).reshape(-1, 3)
    along = samples @ ray
    return np.sqrt(np.maximum((samples**2).sum(1) - along**2, 0)), samples


def _cylinder_silhouette(c, axis, radius):
    """The two points of the circle (centre c, normal axis) on the cylinder's silhouette.

    The silhouette lies on the planes through the camera centre tangent to the cylinder: with
    n = cos t e1 + sin t e2 the surface normal, the point c + radius n is on it iff c . n = -radius.
    """
    e1 = np.cross(axis, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    p, q = c @ e1, c @ e2
    phi, half = np.arctan2(q, p), np.arccos(-radius / np.hypot(p, q))
    return [c + radius * (np.cos(t) * e1 + np.sin(t) * e2) for t in (phi + half, phi - half)]


def test_silhouette_edges_sit_on_the_tube_radius(robot):
    """Against the exact silhouette of straight sections (sheath, rigid): the image of a tangent
    plane of the cylinder through the camera centre. Pixel centres more than 0.35 px inside that
    line are in the mask, those more than 0.35 px outside are not (unless another part of the
    instrument is there), so the tube's width is right to 0.7 px."""
    r = ReferenceRenderer(robot, 285, 380, supersample=1)
    cam = r.camera
    n_inside = n_outside = 0
    try:
        for k in random_joints(robot, 6, seed=2):
            masks = r.render(k).masks
            pts, sec, valid = centreline(robot, k)
            for i, inst in enumerate(robot.instruments):
                r_max = max(s.diameter for s in inst.sections) / 2
                for s in (0, 2):
                    idx = np.flatnonzero((sec[i] == s) & valid[i])
                    if len(idx) < 2 or np.linalg.norm(pts[i, idx[-1]] - pts[i, idx[0]]) < 6:
                        continue
                    a, b = pts[i, idx[0]], pts[i, idx[-1]]
                    length = np.linalg.norm(b - a)
                    axis, radius = (b - a) / length, inst.sections[s].diameter / 2
                    ends_uv = project(torch.from_numpy(np.stack([a, b])), cam).numpy()
                    if np.linalg.norm(ends_uv[1] - ends_uv[0]) < 20:
                        continue  # seen end-on: the round caps are near everywhere
                    for f in (0.4, 0.6):
                        c = a + f * length * axis
                        if c[2] < 5:
                            continue
                        for edge in _cylinder_silhouette(c, axis, radius):
                            m = np.cross(edge, axis)  # normal of the tangent plane through 0
                            m *= np.sign(m @ c)  # positive on the tube's side
                            e_uv = project(torch.from_numpy(edge[None]), cam).numpy()[0]
                            du, dv = np.meshgrid(np.arange(-3, 4), np.arange(-3, 4))
                            px = np.rint(e_uv).astype(int) + np.column_stack([du.ravel(), dv.ravel()])
                            ray = np.column_stack(
                                [(px[:, 0] - cam.cx) / cam.fx, (px[:, 1] - cam.cy) / cam.fy, np.ones(len(px))]
                            )
                            grad = np.hypot(m[0] / cam.fx, m[1] / cam.fy)
                            inside_px = ray @ m / grad  # signed pixel distance to the silhouette line
                            along = np.abs((px - e_uv) @ (np.array([-m[1] / cam.fy, m[0] / cam.fx]) / grad))
                            for p, d_in, along_px in zip(px, inside_px, along):
                                if not _in_image(p, cam) or abs(d_in) < 0.35 or along_px > 2:
                                    continue
                                if d_in > 0:
                                    assert masks[i, p[1], p[0]], (k, i, s, p, d_in)
                                    n_inside += 1
                                    continue
                                dist, samples = _ray_distance(p, cam, pts[i], valid[i])
                                elsewhere = np.linalg.norm(samples - c, axis=1) > 3 * radius
                                if not (dist[elsewhere] < r_max + 0.01).any():
                                    assert not masks[i, p[1], p[0]], (k, i, s, p, d_in)
                                    n_outside += 1
    finally:
        r.close()
    assert n_inside >= 100 and n_outside >= 100


def test_instrument_pulled_into_its_channel_renders_nothing(renderer, robot):
    k = mid_joints(robot)
    k[0] = -500.0  # left instrument fully retracted
    out = renderer.render(k)
    assert not out.masks[0].any()
    assert out.masks[1].any()
    k[3] = -500.0
    out = renderer.render(k)
    assert not out.masks.any() and not out.rgb.any() and not out.alpha.any()


def test_same_joints_give_the_same_bytes(renderer, robot):
    k1, k2 = random_joints(robot, 2, seed=3)
    a = renderer.render(k1)
    renderer.render(k2)
    b = renderer.render(k1)
    assert a.rgb.tobytes() == b.rgb.tobytes()
    assert a.masks.tobytes() == b.masks.tobytes()
    assert a.alpha.tobytes() == b.alpha.tobytes()


def test_dark_sheaths_metallic_tips_and_highlights(robot):
    """The look of real STRAS frames: black glossy sheaths, bright grey tools at the tip.

    Metal pixels are found as those that change when every section is given the sheath's
    material. Writes the image to $STRASNET_RENDER_CHECK when set (to look at it)."""
    k = mid_joints(robot)
    with ReferenceRenderer(robot, 285, 380) as r:
        out = r.render(k)
    with ReferenceRenderer(robot, 285, 380, appearance=Appearance(by_section={})) as r:
        all_sheath = r.render(k)
    if os.environ.get("STRASNET_RENDER_CHECK"):
        import cv2

        cv2.imwrite(os.environ["STRASNET_RENDER_CHECK"], out.rgb[..., ::-1])
    assert np.array_equal(out.masks, all_sheath.masks)
    lum = out.rgb.astype(float).mean(-1)
    covered = out.alpha > 0.99
    metal = covered & (np.abs(lum - all_sheath.rgb.astype(float).mean(-1)) > 10)
    sheath = covered & ~metal
    assert metal.sum() >= 20 and sheath.sum() >= 500
    assert np.median(lum[sheath]) < 40 and np.median(lum[metal]) > 100
    # not flat: glossy streaks on the sheaths
    assert np.percentile(lum[sheath], 99) > 2.5 * np.median(lum[sheath])


def test_distortion_moves_pixels_like_project(robot):
    size = (144, 192)
    r = ReferenceRenderer(robot, *size, distortion=True, supersample=1)
    checked = 0
    try:
        for k in random_joints(robot, 3, seed=4):
            masks = r.render(k).masks
            pts, sec, valid = centreline(robot, k)
            for i in range(len(robot.instruments)):
                keep = valid[i] & (sec[i] <= 2) & (pts[i, :, 2] > 5)
                p = pts[i, keep]
                p = p[np.hypot(p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]) < 1.2]  # inside the lens model
                px = np.rint(project(torch.from_numpy(p), r.camera, distortion=True).numpy()).astype(int)
                inside = (px[:, 0] >= 0) & (px[:, 0] < size[1]) & (px[:, 1] >= 0) & (px[:, 1] < size[0])
                assert masks[i, px[inside, 1], px[inside, 0]].all()
                checked += inside.sum()
        # barrel distortion: the picture shrinks towards the centre, corners have no preimage
        out = r.render(mid_joints(robot))
        assert not out.masks[:, 0, 0].any() and not out.rgb[0, 0].any()
    finally:
        r.close()
    assert checked > 10


def test_bad_joints_are_refused_with_their_names(renderer):
    with pytest.raises(ValueError, match="left_t"):
        renderer.render(np.zeros(5))
    with pytest.raises(ValueError, match="render_batch"):
        renderer.render(np.zeros((2, 6)))
    with pytest.raises(ValueError, match="finite"):
        renderer.render(np.full(6, np.nan))


def test_off_screen_backend_needs_no_x_server(renderer):
    from strasnet.render import offscreen

    assert renderer._window.GetClassName() in (offscreen.EGL, offscreen.OSMESA, os.environ.get(offscreen.ENV))
    assert renderer._window.GetClassName() != "vtkXOpenGLRenderWindow" or os.environ.get("DISPLAY")
