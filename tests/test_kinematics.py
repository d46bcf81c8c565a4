"""Forward kinematics against an independent numpy model of the constant-curvature instrument.

The reference below is written from docs/robot.md, not from the torch code: homogeneous
transforms chained along the visible instrument (straight sheath, Webster & Jones 2010 arc with
curvature kappa, bending-plane angle phi and arc length s, then straight rigid sections), the exit
pose built by ``cv2.Rodrigues``. Where the torch module uses sinc forms, the reference uses the
textbook ``(1 - cos(kappa s)) / kappa`` and rotation matrices, and the straight case separately.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import torch

from strasnet.robot.camera import project
from strasnet.robot.config import Instrument, default_robot
from strasnet.robot.kinematics import forward_kinematics, tip_positions

ROBOT = default_robot()
LEFT, RIGHT = ROBOT.instruments

# Joint configurations (t, r, b) of one instrument covering every case of the translation model.
CASES = {
    "straight": (12.0, 25.0, 0.0),
    "visible_sheath": (9.0, 30.0, -2.0),
    "b_positive": (4.0, -60.0, 3.1),
    "at_exit": (0.0, 10.0, -4.0),
    "partly_retracted": (-7.5, 45.0, 2.5),
    "retracted_b_negative": (-12.0, -80.0, -4.6),
    "bend_inside": (-25.0, 15.0, -3.0),  # the whole bending section and 6.5 mm more are inside
    "all_inside": (-70.0, 0.0, 1.0),
}


# ----------------------------------------------------------------------------- reference model


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def homogeneous(rot: np.ndarray, p) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rot, p
    return out


def straight(s: float) -> np.ndarray:
    return homogeneous(np.eye(3), [0.0, 0.0, s])


def arc(kappa: float, phi: float, s: float) -> np.ndarray:
    """Webster & Jones (2010) constant-curvature arc: base frame -> frame at arc length s."""
    if kappa == 0.0:
        return straight(s)
    ks = kappa * s
    p = [
        math.cos(phi) * (1 - math.cos(ks)) / kappa,
        math.sin(phi) * (1 - math.cos(ks)) / kappa,
        math.sin(ks) / kappa,
    ]
    return homogeneous(rot_z(phi) @ rot_y(ks) @ rot_z(-phi), p)


def exit_pose(axis, angle_deg: float) -> np.ndarray:
    """Exit frame -> camera frame, rotation from cv2.Rodrigues (right-hand rule)."""
    a = np.asarray(axis, dtype=np.float64)
    rvec = a / np.linalg.norm(a) * math.radians(angle_deg)
    rot, _ = cv2.Rodrigues(rvec)
    return rot


def inst_exit(index: int) -> tuple[np.ndarray, np.ndarray]:
    """(rotation, translation) exit -> camera of an instrument, from the YAML values."""
    cfg = ROBOT.to_dict()["instruments"][index]["exit"]
    return exit_pose(cfg["axis"], cfg["angle_deg"]), np.asarray(cfg["translation"], float)


def straight_before_bend(inst: Instrument) -> float:
    return sum(s.length for s in inst.sections[: inst.bending_section])


def reference_frame(u: float, t: float, r: float, b: float, inst: Instrument) -> np.ndarray:
    """Frame (4 x 4, exit coordinates) at arc length u from the exit along the visible part."""
    bend = inst.bending
    a = min(max(t, 0.0), straight_before_bend(inst))  # visible straight sheath
    l_free = max(bend.length - max(-t, 0.0), 0.0)  # bending length beyond the exit
    kappa = b / (bend.diameter * bend.length)
    phi = math.radians(r) + math.pi  # b > 0 bends towards -(cos r, sin r, 0)
    s0 = min(u, a)
    s1 = min(max(u - a, 0.0), l_free)
    s2 = max(u - a - l_free, 0.0)
    return straight(s0) @ arc(kappa, phi, s1) @ straight(s2)


def to_camera(frame: np.ndarray, index: int) -> tuple[np.ndarray, np.ndarray]:
    """(point, tangent) of an exit-frame pose in camera coordinates."""
    rot, trans = inst_exit(index)
    return rot @ frame[:3, 3] + trans, rot @ frame[:3, 2]


def visible_length(t: float, inst: Instrument) -> float:
    distal = sum(s.length for s in inst.sections[inst.bending_section :])
    return max(min(t, straight_before_bend(inst)) + distal, 0.0)


def reference_knots(t: float, inst: Instrument, bend_samples: int):
    """Arc lengths from the exit, section ids, radii, validity of the documented knot layout."""
    lengths = [s.length for s in inst.sections]
    offset = straight_before_bend(inst)
    sigma_e = -t
    us, secs, radii, valid = [], [], [], []
    for j, sec in enumerate(inst.sections):
        lo = sum(lengths[:j]) - offset
        hi = lo + sec.length
        vlo, vhi = max(lo, sigma_e), max(hi, sigma_e)
        n = bend_samples if j == inst.bending_section else 1
        for q in range(n + 1):
            us.append(vlo + (vhi - vlo) * q / n - sigma_e)
            secs.append(j)
            radii.append(sec.diameter / 2)
            valid.append(vhi - vlo > 1e-9)
    return np.array(us), np.array(secs), np.array(radii), np.array(valid)


def joints(left=(5.0, 0.0, 0.0), right=(5.0, 0.0, 0.0), dtype=torch.float64) -> torch.Tensor:
    return torch.tensor([*left, *right], dtype=dtype)


# ----------------------------------------------------------------------------- tests


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("index", [0, 1])
def test_points_match_reference(case, index):
    t, r, b = CASES[case]
    inst = ROBOT.instruments[index]
    k = joints(left=CASES[case]) if index == 0 else joints(right=CASES[case])
    cl = forward_kinematics(k, ROBOT, bend_samples=8)
    us, secs, radii, valid = reference_knots(t, inst, 8)
    expected = np.stack([to_camera(reference_frame(u, t, r, b, inst), index)[0] for u in us])
    np.testing.assert_allclose(cl.points[index].numpy(), expected, atol=1e-9)
    np.testing.assert_array_equal(cl.section[index].numpy(), secs)
    np.testing.assert_allclose(cl.radius[index].numpy(), radii)
    np.testing.assert_array_equal(cl.valid[index].numpy(), valid)


@pytest.mark.parametrize("case", list(CASES))
def test_tip_and_tangent(case):
    t, r, b = CASES[case]
    k = joints(left=CASES[case], right=CASES[case])
    cl = forward_kinematics(k, ROBOT)
    for index, inst in enumerate(ROBOT.instruments):
        frame = reference_frame(visible_length(t, inst), t, r, b, inst)
        tip, tangent = to_camera(frame, index)
        np.testing.assert_allclose(cl.points[index, -1].numpy(), tip, atol=1e-9)
        np.testing.assert_allclose(tip_positions(k, ROBOT)[index].numpy(), tip, atol=1e-9)
        if visible_length(t, inst) > inst.sections[-1].length:
            # The jaws are a straight segment along the tip tangent.
            d = (cl.points[index, -1] - cl.points[index, -2]).numpy()
            np.testing.assert_allclose(d / np.linalg.norm(d), tangent, atol=1e-9)


@pytest.mark.parametrize("case", ["visible_sheath", "b_positive", "partly_retracted"])
def test_bend_end_tangent_by_finite_differences(case):
    """Finely sampled arc: the last chord's direction is the closed-form tangent at its end."""
    t, r, b = CASES[case]
    cl = forward_kinematics(joints(left=CASES[case]), ROBOT, bend_samples=2000)
    sec = cl.section[0]
    bend_idx = torch.nonzero(sec == LEFT.bending_section).squeeze(-1)
    p = cl.points[0, bend_idx].numpy()  # (2001, 3)
    chord = p[-1] - p[-2]
    u_end = max(t, 0.0) + LEFT.bending.length - max(-t, 0.0)
    _, tangent = to_camera(reference_frame(u_end, t, r, b, LEFT), 0)
    np.testing.assert_allclose(chord / np.linalg.norm(chord), tangent, atol=1e-3)
    # ... and the rigid section continues along it (tangent continuity at the knot).
    rigid = cl.points[0, sec == LEFT.bending_section + 1].numpy()
    d = rigid[1] - rigid[0]
    np.testing.assert_allclose(d / np.linalg.norm(d), tangent, atol=1e-9)


