"""The speed benchmark on one tiny configuration: every part runs, the report is well formed, the
GFLOP count matches one made by hand from the layers' shapes, the GEMM rates are their operations
over their time; the goals count only backends whose accuracy check passed (fake checks of the
check's documented shape), the overlay goal's target follows native bf16, the trained models'
fit composes."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from torch import nn

from strasnet.bench.machine import busy_processes
from strasnet.bench.speed import run_benchmark
from strasnet.bench.speed_command import bench, parse_size
from strasnet.bench.speed_goals import OVERLAY_LOOP, bench_loop, check_goals
from strasnet.bench.speed_parts import regressor_spec
from strasnet.bench.speed_gemm import gemm_rates
from strasnet.bench.speed_psi import build_psi, format_share, gflop_per_frame
from strasnet.bench.speed_report import to_markdown, write_reports
from strasnet.bench.timing import time_calls
from strasnet.robot.config import default_robot

pytestmark = pytest.mark.filterwarnings("ignore")
# gemm_n 128: on a CPU without native bf16, the default 2048 GEMM takes about a minute a call in bf16
TINY = {"sizes": [(16, 20)], "batch": 2, "runs": 2, "budget_s": 0.05, "warmup_s": 0.0, "backends": ["float32", "bf16-cl"],
        "gemm_n": 128}


def _positive(row: dict, keys: tuple[str, ...]) -> None:
    for key in keys:
        assert isinstance(row[key], (int, float)) and row[key] > 0, (key, row[key])


@pytest.fixture(scope="module")
def result():
    loop = {"name": "predict", "run": lambda n: time.sleep(0.002 * n), "frames": 5, "size": (16, 20), "backend": "float32"}
    return run_benchmark(regressors=["resnet18", "efficientnet_lite0"], devices=["cpu"], loops=[loop], **TINY)


def test_report_structure(result, tmp_path):
    m = result["machine"]
    assert m["cpu"] and m["torch"] == torch.__version__ and m["torch_threads"] == torch.get_num_threads()
    assert set(m["devices"]) == {"cpu"} and m["opengl"] and isinstance(m["cpu_bf16"], list)
    assert isinstance(m["busy_processes"], list)
    assert [(r["name"], r["runner"], r["height"], r["width"]) for r in result["regressors"]] == [
        ("resnet18", "float32", 16, 20),
        ("resnet18", "bf16-channels_last", 16, 20),
        ("efficientnet_lite0", "float32", 16, 20),
        ("efficientnet_lite0", "bf16-channels_last", 16, 20),
    ]
    gemm = result["gemm"]["cpu"]
    for key in ("float32", "bf16", "int8")[: len(gemm)]:
        assert gemm[key]["n"] == 128 and gemm[key]["gflop_per_s"] == pytest.approx(2 * 128**3 / gemm[key]["ms"] / 1e6)
    for r in result["regressors"]:
        assert r["device"] == "cpu" and r["batch"] == 2 and r["weights"] == "random" and r["check"] is None
        _positive(r, ("parameters_M", "latency_ms", "latency_min_ms", "latency_runs", "frames_per_s",
                      "batch_ms", "batch_runs", "throughput_images_per_s", "gflop_per_frame"))
        assert r["latency_min_ms"] <= r["latency_ms"] and "load_1min" in r and r["batch_skipped"] is None
        assert r["frames_per_s"] == pytest.approx(1e3 / r["latency_ms"])
        assert r["throughput_images_per_s"] == pytest.approx(2e3 / r["batch_ms"])
        assert r["gflop_per_s"] == pytest.approx(r["gflop_per_frame"] * r["frames_per_s"])
        assert r["fraction_of_bf16_gemm"] == pytest.approx(r["gflop_per_s"] / gemm["bf16"]["gflop_per_s"])
        assert r["fraction_of_float32_gemm"] == pytest.approx(r["gflop_per_s"] / gemm["float32"]["gflop_per_s"])
        assert format_share(r, gemm) == pytest.approx(r["gflop_per_s"] / gemm[r["format"]]["gflop_per_s"])
    f32 = [r for r in result["regressors"] if r["backend"] == "float32"]
    bf16 = [r for r in result["regressors"] if r["backend"] == "bf16-cl"]
    assert all(r["max_abs_diff_vs_float32"] == 0.0 for r in f32)  # float32 is the reference
    assert all(1e-4 < r["max_abs_diff_vs_float32"] < 0.5 for r in bf16)  # bf16 did run, and stays near
    assert result["regressors"][2]["cut"] == "block4"  # from conf/regressor/efficientnet_lite0.yaml
    (loop,) = result["loops"]
    assert loop["frames"] == 5 and 1e3 / 2 * 0.5 < loop["frames_per_s"] <= 1e3 / 2  # sleeps 2 ms a frame
    predict_goal = next(g for g in result["goals"] if g["goal"].startswith("whole predict loop"))
    assert predict_goal["met"] is True and predict_goal["frames_per_s"] == loop["frames_per_s"]
    (soft,) = result["soft_renderer"]
    assert soft["batch"] == 2
    _positive(soft, ("forward_ms", "forward_backward_ms", "forward_ms_per_frame", "forward_runs"))
    (ref,) = result["reference_renderer"]
    _positive(ref, ("ms_per_frame", "frames_per_s", "frames", "supersample"))

    json_path, md_path = write_reports(result, tmp_path / "reports")
    assert json.loads(json_path.read_text()) == json.loads(json.dumps(result))  # plain JSON, round trip
    md = md_path.read_text()
    assert md == to_markdown(result)
    assert "| resnet18 (resnet18 / layer2) |" in md and "efficientnet_lite0 / block4" in md
    assert m["cpu"] in md and "16 x 20" in md and "## Goals" in md and "## Whole loops" in md
    assert "GEMM 128 x 128, measured in this run" in md and "int8 dot products (VNNI): " in md
    f32 = next(r for r in result["regressors"] if r["backend"] == "float32")  # its share of float32's GEMM
    assert f"| {100 * format_share(f32, result['gemm']['cpu']):.0f} % (float32) |" in md


def test_time_calls_measures_what_it_calls():
    """A call that sleeps 20 ms is timed at 20 ms or a little more; runs stop at the budget."""
    t = time_calls(lambda: time.sleep(0.02), runs=50, budget_s=0.1, warmup_s=0.0)
    assert 20.0 <= t["min_ms"] <= t["median_ms"] < 60.0
    assert 1 <= t["runs"] <= 6 and t["warmup_calls"] == 1
    assert time_calls(lambda: None, runs=3, budget_s=10.0, warmup_s=0.0)["runs"] == 3


def test_options_are_checked():
    assert parse_size("570x760") == (570, 760)
    with pytest.raises(Exception, match="HEIGHTxWIDTH"):
        parse_size("570-760")
    with pytest.raises(FileNotFoundError, match="resnet50"):  # the message lists the known configs
        regressor_spec("resnet51")
    with pytest.raises(ValueError, match="parts"):
        run_benchmark(parts=["gpu-magic"], devices=["cpu"], **TINY)
    with pytest.raises(ValueError, match="backends"):
        run_benchmark(devices=["cpu"], **(TINY | {"backends": ["auto"]}))
    assert regressor_spec("resnet50")["weights"] is None  # no weights file needed to time it


def test_main_writes_both_files(tmp_path, capsys):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    bench(sizes="16x20", regressors="resnet18", parts="regressors", devices="cpu", backends="float32,onnx",
          no_train=True, latency_only=True, runs=1, budget_s=0, warmup_s=0, batch=2, gemm_n=128, out=tmp_path,
          work=tmp_path / "work", command="strasnet bench speed --sizes 16x20")
    data = json.loads((tmp_path / "bench-speed.json").read_text())
    assert data["command"] == "strasnet bench speed --sizes 16x20"
    assert data["soft_renderer"] == [] and data["reference_renderer"] == []
    f32, onnx = data["regressors"]
    assert onnx["runner"] == "onnxruntime" and onnx["max_abs_diff_vs_float32"] <= 1e-4
    assert f32["batch_ms"] is None and f32["batch_skipped"] == "latency only"
    assert data["trained"]["models"] == {} and data["checks"] == [] and data["total_s"] >= data["wall_s"]
    out = capsys.readouterr().out
    assert "| resnet18 (resnet18 / layer2) |" in out and "Throughput left out ('-'): batch 1 only." in out


def count_gflop(net: nn.Module, size: tuple[int, int]) -> float:
    """GFLOP of one frame counted by hand: 2 x (C_out x C_in / groups x kh x kw) per output pixel of
    every convolution, 2 x in x out per linear layer."""
    total = []

    def conv(m, _inp, out):
        total.append(2 * out.shape[1] * (m.in_channels // m.groups) * m.kernel_size[0] * m.kernel_size[1]
                     * out.shape[2] * out.shape[3])

    def linear(m, _inp, out):
        total.append(2 * m.in_features * m.out_features)

    hooks = [m.register_forward_hook(conv if isinstance(m, nn.Conv2d) else linear)
             for m in net.modules() if isinstance(m, (nn.Conv2d, nn.Linear))]
    with torch.no_grad():
        net(torch.rand(1, 3, *size))
    for h in hooks:
        h.remove()
    return sum(total) / 1e9


@pytest.mark.parametrize("name", ["resnet18", "efficientnet_lite0"])
def test_gflop_per_frame_is_the_layers_multiply_adds(name):
    net = build_psi(name, regressor_spec(name), default_robot())
    assert gflop_per_frame(net, (64, 80)) == pytest.approx(count_gflop(net, (64, 80)), rel=1e-9)


def test_gemm_rate_is_its_flops_over_its_time():
    """Each format's rate is its fastest implementation's 2 n^3 operations over its fastest call."""
    pytest.importorskip("onnxruntime")
    rates = gemm_rates(n=64, runs=3, budget_s=0.1, warmup_s=0.0)
    assert set(rates) == {"float32", "bf16", "int8"}
    for r in rates.values():
        assert r["n"] == 64 and r["gflop_per_s"] == pytest.approx(2 * 64**3 / r["ms"] / 1e6) and r["runs"] >= 1
        assert r["gflop_per_s"] == max(r["candidates"].values()) == r["candidates"][r["via"]]
    assert {"torch matmul", "oneDNN 1x1 convolution, channels_last", "ONNX Runtime MatMul"} == set(rates["float32"]["candidates"])
    assert set(rates["int8"]["candidates"]) == {"ONNX Runtime MatMulInteger (uint8 x int8)",
                                                "ONNX Runtime QLinearConv 1x1 (uint8 x int8)"}
    assert set(gemm_rates(n=32, formats=("float32",), runs=1, budget_s=0.0, warmup_s=0.0)) == {"float32"}


def test_every_gemm_candidate_computes_the_product():
    """The 1 x 1 convolution and ONNX Runtime's MatMul time the n x n product they stand for."""
    pytest.importorskip("onnxruntime")
    from strasnet.bench.speed_gemm import candidates

    for name, call in candidates("float32", "cpu", 16).items():
        out = call()
        out = out[0] if isinstance(out, list) else out.detach().numpy()
        assert out.size == 16 * 16, name  # n outputs for each of n rows / pixels


