"""psi as ONNX: `strasnet export CKPT OUT.pt --onnx OUT.onnx`.

The graph is psi alone: images (B, 3, H, W) RGB in [0, 1] at the model's size -> normalised joints
(B, n) (the model file's ``joints`` ranges turn them into physical units). The batch is dynamic.
It is made with the exporter torch recommends today (``torch.onnx.export(..., dynamo=True)``,
which needs ``onnxscript``); ``onnx`` and ``onnxruntime`` are the optional extra
``pip install -e '.[onnx]'``. The joint names, ranges and the method travel in the graph's
metadata.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from strasnet.errors import UserError
from strasnet.paths import write_atomically
from strasnet.models.regressor import Regressor

INPUT, OUTPUT = "image", "k_hat_norm"


class OnnxUnavailable(UserError, ImportError):
    """ONNX export or runtime asked for, its packages not installed (names the extra)."""


def _require(module: str):
    try:
        return __import__(module)
    except ImportError as e:
        raise OnnxUnavailable(f"{module} is not installed: pip install -e '.[onnx]' (onnx, onnxruntime, onnxscript)") from e


def export_onnx(psi: Regressor, content: dict[str, Any], out: str | Path, opset: int = 18) -> Path:
    """Write psi (eval mode) to ``out`` with a dynamic batch; written under a temporary name, then
    renamed."""
    _require("onnxscript")
    onnx = _require("onnx")
    h, w = content["image_size"]
    example = torch.rand(2, 3, h, w)
    batch = torch.export.Dim("batch", min=1, max=1024)
    program = torch.onnx.export(psi.eval(), (example,), input_names=[INPUT], output_names=[OUTPUT],
                                dynamic_shapes={"image": {0: batch}}, opset_version=opset, dynamo=True)
    model = program.model_proto
    meta = {"strasnet_method": content["method"], "strasnet_tolerance": str(content["tolerance"]),
            "strasnet_joints": json.dumps(content["joints"]), "strasnet_image_size": json.dumps(content["image_size"])}
    for key, value in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    return write_atomically(out, lambda tmp: onnx.save_model(model, str(tmp)))


def onnx_session(path: str | Path):
    """An ONNX Runtime session of an exported psi (CPU)."""
    ort = _require("onnxruntime")
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def run_onnx(session, images: torch.Tensor) -> torch.Tensor:
    """Normalised joints (B, n) of images (B, 3, H, W) in [0, 1] through ONNX Runtime."""
    (out,) = session.run([OUTPUT], {INPUT: images.detach().cpu().float().numpy()})
    return torch.from_numpy(out)