@pytest.mark.parametrize("case", list(CASES))
def test_arc_length_equals_visible_length(case):
    t = CASES[case][0]
    cl = forward_kinematics(joints(left=CASES[case], right=CASES[case]), ROBOT, bend_samples=400)
    seg, _, valid = cl.segments()
    lengths = (seg[..., 1, :] - seg[..., 0, :]).norm(dim=-1)  # (I, M)
    for index, inst in enumerate(ROBOT.instruments):
        expected = visible_length(t, inst)
        total = float(lengths[index][valid[index]].sum())
        assert total == pytest.approx(expected, rel=1e-5, abs=1e-9)
        # Invalid segments carry no length (they collapse onto the exit).
        assert float(lengths[index][~valid[index]].sum()) == pytest.approx(0.0, abs=1e-9)


def test_section_radii_and_validity_cases():
    cl = forward_kinematics(joints(left=CASES["bend_inside"], right=CASES["visible_sheath"]), ROBOT)
    for index, inst in enumerate(ROBOT.instruments):
        for j, s in enumerate(inst.sections):
            assert torch.all(cl.radius[index, cl.section[index] == j] == s.diameter / 2)
    assert section_validity(cl, 0) == [False, False, True, True, True]  # t = -25: bend inside
    assert section_validity(cl, 1) == [True] * 5
    cl0 = forward_kinematics(joints(left=CASES["all_inside"], right=(0.0, 0.0, 1.0)), ROBOT)
    assert not cl0.valid[0].any()
    assert section_validity(cl0, 1) == [False, True, True, True, True]  # t = 0: no sheath


