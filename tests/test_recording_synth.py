"""Generated recordings (strasnet.data.recording.synth, `strasnet generate --recording`), each file
read back against independent truth: PyAV for the videos, the stamps for the log's rate and span,
the mapping applied and numpy.interp for k_s, the outline rasteriser for the masks. Tiny: 32 x 40,
2 s at 25 frames/s, a log at 200 Hz."""

from __future__ import annotations

import csv
from fractions import Fraction

import av
import numpy as np
import pytest
import yaml

from helpers.cli import strasnet
from strasnet.data.format.files import read_mask
from strasnet.data.recording import synth
from strasnet.data.recording.synth import generate_recording
from strasnet.errors import UsageError
from strasnet.render.overlay import instrument_masks
from strasnet.robot.config import default_robot, robot_from_dict

SIZE, SECONDS, FPS, LOG_HZ, DELAY, START, EVERY = (32, 40), 2.0, 25.0, 200.0, 0.12, 1000.0, 10
FRAMES = int(SECONDS * FPS)
ARGS = dict(seconds=SECONDS, fps=FPS, log_hz=LOG_HZ, delay=DELAY, video_start=START, size=SIZE, mask_every=EVERY,
            noise_tau=0.2, seed=7, progress=False)


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    return generate_recording(tmp_path_factory.mktemp("rec") / "rec", **ARGS)


def _csv(path):
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


def _log_joints(root):
    """(stamps ms, joints (n, J) physical) of joints.csv with mapping.yaml applied by hand."""
    mapping = yaml.safe_load((root / "mapping.yaml").read_text())
    assert mapping["time"] == {"column": "stamp", "unit": "ms"}
    header, log = _csv(root / "joints.csv")
    names = default_robot().joints.names
    assert sorted(mapping["joints"]) == sorted(names)  # every joint exactly once
    cols = [mapping["joints"][n] for n in names]
    raw = np.stack([log[:, header.index(c["column"])] for c in cols], axis=1)
    joints = np.stack([c["sign"] * c["scale"] * raw[:, j] + c["offset"] for j, c in enumerate(cols)], axis=1)
    return log[:, header.index("stamp")], joints, cols


def _truth(root):
    header, rows = _csv(root / "truth.csv")
    names = default_robot().joints.names
    return (rows[:, header.index("time")], rows[:, [header.index(f"k_{n}") for n in names]],
            rows[:, [header.index(f"ks_{n}") for n in names]], yaml.safe_load((root / "truth.yaml").read_text()))


def _interp(query, stamps, joints):
    return np.stack([np.interp(query, stamps / 1000.0, joints[:, j]) for j in range(joints.shape[1])], axis=1)


def test_the_layout_and_the_manifest(rec):
    assert sorted(p.name for p in rec.iterdir()) == sorted(
        ["video.mp4", "frame_times.csv", "joints.csv", "mapping.yaml", "backgrounds.mp4", "masks", "recording.yaml",
         "truth.csv", "truth.yaml"])
    manifest = yaml.safe_load((rec / "recording.yaml").read_text())
    assert "offset" not in manifest and "find_offset" not in manifest and "robot" not in manifest
    assert manifest["backgrounds"] == "backgrounds.mp4"
    (session,) = manifest["sessions"]
    assert session == {"recording": "video.mp4", "joints": "joints.csv", "mapping": "mapping.yaml",
                       "frame_times": "frame_times.csv", "video_start": START, "masks": "masks"}
    assert all((rec / v).exists() for k, v in session.items() if k != "video_start")
    truth = yaml.safe_load((rec / "truth.yaml").read_text())
    assert {k: truth[k] for k in ("delay_s", "video_start_s", "fps", "log_hz", "seed")} == {
        "delay_s": DELAY, "video_start_s": START, "fps": FPS, "log_hz": LOG_HZ, "seed": 7}


