"""`strasnet import`: a hand-made recording (tests/helpers/recording.py: joints known functions
of time, a log at 100 Hz, a video at 10 frames/s) imported through the real command line gives
k_s equal to the functions at frame time + offset within linear interpolation's error, leaves out
and counts frames in gaps and outside the log, reads variable frame-rate timestamps, splits per
session, puts masks on their frames, hashes its sources, and passes check-data."""

from __future__ import annotations

import csv
import hashlib
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).parent))
from helpers import recording as rec  # noqa: E402
from helpers.cli import strasnet  # noqa: E402

from strasnet.data.recording.importer import assign_splits  # noqa: E402
from strasnet.data.recording.search import candidate_offsets, spread  # noqa: E402

KS = [f"ks_{n}" for n in rec.NAMES]


def rows_of(root: Path) -> list[dict]:
    with (root / "frames.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def ks_of(rows) -> np.ndarray:
    return np.array([[float(r[c]) for c in KS] for r in rows])


def assert_truth(ks: np.ndarray, t: np.ndarray) -> None:
    """k_s equal to the functions at t: exact for the ramps (the angle modulo 360, on the branch of
    a log sample), within h^2/8 max|f''| for the sine."""
    want = rec.truth(t)
    lin = [0, 2, 3, 4]
    np.testing.assert_allclose(ks[:, lin], want[:, lin], atol=1e-9)
    assert np.all(np.abs(rec.wrap(ks[:, 1] - want[:, 1])) < 1e-9) and np.all(np.abs(ks[:, 1]) <= 180.4 + 1e-9)
    err = np.abs(ks[:, 5] - want[:, 5])
    assert np.all(err <= rec.INTERP_BOUND + 1e-12) and err.max() > 0, err.max()


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_one_session_without_mapping_gives_the_log_at_frame_time_plus_offset(tmp_path):
    s = rec.make_session(tmp_path / "rec", mapped=False)
    out = tmp_path / "ds"
    code, text = strasnet("import", str(out), "--recording", str(s["video"]), "--joints", str(s["joints"]),
                          "--video-start", "0.2", "--offset", "0.05")
    assert code == 0, text
    assert "12 of 12 frames imported (train 11, val 1, test 0)" in text and "offset 0.05 s (given)" in text
    rows = rows_of(out)
    t = np.array([float(r["time"]) for r in rows])
    np.testing.assert_allclose(t, 0.2 + np.arange(12) / rec.FPS, atol=1e-9)
    assert_truth(ks_of(rows), t + 0.05)
    assert {r["day"] for r in rows} == {"1"} and {r["clip"] for r in rows} == {"0"}
    assert [r["split"] for r in rows] == ["train"] * 11 + ["val"]  # the last tenth, contiguous
    for r in rows:  # each image is its own frame (flat grey of level(i), through H.264)
        img = cv2.imread(str(out / r["image"]))
        assert abs(img.mean() - rec.level(int(r["video_frame"]))) < 3
    src = yaml.safe_load((out / "meta.yaml").read_text())["source"]
    sess = src["sessions"][0]
    assert sess["recording"]["sha256"] == sha(s["video"]) and sess["joints"]["sha256"] == sha(s["joints"])
    assert sess["mapping"]["file"] is None and sess["mapping"]["as_read"]["time"] == {"column": "time", "unit": "s"}
    assert src["offset"] == {"s": 0.05, "how": "given"} and src["left_out"] == {"outside_log": 0, "gap": 0}
    code, text = strasnet("check-data", str(out))
    assert code == 0, text


def test_two_sessions_with_mapping_masks_frame_times_and_resizing(tmp_path):
    a = rec.make_session(tmp_path / "a", masks=(3, 7))
    b = rec.make_session(tmp_path / "b", masks=(2,), start=0.0, stop=2.0)
    times_b = 0.3 + np.cumsum(np.r_[0, np.full(11, 0.09)]) + 0.02 * (np.arange(12) % 2)  # irregular
    ft = tmp_path / "b" / "frame_times.csv"
    np.savetxt(ft, np.column_stack([np.arange(12), times_b]), delimiter=",", header="frame,time", comments="",
               fmt=["%d", "%.17g"])
    out = tmp_path / "ds"
    code, text = strasnet("import", str(out), "--recording", str(a["video"]), "--joints", str(a["joints"]),
                          "--recording", str(b["video"]), "--joints", str(b["joints"]), "--mapping", str(a["mapping"]),
                          "--video-start", "0.2", "--video-start", "0", "--frame-times", str(tmp_path / "none.csv"),
                          "--frame-times", str(ft), "--masks", str(a["masks"]), "--masks", str(b["masks"]),
                          "--offset", "-0.03", "--size", "16x20")
    assert code == 1 and "none.csv" in text  # a per-session option is per session: session 1's file is missing
    code, text = strasnet("import", str(out), "--recording", str(a["video"]), "--joints", str(a["joints"]),
                          "--recording", str(b["video"]), "--joints", str(b["joints"]), "--mapping", str(a["mapping"]),
                          "--video-start", "0.2", "--video-start", "0", "--masks", str(a["masks"]),
                          "--masks", str(b["masks"]), "--offset", "-0.03", "--size", "16x20")
    assert code == 0, text
    rows = rows_of(out)
    t = np.array([float(r["time"]) for r in rows])
    assert_truth(ks_of(rows), t - 0.03)
    for day, annotated in ((1, {3, 7}), (2, {2})):
        mine = [r for r in rows if r["day"] == str(day)]
        splits = {int(r["video_frame"]): r["split"] for r in mine}
        assert {i for i, s in splits.items() if s == "test"} == annotated
        assert [i for i, s in splits.items() if s == "val"] == [11]  # 10 unannotated: the last one
        for r in mine:
            img = cv2.imread(str(out / r["image"]), cv2.IMREAD_UNCHANGED)
            assert img.shape == (16, 20, 3)
            if r["split"] == "test":
                for j, name in enumerate(("left", "right")):
                    got = cv2.imread(str(out / r[f"mask_{name}"]), cv2.IMREAD_UNCHANGED)
                    want = cv2.resize(rec.mask_of(int(r["video_frame"]), j), (20, 16), interpolation=cv2.INTER_NEAREST)
                    np.testing.assert_array_equal(got, want)
    meta = yaml.safe_load((out / "meta.yaml").read_text())
    assert meta["image_size"] == [16, 20]
    s1 = meta["source"]["sessions"][0]
    assert s1["mapping"]["sha256"] == sha(a["mapping"]) and s1["mapping"]["as_read"]["joints"]["left_r"]["sign"] == -1
    listing = "".join(f"{sha(f)}  {f.name}\n" for f in sorted(a["masks"].iterdir()))
    assert s1["masks"]["sha256"] == hashlib.sha256(listing.encode()).hexdigest()
    code, text = strasnet("check-data", str(out), "--kind", "invivo")
    assert code == 0, text


def test_frame_times_from_a_csv_and_from_variable_rate_timestamps(tmp_path):
    s = rec.make_session(tmp_path / "rec")
    pts = [0, 40, 80, 150, 190, 300, 340, 420, 470, 560, 600, 700]
    vfr = rec.write_video(tmp_path / "vfr.mkv", pts_ms=pts)
    out = tmp_path / "ds"
    code, text = strasnet("import", str(out), "--recording", str(vfr), "--joints", str(s["joints"]),
                          "--mapping", str(s["mapping"]), "--video-start", "0.5")
    assert code == 0, text
    t = np.array([float(r["time"]) for r in rows_of(out)])
    np.testing.assert_allclose(t, 0.5 + np.array(pts) / 1000, atol=1e-9)
    assert_truth(ks_of(rows_of(out)), t)
    ft = tmp_path / "ft.csv"
    ft.write_text("frame,time\n" + "".join(f"{i},{1.0 - 0.05 * (11 - i):.3f}\n" for i in reversed(range(12))))
    code, text = strasnet("import", str(out), "--overwrite", "--recording", str(vfr), "--joints", str(s["joints"]),
                          "--mapping", str(s["mapping"]), "--frame-times", str(ft), "--video-start", "7")
    assert code == 0, text  # rows in any order; the CSV's times win over timestamps + video start
    t = np.array([float(r["time"]) for r in rows_of(out)])
    np.testing.assert_allclose(t, 0.45 + 0.05 * np.arange(12), atol=1e-9)


def test_frames_in_gaps_and_outside_the_log_are_left_out_and_counted(tmp_path):
    # log at 0 .. 1.0 s without the samples between 0.50 and 0.76 s; frames at 0.25, 0.35, ... 1.35
    s = rec.make_session(tmp_path / "rec", stop=1.0, gap=(0.5, 0.76))
    out = tmp_path / "ds"
    code, text = strasnet("import", str(out), "--recording", str(s["video"]), "--joints", str(s["joints"]),
                          "--mapping", str(s["mapping"]), "--video-start", "0.2", "--offset", "0.05")
    assert code == 0, text
    assert "5 of 12 frames imported" in text and "left out: 4 outside the log, 3 in gaps" in text
    rows = rows_of(out)
    assert [int(r["video_frame"]) for r in rows] == [0, 1, 2, 6, 7]
    assert_truth(ks_of(rows), np.array([float(r["time"]) for r in rows]) + 0.05)
    src = yaml.safe_load((out / "meta.yaml").read_text())["source"]
    assert src["left_out"] == {"outside_log": 4, "gap": 3} and src["sessions"][0]["left_out"] == src["left_out"]
    code, text = strasnet("import", str(tmp_path / "ds2"), "--recording", str(s["video"]), "--joints",
                          str(s["joints"]), "--mapping", str(s["mapping"]), "--video-start", "0.2", "--offset",
                          "0.05", "--max-gap", "0.3")
    assert code == 0 and "8 of 12 frames imported" in text, text  # a wider bound bridges the gap


def test_a_manifest_with_relative_paths_and_its_offset(tmp_path):
    s = rec.make_session(tmp_path / "rec", masks=(4,))
    rec.write_frames(tmp_path / "rec" / "bg")
    (tmp_path / "rec" / "recording.yaml").write_text(yaml.safe_dump({
        "backgrounds": "bg", "offset": 0.1,
        "sessions": [{"recording": "video.mp4", "joints": "joints.csv", "mapping": "mapping.yaml", "masks": "masks",
                      "video_start": 0.2}]}))
    out = tmp_path / "ds"
    code, text = strasnet("import", str(out), "--manifest", str(tmp_path / "rec" / "recording.yaml"))
    assert code == 0, text
    rows = rows_of(out)
    assert_truth(ks_of(rows), np.array([float(r["time"]) for r in rows]) + 0.1)
    assert len(list((out / "backgrounds").glob("*.png"))) == 12
    src = yaml.safe_load((out / "meta.yaml").read_text())["source"]
    assert src["backgrounds"]["files"] == 12 and src["offset"]["s"] == 0.1
    code, text = strasnet("import", str(out), "--overwrite", "--manifest", str(tmp_path / "rec" / "recording.yaml"),
                          "--offset", "0")
    assert code == 0 and "offset 0 s (given)" in text, text  # the command line's offset wins


def test_find_offset_hands_every_session_to_the_search_and_uses_its_delay(tmp_path, monkeypatch):
    """With a stand-in search that reads right_b from the frames' grey level: the shared time axis,
    the candidates and the curve file are the importer's; the delay found serves both sessions."""
    import types

    delay = 0.07
    calls = {}

    def find_offset(frames, times, joints_at, robot, candidates=None):
        grey = np.array([f.mean() for f in frames])
        scores = np.array([-np.nanmean(np.abs(grey - 128 - 50 * joints_at(times + c)[:, 5])) for c in candidates])
        calls.update(frames=len(frames), candidates=candidates)
        return types.SimpleNamespace(offset_s=float(candidates[np.nanargmax(scores)]), candidates=candidates,
                                     scores=scores, frames_used=len(frames))

    def write_offset_curve(path, search):
        np.savetxt(path, np.column_stack([search.candidates, search.scores]), delimiter=",",
                   header="offset_s,score", comments="")
        return path

    stub = types.SimpleNamespace(find_offset=find_offset, write_offset_curve=write_offset_curve)
    monkeypatch.setitem(sys.modules, "strasnet.data.recording.offset", stub)
    args = []
    for k, start in enumerate((0.2, 5.0)):  # two sessions on clocks far apart
        s = rec.make_session(tmp_path / f"s{k}", start=start - 0.6, stop=start + 1.8)
        t = start + np.arange(rec.N) / rec.FPS
        folder = rec.write_frames(tmp_path / f"f{k}", levels=np.round(128 + 50 * rec.truth(t + delay)[:, 5]))
        args += ["--recording", str(folder), "--joints", str(s["joints"]), "--video-start", str(start)]
    out = tmp_path / "ds"
    code, text = strasnet("import", str(out), *args, "--mapping", str(s["mapping"]), "--fps", str(rec.FPS),
                          "--find-offset")
    assert code == 0, text
    assert calls["frames"] == 2 * rec.N and len(calls["candidates"]) == 101 and calls["candidates"][50] == 0
    src = yaml.safe_load((out / "meta.yaml").read_text())["source"]
    assert src["offset"]["how"] == "found" and src["offset"]["s"] == pytest.approx(delay)
    assert src["offset"]["curve"] == "offset_search.csv" and (out / "offset_search.csv").is_file()
    rows = rows_of(out)
    t = np.array([float(r["time"]) for r in rows])
    np.testing.assert_allclose(t, np.r_[0.2 + np.arange(rec.N) / rec.FPS, 5.0 + np.arange(rec.N) / rec.FPS])
    assert_truth(ks_of(rows), t + delay)  # folders of frames: index / --fps + --video-start


def test_splits_subsampling_and_candidates_by_hand():
    assert assign_splits(list(range(10)), {2, 5}, 0.25) == {
        0: "train", 1: "train", 2: "test", 3: "train", 4: "train", 5: "test", 6: "train", 7: "train", 8: "val", 9: "val"}  # 8 others: 2 val
    assert assign_splits([0, 1], set(), 0.9) == {0: "train", 1: "val"}  # a train frame is always left
    picked = spread([1000, 30, 1], 200)
    assert [len(p) for p in picked] == [193, 5, 1] and picked[0][0] == 0 and picked[0][-1] == 999
    np.testing.assert_allclose(candidate_offsets(-0.5, 0.5, 0.01), np.linspace(-0.5, 0.5, 101), atol=1e-12)


CORPUS = yaml.safe_load((Path(__file__).parent / "data" / "bad_inputs.yaml").read_text())["imports"]


def bad_session(root: Path, case: dict) -> list[str]:
    """The good session of the corpus with the case's edit; the arguments of `strasnet import`."""
    s = rec.make_session(root, masks=(3,))
    if "log_cell" in case or "log_drop" in case or "log_rows" in case or "log_shift" in case:
        rows = list(csv.reader(s["joints"].open(newline="")))
        if "log_cell" in case:
            r, col, value = case["log_cell"]
            rows[r][rows[0].index(col)] = value
        if "log_drop" in case:
            j = rows[0].index(case["log_drop"])
            rows = [r[:j] + r[j + 1:] for r in rows]
        if "log_rows" in case:
            rows = rows[: case["log_rows"] + 1]
        if "log_shift" in case:
            rows = rows[:1] + [[str(int(r[0]) + int(case["log_shift"] * 1000))] + r[1:] for r in rows[1:]]
        with s["joints"].open("w", newline="") as f:
            csv.writer(f).writerows(rows)
    if case.get("video") in ("empty", "corrupt"):
        s["video"].write_bytes(b"" if case["video"] == "empty" else b"\x00\x00\x00\x18ftypmp42" + bytes(range(256)) * 8)
    elif case.get("video") == "blank":
        rec.write_video(s["video"], blank=True)
    mapping = yaml.safe_load(s["mapping"].read_text())
    if "mapping" in case:
        key, sub, value = case["mapping"]
        mapping[key][sub] = value
    if "mapping_rename" in case:
        old, new = case["mapping_rename"]
        entry = mapping["joints"].pop(old)
        if new is not None:
            mapping["joints"][new] = entry
    s["mapping"].write_text(yaml.safe_dump(mapping))
    if "manifest" in case:
        (root / "recording.yaml").write_text(yaml.safe_dump(case["manifest"]))
        return ["--manifest", str(root / "recording.yaml")]
    args = ["--recording", str(s["video"]), "--joints", str(s["joints"]), "--mapping", str(s["mapping"]),
            "--masks", str(s["masks"]), "--video-start", "0.2"]
    if "frame_times" in case:
        (root / "frame_times.csv").write_text(case["frame_times"])
        args += ["--frame-times", str(root / "frame_times.csv")]
    args += case.get("args", [])
    return args if "--find-offset" in args else args + ["--offset", "0.05"]


@pytest.mark.parametrize("case", CORPUS, ids=[c["id"] for c in CORPUS])
def test_a_bad_recording_is_one_line_naming_the_culprit_and_leaves_nothing(tmp_path, case):
    if "requires" in case:
        pytest.importorskip(case["requires"])
    args = bad_session(tmp_path / "rec", case)
    out = tmp_path / "out"
    if case.get("out") == "busy":
        out.mkdir()
        (out / "keep.txt").write_text("mine")
    code, text = strasnet("import", str(out), *args)
    assert code == case["code"] and "Traceback" not in text, text[-3000:]
    errors = [ln for ln in text.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and case["culprit"] in errors[0], text[-3000:]
    assert sorted(p.name for p in tmp_path.iterdir()) == (["out", "rec"] if case.get("out") else ["rec"])
    if case.get("out"):
        assert [p.name for p in out.iterdir()] == ["keep.txt"]
