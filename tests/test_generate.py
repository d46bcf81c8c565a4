"""The semi-synthetic generator and the preview sheet, on tiny datasets (32 x 40 px)."""

from __future__ import annotations

import hashlib
from collections import Counter

import cv2
import numpy as np
import pytest

from strasnet.data import generate as gen
from strasnet.data.backgrounds import BackgroundError
from strasnet.data.format import SPLITS, read_dataset
from strasnet.data.generate import assign_days_and_splits, generate_dataset, sample_kinematics
from strasnet.data.preview import INSTRUMENT_COLOURS, overlay_masks, write_preview
from strasnet.data.validate import validate_dataset
from strasnet.robot.config import default_robot

SIZE = (32, 40)


@pytest.fixture(scope="module")
def robot():
    return default_robot()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, robot):
    """12 frames over 2 days, procedural backgrounds."""
    root = tmp_path_factory.mktemp("gen") / "tiny"
    return generate_dataset(root, frames=12, seed=3, size=SIZE, days=2, robot=robot, progress=False)


def _hashes(root):
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


# ------------------------------------------------------------------ sampling, without rendering


def test_kinematics_in_ranges_and_noise_statistics(robot):
    n = 200_000
    k, ks = sample_kinematics(np.random.default_rng(0), robot, n)
    lo, hi, sigma = robot.joints.lower, robot.joints.upper, robot.joints.noise_sigma
    assert k.shape == ks.shape == (n, robot.n_joints)
    assert np.all(k >= lo) and np.all(k <= hi)
    # Uniform: mean at the middle, std span / sqrt(12) (standard errors ~0.1 % of the span).
    assert np.all(np.abs(k.mean(0) - (lo + hi) / 2) < 0.005 * (hi - lo))
    np.testing.assert_allclose(k.std(0), (hi - lo) / np.sqrt(12), rtol=0.01)
    noise = ks - k
    assert np.all(np.abs(noise.mean(0)) < 0.01 * sigma)  # 4.5 standard errors
    np.testing.assert_allclose(noise.std(0), sigma, rtol=0.01)
    # The paper's raw-k_s row is the mean absolute error: sigma * sqrt(2 / pi) for a Gaussian.
    np.testing.assert_allclose(np.abs(noise).mean(0), sigma * np.sqrt(2 / np.pi), rtol=0.01)
    # Same generator state, same draws.
    k2, ks2 = sample_kinematics(np.random.default_rng(0), robot, n)
    np.testing.assert_array_equal(k, k2)
    np.testing.assert_array_equal(ks, ks2)


@pytest.mark.parametrize("frames,days", [(6, 1), (10, 3), (101, 4)])
def test_days_are_even_blocks_with_every_split(frames, days):
    day, split = assign_days_and_splits(np.random.default_rng(0), frames, days)
    sizes = Counter(day.tolist())
    assert sorted(sizes) == list(range(1, days + 1))
    assert max(sizes.values()) - min(sizes.values()) <= 1
    assert np.all(np.diff(day) >= 0)  # contiguous blocks, day 1 first
    for d in range(1, days + 1):
        counts = Counter(s for s, dd in zip(split, day) if dd == d)
        assert set(counts) == set(SPLITS)
        n = sizes[d]
        if n >= 30:  # proportions hold to a frame once rounding is small
            assert abs(counts["train"] - 0.8 * n) <= 1 and abs(counts["val"] - 0.1 * n) <= 1


def test_too_few_frames_per_day_is_refused():
    with pytest.raises(ValueError, match="days=3"):
        assign_days_and_splits(np.random.default_rng(0), 8, 3)


# ------------------------------------------------------------------ generated datasets


def test_generated_dataset_is_valid_and_complete(tiny, robot):
    assert validate_dataset(tiny) == []
    ds = read_dataset(tiny)
    assert len(ds) == 12 and ds.image_size == SIZE
    assert [r.day for r in ds.records] == [1] * 6 + [2] * 6
    for d in (1, 2):
        assert {r.split for r in ds.records if r.day == d} == set(SPLITS)
    k = np.stack([r.k for r in ds.records])
    assert np.all(k >= robot.joints.lower) and np.all(k <= robot.joints.upper)
    src = ds.meta["source"]
    assert src["generator"] == "strasnet.data.generate"
    assert (src["seed"], src["frames"], src["days"], src["size"]) == (3, 12, 2, list(SIZE))
    assert src["backgrounds"] == "procedural"
    assert set(src["in_view"]) == set(robot.instrument_names)


def test_masks_are_the_renderers_masks_for_k(tiny, robot):
    from strasnet.render.reference import ReferenceRenderer

    ds = read_dataset(tiny)
    renderer = ReferenceRenderer(robot, *SIZE)
    for rec in ds.records[:4]:
        expect = np.asarray(renderer.render(rec.k).masks, bool)
        np.testing.assert_array_equal(ds.read_masks(rec), expect)


