"""`strasnet predict` on a live source: a writer process (tests/helpers/live_writer.py) streams
MPEG-TS H.264 at 25 frames/s in real time through a pipe on standard input or UDP on 127.0.0.1.
Rows are written as frames arrive (read while the writer runs, and stamped before the last frame
left), every frame sent is a row or counted as dropped, the latency statistics are numpy's of the
CSV's column, --max-latency drops frames behind a slow psi, a SIGKILL keeps every finished row,
and bad live inputs are one-line errors that leave nothing."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from helpers.cli import strasnet

pytestmark = pytest.mark.filterwarnings("ignore")
ROOT = Path(__file__).resolve().parents[1]
WRITER = Path(__file__).parent / "helpers" / "live_writer.py"
ENV = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "PYVISTA_OFF_SCREEN": "true", "OMP_NUM_THREADS": "1"}
FPS = 25


@pytest.fixture(scope="module")
def model(tmp_path_factory) -> Path:
    """A model file of an untrained tiny psi (ResNet-18 to layer1) at 32 x 40 for the STRAS robot."""
    from strasnet.models.regressor import build_regressor
    from strasnet.robot.config import default_robot_path, robot_from_dict

    robot_dict = yaml.safe_load(default_robot_path().read_text())
    robot = robot_from_dict(robot_dict)
    spec = {"backbone": "resnet18", "cut": "layer1", "weights": None, "head_channels": 8, "head_hidden": [8, 8]}
    torch.manual_seed(0)
    psi = build_regressor(spec, robot, load_weights=False).eval()
    cam, j = robot.camera.resized(32, 40), robot.joints
    content = {
        "format": "strasnet-model", "version": 1, "method": "ours", "tolerance": 0.0, "tolerance_unit": "range",
        "image_size": [32, 40], "input": {}, "psi": psi.state_dict(), "regressor": spec, "robot": robot_dict,
        "camera": {"width": cam.width, "height": cam.height, "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy,
                   "dist": list(cam.dist)},
        "joints": {"names": list(j.names), "kinds": list(j.kinds), "units": list(j.units),
                   "lower": [float(v) for v in j.lower], "upper": [float(v) for v in j.upper]},
        "provenance": {"made_by": "tests/test_predict_live.py"}}
    path = tmp_path_factory.mktemp("live_model") / "model.pt"
    torch.save(content, path)
    return path


def _writer(out: str, frames: int, log: Path, **opts) -> list[str]:
    args = [sys.executable, str(WRITER), out, "--frames", str(frames), "--fps", str(FPS), "--log", str(log)]
    for k, v in opts.items():
        args += [f"--{k.replace('_', '-')}", str(v)]
    return args


def _predict(model: Path, source: str, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "strasnet.cli", "predict", str(model), source, "--out", str(out), "--float32",
            *extra]


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _sent(log: Path) -> np.ndarray:
    return np.array([float(line.split(",")[1]) for line in log.read_text().splitlines()])


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _check_run(out: Path, sent: np.ndarray) -> tuple[list[dict[str, str]], dict]:
    """Every frame sent is a row or dropped; arrivals follow sends; latency stats are the column's."""
    rows, summary = _rows(out / "predictions.csv"), json.loads((out / "predictions.json").read_text())
    assert summary["frames_received"] == len(sent)
    assert len(rows) + summary["frames_dropped"] == len(sent) and summary["frames"] == len(rows)
    index = np.array([int(r["frame"]) for r in rows])
    assert (np.diff(index) > 0).all() and index.max() < len(sent)
    np.testing.assert_allclose([float(r["time_s"]) for r in rows], index / FPS, atol=1e-3)  # stream time
    arrival = np.array([float(r["arrival_s"]) for r in rows])
    assert (arrival >= sent[index]).all()  # a frame arrives after it was sent
    ms = np.array([float(r["latency_ms"]) for r in rows])
    assert (ms > 0).all()
    lat = summary["latency_ms"]
    assert lat["median"] == pytest.approx(np.median(ms), abs=1e-3)
    assert lat["p99"] == pytest.approx(np.percentile(ms, 99), abs=1e-3)
    assert lat["max"] == pytest.approx(ms.max(), abs=1e-3)
    assert summary["source"]["kind"] == "live" and summary["batch"] == 1
    return rows, summary