def test_int8_gemm_computes_the_integer_product():
    """The int8 rate times a real uint8 x int8 product: its result is numpy's, in int32."""
    pytest.importorskip("onnxruntime")
    import numpy as np

    from strasnet.bench.speed_gemm import int8_matmul

    (y,) = int8_matmul(8)()
    rng = np.random.default_rng(0)
    b = rng.integers(-64, 64, size=(8, 8), dtype=np.int8)  # the same draws, in the same order
    a = rng.integers(0, 256, size=(8, 8), dtype=np.uint8)
    assert y.dtype == np.int32 and (y == a.astype(np.int32) @ b.astype(np.int32)).all()


def test_int8_qlinearconv_computes_the_requantised_product():
    """The 1 x 1 QLinearConv candidate is the n x n product of the zero-point-shifted uint8 input
    and the int8 weights, scaled by x_scale w_scale / y_scale, shifted by y_zero, in uint8."""
    pytest.importorskip("onnxruntime")
    import numpy as np

    from strasnet.bench.speed_gemm import onnx_qlinearconv

    n = 8
    (y,) = onnx_qlinearconv(n)()
    rng = np.random.default_rng(0)
    w = rng.integers(-64, 64, size=(n, n, 1, 1), dtype=np.int8)[:, :, 0, 0]  # the same draws, in the same order
    x = rng.integers(0, 256, size=(1, n, 1, n), dtype=np.uint8)[0, :, 0, :]  # (channels, pixels)
    acc = w.astype(np.int64) @ (x.astype(np.int64) - 128)  # (out channels, pixels)
    expected = np.clip(np.round(acc * 0.02 * 0.01 / 0.5) + 128, 0, 255)
    assert y.dtype == np.uint8 and y.shape == (1, n, 1, n)
    assert np.abs(y[0, :, 0, :].astype(np.int64) - expected).max() <= 1  # rounding of the requantisation


