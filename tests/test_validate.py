"""validate_dataset: a good dataset passes; each corruption is found and named; all are listed."""

from __future__ import annotations

import csv
import io
import os

import cv2
import numpy as np
import pytest
import yaml
from rich.console import Console

from strasnet.data.validate import check_data_report, validate_dataset


def _rows(root):
    with open(root / "frames.csv", newline="") as f:
        table = list(csv.reader(f))
    return table[0], table[1:]


def _write_rows(root, header, rows):
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([header, *rows])
    (root / "frames.csv").write_text(buf.getvalue())


def _set_cell(root, row, column, value):
    """Set frames.csv data row ``row`` (1-based) of ``column``."""
    header, rows = _rows(root)
    rows[row - 1][header.index(column)] = value
    _write_rows(root, header, rows)


def _where(problems):
    return [p.where for p in problems]


@pytest.fixture
def ds(tmp_path, make_dataset):
    return make_dataset(tmp_path / "ds", n=12, size=(8, 10))


def test_good_dataset_has_no_problem(ds):
    assert validate_dataset(ds) == []
    assert validate_dataset(ds, require_k=True, require_masks=True, cv_days=True) == []


def test_unreadable_image(ds):
    (ds / "images/000003.png").write_bytes(b"\x89PNG\r\n\x1a\n" + os.urandom(64))
    (ds / "images/000004.png").write_bytes(b"garbage bytes, not an image")
    problems = validate_dataset(ds)
    assert len(problems) == 2
    assert problems[0].where.startswith("images/000003.png (frames.csv row 4")
    assert problems[1].where.startswith("images/000004.png (frames.csv row 5")
    assert all("not a readable PNG" in p.message for p in problems)


