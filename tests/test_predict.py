"""`strasnet predict`: the values psi gives, in physical units, on every kind of input; the CSV and
JSON as documented; the overlay decodes; bad inputs are one line and leave nothing behind."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from helpers.cli import strasnet
from strasnet.cli import app
from strasnet.data.format import read_dataset
from strasnet.data.video import VideoWriter, video_info
from strasnet.inference.model_file import load_model

pytestmark = pytest.mark.filterwarnings("ignore")


def _predict(*args: str):
    return CliRunner().invoke(app, ["predict", *args], catch_exceptions=False)


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _expected(model: Path, images: list[np.ndarray]) -> np.ndarray:
    """Physical joints (B, n) of RGB frames by hand: resize, [0, 1], psi in float32, de-normalise."""
    psi, robot, content = load_model(model)
    h, w = content["image_size"]
    x = np.stack([im if im.shape[:2] == (h, w) else cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA) for im in images])
    with torch.no_grad():
        k = psi(torch.from_numpy(x).permute(0, 3, 1, 2).float() / 255).numpy()
    return robot.joints.lower + k * (robot.joints.upper - robot.joints.lower)


def _raw(rows, names_units) -> np.ndarray:
    return np.array([[float(r[f"{n}_{u}"]) for n, u in names_units] for r in rows])


@pytest.fixture(scope="module")
def model(tiny_runs) -> Path:
    return Path(tiny_runs["ours"]["model_file"])


def _names_units(model: Path):
    _, robot, _ = load_model(model)
    return list(zip(robot.joints.names, robot.joints.units))


def test_dataset_folder_gives_psi_in_physical_units_and_errors_against_k(model, tiny_runs, tmp_path):
    data = Path(tiny_runs["data"])
    res = _predict(str(model), str(data), "--out", str(tmp_path / "p"), "--float32", "--filter", "none")
    assert res.exit_code == 0, res.output
    ds = read_dataset(data)
    records = sorted(ds.records, key=lambda r: r.frame)
    rows = _rows(tmp_path / "p" / "predictions.csv")
    assert [r["name"] for r in rows] == [str(r.frame) for r in records]
    nu = _names_units(model)
    assert list(rows[0])[4:4 + len(nu)] == [f"{n}_{u}" for n, u in nu]  # units in the header
    raw = _raw(rows, nu)
    np.testing.assert_allclose(raw, _expected(model, [ds.read_image(r) for r in records]), rtol=1e-5, atol=1e-4)
    filtered = np.array([[float(r[f"{n}_filtered_{u}"]) for n, u in nu] for r in rows])
    np.testing.assert_array_equal(filtered, raw)  # --filter none
    summary = json.loads((tmp_path / "p" / "predictions.json").read_text())
    k = np.stack([r.k for r in records])
    mae = np.abs(raw - k).mean(0)
    got = summary["errors"]["raw_vs_k"]
    np.testing.assert_allclose([got[n] for n, _ in nu], mae, atol=2e-4)
    ks_mae = np.abs(np.stack([r.ks for r in records]) - k).mean(0)
    np.testing.assert_allclose([summary["errors"]["ks_vs_k"][n] for n, _ in nu], ks_mae, atol=2e-4)
    assert summary["frames"] == len(records) and summary["backend"] == "float32"
    assert {"decode", "preprocess", "psi", "filter"} <= set(summary["speed"]["parts"])
    assert summary["provenance"]["strasnet_version"]


def test_folder_of_larger_frames_is_resized_and_said_so(model, tmp_path):
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (96, 120, 3), dtype=np.uint8) for _ in range(5)]
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, f in enumerate(frames):  # name order with numbers: 2 before 10
        cv2.imwrite(str(folder / f"f{[1, 2, 10, 11, 30][i]}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    res = _predict(str(model), str(folder), "--out", str(tmp_path / "p"), "--float32", "--batch", "2", "--fps", "10")
    assert res.exit_code == 0, res.output
    assert "resized" in res.output
    rows = _rows(tmp_path / "p" / "predictions.csv")
    assert [r["name"] for r in rows] == ["f1.png", "f2.png", "f10.png", "f11.png", "f30.png"]
    assert [float(r["time_s"]) for r in rows] == pytest.approx([0, 0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(_raw(rows, _names_units(model)), _expected(model, frames), rtol=1e-5, atol=1e-4)
    summary = json.loads((tmp_path / "p" / "predictions.json").read_text())
    assert any("resized" in n for n in summary["notes"])


def test_video_input_and_overlay_video_keep_size_and_count(model, tmp_path):
    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 256, (64, 80, 3), dtype=np.uint8) for _ in range(6)]
    clip = tmp_path / "clip.mp4"
    with VideoWriter(clip, 25.0, size=(64, 80)) as w:
        for f in frames:
            w.write(f)
    out = tmp_path / "p"
    res = _predict(str(model), str(clip), "--out", str(out), "--overlay", str(tmp_path / "overlay.mp4"))
    assert res.exit_code == 0, res.output
    rows = _rows(out / "predictions.csv")
    assert len(rows) == 6
    assert [float(r["time_s"]) for r in rows] == pytest.approx([i / 25 for i in range(6)], abs=1e-3)
    count, fps, size = video_info(tmp_path / "overlay.mp4")
    assert (count, size) == (6, (64, 80)) and fps == pytest.approx(25.0)


def test_overlay_png_folder_draws_the_prediction(model, tiny_runs, tmp_path):
    data = Path(tiny_runs["data"])
    res = _predict(str(model), str(data), "--out", str(tmp_path / "p"), "--overlay", str(tmp_path / "ov"),
                   "--split", "test")
    assert res.exit_code == 0, res.output
    ds = read_dataset(data)
    tests = sorted(ds.select(split="test"), key=lambda r: r.frame)
    pngs = sorted((tmp_path / "ov").glob("*.png"))
    assert len(pngs) == len(tests)
    drawn = cv2.cvtColor(cv2.imread(str(pngs[0])), cv2.COLOR_BGR2RGB)
    assert drawn.shape == ds.read_image(tests[0]).shape
    assert (drawn != ds.read_image(tests[0])).any()  # something was drawn


def test_ensemble_std_is_the_spread_of_its_members(tiny_runs, tmp_path):
    a, b = Path(tiny_runs["bsup_ks"]["model_file"]), Path(tiny_runs["bsup_soft_ks"]["model_file"])
    data = Path(tiny_runs["data"])
    res = _predict(str(a), str(data), "--ensemble", str(b), "--out", str(tmp_path / "p"), "--float32",
                   "--split", "test")
    assert res.exit_code == 0, res.output
    ds = read_dataset(data)
    images = [ds.read_image(r) for r in sorted(ds.select(split="test"), key=lambda r: r.frame)]
    ka, kb = _expected(a, images), _expected(b, images)
    rows = _rows(tmp_path / "p" / "predictions.csv")
    nu = _names_units(a)
    std = np.array([[float(r[f"{n}_std_{u}"]) for n, u in nu] for r in rows])
    np.testing.assert_allclose(_raw(rows, nu), (ka + kb) / 2, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(std, np.abs(ka - kb) / np.sqrt(2), rtol=1e-4, atol=1e-4)  # sample std (ddof=1)


@pytest.mark.parametrize("case", ["empty", "grey", "unreadable", "no_model", "video_empty"])
def test_bad_inputs_are_one_line_and_leave_nothing(model, tmp_path, case):
    target = tmp_path / "in"
    m = str(model)
    if case == "empty":
        target.mkdir()
    elif case == "grey":
        target.mkdir()
        cv2.imwrite(str(target / "a.png"), np.zeros((64, 80), np.uint8))
    elif case == "unreadable":
        target = tmp_path / "broken.png"
        target.write_bytes(b"not an image")
    elif case == "no_model":
        target.mkdir()
        cv2.imwrite(str(target / "a.png"), np.zeros((64, 80, 3), np.uint8))
        m = str(tmp_path / "missing.pt")
    else:
        target = tmp_path / "empty.mp4"
        target.write_bytes(b"")
    code, text = strasnet("predict", m, str(target), "--out", str(tmp_path / "p"))
    assert code == 1, text
    assert "Traceback" not in text
    assert [ln for ln in text.splitlines() if ln.startswith("error:")] == [text.strip().splitlines()[-1]]
    culprit = "missing.pt" if case == "no_model" else target.name
    assert culprit in text.strip().splitlines()[-1]
    assert not (tmp_path / "p").exists()


def test_ks_table_tta_and_a_filter_on_a_timed_sequence(model, tmp_path):
    """A generated sequence (time / clip columns): the filter runs per clip and its metrics are
    reported; --tta fills the std columns; --ks of a folder lands in the CSV and the errors."""
    from strasnet.data.sequence import generate_sequence

    seq = generate_sequence(tmp_path / "seq", clips=2, seconds=0.2, fps=25.0, size=(32, 40), seed=3, progress=False)
    res = _predict(str(model), str(seq), "--out", str(tmp_path / "p"), "--filter", "kalman", "--tta")
    assert res.exit_code == 0, res.output
    rows = _rows(tmp_path / "p" / "predictions.csv")
    nu = _names_units(model)
    assert len(rows) == 10 and len({r["clip"] for r in rows}) == 2
    assert all(float(r[f"{n}_std_{u}"]) >= 0 for r in rows for n, u in nu)
    summary = json.loads((tmp_path / "p" / "predictions.json").read_text())
    assert summary["filter"]["name"] == "kalman" and summary["filter_metrics"]["clips"] == 2
    assert "photometric" in summary["uncertainty"]
    # the same frames as a folder, with the dataset's k_s given as a table by image name
    folder = tmp_path / "frames"
    folder.mkdir()
    ds = read_dataset(seq)
    lines = ["image," + ",".join(f"ks_{n}" for n, _ in nu)]
    for r in sorted(ds.records, key=lambda r: r.frame)[:4]:
        name = f"{r.frame:03d}.png"
        cv2.imwrite(str(folder / name), cv2.cvtColor(ds.read_image(r), cv2.COLOR_RGB2BGR))
        lines.append(name + "," + ",".join(f"{v:.6f}" for v in r.ks))
    (tmp_path / "ks.csv").write_text("\n".join(lines) + "\n")
    res = _predict(str(model), str(folder), "--out", str(tmp_path / "q"), "--ks", str(tmp_path / "ks.csv"),
                   "--overlay", str(tmp_path / "ov.mp4"))
    assert res.exit_code == 0, res.output
    rows = _rows(tmp_path / "q" / "predictions.csv")
    first = sorted(ds.records, key=lambda r: r.frame)[0]
    np.testing.assert_allclose([float(rows[0][f"ks_{n}_{u}"]) for n, u in nu], first.ks, rtol=1e-6)  # 7 digits
    errors = json.loads((tmp_path / "q" / "predictions.json").read_text())["errors"]
    assert errors["frames_with_ks"] == 4 and "raw_vs_ks" in errors and "raw_vs_k" not in errors