@pytest.mark.parametrize("name", ["video.mp4", "backgrounds.mp4"])
def test_the_videos_read_back_with_pyav(rec, name):
    with av.open(str(rec / name)) as container:
        stream = container.streams.video[0]
        assert stream.average_rate == Fraction(25)
        frames = [(f.time, f.to_ndarray(format="rgb24")) for f in container.decode(stream)]
    assert len(frames) == FRAMES
    assert all(img.shape == (*SIZE, 3) for _, img in frames)
    times = np.array([t for t, _ in frames])
    assert np.allclose(times, np.arange(FRAMES) / FPS, atol=1e-9)
    if name == "video.mp4":
        header, ft = _csv(rec / "frame_times.csv")
        assert header == ["frame", "time"] and ft[:, 0].tolist() == list(range(FRAMES))
        assert np.allclose(ft[:, 1], START + times, atol=1e-9)  # the container's time on the log's clock


def test_the_log_has_its_rate_and_covers_the_video_with_a_margin(rec):
    header, log = _csv(rec / "joints.csv")
    assert header == ["stamp", *(f"m{j}" for j in range(6))]
    stamps = log[:, 0]
    assert np.allclose(np.diff(stamps), 1000.0 / LOG_HZ, atol=1e-6)  # 200 Hz
    first_frame, last_frame = START * 1000, (START + (FRAMES - 1) / FPS) * 1000
    assert first_frame - 500 - 5 <= stamps[0] <= first_frame - 500 + 1e-6
    assert stamps[-1] >= last_frame + 500 + 2 * DELAY * 1000 - 1e-6  # the video's span + 0.5 s after the delay


def test_the_mapped_log_interpolated_at_frame_time_plus_delay_is_the_truth(rec):
    stamps, joints, cols = _log_joints(rec)
    assert any(c["sign"] == -1 for c in cols) and all(c["sign"] in (1, -1) for c in cols)
    assert any(c["offset"] != 0 for c in cols) and any(c["scale"] != 1 for c in cols)
    time, k, ks, truth = _truth(rec)
    _, ft = _csv(rec / "frame_times.csv")
    assert np.array_equal(time, ft[:, 1])
    assert np.abs(_interp(time + truth["delay_s"], stamps, joints) - ks).max() < 1e-4
    sigma = np.asarray(default_robot().joints.noise_sigma)
    assert np.all(np.abs(ks - k).mean(axis=0) < 3 * sigma)  # k_s is a noisy reading of k
    assert np.all(np.abs(ks - k).mean(axis=0) > 0.1 * sigma)


def test_without_noise_the_log_at_frame_time_plus_delay_is_the_shown_k(tmp_path):
    """The delay convention against the true k: the frame at log time t shows the log at t + delay."""
    root = generate_recording(tmp_path / "r", **(ARGS | dict(seconds=0.4, noise_scale=0.0)))
    stamps, joints, _ = _log_joints(root)
    time, k, _, _ = _truth(root)
    err = np.abs(_interp(time + DELAY, stamps, joints) - k)  # interpolation + half a count
    assert err.max() < 0.01
    off_by_a_frame = np.abs(_interp(time + DELAY + 1 / FPS, stamps, joints) - k)
    assert off_by_a_frame.max(axis=0).min() > 0.01


def test_masks_exist_for_every_mask_every_th_frame_and_follow_k(rec):
    robot = default_robot()
    names = robot.instrument_names
    expected = sorted(f"{i:06d}_{n}.png" for i in range(0, FRAMES, EVERY) for n in names)
    assert sorted(p.name for p in (rec / "masks").iterdir()) == expected
    _, k, ks, _ = _truth(rec)
    camera = robot.camera.resized(*SIZE)
    iou_k, iou_ks = [], []
    for i in range(0, FRAMES, EVERY):
        at_k, at_ks = instrument_masks(k[i], robot, camera), instrument_masks(ks[i], robot, camera)
        for m, name in enumerate(names):
            mask = read_mask(rec / "masks" / f"{i:06d}_{name}.png") > 0
            assert mask.shape == SIZE
            if at_k[m].sum() >= 5:  # in view
                assert mask.any()
            iou_k.append((mask & at_k[m]).sum() / max(1, (mask | at_k[m]).sum()))
            iou_ks.append((mask & at_ks[m]).sum() / max(1, (mask | at_ks[m]).sum()))
    assert np.mean(iou_k) > 0.9 and np.mean(iou_k) > np.mean(iou_ks) + 0.1


