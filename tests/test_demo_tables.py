"""What `make demo` prints after its runs (strasnet.pipeline.demo.print_table): the results, the
shares of the achievable gain, and ours against each baseline frame by frame with the verdict of
each gap's bootstrap interval."""

from __future__ import annotations

from strasnet.pipeline.demo import print_table

ROW = {"t_mae_mm": 2.0, "iou": 0.7}


def test_the_paired_table_says_which_gaps_the_frames_tell_apart(capsys):
    results = {
        "methods": {m: {"left": dict(ROW)} for m in ("raw_ks", "bsup_ks", "ours")},
        "paired": {"bsup_ks": {"left": {"t_mae_mm": {"mean": -0.5, "lo": -0.75, "hi": -0.25, "frames": 300},
                                        "iou": {"mean": 0.01, "lo": -0.01, "hi": 0.03, "frames": 300}}}},
    }
    print_table(results, "demo")
    out = capsys.readouterr().out
    assert "against BSupK_s" in out
    assert "-0.500 [-0.750, -0.250]" in out and "+0.010 [-0.010, +0.030]" in out
    said = " ".join(out.split())
    assert ("the mean over the 300 test frames and, in brackets, its 95 % bootstrap interval; ours ahead beyond the "
            "interval in 1 of 2 comparisons, behind in 0, not told apart by these frames in 1.") in said
    assert "share of the achievable gain" not in out  # no oracle row, no shares


def test_without_a_comparison_only_the_results_are_printed(capsys):
    print_table({"methods": {m: {"left": dict(ROW)} for m in ("raw_ks", "ours")}}, "demo")
    out = capsys.readouterr().out
    assert "raw k_s" in out and "frame by frame" not in out


def test_a_value_read_back_as_null_prints_as_a_dash(capsys):
    # the demo prints the results as results.json gives them back: a NaN there is null
    methods = {"raw_ks": {"left": {"t_mae_mm": 8.0, "iou": 0.3}}, "ours": {"left": {"t_mae_mm": 2.0, "iou": None}},
               "oracle_k": {"left": {"t_mae_mm": 1.0, "iou": 0.8}}}
    print_table({"methods": methods}, "demo")
    lines = [" ".join(line.replace("│", " ").split()) for line in capsys.readouterr().out.splitlines()]
    assert "ours 2.00 -" in lines  # the results
    assert "ours 86 % -" in lines  # its share of the gain: (8 - 2) / (8 - 1), none for the missing IoU
