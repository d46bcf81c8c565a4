"""int8 psi (`strasnet export ... --int8`, `--backend onnx-int8`): calibrated on the training
frames, close to float32 on a trained model, and refused clearly without its file."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from helpers.cli import strasnet
from strasnet.data.format import read_dataset
from strasnet.inference.model_file import load_model
from strasnet.inference.quantize import calibration_images
from strasnet.inference.runtime import TOLERANCE, RunnerError, make_runner

pytestmark = pytest.mark.filterwarnings("ignore")


def test_int8_export_runs_close_to_float32(tiny_runs, tmp_path):
    fit = tiny_runs["bsup_ks"]
    code, text = strasnet("export", fit["best_ckpt"], str(tmp_path / "m.pt"), "--int8", str(tmp_path / "q.onnx"))
    assert code == 0, text
    assert "calibrated on 16 frames" in text  # the tiny dataset's 16 train frames
    psi, _, content = load_model(tmp_path / "m.pt")
    calib = calibration_images(content)
    ds = read_dataset(tiny_runs["data"])
    train = sorted(ds.select(split="train"), key=lambda r: r.frame)
    expected = np.stack([ds.read_image(r) for r in train]).transpose(0, 3, 1, 2).astype(np.float32) / 255
    np.testing.assert_array_equal(calib, expected)  # the train split at the model's size, in order
    runner = make_runner(psi, content["image_size"], backend="onnx-int8", onnx_path=tmp_path / "q.onnx")
    assert runner.name == "onnxruntime-int8"
    x = torch.from_numpy(calib)
    with torch.no_grad():
        ref = psi(x)
    diff = (runner(x) - ref).abs().max().item()
    assert 0 < diff <= TOLERANCE["onnx-int8"], diff  # quantised: not float32, but close on its own frames


def test_int8_needs_its_file_and_calibration_goes_with_int8(tiny_runs, tmp_path):
    psi, _, content = load_model(tiny_runs["bsup_ks"]["model_file"])
    with pytest.raises(RunnerError, match="needs its int8 ONNX file"):
        make_runner(psi, content["image_size"], backend="onnx-int8")
    code, text = strasnet("export", tiny_runs["bsup_ks"]["best_ckpt"], str(tmp_path / "m.pt"), "--calibration",
                          str(tiny_runs["data"]))
    assert code == 2 and "--calibration goes with --int8" in text
    assert not (tmp_path / "m.pt").exists()
