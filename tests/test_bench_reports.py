"""The benchmarks' report renderers on small fixtures made here: values checked by hand (a mean of
two seeds, a share of the achievable gain, a target met or missed), a missing value shown as
missing, and the Markdown the same when rendered again from the JSON written (NaN as null)."""

from __future__ import annotations

import json
import math

import pytest

from strasnet.bench import ceiling, criteria_report, mask_leak_report, uncertainty_report
from strasnet.bench.accuracy_report import to_markdown, write_report
from strasnet.bench.accuracy_results import build_report

KEYS = ("t_mae_mm", "r_mae_deg", "b_mae_mm", "iou")
RAW = (8.0, 20.0, 1.0, 0.3, 4.0, 12.0, 1.0, 0.4)
BASE = (4.0, 10.0, 0.8, 0.6, 2.0, 7.0, 0.5, 0.6)
ORACLE = (1.0, 5.0, 0.2, 0.9, 1.0, 3.0, 0.2, 0.9)


def seed_results(seed: int, ours: tuple) -> dict:
    """One seed's results.json, as the protocol writes it, for raw k_s, both baselines, ours, the oracle."""
    table = {"raw_ks": RAW, "bsup_ks": BASE, "bsup_soft_ks": BASE, "ours": ours, "oracle_k": ORACLE}
    methods = {m: {"left": dict(zip(KEYS, v[:4])), "right": dict(zip(KEYS, v[4:]))} for m, v in table.items()}
    return {"seed": seed, "data_seed": 0, "experiment": "bench_cpu", "split": "test", "image_size": [64, 80],
            "n_frames": 30, "methods": methods, "physical_module": {"iou": 0.9, "analytic_vs_reference": None},
            "wall_s": {"dataset": 1.0, "inpaint": math.nan if seed else 5.0, "total": 20.0}, "torch_threads": 2,
            "epochs": {"ours": 3, "oracle_k": 3}, "best_epochs": {"ours": 2, "oracle_k": 2}, "precision": {"ours": "32-true"}, "ours_init": None}


@pytest.fixture(scope="module")
def accuracy_report():
    # ours' left t: 2.0 and 1.0 -> mean 1.50; share of raw 8 -> oracle 1: (8 - 1.5) / (8 - 1) = 93 %
    seeds = {0: seed_results(0, (2.0, 6.0, 0.5, 0.70, 1.5, 8.0, 0.3, 0.80)),
             1: seed_results(1, (1.0, 4.0, 0.3, 0.80, 1.5, 8.0, 0.3, 0.80))}
    return build_report(seeds)


def row_of(md: str, start: str) -> list[str]:
    """The cells of the first table row of ``md`` that begins with ``start``."""
    line = next(ln for ln in md.splitlines() if ln.startswith(f"| {start} |"))
    return [c.strip() for c in line.strip("|").split("|")]


def test_the_accuracy_report_by_hand(accuracy_report, tmp_path):
    md = to_markdown(accuracy_report)
    mean = md.split("## Mean over 2 seed(s)")[1]
    assert row_of(mean, "ours")[1:5] == ["1.50", "5.00", "0.40", "0.750"]  # (2 + 1) / 2, (6 + 4) / 2, ...
    assert row_of(mean.split("Share of the achievable gain")[1], "ours")[1] == "93 %"
    bar = md.split("## The bar")[1]
    assert row_of(bar, "left t_mae_mm: raw k_s / 3.6")[1:] == ["<= 2.22", "1.5", "yes", "yes"]  # 8 / 3.6; met
    assert row_of(bar, "right t_mae_mm: raw k_s / 3.6")[1:] == ["<= 1.11", "1.5", "yes", "**no**"]  # missed, reachable
    assert row_of(md.split("Wall time [s] per stage")[1], "1")[1:] == ["2", "1", "-", "20"]  # seed 1's NaN: missing
    assert "## The protocol" in md and accuracy_report["protocol"]["description"] in md
    json_path, md_path = write_report(accuracy_report, tmp_path)
    written = json.loads(json_path.read_text())
    assert written["per_seed"]["1"]["wall_s"]["inpaint"] is None  # JSON has no NaN
    assert to_markdown(written) == md_path.read_text() == md


def test_an_ablations_report_says_what_it_changes(accuracy_report):
    """An ablation's sentence, or a generalisation check's, above the protocol's description."""
    plain = to_markdown(accuracy_report).split("## The protocol")[1]
    assert "**Ablation**" not in plain
    report = {**accuracy_report, "experiment": "ablation/cold",
              "protocol": {**accuracy_report["protocol"], "ablation": "Ours from the trunk's weights."}}
    section = to_markdown(report).split("## The protocol")[1]
    assert section.index("**Ablation** (experiment `ablation/cold`): Ours from the trunk's weights.") \
        < section.index(accuracy_report["protocol"]["description"].split()[0])
    assert "**Generalisation check**" not in plain
    report = {**accuracy_report, "experiment": "generalisation/serosa",
              "protocol": {**accuracy_report["protocol"], "tissue": "serosa", "generalisation": "Serosa backgrounds."}}
    section = to_markdown(report).split("## The protocol")[1]
    assert "**Generalisation check** (experiment `generalisation/serosa`): Serosa backgrounds." in section
    assert "on procedural serosa backgrounds" in to_markdown(report) and "procedural mucosa" in to_markdown(accuracy_report)
    assert "**Ablation**" not in section


