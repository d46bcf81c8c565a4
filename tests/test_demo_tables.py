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


def test_the_demo_says_each_regressors_training_and_whether_the_ceiling_converged(capsys):
    """compute_table of two hand-made runs: ours' row adds its warm start to its bottleneck fit;
    the ceiling says whether its patience rule stopped it."""
    from strasnet.evaluation.tables import LABELS
    from strasnet.pipeline.budget import compute_rows, compute_table

    settings = {"budget": 4, "ours_init": "bsup_soft_ks", "ours_warm": 1, "ceiling": {"max_epochs": 8, "patience": 2}}
    fits = {"bsup_ks": {"epochs": 4, "train_batches": 40}, "bsup_soft_ks": {"epochs": 4, "train_batches": 40},
            "ours_warm": {"epochs": 1, "train_batches": 10}, "ours": {"epochs": 3, "train_batches": 30},
            "oracle_k": {"epochs": 6, "train_batches": 60, "stopped_early": True}}
    wall = {"bsup_ks": 10.0, "bsup_soft_ks": 11.0, "ours_warm": 2.5, "ours": 30.0, "oracle_k": 15.0}
    compute = compute_table(fits, wall, settings)
    assert compute["ours"] == {"epochs": 4, "steps": 40, "wall_s": 32.5, "warm_epochs": 1, "bottleneck_epochs": 3}
    assert compute["oracle_k"]["converged"] and compute["oracle_k"]["max_epochs"] == 8
    print_table({"methods": {m: {"left": dict(ROW)} for m in ("raw_ks", "ours")}, "compute": compute}, "demo")
    lines = [" ".join(line.replace("│", " ").split()) for line in capsys.readouterr().out.splitlines()]
    assert "ours 4 40 32 1 epochs of its warm start + 3 of the bottleneck" in lines
    assert "oracle_k 6 60 15 stopped by its patience rule: converged" in lines
    fits["oracle_k"] = {"epochs": 8, "train_batches": 80, "stopped_early": False}
    assert not compute_table(fits, wall, settings)["oracle_k"]["converged"]
    # protocol.converge: every row says whether its patience rule stopped it
    fits["bsup_ks"] = {"epochs": 7, "train_batches": 70, "stopped_early": True}
    fits["ours"] = {"epochs": 9, "train_batches": 90, "stopped_early": False}
    compute = compute_table(fits, wall, {**settings, "converge": {"max_epochs": 10, "patience": 2}})
    assert compute["bsup_ks"]["converged"] and not compute["ours"]["converged"] and compute["ours"]["epochs"] == 10
    rows = {row[0]: row[1:] for row in compute_rows(compute, LABELS)}
    assert rows["BSupK_s"] == [7, 70, "10", "stopped by its patience rule: converged"]
    assert rows["ours"] == [10, 100, "32", "1 epochs of its warm start + 9 of the bottleneck; reached its cap of "
                                          "10 epochs still improving: not converged"]
    assert rows["BSupSoftK_s"][-1] == "ended before its cap of 10 epochs, not by its patience rule"
