"""The accuracy benchmark (strasnet.bench.accuracy) and the protocol runner behind it and the demo:
the mean over seeds and the bar check against hand-computed cases, the report from seed folders,
the protocol blocks of the experiment configs, and one whole seed of the protocol on the smoke
experiment."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import hydra
import pytest
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from strasnet.bench import accuracy
from strasnet.bench.accuracy_report import to_markdown
from strasnet.bench.accuracy_results import check_bar, mean_results, report_name, tip_sensitivity
from strasnet.bench.paper import table_ii
from strasnet.errors import InputError, UserError
from strasnet.paths import CONF_DIR
from strasnet.pipeline.budget import ceiling_overrides, early_stopping, epoch_overrides
from strasnet.pipeline.protocol import protocol_settings
from strasnet.tasks.callbacks import PatienceStopping

KEYS = ("t_mae_mm", "r_mae_deg", "b_mae_mm", "iou")
REPORTS = Path(__file__).resolve().parents[1] / "reports"
ABLATIONS = sorted(f"ablation/{p.stem}" for p in (CONF_DIR / "experiment" / "ablation").glob("*.yaml"))


def report_only(work: Path, out: Path, **options) -> dict:
    """The report of the seed folders under ``work``, written to ``out`` and read back."""
    json_path, _ = accuracy.bench(work=work, out=out, report_only=True, **options)
    return json.loads(json_path.read_text())


def fake_results(seed: int, table: dict[str, tuple], experiment: str = "bench_cpu") -> dict:
    """A results.json of one seed: ``table[method] = (left t, r, b, IoU, right t, r, b, IoU)``."""
    methods = {m: {"left": dict(zip(KEYS, v[:4])), "right": dict(zip(KEYS, v[4:]))} for m, v in table.items()}
    return {"seed": seed, "data_seed": 0, "experiment": experiment, "split": "test", "image_size": [64, 80],
            "n_frames": 30, "methods": methods, "physical_module": {"iou": 0.8 + seed / 100},
            "wall_s": {"dataset": 1.0, "ours": 10.0 + seed, "total": 20.0 + seed}, "torch_threads": 1,
            "epochs": {"ours": 3}, "best_epochs": {"ours": 2}, "precision": {"ours": "32-true"}, "ours_init": None}


RAW = (8.0, 20.0, 1.0, 0.3, 4.0, 12.0, 1.0, 0.4)
BASE = (4.0, 10.0, 0.8, 0.6, 2.0, 7.0, 0.5, 0.6)


def test_mean_results_is_the_mean_of_every_metric():
    a = fake_results(0, {"raw_ks": RAW, "ours": (2.0, 6.0, 0.5, 0.70, 1.0, 4.0, 0.3, 0.80)})
    b = fake_results(1, {"raw_ks": RAW, "ours": (1.0, 4.0, 0.3, 0.80, 2.0, 2.0, 0.5, 0.90)})
    mean = mean_results({0: a, 1: b})
    assert mean["seeds"] == [0, 1]
    assert mean["methods"]["ours"]["left"] == pytest.approx({"t_mae_mm": 1.5, "r_mae_deg": 5.0, "b_mae_mm": 0.4, "iou": 0.75})
    assert mean["methods"]["ours"]["right"] == pytest.approx({"t_mae_mm": 1.5, "r_mae_deg": 3.0, "b_mae_mm": 0.4, "iou": 0.85})
    assert mean["methods"]["raw_ks"]["left"]["t_mae_mm"] == 8.0


def test_bar_check_by_hand():
    # left: t 8/3.6 = 2.22 -> 2.0 meets it; r 20/2.7 = 7.41 -> 6.0 meets; b 1/1.8 = 0.556 -> 0.5 meets;
    # IoU 0.75 > 0.738. right: t 4/3.6 = 1.11 -> 1.5 misses; r 8.0 is above the baselines' 7.0;
    # IoU 0.80 < 0.854 misses.
    ours = (2.0, 6.0, 0.5, 0.75, 1.5, 8.0, 0.3, 0.80)
    res = mean_results({0: fake_results(0, {"raw_ks": RAW, "bsup_ks": BASE, "bsup_soft_ks": BASE, "ours": ours})})
    rows = {r["target"]: r["met"] for r in check_bar(res)}
    assert len(rows) == 2 * (3 * 3 + 2 + 1)  # per instrument: 3 joints x (ratio, 2 baselines), IoU x (2 baselines, paper)
    assert rows["left t_mae_mm: raw k_s / 3.6"] and rows["left r_mae_deg: raw k_s / 2.7"] and rows["left b_mae_mm: raw k_s / 1.8"]
    assert rows["left IoU above the paper's"]
    assert not rows["right t_mae_mm: raw k_s / 3.6"] and not rows["right IoU above the paper's"]
    assert rows["left t_mae_mm: below BSupK_s"] and rows["right t_mae_mm: below BSupSoftK_s"]  # 1.5 < 2.0
    assert not rows["right r_mae_deg: below BSupK_s"] and not rows["right r_mae_deg: raw k_s / 2.7"]
    assert rows["right b_mae_mm: below BSupSoftK_s"]
    assert rows["left IoU: above BSupK_s"] and rows["right IoU: above BSupSoftK_s"]  # 0.75 > 0.6, 0.80 > 0.6
    assert all(r["reachable"] is None for r in check_bar(res))  # no oracle row: reachability unknown


def test_bar_with_an_oracle_by_hand():
    """With oracle_k: ours' share of raw -> oracle on each metric, >= 90 % needed where the oracle
    beats raw k_s; a ratio or paper target the oracle misses is marked unreachable."""
    ours = (2.0, 6.0, 0.5, 0.75, 1.5, 8.0, 0.3, 0.80)
    # left: oracle t 1.0 -> share (8 - 2) / (8 - 1) = 86 % (missed); r 5.0: (20 - 6) / 15 = 93 %;
    # b 0.6: (1 - 0.5) / 0.4 > 100 %; IoU 0.8: (0.75 - 0.3) / 0.5 = 90 % (met: >= 90 %).
    # right: oracle t 4.5 is worse than raw 4.0: no share, and t's ratio 4 / 3.6 = 1.11 is unreachable.
    oracle = (1.0, 5.0, 0.6, 0.80, 4.5, 6.0, 0.2, 0.95)
    table = {"raw_ks": RAW, "bsup_ks": BASE, "bsup_soft_ks": BASE, "ours": ours, "oracle_k": oracle}
    rows = {r["target"]: r for r in check_bar(mean_results({0: fake_results(0, table)}))}
    share = "share of the achievable gain"
    assert rows[f"left t_mae_mm: {share}"]["got"] == "86 %" and not rows[f"left t_mae_mm: {share}"]["met"]
    assert rows[f"left r_mae_deg: {share}"]["got"] == "93 %" and rows[f"left r_mae_deg: {share}"]["met"]
    assert rows[f"left iou: {share}"]["met"] and rows[f"left iou: {share}"]["got"] == "90 %"
    assert f"right t_mae_mm: {share}" not in rows
    assert rows["right t_mae_mm: raw k_s / 3.6"]["reachable"] is False
    assert rows["left t_mae_mm: raw k_s / 3.6"]["reachable"] is True  # oracle 1.0 <= 2.22
    assert rows["right IoU above the paper's"]["reachable"] is True  # oracle 0.95 > 0.854
    md = to_markdown({**_report_of(table), "bar": list(rows.values())})
    assert "The oracle does not beat raw k_s by 5 % of raw's error (of 1 - IoU) on: right t_mae_mm" in md and "| oracle_k |" in md


def _report_of(table: dict) -> dict:
    """The report dict of one fake seed of ``table``, written and read back through --report-only."""
    from strasnet.bench.accuracy_results import build_report

    return build_report({0: fake_results(0, table)})


def test_report_from_seed_folders(tmp_path):
    table = {"raw_ks": RAW, "bsup_ks": BASE, "bsup_soft_ks": BASE, "ours": BASE}
    for seed in (0, 1):
        (tmp_path / f"seed{seed}").mkdir()
        (tmp_path / f"seed{seed}" / "results.json").write_text(json.dumps(fake_results(seed, table)))
    (tmp_path / "seed7").mkdir()  # another experiment's seed is not mixed in
    (tmp_path / "seed7" / "results.json").write_text(json.dumps(fake_results(7, table, experiment="demo")))
    report = report_only(tmp_path, tmp_path / "rep")
    assert report["seeds"] == [0, 1] and set(report["per_seed"]) == {"0", "1"}
    assert report["wall_s"]["total"] == 21.0  # the slowest seed
    assert report["physical_iou"]["mean"] == pytest.approx(0.805)
    md = (tmp_path / "rep" / "bench-accuracy.md").read_text()
    assert "Seed 0:" in md and "Seed 1:" in md and "The bar:" in md and "torch 2." in md
    assert ", native bf16: " in md and isinstance(report["machine"]["cpu_bf16"], list)  # auto's precision hangs on it
    assert not list((tmp_path / "rep").glob("*.tmp"))
    assert "agrees with the VTK reference" not in md and "stages re-run" not in md  # neither was recorded


def test_report_says_what_was_rerun_and_the_renderers_agreement(tmp_path):
    table = {"raw_ks": RAW, "bsup_ks": BASE, "bsup_soft_ks": BASE, "ours": BASE}
    for seed in (0, 1):
        r = fake_results(seed, table)
        r["physical_module"]["analytic_vs_reference"] = {"iou": 0.9991 - seed / 1e4}
        if seed == 1:
            r["rerun"] = [{"stages": ["physical", "ours"], "when": "2026-12-17 16:21 UTC"}]
        (tmp_path / f"seed{seed}").mkdir()
        (tmp_path / f"seed{seed}" / "results.json").write_text(json.dumps(r))
    report = report_only(tmp_path, tmp_path / "rep")
    assert report["physical_iou"]["analytic_vs_reference"] == {"0": 0.9991, "1": 0.999}
    assert set(report["rerun"]) == {"1"}
    md = (tmp_path / "rep" / "bench-accuracy.md").read_text()
    assert "agrees with the VTK reference at IoU 0.9991, 0.9990 (seed 0, 1)" in md
    assert "Seed 1: stages re-run (`--rerun`) in its finished folder: physical, ours on 2026-12-17 16:21 UTC" in md
    assert "Seed 0: stages re-run" not in md


def test_the_report_says_each_fits_precision(tmp_path):
    """trainer.precision=auto is bf16-mixed on a CPU with native bf16 and 32-true elsewhere: the
    report names each seed's, grouped by precision, from its results.json."""
    table = {"raw_ks": RAW, "bsup_ks": BASE, "bsup_soft_ks": BASE, "ours": BASE}
    for seed, precision in ((0, {"physical": None, "ours": "bf16-mixed"}), (1, {"physical": "32-true", "ours": "32-true"})):
        r = {**fake_results(seed, table), "precision": precision}
        (tmp_path / f"seed{seed}").mkdir()
        (tmp_path / f"seed{seed}" / "results.json").write_text(json.dumps(r))
    report_only(tmp_path, tmp_path / "rep")
    md = (tmp_path / "rep" / "bench-accuracy.md").read_text()
    assert "- Precision of the fits, seed 0 (the final test runs in float32): bf16-mixed: ours\n" in md
    assert "- Precision of the fits, seed 1 (the final test runs in float32): 32-true: physical, ours\n" in md


