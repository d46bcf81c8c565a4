"""The speed benchmark on one tiny configuration: every part runs, the report is well formed, the
GFLOP count matches one made by hand from the layers' shapes, the goals are judged as stated."""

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
from strasnet.bench.speed import bench, parse_size, run_benchmark
from strasnet.bench.speed_goals import bench_loop, check_goals
from strasnet.bench.speed_parts import regressor_spec
from strasnet.bench.speed_psi import build_psi, gemm_rates, gflop_per_frame
from strasnet.bench.speed_report import goal_lines, to_markdown, write_reports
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
    for key in ("float32", "bf16"):
        assert gemm[key]["n"] == 128 and gemm[key]["gflop_per_s"] == pytest.approx(2 * 128**3 / gemm[key]["ms"] / 1e6)
    for r in result["regressors"]:
        assert r["device"] == "cpu" and r["batch"] == 2
        _positive(r, ("parameters_M", "latency_ms", "latency_min_ms", "latency_runs", "frames_per_s",
                      "batch_ms", "batch_runs", "throughput_images_per_s", "gflop_per_frame"))
        assert r["latency_min_ms"] <= r["latency_ms"] and "load_1min" in r and r["batch_skipped"] is None
        assert r["frames_per_s"] == pytest.approx(1e3 / r["latency_ms"])
        assert r["throughput_images_per_s"] == pytest.approx(2e3 / r["batch_ms"])
        assert r["gflop_per_s"] == pytest.approx(r["gflop_per_frame"] * r["frames_per_s"])
        assert r["fraction_of_bf16_gemm"] == pytest.approx(r["gflop_per_s"] / gemm["bf16"]["gflop_per_s"])
        assert r["fraction_of_float32_gemm"] == pytest.approx(r["gflop_per_s"] / gemm["float32"]["gflop_per_s"])
    f32 = [r for r in result["regressors"] if r["backend"] == "float32"]
    bf16 = [r for r in result["regressors"] if r["backend"] == "bf16-cl"]
    assert all(r["max_abs_diff_vs_float32"] == 0.0 for r in f32)  # float32 is the reference
    assert all(1e-4 < r["max_abs_diff_vs_float32"] < 0.5 for r in bf16)  # bf16 did run, and stays near
    assert result["regressors"][2]["cut"] == "block4"  # from conf/regressor/efficientnet_lite0.yaml
    (loop,) = result["loops"]
    assert loop["frames"] == 5 and 1e3 / 2 * 0.5 < loop["frames_per_s"] <= 1e3 / 2  # sleeps 2 ms a frame
    predict_goal = next(g for g in result["goals"] if "predict" in g["goal"])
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
    assert m["cpu"] in md and "16 x 20" in md and "## Goals (issue 11)" in md and "## Whole loops" in md
    assert "GEMM 128 x 128, measured in this run" in md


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
          latency_only=True, runs=1, budget_s=0, warmup_s=0, batch=2, gemm_n=128, out=tmp_path,
          command="strasnet bench speed --sizes 16x20")
    data = json.loads((tmp_path / "bench-speed.json").read_text())
    assert data["command"] == "strasnet bench speed --sizes 16x20"
    assert data["soft_renderer"] == [] and data["reference_renderer"] == []
    f32, onnx = data["regressors"]
    assert onnx["runner"] == "onnxruntime" and onnx["max_abs_diff_vs_float32"] <= 1e-4
    assert f32["batch_ms"] is None and f32["batch_skipped"] == "latency only"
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
    rates = gemm_rates(n=64, runs=3, budget_s=0.1, warmup_s=0.0)
    assert set(rates) == {"float32", "bf16"}
    for r in rates.values():
        assert r["n"] == 64 and r["gflop_per_s"] == pytest.approx(2 * 64**3 / r["ms"] / 1e6) and r["runs"] >= 1


def _row(name, fps, backend="float32-cl", diff=0.0, tol=1e-4, size=(570, 760), device="cpu", gflop=60.0):
    return {"name": name, "device": device, "height": size[0], "width": size[1], "frames_per_s": fps,
            "backend": backend, "max_abs_diff_vs_float32": diff, "tolerance": tol, "gflop_per_frame": gflop}


def test_goals_take_the_fastest_backend():
    result = {"gemm": {"cpu": {"float32": {"gflop_per_s": 300.0}, "bf16": {"gflop_per_s": 1500.0}}},
              "regressors": [_row("resnet50", 4.0, "float32"), _row("resnet50", 16.0, "bf16-cl", 0.01, 0.05),
                             _row("resnet50", 99.0, size=(64, 80)),  # another size
                             _row("efficientnet_lite0", 20.0, gflop=15.0)],
              "loops": [_row("predict", 120.0, size=(64, 80)), _row("predict", 9.0)]}
    r50, lite0, loop, cuda = check_goals(result)
    assert (r50["met"], r50["frames_per_s"], r50["backend"]) == (True, 16.0, "bf16-cl")
    assert (r50["max_abs_diff_vs_float32"], r50["agrees"]) == (0.01, True)
    assert r50["ceiling_frames_per_s"] == pytest.approx(1500.0 / 60.0)
    assert (lite0["met"], lite0["frames_per_s"], lite0["ceiling_frames_per_s"]) == (False, 20.0, 100.0)
    assert (loop["met"], loop["frames_per_s"]) == (True, 120.0)  # at the model's size, not 570 x 760
    assert cuda["met"] is None and cuda["frames_per_s"] is None  # nothing measured on CUDA
    result["regressors"].append(_row("resnet50", 40.0, "broken", 0.5, 0.05))  # fastest, but disagrees
    r50 = check_goals(result)[0]
    assert (r50["backend"], r50["met"], r50["agrees"]) == ("bf16-cl", True, True)  # not met by a changed answer
    assert r50["faster_disagreeing"] == {"backend": "broken", "frames_per_s": 40.0, "max_abs_diff_vs_float32": 0.5}
    assert "broken: 40.0 frames / s" in "\n".join(goal_lines(result | {"goals": check_goals(result)}))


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
                         ("predict + fit score", 32), ("predict", 570), ("predict + overlay", 570)}
    for r in rows.values():
        assert r["frames_per_s"] == pytest.approx(r["frames"] / r["seconds"], rel=1e-2) and r["startup_s"] >= 0
        assert {"decode", "psi", "filter"} <= set(r["parts_frames_per_s"])
    assert "fit_score" in rows[("predict + fit score", 32)]["parts_frames_per_s"]
    assert "fit_score" not in rows[("predict", 32)]["parts_frames_per_s"]
    assert "drawing" in rows[("predict + overlay", 570)]["parts_frames_per_s"]
    assert rows[("predict float32", 32)]["backend"] == "float32"
    goal = next(g for g in result["goals"] if "predict loop" in g["goal"])
    assert goal["frames_per_s"] == max(r["frames_per_s"] for (n, h), r in rows.items() if n == "predict" and h == 32)
    assert "Whole loops" in to_markdown(result)