def test_bench_loop_times_the_whole_call():
    row = bench_loop("predict", lambda n: time.sleep(0.01 * n), frames=4, size=(64, 80), warmup_frames=0)
    assert row["frames"] == 4 and 0.04 <= row["seconds"] < 0.2
    assert row["frames_per_s"] == pytest.approx(4 / row["seconds"])
    with pytest.raises(ValueError, match="frames=0"):
        bench_loop("predict", lambda n: None, frames=0, size=(64, 80))


def test_busy_processes_sees_a_busy_child():
    child = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.2)
        busy = busy_processes(interval_s=0.3, top=50, min_percent=1.0)
        assert any(p["pid"] == child.pid and p["cpu_percent"] > 1.0 for p in busy)
    finally:
        child.kill()
        child.wait()


def test_a_model_file_is_timed_at_its_own_size(tmp_path):
    """--models: a trained psi from its model file, at the model's image size only."""
    from strasnet.inference.model_file import export_model

    model = export_model(Path(__file__).parent / "data" / "checkpoints_v0" / "bsup_ks.ckpt", tmp_path / "m.pt")
    result = run_benchmark(regressors=[], models=[model], parts=["regressors"], devices=["cpu"],
                           **(TINY | {"sizes": [(16, 20), (24, 32)]}))
    assert [(r["name"], r["backend"], r["height"], r["width"]) for r in result["regressors"]] == [
        ("model m.pt", "float32", 32, 40), ("model m.pt", "bf16-cl", 32, 40)]  # its size, not --sizes
    assert result["regressors"][0]["backbone"] == "resnet18" and result["regressors"][1]["max_abs_diff_vs_float32"] > 0


