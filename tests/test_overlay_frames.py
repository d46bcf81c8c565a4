"""The overlay's pixels: `predict --overlay`'s frames (OverlayOutput.draw: boxes around the
silhouettes, geometry cached per joint vector, the legend drawn in place) are exactly those of the
plain whole-frame drawing (tests/helpers/overlay_reference.py), and pinned by their SHA-256."""

from __future__ import annotations

import hashlib

import cv2
import numpy as np
import pytest
from omegaconf import OmegaConf

from helpers.overlay_reference import draw_instruments as reference_instruments
from helpers.overlay_reference import overlay_frame
from strasnet.inference.overlay_output import OverlayOutput
from strasnet.render.overlay import MEASURED_COLOR, PREDICTED_COLOR, draw_instruments
from strasnet.robot.config import default_robot

ROBOT = default_robot()
ALPHA = 0.35

# SHA-256 of the 4 frames of _pinned_frames, concatenated, per (size, distortion, with k_s): computed
# with the whole-frame drawing (draw_instruments + draw_legend composed as OverlayOutput.draw
# composes them, i.e. helpers.overlay_reference.overlay_frame) under OpenCV 5.1.0 and numpy 2.4,
# before the drawing was restricted to boxes and cached. OpenCV's anti-aliased lines and text may
# change from one OpenCV release to another; the comparison with the reference below does not
# depend on the release.
PINNED_OPENCV = "5.1"
PINNED = {
    ((570, 760), False, False): "f1c041b23e63666d947b5ae296f10e264e0f630e59da5a945f5840275eaae730",
    ((570, 760), False, True): "03b707c93b3886b50a3fb4c24d0b96e16c9aa73563259ae8618b8a34f331b888",
    ((570, 760), True, False): "1ce8cb913a08039880b92e3051d7ebe06b0fc9c8d5959b93fc0c4c71f236439d",
    ((570, 760), True, True): "27ea05ddb4837640ccdb81d596c1a5c91fe956acdea9fdddcca5afa4e5cc8f3a",
    ((64, 80), False, False): "bdcdab924b09dc1d9220a1b4a26fe26bfb05b9c35ece90311ddbaa967087b54f",
    ((64, 80), False, True): "aea43fa90bc785e5aa78f3315b2ac7d046b0a08a8a97c91505cd66230d47bfde",
    ((64, 80), True, False): "b881448ad30f8fda2e64fb7380973d969f507801eed0a8a6eec5a683dfc3fe22",
    ((64, 80), True, True): "311ac0a8d8183624a0960af0dd1590d2bc1ab1b6b037e3e0bca9364756f7d85c",
}


def _frame(h: int, w: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def _joints(seed: int, n: int = 4, margin: float = 0.0) -> np.ndarray:
    """n joint vectors uniform over the ranges widened by ``margin`` of each span (out of view too)."""
    rng = np.random.default_rng(seed)
    j = ROBOT.joints
    return j.lower - margin * j.span + rng.random((n, ROBOT.n_joints)) * j.span * (1 + 2 * margin)


def _drawer(tmp_path, distortion: bool) -> OverlayOutput:
    cfg = OmegaConf.create({"draw": "raw", "predicted_color": list(PREDICTED_COLOR), "ks_color": list(MEASURED_COLOR),
                            "alpha": ALPHA, "distortion": distortion})
    return OverlayOutput(tmp_path / f"ov_{distortion}", ROBOT, cfg, fps=25.0)


def _pinned_frames(draw, size, with_ks: bool) -> tuple[str, int]:
    ks_all, k_all = _joints(11), _joints(12)
    sha, changed = hashlib.sha256(), 0
    for i in range(4):
        rgb = _frame(*size, seed=i)
        out = draw(rgb, k_all[i], ks_all[i] if with_ks else None)
        changed += int((out != rgb).any(-1).sum())
        sha.update(out.tobytes())
    return sha.hexdigest(), changed


@pytest.mark.skipif(".".join(cv2.__version__.split(".")[:2]) != PINNED_OPENCV,
                    reason=f"the hashes were taken with OpenCV {PINNED_OPENCV}.x")
@pytest.mark.parametrize("key", sorted(PINNED))
def test_overlay_frames_are_the_pinned_ones(tmp_path, key):
    size, distortion, with_ks = key
    drawer = _drawer(tmp_path, distortion)
    digest, changed = _pinned_frames(drawer.draw, size, with_ks)
    assert changed > 100 * (1 + with_ks)  # instruments (and k_s's) were drawn, not only the legend
    assert digest == PINNED[key]
    camera = ROBOT.camera.resized(*size)
    plain, _ = _pinned_frames(lambda rgb, k, ks: overlay_frame(rgb, k, ks, ROBOT, camera, ALPHA, distortion), size,
                              with_ks)
    assert plain == PINNED[key]  # the reference itself still draws what it drew


@pytest.mark.parametrize("size", [(570, 760), (64, 80), (97, 131), (240, 200)])
@pytest.mark.parametrize("distortion", [False, True])
def test_overlay_frames_match_the_whole_frame_drawing(tmp_path, size, distortion):
    """Random joints, some out of view (ranges widened by half a span), k_s on some frames only,
    and joints that repeat (the cached geometry) on frames that differ."""
    drawer = _drawer(tmp_path, distortion)
    camera = ROBOT.camera.resized(*size)
    k_all, ks_all = _joints(21, 10, margin=0.5), _joints(22, 10, margin=0.5)
    plan = [(0, 0), (1, None), (1, 1), (2, 1), (3, None), (3, 3), (4, 4), (5, 5), (6, 5), (7, None), (8, 8), (9, 9),
            (9, 9), (0, 0)]  # (k, k_s) per frame
    seen_drawn = 0
    for f, (i, j) in enumerate(plan):
        rgb = _frame(*size, seed=100 + f)
        ks = None if j is None else ks_all[j]
        got = drawer.draw(rgb, k_all[i], ks)
        want = overlay_frame(rgb, k_all[i], ks, ROBOT, camera, ALPHA, distortion)
        np.testing.assert_array_equal(got, want, err_msg=f"frame {f}")
        bare = reference_instruments(rgb, k_all[i], ROBOT, camera, alpha=ALPHA, distortion=distortion)
        seen_drawn += int((bare != rgb).any())
    assert seen_drawn >= 5  # most of the joints show an instrument
    assert drawer.drawn == len(plan)


@pytest.mark.parametrize("options", [dict(silhouette=False), dict(outline=False, tip=False), dict(centreline=False),
                                     dict(alpha=1.0, thickness=3), dict(alpha=0.0)])
def test_draw_instruments_options_match_the_whole_frame_drawing(options):
    size = (192, 256)
    camera = ROBOT.camera.resized(*size)
    for n, k in enumerate(_joints(31, 6, margin=0.3)):
        rgb = _frame(*size, seed=200 + n)
        for distortion in (False, True):
            np.testing.assert_array_equal(draw_instruments(rgb, k, ROBOT, camera, distortion=distortion, **options),
                                          reference_instruments(rgb, k, ROBOT, camera, distortion=distortion, **options))
