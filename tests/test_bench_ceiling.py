"""The ceiling trained longer (strasnet.bench.ceiling): the oracle of a smoke accuracy report
fitted again with more epochs on the report's own dataset, every other row the report's, the
shares against it by hand, a finished fit reused, a changed dataset refused."""

from __future__ import annotations

import json
import pytest

from strasnet.bench import ceiling
from strasnet.errors import InputError, UsageError
from strasnet.evaluation.tables import MIN_GAIN


@pytest.fixture(scope="module")
def report(smoke_bench):
    """The accuracy report of conftest's smoke seed (3)."""
    return smoke_bench / "rep" / "bench-accuracy.json"


@pytest.fixture(scope="module")
def longer(report, tmp_path_factory):
    work, out = tmp_path_factory.mktemp("ceiling"), tmp_path_factory.mktemp("reports")
    args = {"report_path": report, "epochs": 5, "work": work, "out": out}
    ceiling.bench(**args)
    return json.loads((out / "bench-ceiling.json").read_text()), work, out, args


def test_the_longer_oracle_replaces_the_reports_and_the_rest_is_kept(report, longer):
    rep, work, out, _ = longer
    source = json.loads(report.read_text())
    run = rep["per_seed"]["3"]
    short = source["per_seed"]["3"]["epochs"]["oracle_k"]  # the report's ceiling: its patience rule, 3 to 5
    assert (run["epochs"], rep["short_epochs"], len(run["curve"])) == (5, short, 5) and 3 <= short <= 5
    assert min(run["curve"], key=lambda c: c["select"])["epoch"] == int(run["best_ckpt"].split("-")[-1][:3])
    methods = rep["results"]["methods"]
    assert methods[ceiling.SHORT] == source["results"]["methods"]["oracle_k"]
    for m in ("raw_ks", "bsup_ks", "bsup_soft_ks", "ours"):
        assert methods[m] == source["results"]["methods"][m]
    assert run["raw_ks"] == source["per_seed"]["3"]["methods"]["raw_ks"]  # the same test frames
    raw, oracle, ours = (methods[m]["left"]["t_mae_mm"] for m in ("raw_ks", "oracle_k", "ours"))
    share = rep["gain_share"]["ours"]["left"]["t_mae_mm"]
    if raw - oracle > MIN_GAIN * raw:
        assert share == pytest.approx((raw - ours) / (raw - oracle))
    else:
        assert share is None
    md = (out / "bench-ceiling.md").read_text()
    assert "oracle_k, 5 epochs" in md and f"oracle_k, {short} epochs (the report's)" in md and "fit reused" not in md
    # the report's bar read against the longer ceiling: its `reachable` is the longer oracle's
    need = next(r for r in rep["bar"] if r["target"] == "left b_mae_mm: raw k_s / 1.8")
    assert need["reachable"] == (methods["oracle_k"]["left"]["b_mae_mm"] <= methods["raw_ks"]["left"]["b_mae_mm"] / 1.8)
    assert "## The bar" in md


def test_a_finished_fit_is_reused(longer):
    rep, work, out, args = longer
    best = work / "seed3" / "fit" / "checkpoints" / rep["per_seed"]["3"]["best_ckpt"].split("/")[-1]
    stamp = best.stat().st_mtime_ns
    ceiling.bench(**args)
    again = json.loads((out / "bench-ceiling.json").read_text())
    assert again["per_seed"]["3"]["reused_fit"] and best.stat().st_mtime_ns == stamp
    assert again["results"]["methods"]["oracle_k"] == rep["results"]["methods"]["oracle_k"]


def test_another_dataset_or_no_report_is_refused(report, tmp_path):
    changed = json.loads(report.read_text())
    changed["per_seed"]["3"]["dataset_frames_sha256"] = "0" * 64
    (tmp_path / "r.json").write_text(json.dumps(changed))
    with pytest.raises(InputError, match=r"frames.csv is not the dataset seed 3 of .*r.json ran on"):
        ceiling.bench(tmp_path / "r.json", epochs=1, work=tmp_path / "w")
    with pytest.raises(InputError, match="--report .*nope.json: no such file"):
        ceiling.bench(tmp_path / "nope.json")
    with pytest.raises(UsageError, match=r"seeds \[7\] are not in"):
        ceiling.bench(report, seeds=[7])