def test_predict_loops_time_the_loop_of_a_model_file(tiny_runs, tmp_path):
    """--predict-model: the whole predict loop on generated clips, at the model's size and 570 x 760;
    the row's frames / s is the loop's (start-up apart), and `predict` at the model's size meets or
    misses the 100 frames/s goal."""
    from strasnet.bench.speed_predict import predict_loops

    model = Path(tiny_runs["ours"]["model_file"])  # a bottleneck's: carries the decoder
    loops = predict_loops(model, tmp_path, frames_small=4, frames_full=3)
    result = run_benchmark(regressors=[], parts=[], devices=["cpu"], loops=loops, **TINY)
    rows = {(r["name"], r["height"]): r for r in result["loops"]}
    assert set(rows) == {("predict", 32), ("predict batch 1", 32), ("predict float32", 32), ("predict + overlay", 32),
                         ("predict + fit score", 32), ("predict", 570), ("predict + overlay", 570), (OVERLAY_LOOP, 570)}
    for r in rows.values():
        assert r["frames_per_s"] == pytest.approx(r["frames"] / r["seconds"], rel=1e-2) and r["startup_s"] >= 0
        assert {"decode", "psi", "filter"} <= set(r["parts_frames_per_s"]) and r["model_size"] == [32, 40]
    assert "fit_score" in rows[("predict + fit score", 32)]["parts_frames_per_s"]
    assert "fit_score" not in rows[("predict", 32)]["parts_frames_per_s"]
    assert "drawing" in rows[("predict + overlay", 570)]["parts_frames_per_s"]
    assert {"drawing", "fit_score"} <= set(rows[(OVERLAY_LOOP, 570)]["parts_frames_per_s"])
    assert rows[("predict float32", 32)]["backend"] == "float32"
    scored = rows[(OVERLAY_LOOP, 570)]
    assert scored["fit_score_backend"] in ("float32", "float32-cl", "onnx", "bf16")
    assert set(scored["gflop_per_frame"]) == {"psi", "fit_score"} and min(scored["gflop_per_frame"].values()) > 0
    assert set(rows[("predict", 570)]["gflop_per_frame"]) == {"psi"} and rows[("predict", 570)]["fit_score_backend"] is None
    # the other parts alone, at 570 x 760 only; drawing and encoding for the rows with an overlay
    assert set(scored["parts_alone_ms"]) == {"decode", "preprocess", "drawing", "encoding"}
    assert min(scored["parts_alone_ms"].values()) > 0
    assert set(rows[("predict", 570)]["parts_alone_ms"]) == {"decode", "preprocess"}
    assert "parts_alone_ms" not in rows[("predict", 32)]
    goal = next(g for g in result["goals"] if "predict loop" in g["goal"])
    assert goal["frames_per_s"] == max(r["frames_per_s"] for (n, h), r in rows.items() if n == "predict" and h == 32)
    overlay = next(g for g in result["goals"] if g["goal"].startswith("predict with overlay"))
    assert overlay["met"] is None  # a 32 x 40 model: not the overlay goal's 128 x 160
    assert "Whole loops" in to_markdown(result)


# --------------------------------------------------------------------------- goals and accuracy checks
JOINTS = {"left_t": "mm", "left_r": "deg", "right_t": "mm"}
RULE = {"mae_rel": 0.02, "noise_frac": 0.05, "iou_abs": 0.005, "text": "the test rule"}


def backend_check(passed: bool, scale: float = 0.5) -> dict:
    """One backend's part of a check (acceptance.check_backends' shape): every joint's allowance 0.1,
    its |d MAE| ``scale`` x 0.1 (x 3 on right_t when failed)."""
    d_mae = {j: scale * 0.1 * (-1) ** i for i, j in enumerate(JOINTS)}
    if not passed:
        d_mae["right_t"] = 0.3
    return {"name": "runner", "mae": {j: 1.0 for j in JOINTS}, "iou": {"left": 0.8, "right": 0.7},
            "d_mae": d_mae, "allowed_d_mae": {j: 0.1 for j in JOINTS}, "d_iou": {"left": 0.001, "right": -0.003},
            "per_frame": {"max_abs_d": {"left_t": 0.4, "left_r": 2.0, "right_t": 0.6},
                          "p95_abs_d": {"left_t": 0.2, "left_r": 1.0, "right_t": 0.1},
                          "mean_abs_d": {j: 0.05 for j in JOINTS}},
            "passed": passed, "failures": [] if passed else ["right_t: |d MAE| 0.3 > 0.1"], "seconds": 1.0}


def fake_check(passed: dict[str, bool], calls: list | None = None):
    """A stand-in for acceptance.check_backends: ``passed[backend]`` (default True) for each backend asked."""
    def check(model, data, split="test", backends=None, int8=None, frames=None, device="cpu", log=None):
        if calls is not None:
            calls.append({"model": model, "data": data, "split": split, "backends": list(backends), "int8": int8,
                          "device": device})
        return {"rule": RULE, "data": str(data), "split": split, "frames": 4,
                "reference": {"backend": "float32", "mae": {j: 1.0 for j in JOINTS}, "iou": {"left": 0.8}, "seconds": 1.0},
                "backends": {b: backend_check(passed.get(b, True)) for b in backends}, "skipped": {}}
    return check


def checked(passed: bool | None) -> dict | None:
    from strasnet.bench.speed_check import numbers

    if passed is None:
        return {"passed": None, "why": "left out"}
    entry = {"check": fake_check({"x": passed})("m.pt", "d", backends=["x"]), "left_out": {}}
    return numbers(entry, "x", JOINTS)


def _row(name, fps, backend="float32-cl", check=None, size=(570, 760), device="cpu", gflop=60.0, fmt_=None):
    from strasnet.bench.speed_psi import FORMAT

    return {"name": name, "device": device, "height": size[0], "width": size[1], "frames_per_s": fps, "backend": backend,
            "format": fmt_ or FORMAT.get(backend, "float32"), "gflop_per_frame": gflop, "check": check,
            "weights": "trained"}


GEMM = {"cpu": {f: {"n": 2048, "gflop_per_s": v} for f, v in (("float32", 300.0), ("bf16", 600.0), ("int8", 1200.0))}}


def _goal(goals, start):
    return next(g for g in goals if g["goal"].startswith(start))


