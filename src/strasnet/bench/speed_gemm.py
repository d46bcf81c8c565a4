"""The machine's matrix-product rates in each number format psi's backends compute in: the
ceilings of the speed benchmark's rows and goals.

:func:`gemm_rates` times a square ``n x n`` @ ``n x n`` product (2 n^3 operations) in the same run
as psi, the fastest of the timed calls (other jobs only ever slow a call down), through each
implementation a backend of that format runs on, and keeps the fastest per format (``via`` names
it, ``candidates`` has them all): one library's GEMM can be half another's on the same CPU (torch's
float32 ``a @ b`` goes to MKL, measured at half of oneDNN's and ONNX Runtime's float32 rate on an
AMD EPYC), and a ceiling below what psi reaches proves nothing.

- float32: torch ``a @ b``; oneDNN's 1 x 1 convolution in channels_last (the library of psi's
  torch convolutions; a 1 x 1 convolution of ``n`` channels over ``n`` pixels is this GEMM); ONNX Runtime's
  ``MatMul`` (MLAS, the ``onnx`` backend's);
- bf16: torch ``a @ b`` in bfloat16 and, on a CPU with native bf16, the oneDNN 1 x 1 convolution
  under bf16 autocast (a CPU without AVX-512 BF16 / AMX emulates bf16: its bf16 rate is then below
  its float32 rate, about a minute a call at 2048, and the report shows it);
- int8, on the CPU: ONNX Runtime's ``MatMulInteger`` (uint8 activations x int8 weights -> int32),
  the integer GEMM of the library (MLAS) whose QLinearConv runs the ``onnx-int8`` backend, and that
  ``QLinearConv`` itself as a 1 x 1 convolution (requantised to uint8, as the backend's layers are:
  on an AMD EPYC without VNNI it ran psi's int8 convolutions at up to 112 % of MatMulInteger's
  rate, docs/studies/inference-speed.md), on the VNNI kernels where the CPU has AVX-512 VNNI /
  AVX-VNNI (``inference.runners.int8_arithmetic``); the weights are 7-bit, so that the product is
  exact on the kernels without VNNI too (the rate does not depend on the values).

ONNX Runtime's rates are left out without onnxruntime / onnx, and off the CPU.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
import torch.nn.functional as F

from strasnet.bench.timing import time_calls
from strasnet.inference.runtime import native_bf16

GEMM_N = 2048
GEMM_FORMATS = ("float32", "bf16", "int8")
DTYPES = {"float32": torch.float32, "bf16": torch.bfloat16}


def _cpu_session(graph: Any) -> Any:
    """An ONNX Runtime CPU session of one ONNX ``graph`` (opset 13), with as many threads as torch has."""
    import onnxruntime as ort
    from onnx import helper

    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    options = ort.SessionOptions()
    options.intra_op_num_threads = torch.get_num_threads()
    return ort.InferenceSession(model.SerializeToString(), options, providers=["CPUExecutionProvider"])


def onnx_matmul(n: int, integer: bool) -> Callable[[], Any] | None:
    """A call of ONNX Runtime's ``MatMul`` (float32) or ``MatMulInteger`` (uint8 x int8 -> int32)
    on an ``n x n`` input and an ``n x n`` weight, with as many threads as torch has; None without
    onnxruntime / onnx."""
    try:
        import numpy as np
        import onnxruntime  # noqa: F401 - present, or no candidate (_cpu_session runs it)
        from onnx import TensorProto, helper
    except ImportError:
        return None
    rng = np.random.default_rng(0)
    if integer:
        # 7-bit weights, as the int8 scheme quantises them on a CPU without VNNI: there MLAS adds pairs of
        # uint8 x int8 products in saturating int16 (vpmaddubsw), exact only below 2^15; the rate is the same
        weight = rng.integers(-64, 64, size=(n, n), dtype=np.int8)
        x = rng.integers(0, 256, size=(n, n), dtype=np.uint8)
        op, x_type, w_type, y_type = "MatMulInteger", TensorProto.UINT8, TensorProto.INT8, TensorProto.INT32
    else:
        weight = rng.standard_normal((n, n)).astype(np.float32)
        x = rng.standard_normal((n, n)).astype(np.float32)
        op, x_type, w_type, y_type = "MatMul", TensorProto.FLOAT, TensorProto.FLOAT, TensorProto.FLOAT
    graph = helper.make_graph(
        [helper.make_node(op, ["a", "b"], ["y"])], "gemm", [helper.make_tensor_value_info("a", x_type, [n, n])],
        [helper.make_tensor_value_info("y", y_type, [n, n])],
        initializer=[helper.make_tensor("b", w_type, [n, n], weight.tobytes(), raw=True)])
    session = _cpu_session(graph)
    return lambda: session.run(None, {"a": x})


def onnx_qlinearconv(n: int) -> Callable[[], Any] | None:
    """A call of ONNX Runtime's ``QLinearConv``: a 1 x 1 convolution of ``n`` uint8 channels over
    ``n`` pixels with 7-bit int8 weights, requantised to uint8 (the same 2 n^3 operations as the
    ``n x n`` GEMM), with as many threads as torch has; None without onnxruntime / onnx."""
    try:
        import numpy as np
        import onnxruntime  # noqa: F401 - present, or no candidate (_cpu_session runs it)
        from onnx import TensorProto, helper
    except ImportError:
        return None
    rng = np.random.default_rng(0)
    weight = rng.integers(-64, 64, size=(n, n, 1, 1), dtype=np.int8)
    x = rng.integers(0, 256, size=(1, n, 1, n), dtype=np.uint8)
    scalar = lambda name, kind, value: helper.make_tensor(name, kind, [], [value])  # noqa: E731
    initializers = [helper.make_tensor("w", TensorProto.INT8, [n, n, 1, 1], weight.tobytes(), raw=True),
                    scalar("x_scale", TensorProto.FLOAT, 0.02), scalar("x_zero", TensorProto.UINT8, 128),
                    scalar("w_scale", TensorProto.FLOAT, 0.01), scalar("w_zero", TensorProto.INT8, 0),
                    scalar("y_scale", TensorProto.FLOAT, 0.5), scalar("y_zero", TensorProto.UINT8, 128)]
    node = helper.make_node("QLinearConv", ["x", "x_scale", "x_zero", "w", "w_scale", "w_zero", "y_scale", "y_zero"],
                            ["y"], kernel_shape=[1, 1])
    graph = helper.make_graph([node], "qconv", [helper.make_tensor_value_info("x", TensorProto.UINT8, [1, n, 1, n])],
                              [helper.make_tensor_value_info("y", TensorProto.UINT8, [1, n, 1, n])],
                              initializer=initializers)
    session = _cpu_session(graph)
    return lambda: session.run(None, {"x": x})


def int8_matmul(n: int) -> Callable[[], Any] | None:
    """ONNX Runtime's ``MatMulInteger`` call of :func:`onnx_matmul`."""
    return onnx_matmul(n, integer=True)


