"""The dataset writer and reader: exact round trip, atomic writes, path safety."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest
import yaml

from strasnet.data.format import (
    DatasetError,
    DatasetWriter,
    UnsafePathError,
    frame_columns,
    k_columns,
    ks_columns,
    make_meta,
    mask_columns,
    read_dataset,
    resolve_inside,
)
from strasnet.robot.config import default_robot, robot_from_dict


@pytest.fixture(scope="module")
def robot():
    return default_robot()


def _frames(rng, n, h=6, w=7):
    for i in range(n):
        yield (
            rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
            rng.normal(size=6) * 10,
            rng.normal(size=6) if i % 2 == 0 else None,
            rng.random((2, h, w)) > 0.5 if i % 3 != 1 else None,
        )


def test_column_names_follow_the_robot(robot):
    assert ks_columns(robot) == [
        "ks_left_t", "ks_left_r", "ks_left_b", "ks_right_t", "ks_right_r", "ks_right_b"
    ]
    assert k_columns(robot)[3] == "k_right_t"
    assert mask_columns(robot) == ["mask_left", "mask_right"]
    assert frame_columns(robot, with_k=False, with_masks=False) == [
        "frame", "image", "day", "split", *ks_columns(robot)
    ]


def test_round_trip_is_exact(tmp_path, robot):
    rng = np.random.default_rng(1)
    frames = list(_frames(rng, 7))
    root = tmp_path / "ds"
    splits = ["train", "val", "test", "train", "train", "test", "val"]
    ids = []
    with DatasetWriter(root, make_meta("rt", robot, source="unit test")) as w:
        for (img, ks, k, m), s in zip(frames, splits):
            ids.append(w.add(img, ks, day=3 + len(ids) % 2, split=s, k=k, masks=m))
    assert ids == list(range(7))
    ds = read_dataset(root)
    assert ds.image_size == (6, 7)
    units = ["mm", "deg", "mm"] * 2
    assert ds.meta["joints"] == {"order": list(robot.joints.names), "units": units}
    assert ds.meta["format_version"] == 1 and ds.meta["source"] == "unit test"
    assert robot_from_dict(ds.meta["robot"]).joints.names == robot.joints.names
    right, right0 = ds.robot.instruments[1], robot.instruments[1]
    np.testing.assert_allclose(right.exit_translation, right0.exit_translation)
    assert ds.days == [3, 4]
    for rec, (img, ks, k, m), s, i in zip(ds.records, frames, splits, ids):
        assert rec.frame == i and rec.split == s and rec.day == 3 + i % 2
        np.testing.assert_array_equal(ds.read_image(rec), img)
        np.testing.assert_array_equal(rec.ks, ks)  # bit-exact through the CSV text
        if k is None:
            assert rec.k is None and not rec.has_k
        else:
            np.testing.assert_array_equal(rec.k, k)
        if m is None:
            assert rec.masks is None and ds.read_masks(rec) is None
        else:
            np.testing.assert_array_equal(ds.read_masks(rec), m)


def test_png_on_disk_is_bgr_for_cv2_and_masks_0_255(tmp_path, robot):
    img = np.zeros((4, 5, 3), np.uint8)
    img[..., 0] = 200  # pure red in RGB
    m = np.zeros((2, 4, 5), bool)
    m[0, 1:3, 2:4] = True
    with DatasetWriter(tmp_path / "ds", make_meta("c", robot)) as w:
        w.add(img, np.zeros(6), 0, "train", masks=m)
    bgr = cv2.imread(str(tmp_path / "ds/images/000000.png"), cv2.IMREAD_UNCHANGED)
    assert bgr.shape == (4, 5, 3) and (bgr[..., 2] == 200).all() and (bgr[..., :2] == 0).all()
    mask = cv2.imread(str(tmp_path / "ds/masks/000000_left.png"), cv2.IMREAD_UNCHANGED)
    assert mask.ndim == 2 and set(np.unique(mask)) == {0, 255}
    np.testing.assert_array_equal(mask == 255, m[0])


def test_writing_twice_gives_identical_bytes(tmp_path, make_dataset):
    a, b = make_dataset(tmp_path / "a", n=4), make_dataset(tmp_path / "b", n=4)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert len(files) == 1 + 1 + 4 + 8
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_string_days_round_trip(tmp_path, make_dataset):
    root = make_dataset(tmp_path / "d", n=6, days=["monday", "tuesday"])
    assert read_dataset(root).days == ["monday", "tuesday"]


def test_exception_inside_writer_leaves_nothing(tmp_path, robot):
    root = tmp_path / "out" / "ds"
    with pytest.raises(RuntimeError, match="boom"):
        with DatasetWriter(root, make_meta("a", robot)) as w:
            w.add(np.zeros((4, 4, 3), np.uint8), np.zeros(6), 1, "train")
            raise RuntimeError("boom")
    assert not root.exists()
    assert list((tmp_path / "out").iterdir()) == []  # no temporary sibling left either


def test_existing_root_is_kept_unless_overwrite(tmp_path, make_dataset, robot):
    root = make_dataset(tmp_path / "ds", n=4)
    before = (root / "frames.csv").read_bytes()
    with pytest.raises(FileExistsError, match="overwrite=True"):
        DatasetWriter(root, make_meta("b", robot))
    # A failed overwrite leaves the old dataset as it was.
    with pytest.raises(ValueError, match="finite"):
        with DatasetWriter(root, make_meta("b", robot), overwrite=True) as w:
            w.add(np.zeros((4, 4, 3), np.uint8), [0, 0, np.nan, 0, 0, 0], 1, "train")
    assert (root / "frames.csv").read_bytes() == before
    with DatasetWriter(root, make_meta("b", robot), overwrite=True) as w:
        w.add(np.zeros((4, 4, 3), np.uint8), np.zeros(6), 1, "train")
    ds = read_dataset(root)
    assert ds.meta["name"] == "b" and len(ds) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_empty_existing_root_is_fine(tmp_path, robot):
    (tmp_path / "ds").mkdir()
    with DatasetWriter(tmp_path / "ds", make_meta("e", robot)) as w:
        w.add(np.zeros((4, 4, 3), np.uint8), np.zeros(6), 1, "train")
    assert len(read_dataset(tmp_path / "ds")) == 1


@pytest.mark.parametrize(
    "kwargs, error",
    [
        ({"image": np.zeros((4, 4, 3), np.float32)}, "uint8"),
        ({"image": np.zeros((4, 4), np.uint8)}, "uint8"),
        ({"image": np.zeros((5, 4, 3), np.uint8)}, "differs"),
        ({"ks": np.zeros(5)}, "6 joints"),
        ({"ks": [0, 0, 0, np.inf, 0, 0]}, "finite"),
        ({"split": "training"}, "split"),
        ({"day": "2"}, "int"),
        ({"day": 1.5}, "int or a str"),
        ({"masks": np.zeros((1, 4, 4), bool)}, "shape"),
        ({"masks": np.full((2, 4, 4), 7, np.uint8)}, "bool"),
        ({"frame": 0}, "already used"),
    ],
)
def test_writer_refuses_bad_frames(tmp_path, robot, kwargs, error):
    with pytest.raises((ValueError, TypeError), match=error):
        with DatasetWriter(tmp_path / "ds", make_meta("x", robot)) as w:
            w.add(np.zeros((4, 4, 3), np.uint8), np.zeros(6), 1, "train")
            args = dict(image=np.zeros((4, 4, 3), np.uint8), ks=np.zeros(6), day=1, split="train")
            w.add(**(args | kwargs))
    assert not (tmp_path / "ds").exists()


def test_writer_refuses_mixed_day_types(tmp_path, robot):
    with pytest.raises(TypeError, match="all days"):
        with DatasetWriter(tmp_path / "ds", make_meta("x", robot)) as w:
            w.add(np.zeros((4, 4, 3), np.uint8), np.zeros(6), 1, "train")
            w.add(np.zeros((4, 4, 3), np.uint8), np.zeros(6), "b", "train")


def test_resolve_inside_refuses_escapes(tmp_path):
    root = tmp_path / "root"
    (root / "images").mkdir(parents=True)
    (tmp_path / "secret.png").write_bytes(b"x")
    os.symlink(tmp_path / "secret.png", root / "images" / "out.png")
    os.symlink(root / "images", root / "alias")
    assert resolve_inside(root, "alias/a.png") == (root / "images" / "a.png").resolve()
    for bad, why in [
        ("../secret.png", r"\.\."),
        ("images/../../secret.png", r"\.\."),
        (str(tmp_path / "secret.png"), "absolute"),
        ("C:/data/x.png", "absolute"),
        ("images\\x.png", "separator"),
        ("images/out.png", "outside"),
        ("", "empty"),
    ]:
        with pytest.raises(UnsafePathError, match=why):
            resolve_inside(root, bad)


def test_read_dataset_names_file_and_row(tmp_path, make_dataset):
    root = make_dataset(tmp_path / "ds", n=4)
    csv = (root / "frames.csv").read_text().splitlines()
    cells = csv[2].split(",")
    cells[4] = "nan"
    csv[2] = ",".join(cells)
    (root / "frames.csv").write_text("\n".join(csv) + "\n")
    with pytest.raises(DatasetError, match=r"frames.csv row 2: column ks_left_t: nan is not fin"):
        read_dataset(root)
    (root / "meta.yaml").write_text("name: [unclosed\n")
    with pytest.raises(DatasetError, match=r"meta.yaml: cannot be parsed as YAML"):
        read_dataset(root)


def test_meta_keeps_extra_keys_and_key_order(tmp_path, robot):
    meta = make_meta("x", robot, source={"seed": 3}, notes="hand made")
    with DatasetWriter(tmp_path / "ds", meta) as w:
        w.add(np.zeros((4, 4, 3), np.uint8), np.zeros(6), 1, "train")
    on_disk = yaml.safe_load((tmp_path / "ds/meta.yaml").read_text())
    keys = ["name", "source", "image_size", "robot", "joints", "format_version"]
    assert list(on_disk)[:6] == keys
    assert on_disk["notes"] == "hand made" and on_disk["image_size"] == [4, 4]
    assert on_disk["source"] == {"seed": 3}


def test_dataset_error_lists_problems_and_caps_the_message(tmp_path):
    from strasnet.data.format import Problem

    problems = [Problem(f"frames.csv row {i}", "bad") for i in range(1, 131)]
    err = DatasetError(tmp_path, problems)
    text = str(err)
    assert err.problems == problems
    assert "130 problem(s)" in text and "frames.csv row 100: bad" in text
    assert "frames.csv row 101:" not in text and "30 more" in text and "check-data" in text