def test_numbers_of_a_check_are_its_fractions_and_units():
    n = checked(False)
    # right_t: |0.3| / 0.1; the d IoU of the largest magnitude; per unit, the largest joint's value
    assert n["passed"] is False and n["mae_joint"] == "right_t" and n["mae_fraction"] == pytest.approx(3.0)
    assert n["d_iou"] == -0.003 and n["max_abs_d"] == {"mm": 0.6, "deg": 2.0} and n["p95_abs_d"] == {"mm": 0.2, "deg": 1.0}
    assert checked(True)["mae_fraction"] == pytest.approx(0.5) and checked(True)["passed"] is True
    from strasnet.bench.speed_check import numbers

    assert numbers(None, "float32", JOINTS) == {"passed": True, "reference": True}  # the reference, always
    assert numbers({"check": None, "left_out": {"bf16": "no native bf16"}}, "bf16", JOINTS) == {
        "passed": None, "why": "no native bf16"}


def test_a_faster_backend_that_failed_its_check_does_not_meet_a_goal():
    rows = [_row("resnet50", 6.0, "float32", {"passed": True, "reference": True}),
            _row("resnet50", 11.0, "bf16-cl", checked(True)),
            _row("resnet50", 20.0, "onnx-int8", checked(False)),  # fast enough, but changes the answer
            _row("resnet50", 16.0, "bf16-model-cl", checked(None)),  # fast enough, not checked
            _row("resnet50", 99.0, "onnx-int8", checked(True), size=(64, 80))]  # another size
    goal = _goal(check_goals({"gemm": GEMM, "regressors": rows, "loops": [], "machine": {}}), "psi ResNet-50")
    assert (goal["met"], goal["frames_per_s"], goal["backend"]) == (False, 11.0, "bf16-cl")
    assert goal["check"]["passed"] and goal["check"]["mae_fraction"] == pytest.approx(0.5)
    assert [(f["backend"], f["frames_per_s"]) for f in goal["faster_failed"]] == [("onnx-int8", 20.0)]
    assert [(f["backend"], f["why"]) for f in goal["faster_unchecked"]] == [("bf16-model-cl", "left out")]
    # ceilings at 60 GFLOP a frame: float32 5, bf16 10, int8 20; int8 not accepted, so bf16's is the one
    assert goal["ceilings"] == {"float32": 5.0, "bf16": 10.0, "int8": 20.0}
    assert (goal["ceiling_format"], goal["ceiling_frames_per_s"], goal["above_ceiling"]) == ("bf16", 10.0, True)
    # the same int8 row with a passed check: it is the goal's, met, and its format's ceiling accepted
    rows[2] = _row("resnet50", 20.0, "onnx-int8", checked(True))
    goal = _goal(check_goals({"gemm": GEMM, "regressors": rows, "loops": [], "machine": {}}), "psi ResNet-50")
    assert (goal["met"], goal["backend"], goal["faster_failed"], goal["ceiling_format"]) == (True, "onnx-int8", [], "int8")
    assert goal["above_ceiling"] is False


def test_without_a_passed_check_only_float32_counts():
    rows = [_row("efficientnet_lite0", 9.0, "float32", {"passed": True, "reference": True}),
            _row("efficientnet_lite0", 30.0, "onnx", None)]  # random weights: no check
    goal = _goal(check_goals({"gemm": GEMM, "regressors": rows, "loops": [], "machine": {}}), "psi EfficientNet")
    assert (goal["backend"], goal["frames_per_s"], goal["met"]) == ("float32", 9.0, False)
    assert goal["faster_unchecked"][0]["backend"] == "onnx"
    goal = _goal(check_goals({"gemm": GEMM, "regressors": rows[1:], "loops": [], "machine": {}}), "psi EfficientNet")
    assert (goal["backend"], goal["met"]) == (None, False)  # measured, nothing counts: not met


@pytest.mark.parametrize("bf16, target", [(True, 50.0), (False, 25.0)])
def test_the_overlay_goal_follows_native_bf16(bf16, target):
    loop = {"name": OVERLAY_LOOP, "device": "cpu", "height": 570, "width": 760, "model_size": [128, 160],
            "frames_per_s": 30.0, "backend": "bf16-cl", "parts_frames_per_s": {"decode": 300.0, "drawing": 90.0}}
    other = dict(loop, model_size=[64, 80], frames_per_s=90.0)  # another model size: not this goal's
    goals = check_goals({"gemm": {}, "regressors": [], "loops": [loop, other], "machine": {"native_bf16": bf16}})
    goal = _goal(goals, "predict with overlay and fit score, 570 x 760 video, model at 128 x 160")
    assert goal["target_frames_per_s"] == target and goal["frames_per_s"] == 30.0 and goal["met"] is (30.0 >= target)
    assert ("this one: with" if bf16 else "this one: without") in goal["target_rule"]
    assert goal["parts_frames_per_s"] == {"decode": 300.0, "drawing": 90.0}
    from strasnet.bench.speed_report_goals import goal_lines

    assert (f"{goal['goal']}: end to end 30.0 frames / s; its parts decode 300, drawing 90 frames / s."
            in goal_lines({"goals": goals}))


