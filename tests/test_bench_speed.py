"""The speed benchmark on one tiny configuration: every part runs, the report is well formed."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import torch

from strasnet.bench.speed import main, parse_size, run_benchmark
from strasnet.bench.speed_parts import regressor_spec
from strasnet.bench.speed_report import to_markdown, write_reports
from strasnet.bench.timing import time_calls

TINY = {"sizes": [(16, 20)], "batch": 2, "runs": 2, "budget_s": 0.05, "warmup_s": 0.0}


def _positive(row: dict, keys: tuple[str, ...]) -> None:
    for key in keys:
        assert isinstance(row[key], (int, float)) and row[key] > 0, (key, row[key])


@pytest.fixture(scope="module")
def result():
    return run_benchmark(regressors=["resnet18", "efficientnet_lite0"], devices=["cpu"], **TINY)


def test_report_structure(result, tmp_path):
    m = result["machine"]
    assert m["cpu"] and m["torch"] == torch.__version__ and m["torch_threads"] == torch.get_num_threads()
    assert set(m["devices"]) == {"cpu"} and m["opengl"]
    assert [(r["name"], r["height"], r["width"]) for r in result["regressors"]] == [
        ("resnet18", 16, 20),
        ("efficientnet_lite0", 16, 20),
    ]
    for r in result["regressors"]:
        assert r["device"] == "cpu" and r["batch"] == 2
        _positive(r, ("parameters_M", "latency_ms", "latency_min_ms", "latency_runs", "frames_per_s",
                      "batch_ms", "batch_runs", "throughput_images_per_s"))
        assert r["latency_min_ms"] <= r["latency_ms"] and "load_1min" in r
        assert r["frames_per_s"] == pytest.approx(1e3 / r["latency_ms"])
        assert r["throughput_images_per_s"] == pytest.approx(2e3 / r["batch_ms"])
    assert result["regressors"][1]["cut"] == "block4"  # from conf/regressor/efficientnet_lite0.yaml
    (soft,) = result["soft_renderer"]
    assert soft["batch"] == 2
    _positive(soft, ("forward_ms", "forward_backward_ms", "forward_ms_per_frame", "forward_runs"))
    (ref,) = result["reference_renderer"]
    _positive(ref, ("ms_per_frame", "frames_per_s", "frames", "supersample"))

    json_path, md_path = write_reports(result, tmp_path / "reports")
    assert json.loads(json_path.read_text()) == json.loads(json.dumps(result))  # plain JSON, round trip
    md = md_path.read_text()
    assert md == to_markdown(result)
    assert "| resnet18 | resnet18 / layer2 |" in md and "efficientnet_lite0 / block4" in md
    assert m["cpu"] in md and "16 x 20" in md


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
    assert regressor_spec("resnet50")["weights"] is None  # no weights file needed to time it


def test_main_writes_both_files(tmp_path, capsys):
    assert main(["--sizes", "16x20", "--regressors", "resnet18", "--parts", "regressors", "--devices", "cpu",
                 "--runs", "1", "--budget-s", "0", "--warmup-s", "0", "--batch", "2", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "bench-speed.json").read_text())
    assert data["command"].startswith("python -m strasnet.bench.speed --sizes 16x20")
    assert data["soft_renderer"] == [] and data["reference_renderer"] == []
    assert "| resnet18 |" in capsys.readouterr().out


def test_the_committed_report_is_its_json_rendered():
    reports = Path(__file__).resolve().parents[1] / "reports"
    result = json.loads((reports / "bench-speed.json").read_text())
    assert to_markdown(result) == (reports / "bench-speed.md").read_text()
