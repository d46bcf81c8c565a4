"""Paired per-frame differences (strasnet.evaluation.paired): the bootstrap interval against the
normal approximation and hand cases, pairing by frame id, the verdict. The accuracy report's table
of them: tests/test_bench_accuracy.py."""

from __future__ import annotations

import math

import pytest
import torch

from strasnet.evaluation.paired import (PairedBootstrap, column_of, differences, paired_cells, paired_of_test,
                                        paired_table, verdict, verdict_counts)
from strasnet.report.per_frame import read_per_frame

BOOT = PairedBootstrap(resamples=400, seed=0)


def test_a_constant_gap_has_no_spread():
    cell = BOOT([0.25] * 50)
    assert cell == pytest.approx({"mean": 0.25, "lo": 0.25, "hi": 0.25, "frames": 50})


def test_the_interval_matches_the_normal_approximation_of_a_mean():
    # 4000 frames of N(0.1, 1): the 95 % interval of the mean is about 0.1 +- 1.96 / sqrt(4000).
    d = 0.1 + torch.randn(4000, generator=torch.Generator().manual_seed(3))
    cell = BOOT(d)
    half = 1.96 * float(d.std()) / math.sqrt(4000)
    assert cell["mean"] == pytest.approx(float(d.mean()))
    assert cell["lo"] == pytest.approx(cell["mean"] - half, abs=0.2 * half)
    assert cell["hi"] == pytest.approx(cell["mean"] + half, abs=0.2 * half)


def test_the_same_seed_gives_the_same_interval_and_leaves_torchs_rng_alone():
    d = torch.randn(100, generator=torch.Generator().manual_seed(1))
    torch.manual_seed(5)
    expected = torch.rand(3)
    torch.manual_seed(5)
    first = BOOT(d)
    assert torch.equal(torch.rand(3), expected)  # the resampling ran on a forked generator
    assert BOOT(d) == first
    assert PairedBootstrap(resamples=400, seed=1)(d) != first


def test_bad_settings_and_no_frames_are_refused():
    with pytest.raises(ValueError, match="resamples >= 2"):
        PairedBootstrap(resamples=1)
    with pytest.raises(ValueError, match="0 < level < 1"):
        PairedBootstrap(level=1.0)
    with pytest.raises(ValueError, match="no frames"):
        BOOT([])


def _rows(errors: dict[str, dict[int, float | None]], column: str = "abs_err_left_t") -> list[dict]:
    return [{"method": m, "frame": f, column: v} for m, per in errors.items() for f, v in per.items()]


def test_frames_pair_by_id_and_a_frame_either_lacks_is_left_out():
    rows = _rows({"ours": {3: 1.0, 1: 2.0, 7: 5.0, 9: None}, "bsup_ks": {1: 1.5, 3: 0.5, 9: 2.0, 11: 4.0}})
    rows.reverse()  # the order of the rows does not matter
    # frames 1 and 3 in both: 2.0 - 1.5 and 1.0 - 0.5; 7, 11 in one only, 9 without ours' value
    assert differences(rows, "ours", "bsup_ks", "abs_err_left_t") == [0.5, 0.5]


def test_pairing_finds_a_small_gap_under_a_large_spread_of_frames():
    """Frame difficulty shared by both methods (errors 0..10 mm) hides a 0.05 mm gap from a comparison
    of the two means' spreads, but not from the paired one."""
    g = torch.Generator().manual_seed(0)
    hard = 10 * torch.rand(300, generator=g)
    base = hard + 0.02 * torch.randn(300, generator=g)
    ours = base - 0.05 + 0.02 * torch.randn(300, generator=g)
    rows = _rows({"ours": dict(enumerate(ours.tolist())), "bsup_ks": dict(enumerate(base.tolist()))})
    table = paired_table(rows, "ours", ["bsup_ks", "bsup_soft_ks"], {"left": ["t_mae_mm"]}, BOOT)
    assert list(table) == ["bsup_ks"]  # a baseline without rows is left out
    cell = table["bsup_ks"]["left"]["t_mae_mm"]
    assert cell["mean"] == pytest.approx(-0.05, abs=0.005) and cell["hi"] < 0 and cell["frames"] == 300
    assert verdict(cell, higher_is_better=False) == "better"
    unpaired_half = 1.96 * math.hypot(float(ours.std()), float(base.std())) / math.sqrt(300)
    assert unpaired_half > 0.4 and cell["hi"] - cell["lo"] < 0.01  # eight times the gap, against a tight paired interval


def test_verdict_reads_the_interval_by_the_metrics_direction():
    ahead_in_iou = {"mean": 0.02, "lo": 0.01, "hi": 0.03}
    assert verdict(ahead_in_iou, higher_is_better=True) == "better"
    assert verdict(ahead_in_iou, higher_is_better=False) == "worse"  # as an error: ours is larger
    assert verdict({"mean": 0.01, "lo": -0.01, "hi": 0.03}, higher_is_better=True) == "even"


def test_columns_of_results_keys():
    assert column_of("right", "iou") == "iou_right"
    assert column_of("left", "b_mae_mm") == "abs_err_left_b"
    with pytest.raises(KeyError, match="neither"):
        column_of("left", "frames")


# ours ahead on left t, behind on left IoU, not told apart on right t
CELLS = {"bsup_ks": {"left": {"t_mae_mm": {"mean": -0.5, "lo": -0.75, "hi": -0.25},
                              "iou": {"mean": -0.02, "lo": -0.03, "hi": -0.01}},
                     "right": {"t_mae_mm": {"mean": 0.1, "lo": -0.2, "hi": 0.4}}}}


def test_paired_cells_mark_each_verdict_and_counts_sum_them():
    cells = paired_cells(CELLS["bsup_ks"], ["left", "right"], ["t_mae_mm", "iou"])
    assert cells == ["**-0.500 [-0.750, -0.250]**", "*-0.020 [-0.030, -0.010]*", "+0.100 [-0.200, +0.400]", ""]
    tagged = paired_cells(CELLS["bsup_ks"], ["left"], ["t_mae_mm"], lambda text, v: f"<{v}>{text}")
    assert tagged == ["<better>-0.500 [-0.750, -0.250]"]
    assert verdict_counts(CELLS) == {"better": 1, "worse": 1, "even": 1}


def test_paired_of_test_on_a_per_frame_file(tmp_path):
    path = tmp_path / "per_frame.csv"
    path.write_text("method,frame,day,abs_err_left_t,iou_left\n"
                    "ours,1,1,1.0,0.8\nours,2,1,2.0,\nbsup_ks,1,1,1.5,0.7\nbsup_ks,2,1,3.0,0.6\n")
    results = {"methods": {"ours": {"left": {"t_mae_mm": 1.5, "iou": 0.8}}}}
    table = paired_of_test(read_per_frame(path), results, ["bsup_ks", "bsup_soft_ks"])
    t, iou = table["bsup_ks"]["left"]["t_mae_mm"], table["bsup_ks"]["left"]["iou"]
    assert (t["mean"], t["frames"]) == (pytest.approx(-0.75), 2)  # (1 - 1.5 + 2 - 3) / 2
    assert (iou["mean"], iou["frames"]) == (pytest.approx(0.1), 1)  # frame 2 has no IoU of ours
    assert paired_of_test(read_per_frame(path), {"methods": {}}, ["bsup_ks"]) is None