def test_a_loop_goal_gets_the_ceilings_of_its_networks_together():
    loop = {"name": OVERLAY_LOOP, "device": "cpu", "height": 570, "width": 760, "model_size": [128, 160],
            "frames_per_s": 11.0, "backend": "float32-channels_last", "fit_score_backend": "onnx",
            "gflop_per_frame": {"psi": 3.0, "fit_score": 12.0}, "parts_frames_per_s": {"fit_score": 16.0}}
    goal = _goal(check_goals({"gemm": GEMM, "regressors": [], "loops": [loop], "machine": {}}), "predict with overlay")
    # 15 GFLOP a frame: float32 300 / 15 = 20, bf16 40, int8 80; only float32 ran, so its ceiling is the
    # one, under the target (25: no native bf16 here)
    assert goal["ceilings"] == {"float32": 20.0, "bf16": 40.0, "int8": 80.0}
    assert (goal["ceiling_format"], goal["above_ceiling"], goal["met"]) == ("float32", True, False)
    goal = _goal(check_goals({"gemm": GEMM, "regressors": [], "loops": [dict(loop, fit_score_backend="bf16")],
                              "machine": {}}), "predict with overlay")
    assert (goal["ceiling_format"], goal["ceiling_frames_per_s"], goal["above_ceiling"]) == ("bf16", 40.0, False)
    from strasnet.bench.speed_report_goals import goal_lines

    assert "its networks' GFLOP per frame psi 3.00, fit_score 12.00." in "\n".join(goal_lines({"goals": [goal]}))
    bare = _goal(check_goals({"gemm": GEMM, "regressors": [], "loops": [dict(loop, gflop_per_frame=None)],
                              "machine": {}}), "predict with overlay")
    assert bare["ceilings"] == {} and bare["ceiling_format"] is None  # no GFLOP measured: no ceiling


def test_a_loop_goal_with_its_other_parts_alone_gets_the_ceilings_with_the_parts():
    loop = {"name": OVERLAY_LOOP, "device": "cpu", "height": 570, "width": 760, "model_size": [128, 160],
            "frames_per_s": 11.0, "backend": "float32-channels_last", "fit_score_backend": "onnx",
            "gflop_per_frame": {"psi": 3.0, "fit_score": 12.0}, "parts_frames_per_s": {"fit_score": 16.0},
            "parts_alone_ms": {"decode": 5.0, "drawing": 20.0}}
    machine = {"torch_threads": 2, "cpu_count": 2}
    goal = _goal(check_goals({"gemm": GEMM, "regressors": [], "loops": [loop], "machine": machine}), "predict with overlay")
    # float32: the networks alone 20 frames/s = 0.1 core-s a frame on 2 threads, + 0.025 of the parts:
    # 2 / 0.125 = 16; bf16 2 / (0.05 + 0.025) = 26.7 (above the target 25, but bf16 did not run)
    assert goal["ceilings"] == {"float32": 20.0, "bf16": 40.0, "int8": 80.0}
    assert goal["ceilings_with_parts"] == pytest.approx({"float32": 16.0, "bf16": 80 / 3, "int8": 2 / 0.05})
    assert (goal["ceiling_format"], goal["ceiling_frames_per_s"], goal["above_ceiling"]) == ("float32", 16.0, True)
    # a spare core takes the parts: 4 cores, 2 threads: min(20, 4 / 0.125 = 32) = the networks' 20
    wide = _goal(check_goals({"gemm": GEMM, "regressors": [], "loops": [loop],
                              "machine": {"torch_threads": 2, "cpu_count": 4}}), "predict with overlay")
    assert wide["ceilings_with_parts"]["float32"] == 20.0
    from strasnet.bench.speed_report_goals import goal_lines

    text = "\n".join(goal_lines({"goals": [goal]}))
    assert "**float32 20.0 (16.0 with the parts)**" in text
    assert "its other parts alone, one thread each, ms a frame decode 5.00, drawing 20.00." in text


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the report of a machine without CUDA")
def test_cuda_rows_are_not_measured_without_cuda(result):
    cuda = [g for g in result["goals"] if g["device"] == "cuda"]
    assert cuda and all(g["met"] is None and g["frames_per_s"] is None for g in cuda)
    md = to_markdown(result)
    assert all(f"| {g['goal']} | 300 | - | - |" in md and "not measured" in md for g in cuda)
    # a CUDA goal counts bf16 rows alone (half precision), once they are measured and checked
    rows = [_row("resnet50", 400.0, "float32", {"passed": True, "reference": True}, device="cuda"),
            _row("resnet50", 350.0, "bf16-cl", checked(True), device="cuda")]
    goal = _goal(check_goals({"gemm": {}, "regressors": rows, "loops": [], "machine": {}}), "psi ResNet-50 / layer2, 570 x 760, batch 1, half")
    assert (goal["backend"], goal["met"]) == ("bf16-cl", True)