def test_the_same_seed_gives_the_same_bytes(rec, tmp_path):
    again = generate_recording(tmp_path / "again", **ARGS)
    for name in ("joints.csv", "truth.csv", "mapping.yaml", "frame_times.csv"):
        assert (again / name).read_bytes() == (rec / name).read_bytes(), name


def test_another_delay_shifts_the_stamps_by_exactly_the_difference(tmp_path):
    small = ARGS | dict(seconds=0.4)
    a = generate_recording(tmp_path / "a", **small)
    b = generate_recording(tmp_path / "b", **(small | dict(delay=0.02)))
    (_, la), (_, lb) = _csv(a / "joints.csv"), _csv(b / "joints.csv")
    shift = (0.02 - DELAY) * 1000.0
    rows_a = {round(s, 3): row for s, row in zip(la[:, 0], la[:, 1:])}
    matched = [rows_a.get(round(s - shift, 3)) for s in lb[:, 0]]  # |0.02| < |0.12|: b's log lies inside a's
    assert all(m is not None for m in matched)
    assert np.array_equal(np.stack(matched), lb[:, 1:])  # the same motor readings, later stamps
    index = np.searchsorted(la[:, 0], lb[0, 0] - shift - 1e-3)
    assert np.abs(lb[:, 0] - la[index:index + len(lb), 0] - shift).max() < 1e-6
    assert yaml.safe_load((b / "truth.yaml").read_text())["delay_s"] == 0.02


@pytest.mark.parametrize("option, value", [("--log-hz", "0"), ("--fps", "0"), ("--delay", "2.5"),
                                           ("--mask-every", "0"), ("--sequence", None)])
def test_a_bad_option_exits_2_naming_it(tmp_path, option, value):
    out = tmp_path / "out"
    code, text = strasnet("generate", str(out), "--recording", "--seconds", "2", option, *([value] if value else []))
    assert code == 2, text
    assert option in text and "Traceback" not in text
    assert not out.exists()


def test_a_failed_generation_leaves_nothing(tmp_path, monkeypatch):
    calls = []

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("injected")
        return real(*args, **kwargs)

    real = synth.render_frame
    monkeypatch.setattr(synth, "render_frame", failing)
    with pytest.raises(RuntimeError, match="injected"):
        generate_recording(tmp_path / "out", **(ARGS | dict(seconds=0.4)))
    assert list(tmp_path.iterdir()) == []  # no output, no hidden temporary folder
    file = tmp_path / "a-file"
    file.write_text("not a folder")
    with pytest.raises(UsageError, match="not a folder"):
        generate_recording(file / "out", **ARGS)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_another_robot_is_copied_beside_the_manifest_and_overwrite_replaces(tmp_path):
    cfg = default_robot().to_dict() | {"name": "stras-copy"}
    robot = robot_from_dict(cfg)
    out = tmp_path / "r"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(FileExistsError):
        generate_recording(out, **(ARGS | dict(seconds=0.2, robot=robot)))
    generate_recording(out, **(ARGS | dict(seconds=0.2, robot=robot, overwrite=True)))
    assert not (out / "old.txt").exists()
    assert yaml.safe_load((out / "recording.yaml").read_text())["robot"] == "robot.yaml"
    assert robot_from_dict(yaml.safe_load((out / "robot.yaml").read_text())).to_dict() == cfg
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]
