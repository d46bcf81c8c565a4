"""psi's runners (strasnet.inference.runtime): every backend gives float32's joints within its
tolerance on a tiny regressor whose outputs really vary, ``auto`` keeps the fastest backend it
measured among the exact ones that agree and the lossy ones the model file's accuracy check passed,
and the mistakes (unknown backend, wrong size, no onnxruntime) are one-line errors."""

from __future__ import annotations

import sys

import pytest
import torch

from strasnet.bench.speed_psi import pattern_images, settle
from strasnet.errors import UserError
from strasnet.inference import runtime
from strasnet.inference.onnx_export import OnnxUnavailable, export_onnx
from strasnet.inference.runtime import TOLERANCE, RunnerError, cpu_bf16_flags, make_runner
from strasnet.models.regressor import build_regressor
from strasnet.robot.config import default_robot

pytestmark = pytest.mark.filterwarnings("ignore")
SIZE = (32, 40)
TRUNKS = {
    "resnet18": {"backbone": "resnet18", "cut": "layer1", "head_channels": 8, "head_hidden": [8, 8]},
    "efficientnet_lite0": {"backbone": "efficientnet_lite0", "cut": "block1", "weights": None,
                           "head_channels": 8, "head_hidden": [8, 8]},
}


def images(n: int, seed: int = 1) -> torch.Tensor:
    """(n, 3, H, W) in [0, 1]: a colour per image and a smooth pattern (bench.speed_psi)."""
    return pattern_images(n, SIZE, seed)


def tiny_psi(trunk: str) -> torch.nn.Module:
    """A random psi made to behave like a trained one (bench.speed_psi.settle): batch-norm
    statistics from the images, each joint spreading with std 0.2 around 0.5 over them."""
    torch.manual_seed(0)
    return settle(build_regressor(TRUNKS[trunk], default_robot()), images(16))


@pytest.fixture(scope="module", params=list(TRUNKS))
def psi(request):
    return tiny_psi(request.param)


@pytest.mark.parametrize("backend", ["float32", "float32-cl", "bf16", "bf16-cl", "bf16-model-cl"])
def test_every_torch_backend_agrees_with_float32(psi, backend):
    x = images(8, seed=2)  # other images than the ones the statistics came from
    with torch.no_grad():
        ref = psi(x)  # (8, n)
    assert ref.std(0).min() > 0.1  # the joints really vary: agreeing is not trivial
    before = {k: v.clone() for k, v in psi.state_dict().items()}
    runner = make_runner(psi, SIZE, backend)
    out = runner(x)
    assert out.dtype == torch.float32 and out.device.type == "cpu" and out.shape == ref.shape
    diff = float((out - ref).abs().max())
    assert diff <= TOLERANCE[backend], (runner.name, diff)
    if backend.startswith("bf16"):
        assert diff > 1e-4  # bf16 arithmetic did run (float32 agrees to ~1e-6)
    assert runner.name == runtime.NAMES[backend]
    # psi itself is left as it was: float32, NCHW, same weights
    assert all(torch.equal(before[k], v) for k, v in psi.state_dict().items())
    assert all(p.dtype == torch.float32 and p.is_contiguous() for p in psi.parameters())  # NCHW, not channels_last


def test_onnx_backend_agrees_with_float32(tmp_path):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    psi = tiny_psi("resnet18")
    content = {"image_size": list(SIZE), "method": "ours", "tolerance": 0.0, "joints": {}}
    path = export_onnx(psi, content, tmp_path / "psi.onnx")
    x = images(5, seed=3)  # a batch the export never saw (dynamic batch)
    runner = make_runner(psi, SIZE, "onnx", onnx_path=path)
    with torch.no_grad():
        assert float((runner(x) - psi(x)).abs().max()) <= TOLERANCE["onnx"]
    assert runner.name == "onnxruntime"
    auto = make_runner(psi, SIZE, "auto", onnx_path=path)  # the ONNX file is one of auto's candidates
    assert "onnx" in auto.probe["measured"]
    auto = make_runner(psi, SIZE, "auto", try_onnx=True)  # exported on the fly
    assert auto.probe["measured"]["onnx"]["max_abs_diff"] <= TOLERANCE["onnx"]


def test_auto_keeps_the_fastest_backend_that_agrees(monkeypatch):
    psi = tiny_psi("resnet18")
    monkeypatch.setattr(runtime, "native_bf16", lambda device="cpu": True)  # try the bf16 paths too
    accepted = {"bf16-cl": True, "bf16-model-cl": True}  # a model file whose check passed both
    runner = make_runner(psi, SIZE, "auto", probe_runs=3, accepted=accepted)
    probe = runner.probe
    assert set(probe["measured"]) == {"float32", "float32-cl", "bf16-cl", "bf16-model-cl"}
    assert probe["chosen"] == runner.backend and runner.backend in runtime.BACKENDS and runner.backend != "auto"
    assert probe["check"] == accepted and probe["measured"]["bf16-cl"]["by"] == "accuracy check"
    chosen = probe["measured"][runner.backend]
    for backend, m in probe["measured"].items():  # the exact paths by the tolerance, the lossy by the check
        assert m["accepted"] == (m["max_abs_diff"] <= TOLERANCE[backend] if backend in runtime.EXACT else True)
    accepted_ms = [m["ms"] for m in probe["measured"].values() if m["accepted"]]
    assert chosen["ms"] == min(accepted_ms) and probe["measured"]["float32"]["max_abs_diff"] == 0.0
    x = images(4, seed=4)
    assert torch.equal(runner(x), make_runner(psi, SIZE, runner.backend)(x))  # the chosen path itself


