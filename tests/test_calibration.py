"""check-calibration (inference/calibration*.py, `strasnet check-calibration`): on a generated
dataset the right robot with the true joints gives a ~0 edge offset and little outside the
image, a shifted cx or a flipped joint sign a clearly larger offset and a warning; measured k_s
give about the offset their noise model predicts; the metrics on hand-made masks and a
hand-computed robot; one-line errors."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from strasnet.cli import app
from strasnet.data.generate import generate_dataset
from strasnet.data.ks_table import read_ks_table
from strasnet.errors import InputError
from strasnet.inference.calibration import check_calibration
from strasnet.inference.calibration_metrics import edge_offset, edge_shift, outside_fraction
from strasnet.robot.config import default_robot, robot_from_dict

ROBOT = default_robot()


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return generate_dataset(tmp_path_factory.mktemp("cal") / "data", frames=10, seed=0, size=(96, 128),
                            progress=False)


def check(data, robot=ROBOT, table=None, **kw):
    table = table if table is not None else read_ks_table(data / "frames.csv", ROBOT, prefix="k_")
    return check_calibration(robot, data / "images", table, masks_dir=data / "masks", noisy=False, **kw)


def shifted_camera(dcx: float):
    raw = ROBOT.to_dict()
    raw["camera"] = dict(raw["camera"], cx=raw["camera"]["cx"] + dcx)
    return robot_from_dict(raw)


def test_the_right_robot_fits_its_own_frames(data):
    report = check(data)
    assert len(report.frames) == 10 and not report.skipped
    assert report.offset < 0.1  # px: the overlay's masks against the VTK renderer's
    assert np.nanmax(report.outside) <= 0.1
    assert not report.warnings


@pytest.mark.parametrize("how", ["cx", "sign"])
def test_a_wrong_camera_or_joint_sign_shows(data, how):
    right = check(data).offset
    if how == "cx":
        report = check(data, robot=shifted_camera(30.0))  # 30 px at 760 wide: 5 px here
    else:
        table = read_ks_table(data / "frames.csv", ROBOT, prefix="k_")
        table.values[:, ROBOT.joints.names.index("left_r")] *= -1
        report = check(data, table=table)
    assert report.offset > 1.0 and report.offset > 20 * right
    assert report.warnings


def test_measured_ks_give_the_offset_of_their_noise_model(data):
    table = read_ks_table(data / "frames.csv", ROBOT)
    report = check_calibration(ROBOT, data / "images", table, masks_dir=data / "masks")
    assert 0.5 < report.offset / report.noise_offset < 2.0
    assert report.max_offset_px >= 1.5 * report.noise_offset and not report.warnings


def test_edge_offset_and_shift_on_hand_made_masks():
    a = np.zeros((100, 100), bool)
    a[30:70, 20:80] = True
    assert edge_offset(a, a) == 0.0
    grown = np.zeros_like(a)
    grown[28:72, 18:82] = True  # every edge 2 px further out
    assert abs(edge_offset(a, grown) - 2.0) < 0.1
    tall = np.zeros((100, 100), bool)
    tall[10:90, 40:70] = True
    moved = np.roll(tall, 3, axis=1)
    du, dv = edge_shift(tall, moved)
    # 160 edge pixels on the vertical sides moved 3 px, the 56 of the horizontal ones not at all
    assert abs(du - 3 * 160 / 216) < 0.3 and abs(dv) < 0.1
    assert abs(edge_shift(moved, tall)[0] + du) < 1e-9
    assert np.isnan(edge_offset(np.zeros_like(a), np.zeros_like(a)))


def test_outside_fraction_of_a_hand_computed_robot():
    # one straight instrument along +x of the camera at depth 20 mm: 20 mm visible (t = 0) from
    # the image centre; u = 400 x / 20 + 319.5 leaves the 640 px image at x = 16 mm: 20 % outside
    raw = {"name": "line", "instruments": [{"name": "arm", "sections": [
        {"length": 50.0, "diameter": 1.0}, {"length": 10.0, "diameter": 1.0}, {"length": 10.0, "diameter": 1.0}],
        "exit": {"axis": [0.0, 1.0, 0.0], "angle_deg": 90.0, "translation": [0.0, 0.0, 20.0]}}],
        "camera": {"width": 640, "height": 480, "fx": 400.0, "fy": 400.0, "cx": 319.5, "cy": 239.5},
        "joints": {"ranges": {"arm_t": [-5.0, 5.0], "arm_r": [-90.0, 90.0], "arm_b": [-1.0, 1.0]}}}
    robot = robot_from_dict(raw)
    assert outside_fraction([0.0, 0.0, 0.0], robot, robot.camera) == pytest.approx([0.2], abs=0.03)
    away = robot_from_dict({**raw, "instruments": [{**raw["instruments"][0], "exit": {
        "axis": [0.0, 1.0, 0.0], "angle_deg": 90.0, "translation": [100.0, 0.0, 20.0]}}]})
    assert outside_fraction([0.0, 0.0, 0.0], away, away.camera).tolist() == [1.0]  # never comes in


def invoke(*args):
    return CliRunner().invoke(app, ["check-calibration", *map(str, args)])


def test_cli_writes_overlays_and_numbers_and_exits_3_on_a_warning(data, tmp_path):
    out = tmp_path / "out"
    ok = invoke("--frames", data / "images", "--ks", data / "frames.csv", "--masks", data / "masks",
                "--columns", "k", "--out", out, "--limit", 4)
    assert ok.exit_code == 0, ok.output
    assert "edge offset" in ok.output and "agrees" in ok.output
    assert len(list((out / "overlays").glob("*.png"))) == 4
    numbers = json.loads((out / "calibration.json").read_text())
    assert numbers["summary"]["frames"] == 4 and numbers["summary"]["edge_offset_px"] < 0.1
    overlay = cv2.imread(str(out / "overlays" / "000000.png"))
    assert overlay.shape == (96, 128, 3)
    robot_yaml = tmp_path / "shifted.yaml"
    import yaml

    robot_yaml.write_text(yaml.safe_dump(shifted_camera(30.0).to_dict()))
    bad = invoke("--robot", robot_yaml, "--frames", data / "images", "--ks", data / "frames.csv",
                 "--masks", data / "masks", "--columns", "k")
    assert bad.exit_code == 3 and "warning:" in bad.output, bad.output


def test_bad_inputs_give_one_line(data, tmp_path, capsys):
    import sys

    from strasnet.cli import main

    csv = tmp_path / "ks.csv"
    csv.write_text("frame," + ",".join(f"ks_{n}" for n in ROBOT.joints.names) + "\n0,1,2,x,4,5,6\n")
    sys_argv = sys.argv
    try:
        sys.argv = ["strasnet", "check-calibration", "--frames", str(data / "images"), "--ks", str(csv)]
        with pytest.raises(SystemExit) as code:
            main()
    finally:
        sys.argv = sys_argv
    err = capsys.readouterr().err.strip()
    assert code.value.code == 1 and "\n" not in err
    assert str(csv) in err and "row 1" in err and "column ks_left_b" in err
    table = read_ks_table(data / "frames.csv", ROBOT)
    with pytest.raises(InputError, match="no images"):
        check_calibration(ROBOT, tmp_path, table)
    small = tmp_path / "masks"
    small.mkdir()
    cv2.imwrite(str(small / "000000.png"), np.zeros((10, 10), np.uint8))
    with pytest.raises(InputError, match=r"000000.png: mask is 10 x 10, its frame 96 x 128"):
        check_calibration(ROBOT, data / "images", table, masks_dir=small)
    other = tmp_path / "other.csv"
    other.write_text("frame," + ",".join(f"ks_{n}" for n in ROBOT.joints.names) + "\n99,1,2,3,4,5,6\n")
    with pytest.raises(InputError, match="no row for any"):
        check_calibration(ROBOT, data / "images", read_ks_table(other, ROBOT))
