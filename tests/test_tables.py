"""Markdown tables (strasnet.evaluation.tables): columns from the results' own keys, and the
rendered table of today's STRAS results against one written by hand."""

from __future__ import annotations

import pytest

from strasnet.evaluation.tables import (
    gain_share,
    gain_shares,
    mae_key,
    md_head,
    md_row,
    md_table,
    metric_columns,
    results_markdown,
    results_table,
    unreachable,
)


def entry(t, r, b, iou):
    return {"t_mae_mm": t, "r_mae_deg": r, "b_mae_mm": b, "iou": iou}


STRAS = {
    "methods": {
        "raw_ks": {"left": entry(6.4812, 16.1299, 0.8501, 0.44149), "right": entry(3.38, 13.92, 0.79, 0.5954)},
        "bsup_ks": {"left": entry(2.6549, 9.35, 0.38, 0.695), "right": entry(4.55, 12.75, 0.68, 0.7012)},
        "ours": {"left": entry(2.7431, 9.1119, 0.369, 0.7046), "right": entry(4.306, 12.073, 0.616, 0.7274)},
    },
    "image_size": [64, 80],
    "n_frames": 300,
    "dataset": "data/bench",
}

EXPECTED = """\
| method | left t [mm] | left r [deg] | left b [mm] | left IoU | right t [mm] | right r [deg] | right b [mm] | right IoU |
| --- | --- | --- | --- | --- | --- | --- | --- | --- |
| raw k_s | 6.48 | 16.13 | 0.85 | 0.441 | 3.38 | 13.92 | 0.79 | 0.595 |
| BSupK_s | 2.65 | 9.35 | 0.38 | 0.695 | 4.55 | 12.75 | 0.68 | 0.701 |
| ours | 2.74 | 9.11 | 0.37 | 0.705 | 4.31 | 12.07 | 0.62 | 0.727 |"""


def test_stras_table_is_the_hand_written_one():
    assert "\n".join(results_table(STRAS)) == EXPECTED


def test_stras_columns_follow_the_keys():
    cols = metric_columns(STRAS["methods"])
    assert cols == [("t_mae_mm", "t [mm]", 2), ("r_mae_deg", "r [deg]", 2), ("b_mae_mm", "b [mm]", 2), ("iou", "IoU", 3)]


def test_masks_only_results_are_table_iii():
    res = {"methods": {"raw_ks": {"a": {"iou": 0.25}, "b": {"iou": 0.5}}, "ours": {"a": {"iou": 0.75}, "b": {}}},
           "image_size": [32, 40], "split": "test"}
    assert metric_columns(res["methods"]) == [("iou", "IoU", 3)]
    md = results_markdown(res, "Phantom")
    assert md.startswith("# Phantom (Table III layout)\n")
    assert md.endswith("| method | a IoU | b IoU |\n| --- | --- | --- |\n| raw k_s | 0.250 | 0.500 |\n| ours | 0.750 |  |\n")


def test_columns_of_another_robot_in_the_order_first_seen():
    methods = {"m": {"arm": {"iou": 0.5, "z_mae_cm": 1.0, "count": 3}}, "n": {"arm": {"q_mae_rad": 0.1}}}
    assert metric_columns(methods) == [("iou", "IoU", 3), ("z_mae_cm", "z [cm]", 2), ("q_mae_rad", "q [rad]", 2)]
    assert mae_key(methods["m"]["arm"], "z") == "z_mae_cm" and mae_key(methods["m"]["arm"], "q") is None


def test_row_helpers():
    assert md_row([1, "a", 0.5]) == "| 1 | a | 0.5 |"
    assert md_head(["x", "y"]) == ["| x | y |", "| --- | --- |"]
    assert md_table(["x"], [[1], [2]]) == ["| x |", "| --- |", "| 1 |", "| 2 |"]


def test_gain_share_by_hand():
    assert gain_share(raw=8.0, method=2.0, oracle=1.0, higher_is_better=False) == 6.0 / 7.0
    assert gain_share(raw=0.3, method=0.75, oracle=0.8, higher_is_better=True) == (0.75 - 0.3) / (0.8 - 0.3)
    assert gain_share(raw=4.0, method=1.0, oracle=4.5, higher_is_better=False) is None  # oracle worse than raw
    assert gain_share(raw=4.0, method=1.0, oracle=4.0, higher_is_better=False) is None  # nothing to gain
    # less than MIN_GAIN (5 %) of raw's error, or of 1 - raw's IoU, to gain: no share either
    assert gain_share(raw=4.0, method=1.0, oracle=3.81, higher_is_better=False) is None
    assert gain_share(raw=4.0, method=3.9, oracle=3.79, higher_is_better=False) == pytest.approx(0.1 / 0.21)
    assert gain_share(raw=0.6, method=0.7, oracle=0.619, higher_is_better=True) is None
    assert gain_share(raw=0.6, method=0.61, oracle=0.621, higher_is_better=True) == pytest.approx(0.01 / 0.021)
    assert gain_share(raw=4.0, method=5.0, oracle=2.0, higher_is_better=False) == -0.5  # worse than raw: negative


def test_a_value_read_back_as_null_has_no_share():
    # results.json writes a NaN as null: neither reads back as a number, so neither makes a share
    assert gain_share(raw=8.0, method=None, oracle=1.0, higher_is_better=False) is None
    assert gain_share(raw=None, method=2.0, oracle=1.0, higher_is_better=False) is None
    assert gain_share(raw=8.0, method=float("nan"), oracle=1.0, higher_is_better=False) is None
    res = {"methods": {"raw_ks": {"left": {"t_mae_mm": 8.0, "iou": 0.3}},
                       "ours": {"left": {"t_mae_mm": 2.0, "iou": None}},
                       "oracle_k": {"left": {"t_mae_mm": 1.0, "iou": 0.8}}},
           "image_size": [32, 40]}
    assert gain_shares(res) == {"ours": {"left": {"t_mae_mm": 6.0 / 7.0, "iou": None}}}
    assert "| ours | 86 % | - |" in results_markdown(res)
    assert "| ours | 2.00 |  |" in results_markdown(res)  # the missing IoU: an empty cell


def test_gain_shares_table_of_stras_with_an_oracle():
    res = {**STRAS, "methods": {**STRAS["methods"], "oracle_k": {"left": entry(1.47, 7.07, 0.20, 0.817),
                                                              "right": entry(3.57, 10.56, 0.53, 0.750)}}}
    shares = gain_shares(res)
    assert set(shares) == {"bsup_ks", "ours"}  # neither raw k_s nor the oracle itself
    assert shares["ours"]["left"]["t_mae_mm"] == (6.4812 - 2.7431) / (6.4812 - 1.47)
    assert shares["ours"]["left"]["iou"] == (0.7046 - 0.44149) / (0.817 - 0.44149)
    assert shares["ours"]["right"]["t_mae_mm"] is None  # the oracle's 3.57 does not beat raw 3.38
    assert unreachable(res) == ["right t_mae_mm"]
    md = results_markdown(res)
    assert "| ours | 75 % | 77 % | 74 % | 70 % | - | 55 % | 67 % | 85 % |" in md  # the hand-computed shares
    assert "The oracle does not beat raw k_s by 5 % of raw's error (of 1 - IoU) on: right t_mae_mm" in md
    assert gain_shares(STRAS) == {}  # no oracle row, no shares
