"""A generated recording back through `strasnet import`, against the generator's truth: the
video at one frame rate, the joint log at 200 Hz in motor units (scales, offsets, a sign flip) on a
clock shifted by 1000 s, the log lagging the video by a known delay. Given the delay, import gives
back the generator's k_s at every frame; asked to find it (`--find-offset`, no annotation), it
recovers the delay within one frame period, at the robot's own k_s noise."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from strasnet.cli import app
from strasnet.robot.config import default_robot

runner = CliRunner()
# 30 s of slow motion: the delay search's error shrinks with the recording's length (docs/recordings.md)
SECONDS, SIZE = "30", "64x80"


def cli(*args: str | Path) -> str:
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res.output


def ks_by_video_frame(path: Path, names: list[str], key: str) -> np.ndarray:
    with open(path) as f:
        rows = sorted(csv.DictReader(f), key=lambda r: int(r[key]))
    return np.array([[float(r[f"ks_{n}"]) for n in names] for r in rows])


@pytest.mark.parametrize("fps, delay, seed", [(25, 0.12, 11), (30, -0.2, 21)])
def test_import_gives_back_the_generators_ks_and_finds_the_delay(tmp_path, fps, delay, seed):
    names = default_robot().joints.names
    rec = tmp_path / "rec"
    cli("generate", rec, "--recording", "--seconds", SECONDS, "--fps", str(fps), "--size", SIZE,
        "--seed", str(seed), "--delay", str(delay), "--log-hz", "200")
    truth = yaml.safe_load((rec / "truth.yaml").read_text())
    assert truth["delay_s"] == delay and truth["video_start_s"] == 1000.0
    signs = [j["sign"] for j in yaml.safe_load((rec / "mapping.yaml").read_text())["joints"].values()]
    assert -1 in signs and 1 in signs

    given = tmp_path / "given"
    cli("import", given, "--manifest", rec / "recording.yaml", "--offset", str(delay))
    expected = ks_by_video_frame(rec / "truth.csv", names, "frame")
    imported = ks_by_video_frame(given / "frames.csv", names, "video_frame")
    assert imported.shape == expected.shape == (int(SECONDS) * fps, len(names))
    np.testing.assert_allclose(imported, expected, rtol=0, atol=1e-6)

    found = tmp_path / "found"
    cli("import", found, "--manifest", rec / "recording.yaml", "--find-offset")
    offset = yaml.safe_load((found / "meta.yaml").read_text())["source"]["offset"]
    assert offset["how"] == "found"
    assert abs(offset["s"] - delay) < 1.0 / fps, offset
    with open(found / offset["curve"]) as f:
        curve = [(float(r["offset_s"]), float(r["score"])) for r in csv.DictReader(f) if r["score"]]
    best = max(curve, key=lambda c: c[1])[0]
    assert abs(best - offset["s"]) <= 0.01  # the chosen delay is the curve's peak (refined by at most a step)
