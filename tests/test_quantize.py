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


def test_a_scheme_keeps_the_nodes_it_names_in_float32(tmp_path):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    import onnx

    from strasnet.bench.speed_psi import pattern_images, settle
    from strasnet.inference.onnx_export import export_onnx
    from strasnet.inference.quantize import Scheme, file_weight_bits, float_nodes, quantize_onnx, weight_bits
    from strasnet.models.regressor import build_regressor
    from strasnet.robot.config import default_robot

    torch.manual_seed(0)
    spec = {"backbone": "resnet18", "cut": "layer1", "weights": None, "head_channels": 8, "head_hidden": [8, 8]}
    x = pattern_images(8, (32, 40), 1)
    psi = settle(build_regressor(spec, default_robot()), x)
    fp32 = export_onnx(psi, {"image_size": [32, 40], "method": "ours", "tolerance": 0.0, "joints": {}}, tmp_path / "psi.onnx")
    src = onnx.load(str(fp32))
    convs = [n.name for n in src.graph.node if n.op_type == "Conv"]
    heads = float_nodes(src, ("heads",))
    head_convs = [n for n in convs if n in heads]
    assert head_convs and len(float_nodes(src, ("head_fc",))) == 10  # 2 heads x (3 Gemm + 2 Relu)
    assert float_nodes(src, ("first_conv",)) == convs[:1]
    q = onnx.load(str(quantize_onnx(fp32, tmp_path / "q.onnx", x.numpy(), Scheme(keep_float=("first_conv", "heads")))))
    ops = {n.name: n.op_type for n in q.graph.node}
    assert ops[convs[0]] == "Conv" and all(ops[n] == "Conv" for n in head_convs)  # left in float32
    assert sum(op == "QLinearConv" for op in ops.values()) == len(convs) - 1 - len(head_convs)
    qdq = onnx.load(str(quantize_onnx(fp32, tmp_path / "qdq.onnx", x.numpy(), Scheme(format="qdq", calibration="entropy"))))
    kinds = {n.op_type for n in qdq.graph.node}
    assert "QuantizeLinear" in kinds and "DequantizeLinear" in kinds and "QLinearConv" not in kinds
    bits = weight_bits()  # 7 on a CPU whose int8 kernels saturate (no VNNI), else 8
    allowed = TOLERANCE["onnx-int8"] * (2 if bits == 7 else 1)  # a bit less: twice the weights' rounding step
    for path in (tmp_path / "q.onnx", tmp_path / "qdq.onnx"):
        assert file_weight_bits(path) == bits
        runner = make_runner(psi, (32, 40), backend="onnx-int8", onnx_path=path)
        with torch.no_grad():
            diff = float((runner(x) - psi(x)).abs().max())
        assert 0 < diff <= allowed, (path.name, diff)  # quantised, close on its own frames
    with pytest.raises(ValueError, match="keep_float .stem. unknown"):
        float_nodes(src, ("stem",))
