"""The model file (`strasnet export`, and <run>/model.pt of every regressor fit): self-contained,
``weights_only=True``, the same psi as the checkpoint, and true provenance."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from strasnet.cli import app
from strasnet.inference.model_file import load_model
from strasnet.robot.config import robot_from_dict
from strasnet.tasks.checkpoint import CheckpointError, load_regressor

V0 = Path(__file__).parent / "data" / "checkpoints_v0"
pytestmark = pytest.mark.filterwarnings("ignore")


@pytest.mark.parametrize("method", ["bsup_ks", "bsup_soft_ks", "ours"])
def test_every_regressor_fit_writes_a_model_file_that_stands_alone(tiny_runs, tmp_path, method):
    fit = tiny_runs[method]
    run = Path(fit["output_dir"])
    assert fit["model_file"] == str(run / "model.pt")
    x = torch.rand(3, 3, 32, 40)
    net, _ = load_regressor(fit["best_ckpt"])
    with torch.no_grad():
        expected = net(x)
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(run / "model.pt", alone / "model.pt")
    # a fresh interpreter with nothing but the file: torch.load with weights_only=True
    code = ("import torch, sys; c = torch.load(sys.argv[1], weights_only=True); "
            "print(c['method'], c['image_size'], sorted(c['joints']))")
    res = subprocess.run([sys.executable, "-c", code, str(alone / "model.pt")], capture_output=True, text=True,
                         cwd=alone, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split()[0] == method
    psi, robot, content = load_model(alone / "model.pt")
    with torch.no_grad():
        assert torch.equal(psi(x), expected)
    assert content["method"] == method and content["tolerance"] == (0.0 if method == "bsup_ks" else 0.1)
    assert content["image_size"] == [32, 40]


def test_the_model_file_says_what_it_was_trained_on(tiny_runs):
    _, robot, content = load_model(Path(tiny_runs["ours"]["output_dir"]) / "model.pt")
    cam = robot.camera.resized(32, 40)
    assert (content["camera"]["fx"], content["camera"]["cy"]) == (cam.fx, cam.cy)
    assert content["joints"]["names"] == list(robot.joints.names)
    assert content["joints"]["lower"] == [float(v) for v in robot.joints.lower]
    assert robot_from_dict(content["robot"]).joints.names == robot.joints.names
    prov = content["provenance"]
    frames = Path(tiny_runs["data"]) / "frames.csv"
    assert prov["training_dataset"]["frames_csv_sha256"] == hashlib.sha256(frames.read_bytes()).hexdigest()
    assert prov["training_config"]["stage"]["name"] == "bottleneck"
    assert prov["task"] == "BottleneckTask" and prov["strasnet_version"]
    in_git = subprocess.run(["git", "-C", str(Path(__file__).parent), "rev-parse", "HEAD"], capture_output=True, text=True)
    if in_git.returncode == 0:
        assert prov["git_revision"].startswith(in_git.stdout.strip())


def test_export_of_a_strasnet_0_1_checkpoint(tmp_path):
    res = CliRunner().invoke(app, ["export", str(V0 / "bsup_ks.ckpt"), str(tmp_path / "m.pt")])
    assert res.exit_code == 0, res.output
    psi, _, content = load_model(tmp_path / "m.pt")
    expected = torch.load(V0 / "expected.pt", weights_only=True)
    with torch.no_grad():  # recorded on another CPU: float32 kernels may differ there by an ulp
        torch.testing.assert_close(psi(expected["x"]), expected["bsup_ks"], rtol=0, atol=1e-6)
    assert content["provenance"]["checkpoint_strasnet_version"] == "0.1"


def test_export_refuses_what_is_not_a_regressor(tiny_runs, tmp_path):
    out = tmp_path / "m.pt"
    res = subprocess.run([sys.executable, "-m", "strasnet.cli", "export", tiny_runs["inpaint"]["best_ckpt"], str(out)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 1 and "is an InpaintTask checkpoint; a model file holds a regressor" in res.stderr
    assert "Traceback" not in res.stderr and not out.exists() and not list(tmp_path.iterdir())


def test_a_file_that_is_no_model_file(tmp_path):
    (tmp_path / "x.pt").write_bytes(b"nope")
    with pytest.raises(CheckpointError, match="x.pt: not readable"):
        load_model(tmp_path / "x.pt")
    torch.save({"a": 1}, tmp_path / "y.pt")
    with pytest.raises(CheckpointError, match="not a strasnet model file"):
        load_model(tmp_path / "y.pt")
