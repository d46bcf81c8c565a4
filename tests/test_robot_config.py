"""Robot YAML: the default robot, errors that name the key, a second robot from data only."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import yaml

from strasnet.robot.config import (
    RobotConfigError,
    default_robot,
    default_robot_path,
    load_robot,
    robot_from_dict,
)
from strasnet.robot.kinematics import forward_kinematics, tip_positions

ROBOT = default_robot()
BASE = ROBOT.to_dict()


def test_default_robot_is_stras():
    assert ROBOT.name == "stras" and ROBOT.instrument_names == ("left", "right")
    assert ROBOT.n_joints == 6
    assert ROBOT.joints.names == ("left_t", "left_r", "left_b", "right_t", "right_r", "right_b")
    assert ROBOT.joints.units == ("mm", "deg", "mm") * 2
    assert [s.length for s in ROBOT.instruments[0].sections] == [60, 18.5, 15.8, 10, 15]
    assert [s.length for s in ROBOT.instruments[1].sections] == [60, 18.5, 15.8, 3, 15]
    for inst in ROBOT.instruments:
        assert [s.diameter for s in inst.sections] == [3.5, 3.5, 3.3, 2.8, 0.35]
        assert inst.bending.name == "bending"
    for inst, axis, x in zip(ROBOT.instruments, ([0, -1, 0], [0, 1, 0]), (-13.3, 13.3)):
        rot, _ = cv2.Rodrigues(np.array(axis, float) * math.radians(10.0))
        np.testing.assert_allclose(inst.exit_rotation, rot, atol=1e-12)
        np.testing.assert_allclose(inst.exit_translation, [x, 6.2, 0.0])
    assert np.all(ROBOT.joints.upper > ROBOT.joints.lower)
    np.testing.assert_allclose(ROBOT.joints.noise_sigma, [8.0, 20.6, 1.09, 4.0, 16.4, 0.97])


def test_to_dict_round_trip():
    again = robot_from_dict(ROBOT.to_dict())
    np.testing.assert_array_equal(again.joints.lower, ROBOT.joints.lower)
    assert again.camera == ROBOT.camera
    assert again.instruments[1].sections == ROBOT.instruments[1].sections


def edited(path: str, value=None, drop: bool = False) -> dict:
    """A copy of the default robot's dict with the item at ``path`` ("a.b.0.c") set or dropped."""
    cfg = copy.deepcopy(BASE)
    *parents, last = [int(p) if p.isdigit() else p for p in path.split(".")]
    node = cfg
    for p in parents:
        node = node[p]
    if drop:
        del node[last]
    else:
        node[last] = value
    return cfg


@pytest.mark.parametrize(
    "path, names",
    [
        ("camera.fx", ["robot.camera", "fx"]),
        ("joints", ["joints"]),
        ("joints.ranges.right_b", ["robot.joints.ranges", "right_b"]),
        ("instruments.1.exit.translation", ["instruments[1].exit", "translation"]),
        ("instruments.0.sections.2.length", ["instruments[0].sections[2]", "length"]),
        ("instruments.0.exit", ["instruments[0]", "exit"]),
    ],
)
def test_missing_key_is_named(path, names):
    with pytest.raises(RobotConfigError) as err:
        robot_from_dict(edited(path, drop=True))
    for n in names:
        assert n in str(err.value)


@pytest.mark.parametrize("bad", [[5.0, 5.0], [10.0, -3.0]])
def test_bad_range_is_named(bad):
    with pytest.raises(RobotConfigError, match=r"ranges\.left_t: upper must exceed lower"):
        robot_from_dict(edited("joints.ranges.left_t", bad))


def test_range_that_is_not_a_pair_is_named():
    with pytest.raises(RobotConfigError, match=r"robot\.joints\.ranges\.right_r"):
        robot_from_dict(edited("joints.ranges.right_r", [1.0]))


@pytest.mark.parametrize("dist", [[0.1, 0.2, 0.3], [0.0] * 6])
def test_bad_distortion_length_is_named(dist):
    with pytest.raises(RobotConfigError, match=r"robot\.camera\.dist"):
        robot_from_dict(edited("camera.dist", dist))