def test_the_report_shows_the_checks_and_the_cpu(tmp_path):
    rows = [_row("resnet50", 6.0, "float32", {"passed": True, "reference": True}),
            _row("resnet50", 11.0, "bf16-cl", checked(True)), _row("resnet50", 20.0, "onnx-int8", checked(False))]
    for r in rows:
        r.update(backbone="resnet50", cut="layer2", parameters_M=1.0, runner=r["backend"], latency_ms=1e3 / r["frames_per_s"],
                 latency_runs=3, gflop_per_s=1.0, fraction_of_bf16_gemm=0.1, fraction_of_float32_gemm=0.2, batch=2,
                 batch_ms=None, batch_runs=0, batch_skipped="latency only", throughput_images_per_s=None,
                 max_abs_diff_vs_float32=0.01, load_1min=1.0)
    check = {"name": "resnet50", "model": "r50.pt", "data": "data", "device": "cpu", "backends": ["bf16-cl", "onnx-int8"],
             "left_out": {"float32": "the check's reference"}, "int8_onnx": "x.onnx", "int8_s": 30.0, "seconds": 60.0,
             "error": None, "check": fake_check({"onnx-int8": False})("r50.pt", "data", backends=["bf16-cl", "onnx-int8"])}
    result = {"command": "c", "date": "d", "wall_s": 1.0, "total_s": 2.0, "paper_ms_per_image": 30.0,
              "machine": {"cpu": "Test CPU 9000", "cpu_count": 2, "torch_threads": 2, "cpu_bf16": ["avx512_bf16"],
                          "native_bf16": True, "cpu_int8": ["avx512_vnni"], "torch": "t", "cuda": None, "python": "p",
                          "platform": "x", "devices": {"cpu": "Test CPU 9000"}, "load_average": None,
                          "load_average_end": None, "busy_processes": None},
              "settings": {"warmup_s": 0, "runs": 1, "budget_s": 0, "max_call_s": 0}, "gemm": GEMM,
              "checks": [check], "regressors": rows, "loops": [], "soft_renderer": [], "reference_renderer": []}
    result["goals"] = check_goals(result)
    md = to_markdown(result)
    assert "- CPU: Test CPU 9000, 2 cores seen, torch threads 2; native bf16: avx512_bf16; int8 dot products (VNNI): avx512_vnni" in md
    assert "float32 300 GFLOP/s, bf16 600 GFLOP/s, int8 1200 GOP/s" in md
    # the goal's row: bf16-cl with its check's numbers, int8 named as faster and failed, the ceilings
    assert ("| psi ResNet-50 / layer2, 570 x 760, batch 1 (CPU) | 15 | 11.0 | bf16-cl | 0.50 (left_t) | -0.0030 | "
            "0.6 mm, 2 deg | 0.2 mm, 1 deg | float32 5.0, **bf16 10.0**, int8 20.0 (target above every accepted "
            "format's ceiling) | **not met** | onnx-int8 20.0 f/s (largest abs d MAE / allowance 3.00, d IoU -0.0030) |") in md
    assert "The rule: the test rule." in md and "## Accuracy checks of the backends" in md
    assert "| onnx-int8 | **failed** | 3.00 (right_t) | -0.0030 | right_t: \\|d MAE\\| 0.3 > 0.1 | 1 |" in md
    assert "| bf16-cl | passed | 0.50 (left_t) |" in md


def test_run_check_calibrates_int8_and_hands_the_file_to_the_check(tmp_path, make_dataset, monkeypatch):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    from strasnet.bench import speed_check
    from strasnet.errors import UserError
    from strasnet.inference.model_file import export_model

    monkeypatch.setattr(speed_check, "CALIBRATION_FRAMES", 2)
    model = export_model(Path(__file__).parent / "data" / "checkpoints_v0" / "bsup_ks.ckpt", tmp_path / "m.pt")
    data = make_dataset(tmp_path / "data")  # 32 x 40, the model's size
    calls: list = []
    entry = speed_check.run_check("tiny", model, data, ["float32", "bf16-cl", "onnx-int8"], "cpu", tmp_path / "int8",
                                  check=fake_check({}, calls), log=lambda _m: None)
    (call,) = calls
    assert call["int8"] == entry["int8_onnx"] and Path(entry["int8_onnx"]).is_file() and call["split"] == "test"
    assert entry["left_out"]["float32"] == "the check's reference" and "float32" not in call["backends"]
    assert ("bf16-cl" in call["backends"]) is speed_check.native_bf16("cpu")  # emulated bf16 is left out
    assert entry["check"]["backends"]["onnx-int8"]["passed"] and entry["error"] is None

    def pending(*_a, **_k):
        raise UserError("data: no test split")

    entry = speed_check.run_check("tiny", model, data, ["float32", "float32-cl"], "cpu", tmp_path, check=pending,
                                  log=lambda _m: None)
    assert entry["check"] is None and "no test split" in entry["error"]
    assert speed_check.numbers(entry, "float32-cl", JOINTS) == {"passed": None, "why": entry["error"]}


def test_a_trained_model_is_timed_with_its_check(tmp_path, make_dataset):
    """``trained``: the model's rows at its size carry its check; random weights at the other sizes."""
    from strasnet.inference.model_file import export_model

    conf = tmp_path / "conf"
    (conf / "regressor").mkdir(parents=True)
    (conf / "regressor" / "tiny.yaml").write_text("backbone: resnet18\ncut: layer1\nhead_channels: 8\nhead_hidden: [16, 8]\n")
    model = export_model(Path(__file__).parent / "data" / "checkpoints_v0" / "bsup_ks.ckpt", tmp_path / "m.pt")
    calls: list = []
    result = run_benchmark(regressors=["tiny"], parts=["regressors"], devices=["cpu"], conf_dir=conf,
                           trained={"tiny": model}, check_data=make_dataset(tmp_path / "data"),
                           check=fake_check({"bf16-cl": False}, calls), work=tmp_path / "int8",
                           **(TINY | {"sizes": [(16, 20), (32, 40)]}))
    rows = {(r["height"], r["backend"]): r for r in result["regressors"]}
    assert {(h, r["weights"]) for (h, _), r in rows.items()} == {(16, "random"), (32, "trained")}
    assert rows[32, "float32"]["check"] == {"passed": True, "reference": True}
    bf16 = rows[32, "bf16-cl"]["check"]
    assert bf16["passed"] is False if calls and "bf16-cl" in calls[0]["backends"] else bf16["passed"] is None
    assert rows[16, "bf16-cl"]["check"] is None and result["checks"][0]["model"] == str(model)
    with pytest.raises(Exception, match="not conf/regressor/resnet18.yaml"):
        run_benchmark(regressors=["resnet18"], parts=["regressors"], devices=["cpu"], trained={"resnet18": model},
                      check_data=tmp_path / "data", check=fake_check({}), **TINY)


