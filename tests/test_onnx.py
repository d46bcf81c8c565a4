"""psi exported as ONNX (`strasnet export CKPT OUT.pt --onnx OUT.onnx`) gives the joints torch
gives: ONNX Runtime against torch, max |difference| of the normalised joints <= 1e-4, for several
batch sizes (the batch is dynamic) and for both kinds of trunk."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from strasnet.cli import app
from strasnet.inference.model_file import load_model, model_from_checkpoint
from strasnet.inference.onnx_export import export_onnx, onnx_session, run_onnx
from strasnet.models.regressor import build_regressor
from strasnet.robot.config import default_robot

pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")
pytestmark = pytest.mark.filterwarnings("ignore")
TOLERANCE = 1e-4


def parity(psi, session, size) -> float:
    torch.manual_seed(0)
    worst = 0.0
    for batch in (1, 3, 8):
        x = torch.rand(batch, 3, *size)
        with torch.no_grad():
            ref = psi(x)
        out = run_onnx(session, x)
        assert out.shape == ref.shape
        worst = max(worst, float((out - ref).abs().max()))
    return worst


def test_cli_exports_a_trained_regressor_that_onnx_runtime_reproduces(tiny_runs, tmp_path):
    res = CliRunner().invoke(app, ["export", tiny_runs["ours"]["best_ckpt"], str(tmp_path / "m.pt"),
                                   "--onnx", str(tmp_path / "psi.onnx")])
    assert res.exit_code == 0, res.output
    psi, _, content = load_model(tmp_path / "m.pt")
    session = onnx_session(tmp_path / "psi.onnx")
    assert parity(psi, session, content["image_size"]) <= TOLERANCE
    meta = session.get_modelmeta().custom_metadata_map
    assert meta["strasnet_method"] == "ours" and "left_t" in meta["strasnet_joints"]


def test_efficientnet_lite0_psi_with_imagenet_weights(tiny_runs, tmp_path):
    """The offline pretrained trunk (TensorFlow 'SAME' padding computed per input) at 64 x 80."""
    robot = default_robot()
    psi = build_regressor({"backbone": "efficientnet_lite0", "weights": "imagenet", "head_channels": 16,
                           "head_hidden": [16, 16]}, robot).eval()
    content = model_from_checkpoint(tiny_runs["bsup_ks"]["best_ckpt"]) | {"image_size": [64, 80]}
    session = onnx_session(export_onnx(psi, content, tmp_path / "eff.onnx"))
    assert parity(psi, session, (64, 80)) <= TOLERANCE
