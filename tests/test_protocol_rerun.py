"""``run_protocol(..., rerun=...)``: only the named stages are fitted again in a finished seed
folder (moved since, as benchmark folders are); the rest are reused, file for file."""

import shutil

import pytest
import torch

from strasnet.errors import UsageError
from strasnet.pipeline.protocol import FITS, run_protocol


def _ckpt(seed_dir, key):
    return next((seed_dir / "runs" / key / "checkpoints").glob("best-*.ckpt"))


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    first = tmp_path_factory.mktemp("protocol") / "first" / "seed0"
    results = run_protocol(first, "smoke", seed=0)
    moved = first.parent.parent / "moved" / "seed0"
    shutil.move(str(first), moved)  # fit.json's paths now point to a folder that is gone
    return moved, results


def test_a_whole_run_records_the_renderers_agreement(finished):
    _, results = finished
    floor = results["physical_module"]["analytic_vs_reference"]
    assert floor["frames"] == 512  # the physical test's own pairs (stage default test_size)
    assert 0.98 <= floor["iou"] <= 1.0  # the soft and the VTK renderer draw the same capsules
    assert "rerun" not in results


def test_a_run_compares_ours_with_each_baseline_frame_by_frame(finished):
    """results.json's ``paired``: ours less each baseline on the test frames, the mean as the
    per-frame file gives it by hand; results.md shows it."""
    import csv

    seed_dir, results = finished
    rows = list(csv.DictReader(open(seed_dir / "per_frame.csv")))
    err = {(r["method"], r["frame"]): float(r["abs_err_left_t"]) for r in rows}
    frames = sorted(f for m, f in err if m == "ours")
    for base in ("bsup_ks", "bsup_soft_ks"):
        cell = results["paired"][base]["left"]["t_mae_mm"]
        by_hand = sum(err[("ours", f)] - err[(base, f)] for f in frames) / len(frames)
        assert cell["mean"] == pytest.approx(by_hand, abs=1e-5) and cell["lo"] <= cell["mean"] <= cell["hi"]
        assert cell["frames"] == len(frames) and set(results["paired"][base]) == {"left", "right"}
    assert "bootstrap interval" in (seed_dir / "results.md").read_text()


def test_rerun_fits_only_the_named_stage(finished):
    seed_dir, first = finished
    kept = {k: _ckpt(seed_dir, k).stat().st_mtime_ns for k in FITS if k != "physical"}
    before = _ckpt(seed_dir, "physical").stat().st_mtime_ns
    again = run_protocol(seed_dir, "smoke", seed=0, rerun=["physical"])
    assert {k: _ckpt(seed_dir, k).stat().st_mtime_ns for k in kept} == kept  # not one file rewritten
    assert _ckpt(seed_dir, "physical").stat().st_mtime_ns > before
    assert [r["stages"] for r in again["rerun"]] == [["physical"]]
    for key in kept:
        assert again["wall_s"][key] == first["wall_s"][key]
    stages = {k: v for k, v in again["wall_s"].items() if k != "total"}
    assert again["wall_s"]["total"] == pytest.approx(sum(stages.values()), abs=0.2)
    # the evaluation ran again, on the reused methods' checkpoints at their new place
    assert again["methods"].keys() == first["methods"].keys()
    assert again["methods"]["ours"] == first["methods"]["ours"]
    assert (seed_dir / "results.json").is_file()


def test_rerun_of_the_inpainter_refits_ours_too(finished):
    seed_dir, _ = finished
    bsup = _ckpt(seed_dir, "bsup_ks").stat().st_mtime_ns
    again = run_protocol(seed_dir, "smoke", seed=0, rerun=["inpaint"])
    assert again["rerun"][-1]["stages"] == ["inpaint", "ours"]  # ours trains on beta
    assert len(again["rerun"]) == 2  # the history of re-runs is kept
    assert _ckpt(seed_dir, "bsup_ks").stat().st_mtime_ns == bsup


