"""Backgrounds: procedural tissue (determinism, look statistics, the families) and folder sources."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from strasnet.data.backgrounds import (
    Augmentation,
    BackgroundError,
    BackgroundSource,
    endoscope_border,
    fit_to_size,
    procedural_background,
)


def _write_png(path, rgb: np.ndarray) -> None:
    assert cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def _random_rgb(seed: int, h: int, w: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


@pytest.mark.parametrize("size", [(32, 40), (96, 128)])
def test_procedural_is_deterministic_and_seed_dependent(size):
    a = procedural_background(np.random.default_rng(7), *size)
    b = procedural_background(np.random.default_rng(7), *size)
    c = procedural_background(np.random.default_rng(8), *size)
    assert a.dtype == np.uint8 and a.shape == (*size, 3)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a.astype(int) - c.astype(int)).mean() > 5


def test_procedural_is_vignetted_and_reddish():
    for seed in range(3):
        img = procedural_background(np.random.default_rng(seed), 96, 128).astype(np.float64)
        lum = img.mean(axis=2)
        corners = [lum[:8, :8], lum[:8, -8:], lum[-8:, :8], lum[-8:, -8:]]
        centre = lum[36:60, 48:80]
        assert max(c.mean() for c in corners) < 0.25 * centre.mean()
        r, g, b = (img[20:76, 24:104, c].mean() for c in range(3))
        assert r > 1.3 * g and r > 1.3 * b  # pink/red mucosa, not grey


def test_serosa_is_another_family_drawn_from_the_same_seeds():
    """serosa shares the mucosa's layers but not its look: pale and yellowish (green near red,
    where mucosa has red far above both), brighter, and the same seed gives another image."""
    for seed in range(3):
        mucosa = procedural_background(np.random.default_rng(seed), 96, 128)
        np.testing.assert_array_equal(mucosa, procedural_background(np.random.default_rng(seed), 96, 128, "mucosa"))
        serosa = procedural_background(np.random.default_rng(seed), 96, 128, "serosa")
        np.testing.assert_array_equal(serosa, procedural_background(np.random.default_rng(seed), 96, 128, "serosa"))
        centre = (slice(20, 76), slice(24, 104))
        (mr, mg, _), (sr, sg, sb) = (img[centre].reshape(-1, 3).astype(np.float64).mean(0) for img in (mucosa, serosa))
        assert sg > 0.7 * sr and mg < 0.6 * mr and sb < sg  # yellowish against pink
        assert serosa[centre].mean() > mucosa[centre].mean()
        lum = serosa.astype(np.float64).mean(axis=2)
        assert lum[:8, :8].mean() < 0.25 * lum[36:60, 48:80].mean()  # the same endoscope border


def test_tissue_is_checked_and_named_in_the_provenance(tmp_path):
    assert BackgroundSource(32, 40).describe() == "procedural"  # the default: as datasets always said
    source = BackgroundSource(32, 40, tissue="serosa")
    assert source.describe() == "procedural serosa"
    np.testing.assert_array_equal(source.sample(np.random.default_rng(3)),
                                  procedural_background(np.random.default_rng(3), 32, 40, "serosa"))
    with pytest.raises(BackgroundError, match="'skin'.*mucosa, serosa"):
        BackgroundSource(32, 40, tissue="skin")
    with pytest.raises(BackgroundError, match="'skin'"):
        procedural_background(np.random.default_rng(0), 32, 40, "skin")
    _write_png(tmp_path / "a.png", _random_rgb(0, 32, 40))
    with pytest.raises(BackgroundError, match="one or the other"):
        BackgroundSource(32, 40, folder=tmp_path, tissue="serosa")


def test_endoscope_border_shape():
    border = endoscope_border(60, 80)
    assert border.shape == (60, 80)
    assert border[30, 40] == pytest.approx(border.max())
    assert border[0, 0] == 0.0 and border[59, 79] == 0.0
    np.testing.assert_allclose(border, border[:, ::-1], atol=1e-5)  # centred: symmetric


def test_folder_source_returns_its_images(tmp_path):
    imgs = [_random_rgb(s, 24, 32) for s in (1, 2)]
    for i, im in enumerate(imgs):
        _write_png(tmp_path / f"bg{i}.png", im)
    (tmp_path / "notes.txt").write_text("not an image")  # ignored
    src = BackgroundSource(24, 32, folder=tmp_path)
    assert len(src) == 2 and src.describe() == str(tmp_path)
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(12):
        out = src.sample(rng)
        match = [i for i, im in enumerate(imgs) if np.array_equal(out, im)]
        assert len(match) == 1
        seen.add(match[0])
    assert seen == {0, 1}


def test_folder_source_fits_other_sizes(tmp_path):
    # 48 x 80 -> 24 x 32: scale 0.5 covers the height, width 40 is cropped to its centre 32.
    im = _random_rgb(3, 48, 80)
    _write_png(tmp_path / "a.png", im)
    out = BackgroundSource(24, 32, folder=tmp_path).sample(np.random.default_rng(0))
    ref = cv2.resize(im, (40, 24), interpolation=cv2.INTER_AREA)[:, 4:36]
    np.testing.assert_array_equal(out, ref)
    np.testing.assert_array_equal(fit_to_size(im, 24, 32), ref)


def test_bad_folders_are_named(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(BackgroundError, match=str(empty)):
        BackgroundSource(24, 32, folder=empty)
    with pytest.raises(BackgroundError, match="not a directory"):
        BackgroundSource(24, 32, folder=tmp_path / "missing")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "frame.png").write_bytes(b"this is not a png")
    with pytest.raises(BackgroundError, match="frame.png"):
        BackgroundSource(24, 32, folder=broken)


def test_identity_and_flip_augmentation(tmp_path):
    im = _random_rgb(4, 24, 32)
    none = Augmentation(flip=False, rotation=0, zoom=0, brightness=0, contrast=0, saturation=0, hue=0)
    out = none(np.random.default_rng(0), im, 24, 32)
    assert np.abs(out.astype(int) - im.astype(int)).max() <= 1  # HSV round trip only
    flip = Augmentation(flip=True, rotation=0, zoom=0, brightness=0, contrast=0, saturation=0, hue=0)
    rng = np.random.default_rng(1)
    kinds = set()
    for _ in range(10):
        out = flip(rng, im, 24, 32).astype(int)
        if np.abs(out - im).max() <= 1:
            kinds.add("same")
        elif np.abs(out - im[:, ::-1]).max() <= 1:
            kinds.add("flipped")
        else:
            pytest.fail("flip-only augmentation changed more than the orientation")
    assert kinds == {"same", "flipped"}


def test_heavy_augmentation_varies_one_image_deterministically(tmp_path):
    _write_png(tmp_path / "only.png", procedural_background(np.random.default_rng(0), 48, 64))
    src = BackgroundSource(24, 32, folder=tmp_path, augmentation=Augmentation.heavy())
    a = [src.sample(np.random.default_rng(s)) for s in (0, 1)]
    again = src.sample(np.random.default_rng(0))
    assert a[0].shape == (24, 32, 3)
    np.testing.assert_array_equal(a[0], again)
    assert np.abs(a[0].astype(int) - a[1].astype(int)).mean() > 3