@pytest.mark.parametrize(
    "path, value, match",
    [
        ("instruments.0.bending_section", 0, r"instruments\[0\]\.bending_section"),
        ("instruments.1.sections.1.diameter", 0, r"instruments\[1\]\.sections\[1\]"),
        ("instruments.0.exit.axis", [0, 0, 0], r"instruments\[0\]\.exit\.axis"),
        ("instruments.0.exit.translation", [1.0, 2.0], r"instruments\[0\]\.exit\.translation"),
        ("instruments", [], r"robot\.instruments"),
    ],
)
def test_other_bad_values_are_named(path, value, match):
    with pytest.raises(RobotConfigError, match=match):
        robot_from_dict(edited(path, value))


def test_missing_file_is_named(tmp_path):
    path = tmp_path / "nowhere.yaml"
    with pytest.raises(RobotConfigError, match="nowhere.yaml"):
        load_robot(path)


def test_file_errors_name_file_and_key(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text(yaml.safe_dump(edited("camera.cy", drop=True)))
    with pytest.raises(RobotConfigError) as err:
        load_robot(path)
    assert "broken.yaml" in str(err.value) and "cy" in str(err.value)
    bad = tmp_path / "bad_syntax.yaml"
    bad.write_text("camera: [unclosed\n")
    with pytest.raises(RobotConfigError, match="bad_syntax.yaml"):
        load_robot(bad)


def test_default_robot_path_is_the_shipped_yaml():
    assert default_robot_path().name == "stras.yaml" and default_robot_path().is_file()


# ----------------------------------------------------------------------------- a second robot


def three_arm_robot() -> dict:
    """Three instruments with other lengths; the third has its bending section at index 2."""
    cfg = copy.deepcopy(BASE)
    cfg["name"] = "three_arms"
    cfg["instruments"][0]["sections"] = [
        {"name": "sheath", "length": 40.0, "diameter": 4.0},
        {"name": "bending", "length": 25.0, "diameter": 4.0},
        {"name": "tool", "length": 12.0, "diameter": 2.0},
    ]
    third = {
        "name": "middle",
        "sections": [
            {"name": "sheath", "length": 50.0, "diameter": 3.0},
            {"name": "collar", "length": 5.0, "diameter": 3.0},
            {"name": "bending", "length": 20.0, "diameter": 2.5},
            {"name": "jaws", "length": 8.0, "diameter": 1.0},
        ],
        "bending_section": 2,
        "exit": {"axis": [1.0, 0.0, 0.0], "angle_deg": 0.0, "translation": [0.0, -10.0, 0.0]},
    }
    cfg["instruments"].append(third)
    cfg["joints"]["ranges"].update(
        {"middle_t": [-5.0, 30.0], "middle_r": [-90.0, 90.0], "middle_b": [-3.0, 3.0]}
    )
    cfg["joints"]["noise_sigma"]["middle_t"] = 2.0
    return cfg


def test_second_robot_from_data_only():
    robot = robot_from_dict(three_arm_robot())
    assert robot.n_joints == 9 and robot.instrument_names == ("left", "right", "middle")
    assert robot.joints.names[-3:] == ("middle_t", "middle_r", "middle_b")
    assert robot.joints.noise_sigma[-3] == 2.0 and robot.joints.noise_sigma[-1] == 0.0  # default 0

    # Hand-computed tip of the middle arm: t = 0, r = 0 and b = d * pi / 2 bend it by 90 deg
    # towards -x with radius R = L / theta; the straight jaws then point along -x.
    bend_r = 20.0 / (math.pi / 2)
    b90 = 2.5 * math.pi / 2
    k = torch.tensor([10.0, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 0.0, b90], dtype=torch.float64)
    tips = tip_positions(k, robot)
    assert tips.shape == (3, 3)
    np.testing.assert_allclose(tips[2].numpy(), [-bend_r - 8.0, -10.0, bend_r], atol=1e-9)
    # The changed left arm, straight: tip = exit + (t + 25 + 12) along its tilted axis.
    left = robot.instruments[0]
    np.testing.assert_allclose(
        tips[0].numpy(), left.exit_translation + 47.0 * left.exit_rotation[:, 2], atol=1e-9
    )
    # t = 3 leaves 2 mm of the middle arm's collar inside: collar visible, sheath not.
    k[6] = 3.0
    cl = forward_kinematics(k, robot)
    middle_sec = cl.section[2]
    assert not cl.valid[2, middle_sec == 0].any() and cl.valid[2, middle_sec == 1].all()


def test_second_robot_segments_follow_each_instruments_sections():
    """Instruments with different section layouts: every valid segment joins two points of one
    section, and each instrument keeps all of its segments."""
    robot = robot_from_dict(three_arm_robot())
    k = torch.tensor([5.0, 20.0, 1.0, 5.0, -10.0, 2.0, 8.0, 30.0, -1.5], dtype=torch.float64)
    cl = forward_kinematics(k, robot, bend_samples=6)
    seg, radius, valid = cl.segments()
    for i, inst in enumerate(robot.instruments):
        segs = seg[i][valid[i]]
        expected_count = len(inst.sections) - 1 + 6  # one segment per rigid section, 6 bent
        assert segs.shape[0] == expected_count
        length = (segs[:, 1] - segs[:, 0]).norm(dim=-1).sum()
        # t counts from the bending section's start, so the middle arm's collar is part of t.
        visible = 5.0 if i < 2 else 8.0
        visible += sum(s.length for s in inst.sections[inst.bending_section :])
        assert float(length) == pytest.approx(visible, rel=2e-3)  # chords of a 6-piece arc
        # Each valid segment's radius is that of the section of both its end points.
        radii = sorted({float(x) for x in radius[i][valid[i]]})
        assert radii == sorted({s.diameter / 2 for s in inst.sections})


# ----------------------------------------------------------------------------- normalisation


def test_normalise_round_trip_numpy_and_torch():
    js = ROBOT.joints
    rng = np.random.default_rng(0)
    k = rng.uniform(js.lower, js.upper, (4, 6))
    kn = js.normalise(k)
    assert isinstance(kn, np.ndarray) and kn.min() >= 0 and kn.max() <= 1
    np.testing.assert_allclose(js.denormalise(kn), k)
    np.testing.assert_allclose(js.normalise(js.lower), 0.0)
    np.testing.assert_allclose(js.normalise(js.upper), 1.0)
    for dtype in (torch.float32, torch.float64):
        kt = torch.as_tensor(k, dtype=dtype).reshape(2, 2, 6)
        knt = js.normalise(kt)
        assert isinstance(knt, torch.Tensor) and knt.dtype == dtype and knt.shape == (2, 2, 6)
        torch.testing.assert_close(knt, torch.as_tensor(kn, dtype=dtype).reshape(2, 2, 6))
        torch.testing.assert_close(js.denormalise(knt), kt)
    # Gradients flow through the normalisation (networks train on normalised joints).
    kt = torch.tensor(k[0], requires_grad=True)
    js.normalise(kt).sum().backward()
    torch.testing.assert_close(kt.grad, torch.as_tensor(1.0 / js.span))


def test_scale_is_a_normalised_spread_in_physical_units():
    """A spread of d in normalised units is d * (upper - lower): the difference of two denormalised joints."""
    js = ROBOT.joints
    kn, d = np.full(6, 0.25), np.linspace(0.01, 0.06, 6)
    np.testing.assert_allclose(js.scale(d), js.denormalise(kn + d) - js.denormalise(kn))
    dt = torch.as_tensor(d, dtype=torch.float32)[None]
    assert js.scale(dt).dtype == torch.float32 and js.scale(dt).shape == (1, 6)
    torch.testing.assert_close(js.scale(dt)[0], torch.as_tensor(js.scale(d), dtype=torch.float32))


def test_example_yaml_of_the_docs_is_a_working_robot(tmp_path):
    """The minimal second robot printed in docs/robot.md loads and runs unchanged."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "robot.md").read_text()
    block = text.split("```yaml\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "my_robot.yaml"
    path.write_text(block)
    robot = load_robot(path)
    assert robot.name == "my_robot" and robot.joints.names == ("arm_t", "arm_r", "arm_b")
    k = torch.tensor([[10.0, 0.0, 0.0]], dtype=torch.float64)
    tip = tip_positions(k, robot)[0, 0].numpy()
    arm = robot.instruments[0]
    np.testing.assert_allclose(tip, arm.exit_translation + 47.0 * arm.exit_rotation[:, 2])
