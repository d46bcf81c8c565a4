"""psi in int8 for ONNX Runtime: `strasnet export CKPT OUT.pt --int8 psi_int8.onnx`.

Static quantisation (``onnxruntime.quantization.quantize_static``): weights int8 per output
channel, activations uint8 with ranges measured on calibration frames (the training dataset's
train split by default, ``--calibration`` for others), ONNX Runtime's operator format (QLinearConv
and friends, run by its VNNI kernels on CPUs with AVX-512 VNNI). Measured on this project's
2-core CPU without native bf16 (docs/predict.md): about twice float32's speed; on the demo's
trained ResNet-18 psi the joints moved by at most 0.03 of their ranges and the test MAE did not
change. The file is read by ``--backend onnx-int8 onnx=psi_int8.onnx`` (``strasnet predict``).
"""

from __future__ import annotations

import tempfile
from itertools import islice
from pathlib import Path
from typing import Any

import numpy as np

from strasnet.data.frames import image_batch
from strasnet.errors import UserError
from strasnet.inference.onnx_export import INPUT, OnnxUnavailable, export_onnx
from strasnet.inference.sources import open_source
from strasnet.models.regressor import Regressor
from strasnet.paths import write_atomically

CALIBRATION_FRAMES = 128


def _quantization():
    try:
        from onnxruntime import quantization
    except ImportError as e:
        raise OnnxUnavailable("onnxruntime is not installed: pip install -e '.[onnx]' (onnx, onnxruntime, onnxscript)") from e
    return quantization


def calibration_images(content: dict[str, Any], source: str | Path | None = None,
                       frames: int = CALIBRATION_FRAMES) -> np.ndarray:
    """(N, 3, H, W) float32 in [0, 1] at the model's size: up to ``frames`` frames of ``source``
    (an image folder, video or dataset; a dataset's train split) or, by default, of the training
    dataset named in the model file's provenance."""
    if source is None:
        root = ((content.get("provenance") or {}).get("training_dataset") or {}).get("root")
        if not root or not Path(root).is_dir():
            raise UserError(f"int8 calibration: the training dataset ({root}) is not here; give frames of the "
                            "same kind with --calibration DIR")
        source, split = Path(root), "train"
    else:
        split = "train" if (Path(source) / "meta.yaml").is_file() else None
    rgb = [frame.rgb for frame in islice(open_source(source, split=split), frames)]
    return image_batch(rgb, tuple(int(v) for v in content["image_size"])).numpy()


def quantize_onnx(src: str | Path, out: str | Path, images: np.ndarray) -> Path:
    """An int8 copy of the ONNX psi ``src`` at ``out``, its activation ranges measured on
    ``images`` (N, 3, H, W) float32 in [0, 1]."""
    q = _quantization()
    if images.ndim != 4 or len(images) == 0:
        raise ValueError(f"quantize_onnx: images must be (N, 3, H, W) with N >= 1, got {images.shape}")

    class Frames(q.CalibrationDataReader):
        def __init__(self) -> None:
            self.i = 0

        def get_next(self):
            if self.i >= len(images):
                return None
            self.i += 1
            return {INPUT: images[self.i - 1:self.i]}

    with tempfile.TemporaryDirectory(prefix="strasnet-int8-") as tmp:
        prepared = Path(tmp) / "prepared.onnx"
        q.shape_inference.quant_pre_process(str(src), str(prepared))
        return write_atomically(out, lambda path: q.quantize_static(
            str(prepared), str(path), Frames(), quant_format=q.QuantFormat.QOperator, per_channel=True,
            weight_type=q.QuantType.QInt8, activation_type=q.QuantType.QUInt8))


def export_int8(psi: Regressor, content: dict[str, Any], out: str | Path, images: np.ndarray) -> Path:
    """psi (a model file's) as int8 ONNX at ``out``: exported in float32, then quantised."""
    with tempfile.TemporaryDirectory(prefix="strasnet-int8-") as tmp:
        fp32 = export_onnx(psi, content, Path(tmp) / "psi.onnx")
        return quantize_onnx(fp32, out, images)