def test_stdin_rows_are_written_while_the_stream_runs(model, tmp_path):
    out, log, n = tmp_path / "p", tmp_path / "sent.log", 50
    writer = subprocess.Popen(_writer("-", n, log, hold=5, until=out / "predictions.csv"), stdout=subprocess.PIPE,
                              env=ENV)
    pred = subprocess.Popen(_predict(model, "-", out), stdin=writer.stdout, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=ENV)
    writer.stdout.close()
    seen_while_writing = 0
    while writer.poll() is None:
        if (out / "predictions.csv").exists():
            seen_while_writing = max(seen_while_writing, len(_rows(out / "predictions.csv")))
        time.sleep(0.1)
    text, _ = pred.communicate(timeout=60)
    assert pred.returncode == 0, text
    assert seen_while_writing >= 10  # rows were there before the writer finished
    sent = _sent(log)
    rows, summary = _check_run(out, sent)
    assert summary["frames_dropped"] == 0 and summary["end"] == "end of stream" and summary["source"]["via"] == "stdin"
    arrival = np.array([float(r["arrival_s"]) for r in rows])
    assert (arrival[10:n - 10] < sent[-1]).all()  # predicted while the writer was still sending
    print(f"stdin: latency_ms {summary['latency_ms']}, transport (decoded - sent) median "
          f"{np.median(arrival[10:] - sent[10:]) * 1000:.1f} ms")


def test_udp_stream_ends_when_it_goes_quiet(model, tmp_path):
    """The command in this process reads UDP on 127.0.0.1; the writer starts once the port is bound."""
    out, log, n, port = tmp_path / "p", tmp_path / "sent.log", 40, _free_udp_port()
    writer = subprocess.Popen(_writer(f"udp://127.0.0.1:{port}?pkt_size=1316", n, log, wait_udp=port), env=ENV)
    code, text = strasnet("predict", str(model), f"udp://127.0.0.1:{port}", "--out", str(out), "--float32",
                          "--timeout", "0.5")
    assert writer.wait(timeout=30) == 0 and code == 0, text
    rows, summary = _check_run(out, _sent(log))
    assert len(rows) == n and summary["end"] == "nothing arrived for 0.5 s (--timeout)"
    assert summary["source"]["via"] == "stream" and summary["source"]["format"] == "mpegts"
    print(f"udp: latency_ms {summary['latency_ms']}")


def test_max_latency_drops_frames_behind_a_slow_psi(model, tmp_path, monkeypatch):
    """psi made to take 0.1 s a frame (10 frames/s against 25 arriving): frames older than 0.15 s
    when psi would take them are dropped and counted; the others wait at most that long."""
    from strasnet.hydra_app import compose_config
    from strasnet.inference.predict_live import run_live_predict
    from strasnet.inference.predictor import Predictor

    joints = Predictor.joints

    def slow(self, x):
        time.sleep(0.1 * len(x))
        return joints(self, x)

    monkeypatch.setattr(Predictor, "joints", slow)
    out, log, n, port = tmp_path / "p", tmp_path / "sent.log", 50, _free_udp_port()
    writer = subprocess.Popen(_writer(f"udp://127.0.0.1:{port}", n, log, wait_udp=port), env=ENV)
    cfg = compose_config("predict", ["backend=float32", "batch=1", "live.max_latency_s=0.15", "live.timeout_s=1"])
    summary = run_live_predict([model], f"udp://127.0.0.1:{port}", out, cfg, quiet=True)
    assert writer.wait(timeout=30) == 0
    rows, _ = _check_run(out, _sent(log))
    assert summary["frames_dropped"] == summary["dropped"]["late"] + summary["dropped"]["queue_full"] > n // 3
    assert len(rows) > 5
    ms = np.array([float(r["latency_ms"]) for r in rows])
    # waited at most 0.15 s, then psi's 0.1 s (and slack for a busy machine); without the bound the
    # queue of 32 frames would make it seconds
    assert ms.max() < 150 + 100 + 250
    print(f"max-latency: {len(rows)} rows, {summary['frames_dropped']} dropped, latency_ms {summary['latency_ms']}")