def section_validity(cl, index: int) -> list[bool]:
    sec = cl.section[index]
    return [bool(cl.valid[index, sec == j].all()) for j in range(int(sec.max()) + 1)]


def test_straight_limit():
    """b = 0: a straight line along the channel axis; tiny b is continuous with it."""
    for index, inst in enumerate(ROBOT.instruments):
        for t in (-10.0, 0.0, 20.0):
            k = joints(left=(t, 37.0, 0.0), right=(t, -12.0, 0.0))
            p = forward_kinematics(k, ROBOT).points[index].numpy()
            rot, trans = inst_exit(index)
            rel = (p - trans) @ rot  # exit coordinates
            np.testing.assert_allclose(rel[:, :2], 0.0, atol=1e-12)
            assert rel[-1, 2] == pytest.approx(visible_length(t, inst))
            kt = joints(left=(t, 37.0, 1e-7), right=(t, -12.0, -1e-7))
            pt = forward_kinematics(kt, ROBOT).points[index].numpy()
            np.testing.assert_allclose(pt, p, atol=1e-5)


def test_batching_equals_single_calls():
    g = torch.Generator().manual_seed(0)
    lo, hi = torch.as_tensor(ROBOT.joints.lower), torch.as_tensor(ROBOT.joints.upper)
    k = lo + (hi - lo) * torch.rand(2, 3, 6, generator=g, dtype=torch.float64)
    k[0, 1, 2] = 0.0  # one straight instrument inside the batch
    cl = forward_kinematics(k, ROBOT)
    seg, radius, valid = cl.segments()
    assert cl.points.shape[:3] == (2, 3, 2) and cl.valid.shape == cl.points.shape[:-1]
    assert seg.shape[:3] == (2, 3, 2) and valid.shape == seg.shape[:-2]
    for i in range(2):
        for j in range(3):
            one = forward_kinematics(k[i, j], ROBOT)
            torch.testing.assert_close(cl.points[i, j], one.points, rtol=0, atol=1e-12)
            assert torch.equal(cl.valid[i, j], one.valid)
            s1, r1, v1 = one.segments()
            torch.testing.assert_close(seg[i, j], s1, rtol=0, atol=1e-12)
            assert torch.equal(radius, r1) and torch.equal(valid[i, j], v1)
    # float32 input gives float32 output close to the float64 result.
    p32 = forward_kinematics(k.float(), ROBOT).points
    assert p32.dtype == torch.float32
    torch.testing.assert_close(p32.double(), cl.points, atol=1e-3, rtol=0)