def test_rerun_refuses_unknown_stages_and_unfinished_folders(tmp_path, finished):
    seed_dir, _ = finished
    with pytest.raises(UsageError, match="expected stages among physical"):
        run_protocol(seed_dir, "smoke", seed=0, rerun=["nope"])
    with pytest.raises(UsageError, match="results.json is missing"):
        run_protocol(tmp_path / "seed0", "smoke", seed=0, rerun=["physical"])
    with pytest.raises(UsageError, match="seed=0, not experiment=smoke seed=1"):
        run_protocol(seed_dir, "smoke", seed=1, rerun=["physical"])


def test_ours_starts_from_its_warm_start_and_is_refitted_with_it(finished):
    """protocol.ours_init / ours_warm (smoke: 1 epoch of BSupSoftK_s' loss): ours' fit starts from
    the warm-start fit's chosen psi, so a re-run of the warm start refits ours too, from the new
    checkpoint; a re-run of the full-budget baseline leaves ours alone."""
    seed_dir, first = finished
    assert first["ours_init"] == "bsup_soft_ks" and first["epochs"]["ours_warm"] == 1
    again = run_protocol(seed_dir, "smoke", seed=0, rerun=["ours_warm"])
    assert again["rerun"][-1]["stages"] == ["ours_warm", "ours"]
    hp = torch.load(_ckpt(seed_dir, "ours"), map_location="cpu", weights_only=True)["hyper_parameters"]
    assert hp["psi_init"] == str(_ckpt(seed_dir, "ours_warm"))
    ours = _ckpt(seed_dir, "ours").stat().st_mtime_ns
    again = run_protocol(seed_dir, "smoke", seed=0, rerun=["bsup_soft_ks"])
    assert again["rerun"][-1]["stages"] == ["bsup_soft_ks"] and _ckpt(seed_dir, "ours").stat().st_mtime_ns == ours


def test_the_ceiling_trains_to_its_convergence(finished):
    """protocol.ceiling (smoke: patience 1, 3 to 5 epochs): oracle_k stops when an epoch brings no
    new best of its val loss against k, never before the budget; results.json says whether the
    patience rule stopped it, and the recorded curve agrees with that by hand."""
    import csv

    seed_dir, first = finished
    rows = [r for r in csv.DictReader(open(seed_dir / "runs" / "oracle_k" / "csv" / "metrics.csv")) if r.get("val/select")]
    val = [float(r["val/select"]) for r in rows]
    row = first["compute"]["oracle_k"]
    # patience 1: the fit stops after the first epoch that is no new best, but not before the
    # budget of 3 epochs; without one it runs to its cap of 5, not converged
    stalls = [e for e in range(1, len(val)) if val[e] >= min(val[:e])]
    expected = max(3, stalls[0] + 1) if stalls else 5
    assert len(val) == row["epochs"] == first["epochs"]["oracle_k"] == expected
    assert row["converged"] == bool(stalls) and row["max_epochs"] == 5


def test_the_budget_is_checked_before_any_fit(tmp_path, monkeypatch):
    """An experiment that gives one regressor epochs of its own, or a ceiling shorter than the
    budget, is refused with the option named, and nothing is written."""
    import strasnet.pipeline.protocol as protocol

    settings = protocol.protocol_settings
    for change, match in [({"oracle": ["trainer.max_epochs=4"]}, "protocol.oracle: 'trainer.max_epochs=4'"),
                          ({"ours": ["+trainer.max_steps=9"]}, "protocol.ours: '[+]trainer.max_steps=9'"),
                          ({"ceiling": {"max_epochs": 2, "patience": 1}}, "protocol.ceiling.max_epochs"),
                          ({"ours_warm": 3}, "protocol.ours_warm"),
                          ({"budget": 0}, "protocol.budget")]:
        monkeypatch.setattr(protocol, "protocol_settings", lambda e, c=change: {**settings(e), **c})
        with pytest.raises(UsageError, match=match):
            run_protocol(tmp_path / "seed0", "smoke", seed=0)
        assert not (tmp_path / "seed0" / "runs").exists() and not (tmp_path / "seed0" / "data").exists()