def test_truncated_frames_csv(ds):
    text = (ds / "frames.csv").read_text()
    last = text.rstrip("\n").rsplit("\n", 1)[1]
    (ds / "frames.csv").write_text(text.rstrip("\n")[: -len(last) // 2])  # cut mid-row
    problems = validate_dataset(ds)
    assert [str(p) for p in problems] == [
        f"frames.csv row 12: has {last[: len(last) - len(last) // 2].count(',') + 1} field(s), "
        "the header has 18 (file truncated?)"
    ]


@pytest.mark.parametrize("value, message", [
    ("nan", "nan is not finite"),
    ("-inf", "-inf is not finite"),
    ("", "column ks_left_r is empty"),
    ("1.2.3", "'1.2.3' is not a number"),
])
def test_bad_kinematics(ds, value, message):
    _set_cell(ds, 5, "ks_left_r", value)
    problems = validate_dataset(ds)
    assert len(problems) == 1
    assert problems[0].where == "frames.csv row 5" and message in problems[0].message


def test_nan_in_ground_truth_and_partial_k(ds):
    _set_cell(ds, 2, "k_right_b", "NaN")
    _set_cell(ds, 3, "k_left_t", "")
    problems = validate_dataset(ds)
    assert _where(problems) == ["frames.csv row 2", "frames.csv row 3"]
    assert "not finite" in problems[0].message and "partly empty" in problems[1].message


def test_all_empty_k_is_fine(ds):
    header, rows = _rows(ds)
    for c in header:
        if c.startswith("k_"):
            rows[0][header.index(c)] = ""
    _write_rows(ds, header, rows)
    assert validate_dataset(ds) == []
    assert "lack ground truth" in validate_dataset(ds, require_k=True)[0].message


@pytest.mark.parametrize("column", ["image", "mask_right"])
def test_paths_leaving_the_root(ds, tmp_path, column):
    outside = tmp_path / "outside.png"
    outside.write_bytes((ds / "images/000000.png").read_bytes())
    _set_cell(ds, 1, column, "../outside.png")
    _set_cell(ds, 2, column, str(outside))
    os.symlink(outside, ds / "images" / "link.png")
    _set_cell(ds, 3, column, "images/link.png")
    problems = validate_dataset(ds)
    assert _where(problems) == ["frames.csv row 1", "frames.csv row 2", "frames.csv row 3"]
    assert "'..'" in problems[0].message and "absolute" in problems[1].message
    assert "outside the dataset root" in problems[2].message
    assert all(column in p.message for p in problems)


def test_wrong_size_mask(ds):
    cv2.imwrite(str(ds / "masks/000006_left.png"), np.zeros((9, 10), np.uint8))
    problems = validate_dataset(ds)
    assert len(problems) == 1
    assert problems[0].where == "masks/000006_left.png (frames.csv row 7, mask_left)"
    assert "size 9 x 10 differs from image_size 8 x 10" in problems[0].message


def test_mask_values_and_channels(ds):
    m = np.zeros((8, 10), np.uint8)
    m[2:4, 2:4] = 128
    m[5, 5] = 1
    cv2.imwrite(str(ds / "masks/000001_right.png"), m)
    cv2.imwrite(str(ds / "masks/000002_left.png"), np.zeros((8, 10, 3), np.uint8))
    cv2.imwrite(str(ds / "images/000003.png"), np.zeros((8, 10), np.uint8))
    problems = validate_dataset(ds)
    by_file = {p.where.split(" ")[0]: p.message for p in problems}
    assert by_file == {
        "masks/000001_right.png": "mask values must be 0 or 255, found 1, 128",
        "masks/000002_left.png": "mask must be single channel, got 3 channels",
        "images/000003.png": "image must be RGB (3 channels), got 1",
    }


def test_missing_files_are_named(ds):
    (ds / "images/000010.png").unlink()
    (ds / "masks/000011_left.png").unlink()
    problems = validate_dataset(ds)
    assert [str(p) for p in problems] == [
        "images/000010.png (frames.csv row 11, image): file not found",
        "masks/000011_left.png (frames.csv row 12, mask_left): file not found",
    ]
    assert validate_dataset(ds, check_images=False) == []


def test_missing_column(ds):
    header, rows = _rows(ds)
    j = header.index("ks_right_b")
    _write_rows(ds, header[:j] + header[j + 1 :], [r[:j] + r[j + 1 :] for r in rows])
    problems = validate_dataset(ds)
    assert [str(p) for p in problems] == [
        "frames.csv: missing required column(s) ['ks_right_b']"
    ]


def test_incomplete_optional_groups(ds):
    header, rows = _rows(ds)
    drop = [header.index("k_left_b"), header.index("mask_left")]
    keep = [j for j in range(len(header)) if j not in drop]
    _write_rows(ds, [header[j] for j in keep], [[r[j] for j in keep] for r in rows])
    messages = [p.message for p in validate_dataset(ds)]
    assert "ground-truth columns incomplete: missing ['k_left_b']" in messages
    assert "mask columns incomplete: missing ['mask_left']" in messages


def test_row_level_checks(ds):
    _set_cell(ds, 2, "frame", "0")
    _set_cell(ds, 3, "frame", "x3")
    _set_cell(ds, 4, "split", "training")
    _set_cell(ds, 5, "day", "")
    _set_cell(ds, 6, "mask_left", "")
    problems = validate_dataset(ds)
    assert [str(p) for p in problems] == [
        "frames.csv row 2: frame id 0 already used in row 1",
        "frames.csv row 3: frame 'x3' is not an integer >= 0",
        "frames.csv row 4: split 'training' is not one of ['train', 'val', 'test']",
        "frames.csv row 5: column day is empty",
        "frames.csv row 6: masks are partly empty (['mask_left']); give all or none",
    ]


def test_days_must_have_one_type(ds):
    _set_cell(ds, 1, "day", "monday")
    problems = validate_dataset(ds)
    assert len(problems) == 1 and "mixes integers and strings" in problems[0].message


def test_meta_problems(ds):
    meta = yaml.safe_load((ds / "meta.yaml").read_text())
    del meta["source"]
    meta["format_version"] = 2
    meta["image_size"] = [8]
    meta["joints"]["units"] = ["mm"] * 6
    meta["robot"]["camera"].pop("fx")
    (ds / "meta.yaml").write_text(yaml.safe_dump(meta))
    messages = [p.message for p in validate_dataset(ds) if p.where == "meta.yaml"]
    assert len(messages) == 4
    assert "missing key 'source'" in messages
    assert any("format_version 2 is not supported" in m for m in messages)
    assert any("image_size [8]" in m for m in messages)
    assert any("invalid robot config" in m and "fx" in m for m in messages)
    # Without a robot the joint order from meta still names the columns: rows are checked.
    _set_cell(ds, 1, "ks_left_t", "nan")
    assert "frames.csv row 1" in _where(validate_dataset(ds))


def test_missing_files_at_top_level(tmp_path):
    (tmp_path / "empty").mkdir()
    assert [str(p) for p in validate_dataset(tmp_path / "empty")] == [
        "meta.yaml: missing (every dataset needs a meta.yaml)",
        "frames.csv: missing (every dataset needs a frames.csv)",
    ]
    assert "is not a folder" in validate_dataset(tmp_path / "nowhere")[0].message


def test_split_and_day_requirements(tmp_path, make_dataset):
    root = make_dataset(tmp_path / "one", n=6, days=1, with_k=False, with_masks="test")
    assert validate_dataset(root, require_masks=True) == []
    messages = [p.message for p in validate_dataset(root, require_k=True, cv_days=True)]
    assert any("6 frame(s) lack ground truth k" in m for m in messages)
    assert any("needs 2 or more days" in m for m in messages)
    root = make_dataset(tmp_path / "notest", n=4, days=2, with_masks="test")
    messages = [p.message for p in validate_dataset(root, cv_days=True)]
    assert messages == ["day 1 has no test frame with masks", "day 2 has no test frame with masks"]
    header, rows = _rows(root)
    for r in rows:
        r[header.index("split")] = "val"
    _write_rows(root, header, rows)
    assert [p.message for p in validate_dataset(root)] == ["no frame in split 'train'"]


def test_many_problems_all_listed(ds, tmp_path):
    (ds / "images/000000.png").write_bytes(b"not a png")
    _set_cell(ds, 2, "ks_left_b", "inf")
    _set_cell(ds, 3, "image", "../../etc/passwd")
    cv2.imwrite(str(ds / "masks/000004_right.png"), np.full((8, 10), 3, np.uint8))
    cv2.imwrite(str(ds / "masks/000005_left.png"), np.zeros((4, 4), np.uint8))
    text = (ds / "frames.csv").read_text()
    (ds / "frames.csv").write_text(text.rstrip("\n")[:-30])
    problems = validate_dataset(ds)
    wheres = _where(problems)
    assert len(problems) == 6
    assert "frames.csv row 2" in wheres and "frames.csv row 3" in wheres
    assert "frames.csv row 12" in wheres
    for f in ["images/000000.png", "masks/000004_right.png", "masks/000005_left.png"]:
        assert any(w.startswith(f) for w in wheres), f


def test_check_data_report_prints_every_problem(ds):
    _set_cell(ds, 2, "ks_left_b", "inf")
    (ds / "images/000007.png").write_bytes(b"x")
    console = Console(file=io.StringIO(), width=200)
    problems, text = check_data_report(ds, console=console)
    printed = console.file.getvalue()
    assert len(problems) == 2
    for p in problems:
        assert p.where in text and p.where in printed
    assert "2 problem(s)" in text and "day 1: train 4, val 1, test 1" in text
    console = Console(file=io.StringIO(), width=200)
    (ds / "images/000007.png").write_bytes((ds / "images/000006.png").read_bytes())
    _set_cell(ds, 2, "ks_left_b", "1.0")
    problems, text = check_data_report(ds, console=console)
    assert problems == [] and "OK: no problem found" in text


def test_check_data_report_kind_adds_requirements(tmp_path, make_dataset):
    root = make_dataset(tmp_path / "ph", n=6, days=1, with_k=False, with_masks="test")
    quiet = Console(file=io.StringIO())
    assert check_data_report(root, kind="phantom", console=quiet)[0] == []
    problems, _ = check_data_report(root, kind="semisynthetic", console=quiet)
    assert [p.message for p in problems] == [
        "6 frame(s) lack ground truth k (needed here), first at row 1"
    ]
    problems, _ = check_data_report(root, kind="invivo", console=quiet)
    assert "needs 2 or more days" in problems[0].message
    with pytest.raises(ValueError, match="kind 'lab'"):
        check_data_report(root, kind="lab", console=quiet)


def test_header_only_frames_csv(ds):
    header, _ = _rows(ds)
    _write_rows(ds, header, [])
    assert [str(p) for p in validate_dataset(ds)] == ["frames.csv: has a header but no frame row"]