def test_wrong_joint_count_is_refused():
    with pytest.raises(ValueError, match="6 joints"):
        forward_kinematics(torch.zeros(5), ROBOT)


# ----------------------------------------------------------------------------- sign conventions


def exit_coords(p: torch.Tensor, index: int) -> np.ndarray:
    rot, trans = inst_exit(index)
    return (p.numpy() - trans) @ rot


def test_bending_direction_sign():
    """r = 0, b > 0 bends the tip towards -x of the exit frame; r = 90 deg towards -y."""
    for index in (0, 1):
        for r, axis, sign in ((0.0, 0, -1), (90.0, 1, -1), (180.0, 0, 1)):
            cfg = (10.0, r, 2.0)
            k = joints(left=cfg) if index == 0 else joints(right=cfg)
            tip = exit_coords(tip_positions(k, ROBOT)[index], index)
            assert np.sign(tip[axis]) == sign and abs(tip[axis]) > 10.0
            assert abs(tip[1 - axis]) < 1e-9
            k_neg = joints(left=(10.0, r, -2.0)) if index == 0 else joints(right=(10.0, r, -2.0))
            tip_neg = exit_coords(tip_positions(k_neg, ROBOT)[index], index)
            np.testing.assert_allclose(tip_neg[:2], -tip[:2], atol=1e-9)


def test_channel_axes_tilt_outwards():
    """Straight instruments: the left axis goes towards -x of the camera, the right towards +x."""
    tips = tip_positions(joints(left=(10.0, 0.0, 0.0), right=(10.0, 0.0, 0.0)), ROBOT)
    for index, sign in ((0, -1), (1, 1)):
        d = tips[index].numpy() - ROBOT.instruments[index].exit_translation
        d = d / np.linalg.norm(d)
        assert np.sign(d[0]) == sign
        assert math.degrees(math.acos(d[2])) == pytest.approx(10.0)
        assert d[1] == pytest.approx(0.0, abs=1e-12)


def test_left_exit_is_left_of_and_slightly_below_the_lens():
    cam = ROBOT.camera
    for index, left_side in ((0, True), (1, False)):
        e = ROBOT.instruments[index].exit_translation
        assert (e[0] < 0) == left_side and e[1] > 0 and abs(e[1]) < abs(e[0]) and e[2] == 0.0
        # The straight instrument shows in the lower-left (right: lower-right) quadrant.
        k = joints(left=(30.0, 0.0, 0.0), right=(30.0, 0.0, 0.0))
        p = forward_kinematics(k, ROBOT).points[index]
        p = p[p[:, 2] >= cam.near]
        uv = project(p, cam)
        inside = (uv[:, 0] >= -0.5) & (uv[:, 0] < cam.width - 0.5) & (uv[:, 1] < cam.height - 0.5)
        assert inside.any()
        assert torch.all((uv[inside, 0] < cam.cx) == left_side)
        assert torch.all(uv[inside, 1] > cam.cy)