def test_the_ceiling_report_reads_the_shares_against_the_longer_oracle(accuracy_report):
    """The longer oracle's left t of 0.5: ours' share (8 - 1.5) / (8 - 0.5) = 87 %, below the bar's 90 %."""
    longer = {m: dict(v) for m, v in accuracy_report["results"]["methods"]["oracle_k"].items()}
    longer["left"]["t_mae_mm"] = 0.5
    runs = {s: {"oracle": longer, "raw_ks": accuracy_report["per_seed"][str(s)]["methods"]["raw_ks"], "epochs": 10,
                "best_ckpt": "fit/checkpoints/best-009.ckpt", "reused_fit": False, "wall_s": {"fit": 9.0, "total": 12.0},
                "curve": [{"epoch": 0, "select": 0.5, "gt_iou": [0.8, None]}]} for s in (0, 1)}
    rep = {**ceiling.build(accuracy_report, runs, 10, "reports/bench-accuracy.json"), "command": "strasnet bench ceiling"}
    md = ceiling.to_markdown(rep)
    assert row_of(md.split("Against the 10-epoch ceiling")[1], "ours")[1] == "87 %"
    assert row_of(md.split("## The bar")[1], "left t_mae_mm: share of the achievable gain")[1:] == [
        ">= 90 %", "87 %", "yes", "**no**"]
    assert "oracle_k, 10 epochs" in md and "of epoch 9 (the last)" in md
    assert row_of(md.split("Validation per epoch of the longer fit")[1], "0")[3] == "0.800 / -"  # no IoU: missing


def test_the_uncertainty_report_by_hand():
    """Frames ranked by a score: 4 frames, errors 0.1 .. 0.4; the score ranks them in order, so the
    3 (= 0.75 * 4) trusted frames are the oracle's: error 0.2; a constant score has no rho."""
    per_frame = {"error_single": [[0.1, 0.1], [0.2, 0.2], [0.3, 0.3], [0.4, 0.4]],
                 "fit_score": [1.0, 2.0, 3.0, 4.0], "fit_score_ks": [5.0] * 4}
    raw = {"per_frame": per_frame, "instrument_joints": [[0], [1]], "instruments": ["left", "right"]}
    scores = uncertainty_report.score_rows(raw, 0.75)
    assert scores["fit_score"]["spearman"] == pytest.approx(1.0) and scores["fit_score_ks"]["spearman"] is None
    assert scores["fit_score"]["error_trusted"] == pytest.approx(0.2) == scores["fit_score"]["error_oracle"]
    report = {"keep": 0.75, "data": "d", "split": "test", "frames": 4, "image_size": [24, 30], "models": ["a.pt"],
              "methods": ["ours"], "scores": scores, "fit_score_model": "a.pt", "fit_score_loss": "none",
              "fit_score_gamma_weights": None, "tta_variants": None}
    md = uncertainty_report.markdown(report)
    assert row_of(md, "`fit_score`")[2:] == ["1.000", "0.2500", "0.2000", "0.2000"]
    assert row_of(md, "`fit_score_ks`")[2] == "n/a"  # no ranking: shown as missing


def test_the_mask_leak_report_by_hand():
    """One frame leaking 1 of its 4 instrument pixels (25 %), one none, one without instrument pixels
    (left out); the hole covers half the image in each."""
    raw = {"frames": [0, 1, 2], "instruments": ["left"], "ms_per_frame": {"grid": 2.0},
           "per_frame": {"grid": {"leaked": [[1, 1], [0, 0], [0, 0]], "total": [[4, 4], [2, 2], [0, 0]],
                                  "area": [0.5, 0.5, 0.5]}}}
    summary = mask_leak_report.summarise(raw)
    assert summary["grid"]["frames"] == 2 and summary["grid"]["mean"] == pytest.approx(0.125)
    assert summary["grid"]["pooled"] == pytest.approx(1 / 6)
    report = {**raw, "summary": summary, "truth_source": ["masks"] * 3, "image_size": [4, 4], "data": "d",
              "split": "test", "renderer": "analytic", "seed": 0, "torch_threads": 1,
              "expansions": {"grid": {"expansion": "grid", "grid": [6, 8]}}}
    md = mask_leak_report.markdown(report)
    # mean, median (torch's: the lower middle), p95, max, pooled, frames leaking
    assert row_of(md, "`grid`")[1:8] == ["grid 6 x 8", "12.5", "0.0", "23.8", "25.0", "16.7", "50.0"]
    assert "- `grid`: 0: 25.0, 1: 0.0" in md


def test_the_criteria_report_by_hand():
    """A criterion that orders three epochs as the IoU does (rho +1), one that reverses them (rho
    -1); a missing rho is shown as missing."""
    gt = {"iou_mean": [0.3, 0.2, 0.1]}  # 1 - IoU: the last epoch is best
    run = {"run": "runs/a", "dir": "runs/a", "method": "ours", "epochs": [0, 1, 2], "gt": gt,
           "criteria": {"good": [3.0, 2.0, 1.0], "bad": [1.0, 2.0, 3.0]},
           "rho": {"good": {"iou_mean": 1.0}, "bad": {"iou_mean": -1.0}},
           "choice": {"good": {"epoch": 2, "gt": {"iou_mean": 0.1}}, "bad": {"epoch": 0, "gt": {"iou_mean": 0.3}}},
           "best": {"iou_mean": {"epoch": 2, "value": 0.1}}}
    from strasnet.bench.criteria import pool

    pooled = pool([run])
    assert pooled["bad"]["regret"]["iou_mean"] == pytest.approx(0.2) and pooled["good"]["best_hits"]["iou_mean"] == 1
    pooled["bad"]["rho"]["iou_mean"] = None
    md = criteria_report.markdown({"runs": [run], "pooled": {"all": pooled}})
    assert row_of(md, "`good`")[1:5] == ["1", "+1.00", "0.000", "-"]  # no nMAE: its regret missing
    assert row_of(md, "`bad`")[2] == "-"
    assert row_of(md, "best by IoU (GT)")[1] == "e2 IoU 0.900"