def test_sigkill_mid_stream_keeps_every_finished_row(model, tmp_path):
    out, log = tmp_path / "p", tmp_path / "sent.log"
    writer = subprocess.Popen(_writer("-", 250, log, hold=5, until=out / "predictions.csv"), stdout=subprocess.PIPE,
                              stderr=subprocess.DEVNULL, env=ENV)
    pred = subprocess.Popen(_predict(model, "-", out), stdin=writer.stdout, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=ENV)
    writer.stdout.close()
    csv_path, end = out / "predictions.csv", time.monotonic() + 60
    while time.monotonic() < end and not (csv_path.exists() and len(_rows(csv_path)) >= 20):
        time.sleep(0.05)
    seen = len(_rows(csv_path))
    pred.send_signal(signal.SIGKILL)
    pred.wait(timeout=10)
    writer.kill()
    writer.wait(timeout=10)
    text = csv_path.read_text()
    assert text.endswith("\n")  # the last row is whole
    rows = _rows(csv_path)
    header = text.splitlines()[0].split(",")
    assert header[:4] == ["frame", "name", "time_s", "clip"] and header[-2:] == ["arrival_s", "latency_ms"]
    assert len(rows) >= seen >= 20
    assert [int(r["frame"]) for r in rows] == list(range(len(rows)))  # no drop without --max-latency
    for r in rows:
        assert None not in r and all(r[c] != "" for c in header if "std" not in c and c not in ("clip", "fit_score"))
        [float(r[c]) for c in header if c not in ("name", "clip") and r[c] != ""]
    assert not (out / "predictions.json").exists()  # the run never finished


@pytest.mark.parametrize("case", ["udp-silent", "rtsp-refused", "camera-missing", "overlay"])
def test_bad_live_inputs_are_one_line_and_leave_nothing(model, tmp_path, case):
    out = tmp_path / "p"
    source, extra, culprit, code = {
        "udp-silent": (f"udp://127.0.0.1:{_free_udp_port()}", ["--timeout", "0.5"], "nothing arrived within 0.5 s", 1),
        "rtsp-refused": ("rtsp://127.0.0.1:1/none", [], "rtsp://127.0.0.1:1/none: cannot open the live source", 1),
        "camera-missing": ("/dev/video99", [], "/dev/video99: no such camera device", 1),
        "overlay": ("/dev/video99", ["--overlay", str(tmp_path / "o.mp4")], "--overlay is for a video", 2),
    }[case]
    got, text = strasnet("predict", str(model), source, "--out", str(out), "--float32", *extra)
    assert got == code, text
    assert "Traceback" not in text
    assert [ln for ln in text.splitlines() if ln.startswith("error:")] == [text.strip().splitlines()[-1]]
    assert culprit in text.strip().splitlines()[-1]
    assert not out.exists()


def test_text_on_stdin_is_one_line_and_leaves_nothing(model, tmp_path, monkeypatch):
    """A CSV piped in on file descriptor 0 (what `-` reads) instead of a video stream."""
    read, write = os.pipe()
    os.write(write, b"frame,time\n0,0.0\n1,0.04\n")
    os.close(write)
    saved = os.dup(0)
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO()))  # not a terminal
    try:
        os.dup2(read, 0)
        got, text = strasnet("predict", str(model), "-", "--out", str(tmp_path / "p"), "--float32")
    finally:
        os.dup2(saved, 0)
        os.close(saved)
        os.close(read)
    assert got == 1 and "Traceback" not in text, text
    assert text.strip().splitlines()[-1].startswith("error: -: standard input is not a video stream")
    assert not (tmp_path / "p").exists()


def test_sigterm_ends_a_live_run_like_the_end_of_its_stream(model, tmp_path):
    out, log = tmp_path / "p", tmp_path / "sent.log"
    writer = subprocess.Popen(_writer("-", 250, log, hold=5, until=out / "predictions.csv"), stdout=subprocess.PIPE,
                              stderr=subprocess.DEVNULL, env=ENV)
    pred = subprocess.Popen(_predict(model, "-", out), stdin=writer.stdout, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=ENV)
    writer.stdout.close()
    csv_path, end = out / "predictions.csv", time.monotonic() + 60
    while time.monotonic() < end and not (csv_path.exists() and len(_rows(csv_path)) >= 10):
        time.sleep(0.05)
    pred.send_signal(signal.SIGTERM)
    text, _ = pred.communicate(timeout=30)
    writer.kill()
    writer.wait(timeout=10)
    assert pred.returncode == 0, text
    summary, rows = json.loads((out / "predictions.json").read_text()), _rows(csv_path)
    assert summary["end"] == "stopped by SIGTERM" and summary["frames"] == len(rows) >= 10
    assert summary["frames_received"] == len(rows) + summary["frames_dropped"] + summary["frames_left"]
    assert summary["latency_ms"]["median"] == pytest.approx(np.median([float(r["latency_ms"]) for r in rows]), abs=1e-3)
