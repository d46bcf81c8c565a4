"""psi in int8 for ONNX Runtime: `strasnet export CKPT OUT.pt --int8 psi_int8.onnx`, and the int8
file `strasnet check-backends` makes and checks.

Static quantisation (``onnxruntime.quantization.quantize_static``) by a :class:`Scheme`; the
default, :data:`SCHEME`: weights int8 per output channel, activations uint8 with min-max ranges
measured on 128 calibration frames (the training dataset's train split by default,
``--calibration`` for others), ONNX Runtime's operator format (QLinearConv and friends, run by its
VNNI kernels on CPUs with AVX-512 VNNI), and the graph's first two convolutions left in float32.

Why that one: measured on psi fitted for 2 epochs at 570 x 760 (oracle_k, 360 semi-synthetic
frames; the accuracy check on the 36 test frames, :mod:`strasnet.inference.acceptance`) on a
2-core AMD EPYC with AVX-512 VNNI and BF16, batch 1, shared with other jobs (indicative). With
every convolution in int8, ResNet-50/layer2 passed the check (50.5 ms, a third of bf16-cl's
time) but EfficientNet-Lite0/block4 failed it on the IoU (left -0.035, right -0.008; its joints
moved by up to 5.4 deg). Keeping its first two convolutions in float32, the stem on the
normalised image and the first depthwise one, cut its mean deviation from float32 fourfold (0.079
to 0.020 of the joints' noise sigma; no other single convolution did better than 0.059) and made
it pass (IoU +0.002 / -0.0005) at the same speed (20.3 ms); ResNet-50 passes with it too, with
smaller deviations, at 54.3 ms. Per-tensor weights, 7-bit weights (``reduce_range``), and QDQ
with nodes left in float failed the check on one model or both; percentile ranges passed like
min-max, at no gain; the heads in float32 were slower and no more accurate; 288 calibration
frames instead of 128 changed nothing that the check sees.

On a CPU without int8 dot products (no AVX-512 VNNI, AVX-VNNI or AMX) ONNX Runtime's kernels add
pairs of uint8 x int8 products in saturating int16 (AVX2's vpmaddubsw), which 8-bit weights
overflow: on such a 2-core AMD EPYC (AVX2 only) a tiny psi's QDQ int8 moved its joints by 0.37 of
their range against 0.05 allowed (tests/test_quantize.py). There the scheme takes 7-bit weights
(``reduce_range``), whose pair sums stay exact; an int8 file made with 8-bit weights elsewhere is
no ``auto`` candidate there (:mod:`strasnet.inference.runtime`).
"""

from __future__ import annotations

import ast
import re
import tempfile
from dataclasses import dataclass
from itertools import islice
from pathlib import Path
from typing import Any

import numpy as np

from strasnet.data.frames import image_batch
from strasnet.errors import UserError
from strasnet.inference.onnx_export import INPUT, OnnxUnavailable, export_onnx
from strasnet.inference.runners import int8_arithmetic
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


@dataclass(frozen=True)
class Scheme:
    """How psi is quantised: ONNX Runtime's ``format`` (``qoperator``: QLinearConv and friends;
    ``qdq``: QuantizeLinear / DequantizeLinear pairs that its optimiser fuses), the activation
    ranges' ``calibration`` (``minmax``; ``percentile``, at ``percentile``; ``entropy``), weights
    ``per_channel``, ``reduce_range`` (7-bit weights; None: where this CPU's int8 kernels saturate,
    :func:`~strasnet.inference.runners.int8_arithmetic`, else 8-bit), the nodes kept in float32 (``keep_float``:
    ``first_conv``, the trunk's stem; ``first_convs:N``, the first N convolutions in the graph's
    order; ``head_fc``, the heads' fully connected layers; ``heads``, all of the heads), and ``stride``, the calibration frames whose activations ONNX Runtime holds
    at once before it merges their ranges into the running ones (None: all of them; every
    activation of a frame is held, hundreds of MB at 570 x 760). Min-max ranges merge exactly;
    entropy's histograms do not (measured on the tiny psi of tests/test_quantize.py: a frame at a
    time moved joints by 0.54 of their range, all at once by 0.04), so entropy takes them all."""

    format: str = "qoperator"
    calibration: str = "minmax"
    per_channel: bool = True
    reduce_range: bool | None = None
    keep_float: tuple[str, ...] = ()
    percentile: float = 99.999
    stride: int | None = 1

    def __post_init__(self) -> None:
        if self.calibration == "entropy" and self.stride is not None:
            object.__setattr__(self, "stride", None)


SCHEME = Scheme(keep_float=("first_convs:2",))  # measured the best (module docstring)


def weight_bits(scheme: Scheme = SCHEME) -> int:
    """7 or 8: the weights' bits ``scheme`` quantises to on this CPU."""
    if scheme.reduce_range is None:
        return 7 if int8_arithmetic() == "saturating" else 8
    return 7 if scheme.reduce_range else 8


def file_weight_bits(model: bytes | str | Path) -> int:
    """7 or 8: the bits the int8 weights of the ONNX ``model`` (bytes or file) use (7: every int8
    initializer within [-64, 64], what ``reduce_range`` writes: a pair of uint8 x int8 products then
    stays within 2 x 255 x 64 = 32640 < 2^15)."""
    import onnx
    from onnx import numpy_helper

    proto = onnx.load_from_string(model) if isinstance(model, bytes) else onnx.load(str(model))
    for init in proto.graph.initializer:
        if init.data_type == onnx.TensorProto.INT8:
            w = numpy_helper.to_array(init)
            if w.size and (w.min() < -64 or w.max() > 64):
                return 8
    return 7