def test_report_only_without_seeds_fails_clearly(tmp_path):
    with pytest.raises(UserError, match="no finished seed"):
        accuracy.bench(work=tmp_path, out=tmp_path / "rep", report_only=True)
    assert not (tmp_path / "rep").exists() or not list((tmp_path / "rep").iterdir())


@pytest.mark.parametrize("experiment", ["smoke", "demo", "bench_cpu", *ABLATIONS])
def test_protocol_blocks_compose_with_their_stages(experiment):
    settings = protocol_settings(experiment)
    assert settings["frames"] >= 8 and len(settings["image_size"]) == 2
    fits = {"physical": settings["physical"], "inpaint": settings["inpaint"],
            "bottleneck": [*settings.get("regressors", []), *settings.get("ours", [])]}
    for stage, overrides in fits.items():
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose("config", overrides=[f"experiment={experiment}", f"stage={stage}", *overrides])
        assert cfg.stage.name == stage


def bottleneck_config(experiment: str):
    """The composed config of ``strasnet fit experiment=<experiment> stage=bottleneck``."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=[f"experiment={experiment}", "stage=bottleneck"])


def test_bench_cpu_has_one_fixed_dataset():
    assert protocol_settings("bench_cpu")["data_seed"] == 0


OURS = ["stage.task.alpha_a=1.0", "stage.task.select=loss_r_frozen0"]


def test_bench_cpu_is_the_warm_start_then_the_bottleneck_with_l_a_weighed_1_in_one_budget():
    """bench_cpu: ours from 3 epochs with BSupSoftK_s' loss, then 8 of the bottleneck with L_a
    weighed 1 and chosen by loss_r_frozen0 (set by protocol.ours alone: the stage config keeps its
    own values); the baselines train the same 11 epochs, the ceiling at least as many."""
    now = protocol_settings("bench_cpu")
    assert (now["ours_init"], now["ours"], now["budget"], now["ours_warm"]) == ("bsup_soft_ks", OURS, 11, 3)
    epochs = epoch_overrides(now)
    assert epochs["bsup_ks"] == epochs["bsup_soft_ks"] == ["trainer.max_epochs=11"]
    assert epochs["ours_warm"] == ["trainer.max_epochs=3"] and epochs["ours"] == ["trainer.max_epochs=8"]
    assert "+trainer.min_epochs=11" in epochs["oracle_k"]
    cfg = bottleneck_config("bench_cpu")
    assert (cfg.stage.task.alpha_a, cfg.trainer.max_epochs, cfg.stage.task.select) == (10, 11, "select")
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        ours = compose("config", overrides=["experiment=bench_cpu", "stage=bottleneck", *now["ours"], *epochs["ours"]])
    assert (ours.stage.task.alpha_a, ours.trainer.max_epochs, ours.stage.task.select) == (1.0, 8, "loss_r_frozen0")
    assert ours.stage.monitor == "val/select" and 0 in ours.stage.task.criteria.frozen_epochs
    # the demo: the benchmark's ours, with phi's and psi's warm-ups over its first epoch (1200 / 16)
    # and phi at half the stage's width; beta at half its width too (docs/studies/demo-run.md)
    demo = protocol_settings("demo")
    assert demo["ours_init"] == now["ours_init"]
    assert demo["ours"] == [*now["ours"], "stage.task.phi_warmup_steps=75", "stage.task.lr_warmup_steps=75",
                            "stage.task.decoder_base=8"]
    assert "stage.task.base=16" in demo["inpaint"]


@pytest.mark.parametrize("experiment", ["smoke", "demo", "bench_cpu", *ABLATIONS])
def test_every_protocol_gives_every_regressor_the_same_budget(experiment):
    """Ours' warm start and bottleneck epochs add up to the baselines' epochs; the ceiling gets at
    least as many, and its early stopping composes into a Lightning callback."""
    settings = protocol_settings(experiment)
    least = "trainer.max_epochs=" if settings.get("converge") is None else "+trainer.min_epochs="
    epochs = {k: [o for o in v if o.startswith("trainer.max_epochs=" if k == "ours_warm" else least)]
              for k, v in epoch_overrides(settings).items() if k != "oracle_k"}
    n = {k: int(v[0].split("=")[1]) for k, v in epochs.items()}
    assert n["bsup_ks"] == n["bsup_soft_ks"] == n["ours"] + n.get("ours_warm", 0) == settings["budget"]
    cap = [o for o in epoch_overrides(settings)["oracle_k"] if o.startswith("trainer.max_epochs=")]
    assert int(cap[0].split("=")[1]) >= settings["budget"]
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[f"experiment={experiment}", "stage=baseline",
                                           *epoch_overrides(settings)["oracle_k"]])
    stop = hydra.utils.instantiate(cfg.callbacks.early_stopping)
    assert isinstance(stop, PatienceStopping) and stop.monitor == "val/select" and stop.patience == settings["ceiling"]["patience"]
    assert cfg.trainer.min_epochs == settings["budget"]


def test_converge_trains_every_label_free_regressor_to_its_own_patience_rule():
    """protocol.converge: the baselines and ours' bottleneck each to the convergence of its own
    val/select, at least the budget, one cap of psi epochs for all (ours' warm start counted); the
    ceiling never shorter than the longest of them."""
    settings = {"budget": 4, "ours_init": "bsup_soft_ks", "ours_warm": 1, "ceiling": {"max_epochs": 8, "patience": 2},
                "converge": {"max_epochs": 9, "patience": 3}}
    epochs = epoch_overrides(settings)
    stop = early_stopping(3)
    assert epochs["bsup_ks"] == epochs["bsup_soft_ks"] == ["trainer.max_epochs=9", "+trainer.min_epochs=4", stop]
    assert epochs["ours_warm"] == ["trainer.max_epochs=1"]
    assert epochs["ours"] == ["trainer.max_epochs=8", "+trainer.min_epochs=3", stop]  # 1 + 8 = the cap of 9
    assert epochs["oracle_k"] == ["trainer.max_epochs=8", "+trainer.min_epochs=4", early_stopping(2)]
    assert ceiling_overrides(settings, 12) == ["trainer.max_epochs=12", "+trainer.min_epochs=12", early_stopping(2)]
    assert ceiling_overrides(settings, 6)[:2] == ["trainer.max_epochs=8", "+trainer.min_epochs=6"]
    for bad in ({"max_epochs": 3, "patience": 3}, {"max_epochs": 9, "patience": 0}, {"max_epochs": "9", "patience": 1}):
        with pytest.raises(UserError, match="protocol.converge"):
            epoch_overrides({**settings, "converge": bad})
    off = epoch_overrides({k: v for k, v in settings.items() if k != "converge"})
    assert off["bsup_ks"] == ["trainer.max_epochs=4"] and off["ours"] == ["trainer.max_epochs=3"]


def test_the_converge_ablation_composes_its_early_stopping():
    settings = protocol_settings("ablation/converge")
    assert settings["converge"] == {"max_epochs": 30, "patience": 3} and settings["budget"] == 11
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=["experiment=ablation/converge", "stage=bottleneck", *settings["ours"],
                                           *epoch_overrides(settings)["ours"]])
    stop = hydra.utils.instantiate(cfg.callbacks.early_stopping)
    assert (cfg.trainer.max_epochs, cfg.trainer.min_epochs) == (27, 8) and stop.patience == 3
    assert stop.monitor == cfg.stage.monitor == "val/select" and cfg.stage.task.select == "loss_r_frozen0"


def test_the_report_says_where_ours_started(tmp_path):
    table = {"raw_ks": RAW, "bsup_ks": BASE, "bsup_soft_ks": BASE, "ours": BASE}
    for seed in (0, 1):
        r = {**fake_results(seed, table), "ours_init": "bsup_soft_ks" if seed else None}
        (tmp_path / f"seed{seed}").mkdir()
        (tmp_path / f"seed{seed}" / "results.json").write_text(json.dumps(r))
    report_only(tmp_path, tmp_path / "rep")
    md = (tmp_path / "rep" / "bench-accuracy.md").read_text()
    assert "(seed 0: the trunk, seed 1: BSupSoftK_s)" in md and "`protocol.ours_init`" in md


def test_the_benchmark_sizes():
    """bench_cpu at 128 x 160; ablation/size_64x80 at the first size, on the same dataset size."""
    big, small = protocol_settings("bench_cpu"), protocol_settings("ablation/size_64x80")
    assert big["image_size"] == [128, 160] and small["image_size"] == [64, 80]
    assert big["frames"] == small["frames"] and big["data_seed"] == small["data_seed"]


def test_an_ablations_report_is_named_for_it_and_says_its_protocol(tmp_path):
    """An ablation's report is bench-accuracy-<experiment, / as ->, its command `make bench-accuracy
    EXP=...`; the protocol section is the ablation's protocol.ablation, then bench_cpu's protocol.description."""
    experiment = "ablation/size_64x80"
    assert report_name(experiment) == "bench-accuracy-ablation-size_64x80" and report_name("bench_cpu") == "bench-accuracy"
    table = {"raw_ks": RAW, "bsup_ks": BASE, "bsup_soft_ks": BASE, "ours": BASE}
    (tmp_path / "seed0").mkdir()
    seed = {**fake_results(0, table, experiment), "epochs": {"physical": 8, "inpaint": 4, "ours": 3},
            "best_epochs": {"physical": 7, "inpaint": 3, "ours": 2}}
    (tmp_path / "seed0" / "results.json").write_text(json.dumps(seed))
    out = tmp_path / "rep"
    report = report_only(tmp_path, out, experiment=experiment, alongside="nothing but an editor")
    name = report_name(experiment)
    assert sorted(p.name for p in out.iterdir()) == [f"{name}.json", f"{name}.md"]
    assert report["command"] == f"make bench-accuracy EXP={experiment}" and report["name"] == name
    settings = protocol_settings(experiment)
    description, ablation = settings["description"], settings["ablation"]
    md = (out / f"{name}.md").read_text()
    assert report["protocol"]["description"] == description and report["protocol"]["ablation"] == ablation
    assert f"## The protocol\n\n**Ablation** (experiment `{experiment}`): {ablation}\n\n{description}" in md
    assert f"`{name}-errors.png`" in md
    assert report["alongside"] == "nothing but an editor" and "meanwhile: nothing but an editor" in md
    # The paper's 20400 frames x 100 epochs at 570 x 760 against 80 % of 3000 frames x the regressors'
    # budget of 10 epochs (not rho's 8, nor the ceiling's) at 64 x 80.
    ratio = 570 * 760 * 20400 * 100 / (64 * 80 * 2400 * 10)
    assert f"about {ratio:.0f} times" in md


def test_a_seed_carried_from_an_earlier_report_joins_the_mean(tmp_path):
    """Seed 0 in one session's report, seed 1 run in another: --carry makes one report of both,
    says where seed 0 came from, and refuses a report of another experiment."""
    def seed_dir(work, seed, ours):
        (work / f"seed{seed}").mkdir(parents=True)
        res = fake_results(seed, {"raw_ks": RAW, "bsup_ks": BASE, "bsup_soft_ks": BASE, "ours": ours})
        (work / f"seed{seed}" / "results.json").write_text(json.dumps(res))

    seed_dir(tmp_path / "first", 0, (2.0, 6.0, 0.5, 0.70, 1.0, 4.0, 0.3, 0.80))
    report_only(tmp_path / "first", tmp_path / "a", alongside="an editor")
    seed_dir(tmp_path / "second", 1, (1.0, 4.0, 0.3, 0.80, 2.0, 2.0, 0.5, 0.90))
    carry = tmp_path / "a" / "bench-accuracy.json"
    report = report_only(tmp_path / "second", tmp_path / "b", carry=carry)
    assert report["seeds"] == [0, 1] and report["results"]["seeds"] == [0, 1]
    assert report["results"]["methods"]["ours"]["left"]["t_mae_mm"] == pytest.approx(1.5)
    assert report["carried"]["0"]["report"] == str(carry) and report["carried"]["0"]["alongside"] == "an editor"
    assert f"Seed 0: carried (`--carry`) from `{carry}`" in (tmp_path / "b" / "bench-accuracy.md").read_text()
    # a seed under --work wins over the carried one; a report of another experiment is refused
    again = tmp_path / "b" / "bench-accuracy.json"
    assert report_only(tmp_path / "second", tmp_path / "c", carry=again)["carried"]["0"]["report"] == str(carry)
    with pytest.raises(InputError, match=f"--carry {again}: a report of experiment=bench_cpu, not of "
                                         "experiment=ablation/cold"):
        report_only(tmp_path / "second", tmp_path / "d", experiment="ablation/cold", carry=again)
    # seeds that ran on different datasets do not make one mean
    for work, seed, sha in ((tmp_path / "first", 0, "a" * 64), (tmp_path / "second", 1, "b" * 64)):
        path = work / f"seed{seed}" / "results.json"
        path.write_text(json.dumps({**json.loads(path.read_text()), "dataset_frames_sha256": sha}))
    report_only(tmp_path / "first", tmp_path / "a")
    with pytest.raises(InputError, match="seed 0 ran on another dataset .frames.csv SHA-256 aaaaaaaaaaaa..., here bbbbbbbbbbbb"):
        report_only(tmp_path / "second", tmp_path / "e", carry=carry)


def test_the_report_compares_frame_by_frame_and_a_carried_seed_keeps_it(tmp_path):
    """A seed folder with runs/test/per_frame.csv gets ``paired`` in the report and its table in the
    Markdown; carried into a later report, the seed keeps it."""
    table = {"raw_ks": RAW, "bsup_ks": BASE, "bsup_soft_ks": BASE, "ours": BASE}
    seed0 = tmp_path / "first" / "seed0"
    (seed0 / "runs" / "test").mkdir(parents=True)
    (seed0 / "results.json").write_text(json.dumps(fake_results(0, table)))
    for figure in ("errors.png", "iou.png", "qualitative.png"):  # the test run's figures, copied with the report
        (seed0 / "runs" / "test" / figure).write_bytes(b"")
    columns = ["method", "frame", "day"] + [f"abs_err_{i}_{k}" for i in ("left", "right") for k in "trb"] + ["iou_left", "iou_right"]
    with open(seed0 / "runs" / "test" / "per_frame.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for frame in range(30):
            for method, err, iou in (("bsup_ks", 1.0, 0.6), ("bsup_soft_ks", 1.0, 0.6), ("ours", 0.9, 0.65)):
                w.writerow([method, frame, "1", *[err + frame / 100] * 6, iou, ""])  # right IoU: no frame
    report = report_only(tmp_path / "first", tmp_path / "a")
    paired = report["per_seed"]["0"]["paired"]
    assert paired["bsup_ks"]["left"]["t_mae_mm"] == pytest.approx({"mean": -0.1, "lo": -0.1, "hi": -0.1, "frames": 30})
    assert paired["bsup_soft_ks"]["left"]["iou"]["mean"] == pytest.approx(0.05)
    assert "iou" not in paired["bsup_ks"]["right"]  # no frame has a right IoU
    md = (tmp_path / "a" / "bench-accuracy.md").read_text()
    assert "## Ours against each baseline, frame by frame" in md
    assert "| 0 | BSupK_s | **-0.100 [-0.100, -0.100]** |" in md and "**+0.050 [+0.050, +0.050]**" in md

    seed1 = tmp_path / "second" / "seed1"
    seed1.mkdir(parents=True)
    (seed1 / "results.json").write_text(json.dumps(fake_results(1, table)))
    later = report_only(tmp_path / "second", tmp_path / "b", carry=tmp_path / "a" / "bench-accuracy.json")
    assert later["per_seed"]["0"]["paired"] == paired and "paired" not in later["per_seed"]["1"]
    assert "frame-by-frame comparison" in (tmp_path / "b" / "bench-accuracy.md").read_text()


def test_bench_cpu_uses_the_pretrained_trunk_for_every_regressor():
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=["experiment=bench_cpu", "stage=baseline"])
    assert cfg.regressor.backbone == "efficientnet_lite0" and cfg.regressor.weights == "imagenet"
    assert cfg.physical == "analytic" and cfg.tolerance == 0.1


def test_one_seed_of_the_protocol_end_to_end(smoke_bench):
    """The smoke experiment through every stage, then the report of that one seed (conftest's
    smoke_bench ran it)."""
    tmp_path, out = smoke_bench, smoke_bench / "rep"
    seed = json.loads((tmp_path / "seed3" / "results.json").read_text())
    assert set(seed["methods"]) == {"raw_ks", "bsup_ks", "bsup_soft_ks", "ours", "oracle_k"}
    assert set(seed["gain_share"]) == {"bsup_ks", "bsup_soft_ks", "ours"}
    assert seed["split"] == "test" and seed["seed"] == 3 and seed["data_seed"] == 3  # smoke: no fixed data seed
    stages = {"dataset", "physical", "inpaint", "bsup_ks", "bsup_soft_ks", "ours_warm", "ours", "oracle_k", "test", "total"}
    assert set(seed["wall_s"]) == stages
    assert seed["wall_s"]["total"] >= sum(v for k, v in seed["wall_s"].items() if k != "total") - 1
    assert 0.0 <= seed["physical_module"]["iou"] <= 1.0
    # equal compute: ours' warm start + bottleneck epochs and steps are the baselines'; the wall
    # time of its row is both fits'
    compute = seed["compute"]
    assert compute["bsup_ks"]["epochs"] == compute["bsup_soft_ks"]["epochs"] == compute["ours"]["epochs"] == 3
    assert (compute["ours"]["warm_epochs"], compute["ours"]["bottleneck_epochs"]) == (1, 2)
    assert compute["ours"]["steps"] == compute["bsup_ks"]["steps"] == compute["bsup_soft_ks"]["steps"]
    assert compute["ours"]["wall_s"] == pytest.approx(seed["wall_s"]["ours_warm"] + seed["wall_s"]["ours"], abs=0.11)
    assert 3 <= compute["oracle_k"]["epochs"] <= 5
    assert "| BSupK_s | 3 | " in (tmp_path / "seed3" / "results.md").read_text()
    report = json.loads((out / "bench-accuracy.json").read_text())
    assert report["results"]["methods"] == seed["methods"]  # one seed: the mean is that seed
    assert report["per_seed"]["3"]["methods"] == seed["methods"]
    assert {"results", "per_seed", "physical_iou", "wall_s", "bar", "versions"} <= set(report)
    curves = report["validation_curves"]["3"]
    assert [r["epoch"] for r in curves["ours"]] == [0, 1]  # smoke: 1 epoch of warm start + 2 of the bottleneck
    best = seed["best_epochs"]["ours"]
    assert min(curves["ours"], key=lambda r: r["select"])["epoch"] == best  # the checkpoint is the min
    # ours' val L_r beside it (t-independent, the label-free comparison across settings); none for psi alone
    assert all(r["loss_r"] > 0 for r in curves["ours"]) and "loss_r" not in curves["bsup_ks"][0]
    # mse_ks (k_hat against k_s) for every regressor; BSupK_s's L_a at t = 0 is that MSE
    assert all(r["mse_ks"] > 0 for m in ("bsup_ks", "bsup_soft_ks", "ours", "oracle_k") for r in curves[m])
    assert [r["mse_ks"] for r in curves["bsup_ks"]] == pytest.approx([r["select"] for r in curves["bsup_ks"]])
    # each curve names the criterion its val/select is (the fit's stage.task.select)
    assert {r["criterion"] for r in curves["bsup_ks"]} == {"select"}
    md = (out / "bench-accuracy.md").read_text()
    assert "Validation per epoch" in md and "ours mse_ks" in md and "BSupK_s `select`" in md
    for figure in ("errors.png", "iou.png", "qualitative.png"):
        assert (tmp_path / "seed3" / figure).stat().st_size > 1000
        assert (out / f"bench-accuracy-{figure}").stat().st_size > 1000


def test_a_curve_names_its_criterion_from_the_fits_hparams(tmp_path):
    """criterion_of reads the top-level select of a fit's hparams.yaml, not a nested one."""
    from strasnet.bench.accuracy_results import criterion_of

    hp = tmp_path / "hparams.yaml"
    hp.write_text("criteria:\n  select: nested\nlr: 0.001\nselect: loss_r_frozen0\n")
    assert criterion_of(hp) == "loss_r_frozen0"
    hp.write_text("lr: 0.001\n")
    assert criterion_of(hp) is None and criterion_of(tmp_path / "missing.yaml") is None


def test_tip_sensitivity_scales_with_the_image():
    """Pixels per joint unit double when the image doubles (a pinhole property), and are > 0."""
    small = tip_sensitivity((64, 80), samples=4000)
    large = tip_sensitivity((128, 160), samples=4000)
    assert set(small) == {"left_t", "left_r", "left_b", "right_t", "right_r", "right_b"}
    for name, px in small.items():
        assert px > 0
        assert large[name] == pytest.approx(2 * px, rel=0.05), name


def test_protocol_dataset_is_reused_only_when_it_matches(tmp_path):
    from strasnet.pipeline.protocol import make_dataset

    root = make_dataset(tmp_path, frames=8, size=(32, 40), seed=0)
    stamp = (root / "frames.csv").stat().st_mtime_ns
    assert make_dataset(tmp_path, frames=8, size=(32, 40), seed=0) == root
    assert (root / "frames.csv").stat().st_mtime_ns == stamp  # reused, not written again
    make_dataset(tmp_path, frames=10, size=(32, 40), seed=0)  # another size of dataset: regenerated
    assert len((root / "frames.csv").read_text().strip().splitlines()) == 1 + 10
    # protocol.splits in frame counts: another split of the same frames is another dataset
    make_dataset(tmp_path, frames=10, size=(32, 40), seed=0, splits=[6, 1, 3])
    with open(root / "frames.csv", newline="") as f:
        assert sorted(r["split"] for r in csv.DictReader(f)) == ["test"] * 3 + ["train"] * 6 + ["val"]
    stamp = (root / "frames.csv").stat().st_mtime_ns
    make_dataset(tmp_path, frames=10, size=(32, 40), seed=0, splits=[0.6, 0.1, 0.3])  # the same shares
    assert (root / "frames.csv").stat().st_mtime_ns == stamp
    # protocol.tissue: the same frames on another background family are another dataset
    make_dataset(tmp_path, frames=10, size=(32, 40), seed=0, splits=[0.6, 0.1, 0.3], tissue="serosa")
    assert (root / "frames.csv").stat().st_mtime_ns != stamp
    assert yaml.safe_load((root / "meta.yaml").read_text())["source"]["backgrounds"] == "procedural serosa"


def test_paper_table_matches_the_bar():
    """The bar's IoU targets are the paper's ours; its ratios the paper's left raw / ours, rounded down."""
    paper = table_ii()
    ours, raw = paper["methods"]["ours"]["left"], paper["methods"]["raw_ks"]["left"]
    for key, ratio in paper["bar"]["ratio"].items():
        assert ratio == int(10 * raw[key] / ours[key]) / 10, key
    assert set(paper["methods"]) == {"raw_ks", *paper["bar"]["baselines"], "ours"}


def test_the_committed_record_loads_and_renders():
    """reports/bench-accuracy.json renders (its bar is check_bar of its mean, its mean the mean of its seeds)."""
    report = json.loads((REPORTS / "bench-accuracy.json").read_text())
    md = to_markdown(report)
    assert "## The bar" in md and report["protocol"]["description"] in md
    assert check_bar(report["results"]) == report["bar"]
    assert mean_results({int(s): r for s, r in report["per_seed"].items()}) == report["results"]