def candidates(fmt: str, device: str, n: int) -> dict[str, Callable[[], Any]]:
    """The implementations of format ``fmt`` timed on ``device``, by name."""
    on_cpu = torch.device(device).type == "cpu"
    g = torch.Generator().manual_seed(0)
    out: dict[str, Callable[[], Any]] = {}
    if fmt in DTYPES:
        a = torch.randn(n, n, generator=g).to(device, DTYPES[fmt])  # (n, n)
        b = torch.randn(n, n, generator=g).to(device, DTYPES[fmt])  # (n, n)
        out["torch matmul"] = lambda: a @ b
        if on_cpu and (fmt == "float32" or native_bf16("cpu")):
            x = torch.randn(1, n, 1, n, generator=g).contiguous(memory_format=torch.channels_last)  # n pixels
            w = torch.randn(n, n, 1, 1, generator=g).contiguous(memory_format=torch.channels_last)
            bf16 = fmt == "bf16"

            def conv() -> torch.Tensor:
                with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                    return F.conv2d(x, w)

            out["oneDNN 1x1 convolution, channels_last"] = conv
    if on_cpu and fmt in ("float32", "int8"):
        call = onnx_matmul(n, integer=fmt == "int8")
        if call is not None:
            out["ONNX Runtime " + ("MatMulInteger (uint8 x int8)" if fmt == "int8" else "MatMul")] = call
    if on_cpu and fmt == "int8":
        call = onnx_qlinearconv(n)
        if call is not None:
            out["ONNX Runtime QLinearConv 1x1 (uint8 x int8)"] = call
    return out


def gemm_rates(device: str = "cpu", n: int = GEMM_N, formats: Sequence[str] = GEMM_FORMATS,
               **timing: Any) -> dict[str, dict[str, Any]]:
    """Per format of ``formats`` on ``device``: the fastest implementation's operations per second
    (``gflop_per_s``: 2 per multiply-add, in 1e9 / s) of an ``n x n`` @ ``n x n`` product, its
    ``via``, times and ``candidates`` (every implementation's rate). A format with no
    implementation here (int8 on CUDA or without onnxruntime) is left out."""
    out: dict[str, dict[str, Any]] = {}
    for fmt in formats:
        rates = {}
        for via, call in candidates(fmt, device, n).items():
            t = time_calls(call, device, **timing)
            rates[via] = {"n": n, "ms": t["min_ms"], "median_ms": t["median_ms"], "runs": t["runs"],
                          "gflop_per_s": 2 * n**3 / t["min_ms"] / 1e6}
        if rates:
            via = max(rates, key=lambda k: rates[k]["gflop_per_s"])
            out[fmt] = {**rates[via], "via": via, "candidates": {k: v["gflop_per_s"] for k, v in rates.items()}}
    return out