def test_same_arguments_give_identical_bytes(tmp_path, robot):
    # Same folder name (it is the dataset's name in meta.yaml), different parents.
    a = generate_dataset(tmp_path / "a" / "ds", frames=6, seed=11, size=SIZE, robot=robot, progress=False)
    b = generate_dataset(tmp_path / "b" / "ds", frames=6, seed=11, size=SIZE, robot=robot, progress=False)
    ha, hb = _hashes(a), _hashes(b)
    n_train = sum(r.split == "train" for r in read_dataset(a).records)
    # meta, csv, images, masks, and the backgrounds of the training frames
    assert len(ha) == 1 + 1 + 6 * (1 + len(robot.instruments)) + n_train
    assert ha == hb
    c = generate_dataset(tmp_path / "c" / "ds", frames=6, seed=12, size=SIZE, robot=robot, progress=False)
    assert _hashes(c)["images/000000.png"] != ha["images/000000.png"]


def test_folder_backgrounds_show_where_no_instrument_is(tmp_path, robot):
    from strasnet.render.reference import ReferenceRenderer

    folder = tmp_path / "bgs"
    folder.mkdir()
    bgs = [np.random.default_rng(s).integers(0, 256, (*SIZE, 3), dtype=np.uint8) for s in (1, 2)]
    for i, bg in enumerate(bgs):
        assert cv2.imwrite(str(folder / f"bg{i}.png"), cv2.cvtColor(bg, cv2.COLOR_RGB2BGR))
    root = generate_dataset(
        tmp_path / "ds", frames=6, seed=0, size=SIZE, backgrounds=folder, robot=robot, progress=False
    )
    ds = read_dataset(root)
    assert ds.meta["source"]["backgrounds"] == str(folder)
    renderer = ReferenceRenderer(robot, *SIZE, supersample=gen.default_supersample(SIZE[0]))
    used = set()
    for rec in ds.records:
        img = ds.read_image(rec)
        cover = renderer.render(rec.k).alpha > 0
        # Two pixels away from any coverage, the blurred instrument layer has no weight.
        far = cv2.dilate(cover.astype(np.uint8), np.ones((5, 5), np.uint8)) == 0
        assert far.mean() > 0.3
        match = [i for i, bg in enumerate(bgs) if np.array_equal(img[far], bg[far])]
        assert len(match) == 1
        used.add(match[0])
        assert not np.array_equal(img[cover], bgs[match[0]][cover]) or not cover.any()
    assert used == {0, 1}


def test_bad_backgrounds_folder_is_named_and_nothing_written(tmp_path, robot):
    folder = tmp_path / "nothing_here"
    folder.mkdir()
    (folder / "readme.txt").write_text("no images")
    out = tmp_path / "ds"
    with pytest.raises(BackgroundError, match="nothing_here"):
        generate_dataset(out, frames=4, seed=0, size=SIZE, backgrounds=folder, robot=robot, progress=False)
    assert not out.exists()


def test_failure_midway_leaves_no_dataset(tmp_path, robot, monkeypatch):
    calls = {"n": 0}
    real = gen.render_frame

    def failing(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt  # as Ctrl-C during rendering
        return real(*args, **kwargs)

    monkeypatch.setattr(gen, "render_frame", failing)
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(tmp_path / "ds", frames=6, seed=0, size=SIZE, robot=robot, progress=False)
    assert list(tmp_path.iterdir()) == []  # neither the dataset nor its temporary folder


# ------------------------------------------------------------------ preview


def test_overlay_tints_inside_the_mask():
    img = np.full((10, 12, 3), 100, np.uint8)
    masks = np.zeros((2, 10, 12), bool)
    masks[0, 2:8, 2:6] = True
    out = overlay_masks(img, masks, alpha=0.5)
    inner = out[4, 3].astype(int)  # inside, off the contour
    expect = np.round(100 * 0.5 + np.array(INSTRUMENT_COLOURS[0]) * 0.5)
    np.testing.assert_array_equal(inner, expect)
    np.testing.assert_array_equal(out[2, 2], INSTRUMENT_COLOURS[0])  # the outline
    np.testing.assert_array_equal(out[0, 11], img[0, 11])  # outside: untouched


def test_preview_sheet(tiny, tmp_path):
    png = write_preview(tiny, tmp_path / "preview.png", n=4, seed=0)
    sheet = cv2.imread(str(png))
    # 32 px images are shown 6x (192 px); three columns; a 22 px title bar.
    assert sheet.shape == (22 + 4 * 192, 3 * 240, 3)


def test_backgrounds_are_the_training_frames_without_instruments(tmp_path, robot):
    root = generate_dataset(tmp_path / "ds", frames=10, seed=5, size=SIZE, robot=robot, progress=False)
    ds = read_dataset(root)
    written = sorted(p.name for p in (root / "backgrounds").iterdir())
    train = [r for r in ds.records if r.split == "train"]
    assert written == [f"{r.frame:06d}.png" for r in train]
    from strasnet.render.reference import ReferenceRenderer

    renderer = ReferenceRenderer(robot, *SIZE, supersample=gen.default_supersample(SIZE[0]))
    for r in train:
        image = ds.read_image(r)
        bg = cv2.cvtColor(cv2.imread(str(root / "backgrounds" / f"{r.frame:06d}.png")), cv2.COLOR_BGR2RGB)
        # Where no instrument covers any part of a pixel (thin jaws included), frame == background.
        untouched = renderer.render(r.k).alpha == 0
        untouched = cv2.erode(untouched.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)  # blur
        assert untouched.mean() > 0.5 and np.array_equal(image[untouched], bg[untouched])