# ----------------------------------------------------------------------------- worked example

# docs/robot.md, "Worked example": the same numbers, printed there to 4 decimals.
WORKED = {
    "k": [10.0, 30.0, -2.0, -5.0, 0.0, 3.0],
    "left_arc_end_exit": [4.4544, 2.5717, 27.5095],
    "left_tip": [-0.8301, 19.8047, 64.9801],
    "right_tip": [-3.2604, 6.2, 43.5755],
    "left_uv": [388.3768, 402.1262],
    "right_uv": [361.7944, 334.2826],
    "left_uv_distorted": [388.5732, 397.7849],
    "left_uv_96x128": [64.9950, 67.3107],
}


def test_worked_example_of_the_docs():
    k = torch.tensor(WORKED["k"], dtype=torch.float64)
    cl = forward_kinematics(k, ROBOT)
    arc_end = cl.points[0, cl.section[0] == LEFT.bending_section][-1]
    np.testing.assert_allclose(exit_coords(arc_end, 0), WORKED["left_arc_end_exit"], atol=1e-4)
    tips = tip_positions(k, ROBOT)
    np.testing.assert_allclose(tips[0].numpy(), WORKED["left_tip"], atol=1e-4)
    np.testing.assert_allclose(tips[1].numpy(), WORKED["right_tip"], atol=1e-4)
    uv = project(tips, ROBOT.camera).numpy()
    np.testing.assert_allclose(uv[0], WORKED["left_uv"], atol=1e-4)
    np.testing.assert_allclose(uv[1], WORKED["right_uv"], atol=1e-4)
    uv_d = project(tips[0], ROBOT.camera, distortion=True).numpy()
    np.testing.assert_allclose(uv_d, WORKED["left_uv_distorted"], atol=1e-4)
    uv_s = project(tips[0], ROBOT.camera.resized(96, 128)).numpy()
    np.testing.assert_allclose(uv_s, WORKED["left_uv_96x128"], atol=1e-4)


# ----------------------------------------------------------------------------- gradients


@pytest.mark.parametrize(
    "k",
    [
        [7.3, -21.0, -2.3, -6.1, 33.0, 1.9],  # visible sheath | partly retracted bend
        [-24.0, 10.0, -1.5, 12.0, -40.0, 0.0],  # bend inside | straight (b = 0 exactly)
        [3.0, 0.0, 0.0, -9.0, 0.0, 0.0],  # b = 0 and r = 0 exactly on both
    ],
)
def test_gradcheck_all_joints(k):
    k = torch.tensor(k, dtype=torch.float64, requires_grad=True)
    fn = lambda q: forward_kinematics(q, ROBOT, bend_samples=4).points  # noqa: E731
    assert torch.autograd.gradcheck(fn, (k,), eps=1e-6, atol=1e-6)


def test_gradient_at_zero_bending_is_finite_and_lateral():
    """At b = 0 the tip moves sideways with b: d tip / d b is finite and orthogonal to the axis."""
    k = joints(left=(5.0, 0.0, 0.0), right=(5.0, 0.0, 0.0)).requires_grad_(True)
    tip_x_exit = exit_coords(tip_positions(k, ROBOT)[0].detach(), 0)
    assert abs(tip_x_exit[0]) < 1e-12
    rot, _ = inst_exit(0)
    # Tip x in the exit frame as a torch expression, differentiated w.r.t. left b.
    x = (tip_positions(k, ROBOT)[0] @ torch.as_tensor(rot[:, 0])).sum()
    (grad,) = torch.autograd.grad(x, k)
    assert torch.isfinite(grad).all()
    # Small-angle limit: tip x = -(theta/2 * l_bend + theta * l_rest) with theta = b / d.
    bend = LEFT.bending
    rest = sum(s.length for s in LEFT.sections[2:])
    assert float(grad[2]) == pytest.approx(-(bend.length / 2 + rest) / bend.diameter, rel=1e-9)
