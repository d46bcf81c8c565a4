"""The accuracy check of psi's backends (strasnet.inference.acceptance, `strasnet check-backends`):
the rule on hand-made numbers, the check on a tiny dataset against independently computed MAE and
IoU, the check travelling in the model file, and `--backend auto` never taking a backend the check
failed, even when it is the fastest."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import write_random_dataset
from helpers.cli import strasnet
from strasnet.bench.speed_psi import settle
from strasnet.data.format import read_dataset
from strasnet.data.frames import image_batch
from strasnet.errors import UserError
from strasnet.evaluation.metrics import per_frame_iou
from strasnet.inference import acceptance, runtime
from strasnet.inference.acceptance import RULE, accepted_backends, check_backends, judge, write_check
from strasnet.inference.model_file import export_model, load_model
from strasnet.inference.predictor import Predictor
from strasnet.inference.quantize import export_int8
from strasnet.render.soft import SoftRenderer
from strasnet.robot.config import default_robot, load_robot
from strasnet.tasks.baseline import BaselineTask

pytestmark = pytest.mark.filterwarnings("ignore")
SIZE = (32, 40)
TINY_PSI = {"backbone": "resnet18", "cut": "layer1", "weights": None, "head_channels": 8, "head_hidden": [8, 8]}
SIGMA = {"a_t": 8.0, "a_r": 20.0}


def scores(mae: dict, iou: dict) -> dict:
    return {"mae": mae, "iou": iou}


def test_a_joint_exactly_at_its_bound_passes_and_just_past_it_fails():
    ref = scores({"a_t": 1.0, "a_r": 100.0}, {"left": 0.5})
    # a_t: max(0.02 x 1.0, 0.05 x 8) = 0.4 (the noise floor); a_r: max(0.02 x 100, 0.05 x 20) = 2.0 (the MAE's share)
    at = judge(ref, scores({"a_t": 1.4, "a_r": 98.0}, {"left": 0.505}), SIGMA)
    assert at["passed"] and at["failures"] == []
    assert at["allowed_d_mae"] == pytest.approx({"a_t": 0.4, "a_r": 2.0}, abs=1e-12)
    assert at["d_mae"] == pytest.approx({"a_t": 0.4, "a_r": -2.0}) and at["d_iou"]["left"] == pytest.approx(0.005)
    past = judge(ref, scores({"a_t": 1.401, "a_r": 100.0}, {"left": 0.5}), SIGMA)
    assert not past["passed"] and len(past["failures"]) == 1 and past["failures"][0].startswith("a_t:")
    past = judge(ref, scores({"a_t": 1.0, "a_r": 97.99}, {"left": 0.5}), SIGMA)  # better or worse: both count
    assert not past["passed"] and past["failures"][0].startswith("a_r:")
    iou = judge(ref, scores({"a_t": 1.0, "a_r": 100.0}, {"left": 0.4949}), SIGMA)
    assert not iou["passed"] and iou["failures"] == ["left: IoU moved by -0.0051, allowed 0.005"]
    unseen = judge(scores({"a_t": 1.0}, {"left": None}), scores({"a_t": 1.0}, {"left": None}), SIGMA)
    assert unseen["passed"] and unseen["d_iou"] == {"left": None}  # no frame shows it: not judged
    assert RULE == {"mae_rel": 0.02, "noise_frac": 0.05, "iou_abs": 0.005}


@pytest.fixture(scope="module")
def setup(tmp_path_factory) -> dict:
    """A 48-frame dataset at 32 x 40, a psi settled on its frames (joints spread like trained
    ones) in a model file, and an int8 ONNX of it calibrated on black frames (its activation
    ranges collapse, so real frames clip)."""
    base = tmp_path_factory.mktemp("accept")
    data = write_random_dataset(base / "data", n=48, size=SIZE)
    robot = default_robot()
    torch.manual_seed(0)
    task = BaselineTask(robot.to_dict(), list(SIZE), regressor=TINY_PSI)
    ds = read_dataset(data)
    settle(task.psi, image_batch([ds.read_image(r) for r in ds.records], SIZE))
    torch.save({"hyper_parameters": dict(task.hparams), "state_dict": task.state_dict(), "strasnet": task.describe()},
               base / "m.ckpt")
    export_model(base / "m.ckpt", base / "model.pt")
    psi, _, content = load_model(base / "model.pt")
    export_int8(psi, content, base / "black.onnx", np.zeros((4, 3, *SIZE), np.float32))
    return {"base": base, "data": data, "model": base / "model.pt", "black": base / "black.onnx"}


def copy_model(setup, tmp_path) -> Path:
    return Path(shutil.copy(setup["model"], tmp_path / "model.pt"))


def test_check_measures_what_an_independent_evaluation_gives(setup):
    check = check_backends(setup["model"], setup["data"], backends=["float32-cl"])
    psi, robot, _ = load_model(setup["model"])
    ds = read_dataset(setup["data"])
    test = sorted(ds.select(split="test"), key=lambda r: r.frame)
    assert check["frames"] == len(test) == 8 and check["split"] == "test"
    x = image_batch([ds.read_image(r) for r in test], SIZE)
    k = torch.as_tensor(np.stack([r.k for r in test]), dtype=torch.float32)
    with torch.no_grad():
        k_hat = robot.joints.denormalise(psi(x))
    mae = (k_hat - k).abs().mean(0)
    assert check["reference"]["mae"] == pytest.approx(dict(zip(robot.joints.names, mae.tolist())), rel=1e-5)
    gt = torch.from_numpy(np.stack([ds.read_masks(r) for r in test]))  # (N, I, H, W) at the model's size
    iou, defined = per_frame_iou(SoftRenderer(robot, *SIZE).hard(k_hat), gt)
    expected = (iou * defined).sum(0) / defined.sum(0)
    assert check["reference"]["iou"] == pytest.approx(dict(zip(robot.instrument_names, expected.tolist())), abs=1e-6)
    cl = check["backends"]["float32-cl"]
    assert cl["passed"] and cl["failures"] == [] and max(cl["per_frame"]["max_abs_d"].values()) < 1e-3
    sigma = dict(zip(robot.joints.names, robot.joints.noise_sigma.tolist()))
    assert cl["allowed_d_mae"] == pytest.approx({j: max(0.02 * m, 0.05 * sigma[j]) for j, m in
                                                 check["reference"]["mae"].items()})
    json.dumps(check)  # JSON-ready


def test_an_int8_that_clips_fails_and_auto_never_takes_it(setup, tmp_path, monkeypatch):
    pytest.importorskip("onnxruntime")
    model = copy_model(setup, tmp_path)
    check = check_backends(model, setup["data"], backends=["onnx-int8"], int8=setup["black"])
    int8 = check["backends"]["onnx-int8"]
    assert not int8["passed"] and int8["failures"] and int8["int8"]["source"] == f"the file {setup['black']}"
    assert max(int8["per_frame"]["max_abs_d"].values()) > 1.0  # physical units: it really moved
    write_check(model, check, int8=setup["black"])
    content = torch.load(model, weights_only=True)
    assert content["int8_onnx"].dtype == torch.uint8
    assert content["int8_onnx"].numpy().tobytes() == setup["black"].read_bytes()
    assert accepted_backends(content) == {"onnx-int8": False}
    # int8 measured fastest: only the check stands between it and auto
    monkeypatch.setattr(runtime, "probe_ms", lambda runner, x, runs: 0.1 if runner.backend == "onnx-int8" else 10.0)
    psi, _, content = load_model(model)
    runner = runtime.make_runner(psi, SIZE, "auto", accepted=accepted_backends(content),
                                 int8_onnx=content["int8_onnx"])
    assert runner.backend != "onnx-int8" and "onnx-int8" not in runner.probe["measured"]
    assert "failed the model file's accuracy check" in runner.probe["skipped"]["onnx-int8"]
    assert Predictor([model], backend="auto").runners[0].backend != "onnx-int8"
    # the same bytes from the file and from the model file: the same joints
    x = torch.rand(3, 3, *SIZE, generator=torch.Generator().manual_seed(5))
    by_file = runtime.make_runner(psi, SIZE, "onnx-int8", onnx_path=setup["black"])
    by_bytes = runtime.make_runner(psi, SIZE, "onnx-int8", int8_onnx=content["int8_onnx"])
    assert torch.equal(by_file(x), by_bytes(x))


def test_a_passed_check_makes_int8_a_candidate_and_no_check_keeps_auto_exact(setup, tmp_path, monkeypatch):
    pytest.importorskip("onnxruntime")
    model = copy_model(setup, tmp_path)
    monkeypatch.setattr(runtime, "probe_ms", lambda runner, x, runs: 0.1 if runner.backend == "onnx-int8" else 10.0)
    assert "backend_check" not in torch.load(model, weights_only=True)
    runner = Predictor([model], backend="auto").runners[0]  # no check in the file: the exact paths only
    assert runner.backend in ("float32", "float32-cl") and set(runner.probe["measured"]) <= set(runtime.EXACT)
    assert runner.probe["skipped"]["onnx-int8"] == runtime.NO_CHECK
    monkeypatch.setattr(acceptance, "RULE", {"mae_rel": 0.02, "noise_frac": 1e3, "iou_abs": 1.0})  # a lax rule
    code, text = strasnet("check-backends", str(model), str(setup["data"]), "--backends", "onnx-int8")
    assert code == 0, text
    content = torch.load(model, weights_only=True)  # the int8 made here (data's train split) travels in it
    check = content["backend_check"]
    assert check["backends"]["onnx-int8"]["passed"] and check["rule"]["noise_frac"] == 1e3
    assert "made here, calibrated on 32 frames of" in check["backends"]["onnx-int8"]["int8"]["source"]
    assert accepted_backends(content) == {"onnx-int8": True} and "onnx-int8" in text and "wrote the check" in text
    assert Predictor([model], backend="auto").runners[0].backend == "onnx-int8"
    int8 = check["backends"]["onnx-int8"]["int8"]
    assert int8["weight_bits"] in (7, 8) and int8["int8_arithmetic"] in ("vnni", "saturating")
    # on a CPU without VNNI an 8-bit int8 file saturates: its pass on a CPU with VNNI does not count
    # there; a check made on such a CPU, or 7-bit weights, do
    monkeypatch.setattr(acceptance, "int8_arithmetic", lambda: "saturating")
    for kind, bits, counts in (("vnni", 8, False), ("vnni", 7, True), ("saturating", 8, True)):
        int8["int8_arithmetic"] = kind
        monkeypatch.setattr(acceptance, "file_weight_bits", lambda model, bits=bits: bits)
        assert accepted_backends(content) == {"onnx-int8": counts}, (kind, bits)
    monkeypatch.setattr(acceptance, "int8_arithmetic", lambda: "vnni")
    assert accepted_backends(content) == {"onnx-int8": True}
    content["int8_onnx"] = torch.frombuffer(bytearray(setup["black"].read_bytes()), dtype=torch.uint8)
    assert accepted_backends(content) == {"onnx-int8": False}  # another int8 file than the one checked


def test_write_check_round_trip_and_skipped_backends(setup, tmp_path, monkeypatch):
    model = copy_model(setup, tmp_path)
    os.chmod(model, 0o640)
    monkeypatch.setattr(runtime, "native_bf16", lambda device="cpu": False)
    check = check_backends(model, setup["data"], backends=["float32-cl", "bf16-cl"], frames=3)
    assert check["frames"] == 3 and "no native bf16" in check["skipped"]["bf16-cl"] and list(check["backends"]) == ["float32-cl"]
    before = torch.load(model, weights_only=True)
    write_check(model, check)
    after = torch.load(model, weights_only=True)  # weights_only: plain containers only
    assert after["backend_check"] == json.loads(json.dumps(check)) and "int8_onnx" not in after
    assert all(torch.equal(before["psi"][k], v) for k, v in after["psi"].items())
    assert accepted_backends(after) == {"float32-cl": True} and accepted_backends(before) == {}
    assert (model.stat().st_mode & 0o777) == 0o640
    load_model(model)  # still a model file


def test_cli_bad_input_is_one_line_and_leaves_the_model_file_unchanged(setup, tmp_path, monkeypatch):
    model = copy_model(setup, tmp_path)
    original = model.read_bytes()
    no_test = write_random_dataset(tmp_path / "no_test", n=2, days=1, size=SIZE)  # train and val only
    tri = write_random_dataset(tmp_path / "tri", n=6, size=SIZE,
                               robot=load_robot(Path(__file__).parent / "data" / "robots" / "tri.yaml"))
    cases = [((str(model), str(no_test)), f"{no_test}: no frames in split 'test'"),
             ((str(model), str(tri)), f"{tri}: its joints are"),
             ((str(model), str(setup["data"]), "--backends", "int4"), "--backends: 'int4' is not a backend"),
             ((str(model), str(setup["data"]), "--int8", str(tmp_path / "none.onnx")), "none.onnx: no such file")]
    for args, message in cases:
        code, text = strasnet("check-backends", *args)
        assert code != 0 and message in text, text
        assert len([line for line in text.splitlines() if line.strip()]) == 1, text
        assert model.read_bytes() == original
    real_access = os.access  # read-only for this user (root writes anyway: say so through os.access)
    monkeypatch.setattr(os, "access", lambda p, mode: real_access(p, mode) and not (Path(p) == model and mode & os.W_OK))
    code, text = strasnet("check-backends", str(model), str(setup["data"]), "--backends", "float32-cl")
    assert code == 1 and f"model file {model}: not writable" in text and len(text.strip().splitlines()) == 1
    assert model.read_bytes() == original
    monkeypatch.undo()
    with pytest.raises(UserError, match="no such file"):
        write_check(tmp_path / "missing.pt", {})