# --------------------------------------------------------------------------- the trained models
@pytest.mark.parametrize("name, backbone, cut", [("resnet50", "resnet50", "layer2"),
                                                 ("efficientnet_lite0", "efficientnet_lite0", "block4")])
def test_the_trained_models_fit_composes(tmp_path, name, backbone, cut):
    """The benchmark's fit is oracle_k (psi on the true k, tolerance 0) at 570 x 760, on the CPU."""
    from strasnet.bench.speed_trained import fit_overrides
    from strasnet.hydra_app import compose_stage

    cfg = compose_stage("fit", fit_overrides(name, tmp_path / "data"), tmp_path / "run")
    assert cfg.stage.name == "baseline" and cfg.stage.task.target == "k" and cfg.tolerance == 0
    assert (cfg.regressor.backbone, cfg.regressor.cut) == (backbone, cut)
    assert list(cfg.data.image_size) == [570, 760] and cfg.data.batch_size == 4 and cfg.data.root == str(tmp_path / "data")
    assert cfg.trainer.max_epochs == 2 and cfg.trainer.accelerator == "cpu"


def test_a_finished_fit_is_reused_only_with_the_same_overrides(tmp_path):
    import yaml

    from strasnet.bench.speed_trained import finished_fit, parse_trained

    run = tmp_path / "fit"
    (run / ".hydra").mkdir(parents=True)
    (run / "model.pt").write_bytes(b"x")
    (run / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(["a=1", "b=2"]))
    (run / "fit.json").write_text(json.dumps({"status": "finished", "model_file": str(run / "model.pt")}))
    assert finished_fit(run, ["a=1", "b=2"])["model_file"] == str(run / "model.pt")
    assert finished_fit(run, ["a=1", "b=3"]) is None
    (run / "model.pt").unlink()
    assert finished_fit(run, ["a=1", "b=2"]) is None  # the model file is gone
    model = tmp_path / "r50.pt"
    model.write_bytes(b"x")
    assert parse_trained(f"resnet50={model}", ["resnet50", "efficientnet_lite0"]) == {"resnet50": model}
    for bad, match in ((f"resnet51={model}", "not among"), ("resnet50", "NAME=MODEL_FILE"), ("resnet50=nope.pt", "no such")):
        with pytest.raises(Exception, match=match):
            parse_trained(bad, ["resnet50"])


def test_trained_models_are_fitted_once_then_reused(tmp_path):
    """The whole maker at a tiny size: a dataset, one oracle_k fit per regressor, a model file each;
    a second call reuses both (no fit), a given file is taken as it is."""
    from strasnet.bench.speed_trained import trained_models

    logs: list[str] = []
    models, info = trained_models(["resnet18"], {}, tmp_path, size=(32, 40), frames=20, epochs=1, log=logs.append)
    (m,) = models.values()
    assert m["made"] and not m["reused"] and Path(m["model"]).is_file() and m["fit_s"] > 0
    assert info["generated"] and Path(info["data"], "meta.yaml").is_file() and "regressor=resnet18" in m["overrides"]
    assert not info["reused"]
    again, info = trained_models(["resnet18"], {}, tmp_path, size=(32, 40), frames=20, epochs=1, log=logs.append)
    assert again["resnet18"]["reused"] and again["resnet18"]["model"] == m["model"] and info["reused"]
    given, info = trained_models(["resnet18"], {"resnet18": Path(m["model"])}, tmp_path, data=info["data"])
    assert given["resnet18"] == {"model": m["model"], "made": False} and not info["generated"]


def test_a_row_off_the_cpu_takes_the_cpu_check_where_its_own_could_not_run():
    from strasnet.bench.speed import row_check
    from strasnet.bench.speed_report_goals import check_cells

    cpu = {"check": fake_check({"bf16-cl": True})("m.pt", "d", backends=["bf16-cl"]), "left_out": {}}
    cuda = {"check": None, "left_out": {}, "error": "check_backends takes no device: no check on cuda"}
    got = row_check(cuda, cpu, "bf16-cl", JOINTS)
    assert got["passed"] is True and got["checked_on"] == "cpu" and "checked on the CPU" in check_cells(got)[0]
    assert row_check(cpu, cpu, "bf16-cl", JOINTS).get("checked_on") is None  # the CPU's own
    assert row_check(cuda, None, "bf16-cl", JOINTS) == {"passed": None, "why": cuda["error"]}  # nothing to go on