def test_auto_takes_a_lossy_backend_only_where_the_check_passed_it(monkeypatch):
    psi = tiny_psi("resnet18")
    monkeypatch.setattr(runtime, "native_bf16", lambda device="cpu": True)
    # bf16 measured fastest whatever the clock says: only the check stands between it and auto
    monkeypatch.setattr(runtime, "probe_ms", lambda runner, x, runs: 1.0 if runner.backend.startswith("bf16") else 9.0)
    runner = make_runner(psi, SIZE, "auto")  # a model file without a check
    assert runner.backend in ("float32", "float32-cl") and set(runner.probe["measured"]) == {"float32", "float32-cl"}
    assert runner.probe["skipped"]["bf16-cl"] == runtime.NO_CHECK == runner.probe["skipped"]["bf16-model-cl"]
    assert runner.probe["check"] == "none in the model file"
    assert "strasnet check-backends MODEL DATA" in runtime.NO_CHECK
    runner = make_runner(psi, SIZE, "auto", accepted={"bf16-cl": False, "bf16-model-cl": True})
    assert runner.backend == "bf16-model-cl" and "bf16-cl" not in runner.probe["measured"]
    assert "failed the model file's accuracy check" in runner.probe["skipped"]["bf16-cl"]
    runner = make_runner(psi, SIZE, "auto", accepted={"onnx": True})  # a check that measured neither
    assert runner.backend in ("float32", "float32-cl")
    assert "--backends bf16-cl" in runner.probe["skipped"]["bf16-cl"]


def test_a_tolerance_of_ones_own_rejects_bf16_in_auto(monkeypatch):
    monkeypatch.setattr(runtime, "native_bf16", lambda device="cpu": True)
    runner = make_runner(tiny_psi("resnet18"), SIZE, "auto", tolerance=1e-6, accepted={"bf16-cl": True})
    assert runner.backend in ("float32", "float32-cl")  # bf16 differs by more than 1e-6
    assert not runner.probe["measured"]["bf16-cl"]["accepted"]
    assert make_runner(tiny_psi("resnet18"), SIZE, "bf16", tolerance=0.2).tolerance == 0.2


def test_auto_without_native_bf16_leaves_bf16_out_and_says_why(monkeypatch):
    monkeypatch.setattr(runtime, "native_bf16", lambda device="cpu": False)
    runner = make_runner(tiny_psi("resnet18"), SIZE, "auto")
    assert set(runner.probe["measured"]) == {"float32", "float32-cl"}
    assert "no native bf16" in runner.probe["skipped"]["bf16-cl"] and "onnx" in runner.probe["skipped"]
    runner = make_runner(tiny_psi("resnet18"), SIZE, "auto", accepted={"bf16-cl": True})  # passed, but emulated
    assert "no native bf16" in runner.probe["skipped"]["bf16-cl"] and "bf16-cl" not in runner.probe["measured"]


def test_onnx_without_onnxruntime_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # `import onnxruntime` now fails
    psi = tiny_psi("resnet18")
    (tmp_path / "psi.onnx").write_bytes(b"")
    with pytest.raises(OnnxUnavailable, match=r"onnxruntime is not installed: pip install -e '\.\[onnx\]'") as e:
        make_runner(psi, SIZE, "onnx", onnx_path=tmp_path / "psi.onnx")
    assert isinstance(e.value, UserError) and "\n" not in str(e.value)
    runner = make_runner(psi, SIZE, "auto", onnx_path=tmp_path / "psi.onnx")  # auto goes on without it
    assert "onnxruntime is not installed" in runner.probe["skipped"]["onnx"]


def test_mistakes_are_one_line_errors(tmp_path):
    psi = tiny_psi("resnet18")
    with pytest.raises(RunnerError, match="backend 'int4' unknown; choose one of float32, float32-cl"):
        make_runner(psi, SIZE, "int4")
    with pytest.raises(RunnerError, match=r"images must be \(B, 3, 32, 40\), got \(1, 3, 64, 80\)"):
        make_runner(psi, SIZE, "float32")(torch.rand(1, 3, 64, 80))
    with pytest.raises(RunnerError, match="no such file"):
        make_runner(psi, SIZE, "onnx", onnx_path=tmp_path / "missing.onnx")
    if not torch.cuda.is_available():
        with pytest.raises(RunnerError, match="CUDA is not available"):
            make_runner(psi, SIZE, "float32", device="cuda")


def test_cpu_bf16_flags_reads_cpuinfo(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nflags\t\t: fpu avx512f avx512_bf16 amx_tile amx_bf16\n")
    assert cpu_bf16_flags(info) == ["avx512_bf16", "amx_bf16"]
    info.write_text("flags\t\t: fpu avx512f avx512_vnni\n")
    assert cpu_bf16_flags(info) == [] and cpu_bf16_flags(tmp_path / "none") == []


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
@pytest.mark.parametrize("backend", ["float32", "bf16", "bf16-cl", "auto"])
def test_cuda_backends_agree_with_float32(backend):
    psi = tiny_psi("resnet18")
    x = images(8, seed=2)
    runner = make_runner(psi, SIZE, backend, device="cuda")
    with torch.no_grad():
        ref = psi(x)
    assert runner.name.startswith("cuda-") and runner.device.type == "cuda"
    assert float((runner(x) - ref).abs().max()) <= TOLERANCE[runner.backend]