def _scopes(node: Any) -> list[str]:
    """The module paths torch's exporter recorded for an ONNX node (``['', 'heads.left', 'heads.left.fc', ...]``)."""
    value = next((p.value for p in node.metadata_props if p.key.endswith("name_scopes")), "[]")
    try:
        return [str(v) for v in ast.literal_eval(value)]
    except (ValueError, SyntaxError):
        return []


def float_nodes(model: Any, keep: tuple[str, ...]) -> list[str]:
    """The names of the nodes of the ONNX ``model`` that ``keep`` (see :class:`Scheme`) leaves in float32."""
    first = 0
    for item in keep:
        if item == "first_conv" or re.fullmatch(r"first_convs:[1-9]\d*", item):
            first = max(first, 1 if item == "first_conv" else int(item.split(":")[1]))
        elif item not in ("head_fc", "heads"):
            raise ValueError(f"int8 scheme: keep_float '{item}' unknown; choose first_conv, first_convs:N, head_fc, heads")
    convs = [n.name for n in model.graph.node if n.op_type == "Conv"]
    names = convs[:first]
    for n in model.graph.node:
        scopes = _scopes(n)
        if "heads" in keep and any(v.startswith("heads.") for v in scopes):
            names.append(n.name)
        elif "head_fc" in keep and any(re.fullmatch(r"heads\.[^.]+\.fc", v) for v in scopes):
            names.append(n.name)
    return names


def quantize_onnx(src: str | Path, out: str | Path, images: np.ndarray, scheme: Scheme = SCHEME) -> Path:
    """An int8 copy of the ONNX psi ``src`` at ``out``, its activation ranges measured on
    ``images`` (N, 3, H, W) float32 in [0, 1], by ``scheme`` (its ``stride`` frames at a time: ONNX
    Runtime would otherwise hold every frame's every activation, tens of GB at 570 x 760)."""
    q = _quantization()
    import onnx

    if images.ndim != 4 or len(images) == 0:
        raise ValueError(f"quantize_onnx: images must be (N, 3, H, W) with N >= 1, got {images.shape}")

    class Frames(q.CalibrationDataReader):
        def __init__(self) -> None:
            self.i, self.end = 0, len(images)

        def __len__(self) -> int:
            return len(images)

        def set_range(self, start_index: int, end_index: int) -> None:
            self.i, self.end = start_index, min(end_index, len(images))

        def get_next(self):
            if self.i >= self.end:
                return None
            self.i += 1
            return {INPUT: images[self.i - 1:self.i]}

    methods = {"minmax": q.CalibrationMethod.MinMax, "percentile": q.CalibrationMethod.Percentile,
               "entropy": q.CalibrationMethod.Entropy}
    formats = {"qoperator": q.QuantFormat.QOperator, "qdq": q.QuantFormat.QDQ}
    with tempfile.TemporaryDirectory(prefix="strasnet-int8-") as tmp:
        prepared = Path(tmp) / "prepared.onnx"
        q.shape_inference.quant_pre_process(str(src), str(prepared))
        exclude = float_nodes(onnx.load(str(src)), scheme.keep_float)
        options = {"CalibPercentile": scheme.percentile}
        if scheme.stride is not None and scheme.stride < len(images):
            options["CalibStridedMinMax"] = scheme.stride  # ONNX Runtime needs it to divide the frames
            images = images[: len(images) - len(images) % scheme.stride]
        reduce_range = weight_bits(scheme) == 7
        return write_atomically(out, lambda path: q.quantize_static(
            str(prepared), str(path), Frames(), quant_format=formats[scheme.format], per_channel=scheme.per_channel,
            reduce_range=reduce_range, weight_type=q.QuantType.QInt8, activation_type=q.QuantType.QUInt8,
            calibrate_method=methods[scheme.calibration], nodes_to_exclude=exclude, extra_options=options))


def export_int8(psi: Regressor, content: dict[str, Any], out: str | Path, images: np.ndarray,
                scheme: Scheme = SCHEME) -> Path:
    """psi (a model file's) as int8 ONNX at ``out``: exported in float32, then quantised by ``scheme``."""
    with tempfile.TemporaryDirectory(prefix="strasnet-int8-") as tmp:
        fp32 = export_onnx(psi, content, Path(tmp) / "psi.onnx")
        return quantize_onnx(fp32, out, images, scheme)


def int8_model(psi: Regressor, content: dict[str, Any], out: str | Path,
               data: str | Path | None = None) -> tuple[Path, str]:
    """psi as int8 ONNX at ``out``, calibrated on the training split named in the model file's
    provenance or, where that dataset is not here, on ``data``'s train split; returns the file and
    what it was calibrated on, in words."""
    try:
        images, on = calibration_images(content), "the model's training split"
    except UserError:
        if data is None:
            raise
        images, on = calibration_images(content, data), f"{data}'s train split"
    return export_int8(psi, content, out, images), f"calibrated on {len(images)} frames of {on}"
