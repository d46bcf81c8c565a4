"""The fit score's networks as one graph, run by torch or by ONNX Runtime.

:class:`RelativeGraph` is the part of :meth:`FitScorer.relative
<strasnet.inference.fit_score.FitScorer.relative>` after the renders: from the frames x, the
masks m_hat = rho(k_hat) and beta's hole, it inpaints x_b, paints x_hat = phi(m_hat, x_b) and
returns L_r(x_hat, x) / L_r(x_b, x) per frame, with Gamma(x) computed once::

    x (B, 3, H, W), m_hat (B, I, H, W), hole (B, 1, H, W)  ->  relative (B,)

These are nearly all of the score's multiply-adds (the renders are cheap element-wise work that
stays in torch). Exported whole (:func:`fit_session`: ``torch.onnx.export(..., dynamo=True)``,
dynamic batch), ONNX Runtime fuses each convolution with its BatchNorm and ReLU and runs it in
float32: the same arithmetic as torch's, its scores within :data:`ONNX_TOLERANCE` (relative) of
torch's float32 (measured 4e-7 on the CPU benchmark's bottleneck at 128 x 160), about twice as
fast on a CPU as torch's NCHW float32 (docs/predict.md).

The export takes seconds (about 20 at 128 x 160 on 2 cores), so its bytes are cached under
:func:`cache_dir`, named by a digest of everything the graph holds (the networks' weights and
buffers, the loss's layers and weights, the image size, torch's version): a model file is
exported once per machine. A cache that cannot be written is skipped with the graph built in
memory.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import torch
from torch import nn

from strasnet.inference.onnx_export import OnnxUnavailable
from strasnet.inference.runners import onnxruntime_module
from strasnet.losses.perceptual import PerceptualLoss
from strasnet.paths import write_atomically

GRAPH_VERSION = 1  # of RelativeGraph's inputs and output; part of the cache's digest
INPUTS, OUTPUT = ("x", "m_hat", "hole"), "relative"
ONNX_TOLERANCE = 1e-4  # largest |relative_onnx / relative_float32 - 1| of a frame that onnx is held to


class RelativeGraph(nn.Module):
    """``(x, m_hat, hole) -> L_r(x_hat, x) / L_r(x_b, x)`` (B,), the module docstring's graph; it
    holds the scorer's own networks (no copy)."""

    def __init__(self, inpainter: nn.Module, phi: nn.Module, loss: PerceptualLoss):
        super().__init__()
        self.inpainter, self.phi, self.loss = inpainter, phi, loss

    def forward(self, x: torch.Tensor, m_hat: torch.Tensor, hole: torch.Tensor) -> torch.Tensor:
        loss = self.loss
        x_b = self.inpainter.inpaint(x, hole).float()  # = beta(x, k)
        x_hat = self.phi(m_hat, x_b).float()
        fx = loss.features(x)  # once for both losses
        fit = loss.per_frame_of_features(loss.features(x_hat), fx, x_hat, x)
        background = loss.per_frame_of_features(loss.features(x_b), fx, x_b, x)
        return fit / background.clamp_min(1e-12)


def cache_dir() -> Path:
    """``$STRASNET_CACHE``, else ``$XDG_CACHE_HOME/strasnet``, else ``~/.cache/strasnet``."""
    if os.environ.get("STRASNET_CACHE"):
        return Path(os.environ["STRASNET_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "strasnet"


def digest(graph: RelativeGraph, size: tuple[int, int], masks: int) -> str:
    """A hex digest of everything the exported graph depends on."""
    h = hashlib.sha256()
    loss = graph.loss
    head = {"version": GRAPH_VERSION, "torch": torch.__version__, "size": list(size), "masks": masks,
            "backbone": loss.backbone, "layers": list(loss.layers), "layer_weights": list(loss.layer_weights),
            "pixel": loss.pixel, "pixel_weight": loss.pixel_weight}
    h.update(json.dumps(head, sort_keys=True).encode())
    for name, tensor in sorted(graph.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def export_graph(graph: RelativeGraph, size: tuple[int, int], masks: int, opset: int = 18) -> bytes:
    """The ONNX bytes of ``graph`` (eval mode) for frames of ``size`` and ``masks`` instruments,
    batch dynamic."""
    try:
        import onnxscript  # noqa: F401  (the dynamo exporter's)
    except ImportError as e:
        raise OnnxUnavailable("onnxscript is not installed: pip install -e '.[onnx]' (onnx, onnxruntime, onnxscript)") from e
    h, w = size
    example = (torch.rand(2, 3, h, w), torch.rand(2, masks, h, w), torch.zeros(2, 1, h, w))
    batch = torch.export.Dim("batch", min=1, max=1024)
    shapes = {name: {0: batch} for name in INPUTS}
    program = torch.onnx.export(graph.eval(), example, input_names=list(INPUTS), output_names=[OUTPUT],
                                dynamic_shapes=shapes, opset_version=opset, dynamo=True, verbose=False)
    return program.model_proto.SerializeToString()


def graph_bytes(graph: RelativeGraph, size: tuple[int, int], masks: int) -> tuple[bytes, dict[str, Any]]:
    """The exported graph from the cache, or exported now (and cached); with where it came from."""
    key = digest(graph, size, masks)
    path = cache_dir() / f"fit-score-{key[:24]}.onnx"
    if path.is_file():
        return path.read_bytes(), {"onnx": str(path), "exported": False}
    model = export_graph(graph, size, masks)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomically(path, lambda tmp: tmp.write_bytes(model))
        where = str(path)
    except OSError:
        where = None  # no cache here: the graph lives in memory only
    return model, {"onnx": where, "exported": True}


class OnnxRelative:
    """``(x, m_hat, hole) -> relative`` (B,) float32 through an ONNX Runtime session of the graph
    (CPU, torch's thread count); ``source`` says whether it was exported now and where it is cached."""

    def __init__(self, graph: RelativeGraph, size: tuple[int, int], masks: int):
        ort = onnxruntime_module()
        model, self.source = graph_bytes(graph, size, masks)
        options = ort.SessionOptions()
        options.intra_op_num_threads = torch.get_num_threads()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        self.session = ort.InferenceSession(model, options, providers=["CPUExecutionProvider"])

    def __call__(self, x: torch.Tensor, m_hat: torch.Tensor, hole: torch.Tensor) -> torch.Tensor:
        feeds = {name: t.detach().float().cpu().contiguous().numpy() for name, t in zip(INPUTS, (x, m_hat, hole))}
        (out,) = self.session.run([OUTPUT], feeds)
        return torch.from_numpy(out)
