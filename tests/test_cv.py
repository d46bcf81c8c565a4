"""Leave-one-day-out cross-validation (`strasnet cv`).

Fast: the aggregate (cv.json / cv.md) on hand-made fold results with known numbers, the filter
of the backgroundizer's images by day, the command line the `cv` command builds, and one real
fold of one baseline through the CLI. Slow: the whole 3-day CV on the smoke experiment, with a
check, from frames.csv and each stage's saved config, that no training saw its test day.
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path

import cv2
import numpy as np
import pytest
from omegaconf import OmegaConf
from typer.testing import CliRunner

from strasnet.cli import app
from strasnet.pipeline.cv.fold import fold_backgrounds, split_overrides, stage_experiment
from strasnet.pipeline.cv.launch import cv_args
from strasnet.pipeline.cv.summary import CVSummary, aggregate_cv, write_cv_summary

runner = CliRunner()
pytestmark = pytest.mark.filterwarnings("ignore")


def cli(*args: str) -> None:
    res = runner.invoke(app, list(args), catch_exceptions=False)
    assert res.exit_code == 0, res.output


# --------------------------------------------------------------------------- aggregate


def fold(root: Path, name: str, day, iou: dict, mae: float | None = None) -> None:
    """A fold folder with a results.json as run_fold writes it; iou: method -> (left, right)."""
    job = root / name
    (job / ".hydra").mkdir(parents=True)
    methods = {}
    for m, (l, r) in iou.items():
        methods[m] = {"left": {"iou": l}, "right": {"iou": r}}
        if mae is not None:
            methods[m]["left"]["t_mae_mm"] = mae
    days = [1, 2, 3, 10]
    res = {"dataset": "/d", "split": "test", "image_size": [32, 40], "iou_renderer": "reference", "n_frames": 7,
           "methods": methods,
           "cv": {"held_out_day": day, "training_days": [d for d in days if d != day], "n_test_frames": 7,
                  "dataset": "/d", "backgrounds": {"used": 5, "days": [d for d in days if d != day],
                                                   "excluded_held_out_day": 2, "unattributed": 1}}}
    (job / "results.json").write_text(json.dumps(res))


@pytest.fixture
def cv_dir(tmp_path) -> Path:
    root = tmp_path / "cv"
    fold(root, "day_1", 1, {"raw_ks": (0.40, 0.45), "ours": (0.60, 0.50)}, mae=2.0)
    fold(root, "day_2", 2, {"raw_ks": (0.42, 0.47), "ours": (0.50, 0.56)}, mae=4.0)
    fold(root, "day_10", 10, {"raw_ks": (0.44, 0.43), "ours": (0.55, 0.59)})
    # a job without results (failed fold) and a foreign folder are ignored
    (root / "day_3" / ".hydra").mkdir(parents=True)
    (root / "notes").mkdir()
    return root


def test_aggregate_gives_per_day_values_and_their_mean(cv_dir):
    s = write_cv_summary(cv_dir)
    assert s == json.loads((cv_dir / "cv.json").read_text())
    assert s["days"] == ["1", "2", "10"]  # numeric order, not "1", "10", "2"
    assert s["folds"]["2"]["methods"]["ours"]["left"]["iou"] == 0.50
    assert s["folds"]["10"]["training_days"] == [1, 2, 3]
    assert s["mean"]["ours"]["left"]["iou"] == pytest.approx((0.60 + 0.50 + 0.55) / 3)
    assert s["mean"]["raw_ks"]["right"]["iou"] == pytest.approx((0.45 + 0.47 + 0.43) / 3)
    assert s["std"]["ours"]["right"]["iou"] == pytest.approx(statistics.pstdev([0.50, 0.56, 0.59]))
    # a metric present on some days only is averaged over those, and says so
    assert s["mean"]["ours"]["left"]["t_mae_mm"] == pytest.approx(3.0)
    assert s["n_days"]["ours"]["left"] == {"iou": 3, "t_mae_mm": 2}
    md = (cv_dir / "cv.md").read_text()
    assert "Table III" in md
    assert "| ours | 0.600 | 0.500 | 0.550 | 0.550 | 0.500 | 0.560 | 0.590 | 0.550 |" in md
    assert "| raw k_s | 0.400 | 0.420 | 0.440 | 0.420 |" in md
    assert "| day 10 | 1, 2, 3 | 7 | 5 of days 1, 2, 3 (1 of unknown day); 2 of day 10 left out |" in md


def test_a_null_value_of_a_fold_is_left_out_of_the_mean_and_of_the_figure(tmp_path):
    # a fold's results.json holds a NaN IoU as null (an instrument without masks that day)
    from strasnet.report.multirun import cv_figure

    root = tmp_path / "cv"
    fold(root, "day_1", 1, {"ours": (0.60, None)})
    fold(root, "day_2", 2, {"ours": (0.50, 0.40)})
    s = write_cv_summary(root)
    assert s["mean"]["ours"]["left"]["iou"] == pytest.approx(0.55)
    assert s["mean"]["ours"]["right"]["iou"] == 0.40 and s["n_days"]["ours"]["right"] == {"iou": 1}
    assert "| ours | 0.600 | 0.500 | 0.550 |  | 0.400 | 0.400 |" in (root / "cv.md").read_text()
    back = json.loads((root / "cv.json").read_text())
    assert back["folds"]["1"]["methods"]["ours"]["right"]["iou"] is None
    assert cv_figure(back, root / "cv_iou.png").stat().st_size > 0


def test_report_command_rewrites_the_cv_summary(cv_dir):
    res = runner.invoke(app, ["report", str(cv_dir)], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    for name in ("cv.json", "cv.md", "cv_iou.png"):
        assert f"wrote {cv_dir / name}" in res.output and (cv_dir / name).stat().st_size > 0
    assert not (cv_dir / "sweep.json").exists()


def test_two_folds_of_one_day_are_refused(cv_dir):
    fold(cv_dir, "again", 2, {"raw_ks": (0.1, 0.1)})
    with pytest.raises(ValueError, match="two folds hold out day 2"):
        aggregate_cv(cv_dir)


def test_callback_writes_the_aggregate_and_ignores_other_multiruns(cv_dir, tmp_path):
    CVSummary(figure=True).on_multirun_end(OmegaConf.create({"hydra": {"sweep": {"dir": str(cv_dir)}}}))
    assert (cv_dir / "cv.json").is_file() and (cv_dir / "cv_iou.png").stat().st_size > 0
    other = tmp_path / "fit_sweep"
    (other / "0" / ".hydra").mkdir(parents=True)
    (other / "0" / "fit.json").write_text("{}")
    (other / "1" / ".hydra").mkdir(parents=True)
    (other / "1" / "results.json").write_text(json.dumps({"methods": {}}))  # a test run, not a fold
    CVSummary().on_multirun_end(OmegaConf.create({"hydra": {"sweep": {"dir": str(other)}}}))
    assert not (other / "cv.json").exists()


# --------------------------------------------------------------------------- fold inputs


def test_backgrounds_of_the_held_out_day_are_left_out(tmp_path, make_dataset):
    from strasnet.data.format import read_dataset

    root = make_dataset(tmp_path / "d", n=18, days=3)
    records = read_dataset(root).records
    (root / "backgrounds").mkdir()
    img = np.zeros((32, 40, 3), np.uint8)
    for r in records:
        if r.split == "train":
            cv2.imwrite(str(root / "backgrounds" / f"{r.frame:06d}.png"), img)
    cv2.imwrite(str(root / "backgrounds" / "extra_scene.png"), img)  # no frame id: unattributed
    info = fold_backgrounds(root, 2, tmp_path / "bg")
    kept = sorted(p.name for p in (tmp_path / "bg").iterdir())
    day_of = {f"{r.frame:06d}.png": r.day for r in records}
    expected = sorted(n for n, d in day_of.items() if d != 2 and (root / "backgrounds" / n).exists())
    assert kept == sorted([*expected, "extra_scene.png"])
    assert info["used"] == len(expected) + 1 and info["unattributed"] == 1
    assert info["excluded_held_out_day"] == sum(1 for r in records if r.split == "train" and r.day == 2)
    assert info["days"] == [1, 3]
    assert all((tmp_path / "bg" / n).resolve().parent == (root / "backgrounds").resolve() for n in kept)


def test_cv_command_line_is_a_multirun_over_the_days(tmp_path, make_dataset):
    root = make_dataset(tmp_path / "data" / "invivo", n=18, days=[3, 1, 2], with_k=False, with_masks="test")
    args = cv_args([f"data.root={root}", "experiment=smoke", "-m"])
    assert args[:2] == ["-m", "stage=cv_fold"] and args.count("-m") == 1
    assert "data.fold=1,2,3" in args and "hydra.sweep.subdir=day_${data.fold}" in args
    assert "hydra.job.name=cv" in args  # the folds' log: <fold>/cv.log
    # the data root as the folds will resolve it (here through paths.data_dir and the data default)
    assert "data.fold=1,2,3" in cv_args([f"paths.data_dir={tmp_path / 'data'}"])
    assert "data.fold=2" in cv_args([f"data.root={root}", "data.fold=2"])
    # Hydra's own flags pass through; only the overrides are composed
    shown = cv_args([f"data.root={root}", "--cfg", "job"])
    assert shown[shown.index("--cfg") + 1] == "job" and "data.fold=1,2,3" in shown
    with pytest.raises(ValueError, match="stage=cv_fold"):
        cv_args([f"data.root={root}", "stage=baseline"])
    one_day = make_dataset(tmp_path / "one", n=6, days=1)
    with pytest.raises(ValueError, match="2 or more days"):
        cv_args([f"data.root={one_day}"])


def test_overrides_reach_the_stages_they_belong_to():
    common, data = split_overrides([
        "stage=cv_fold", "data=invivo", "data.root=/d", "data.fold=2", "data.batch_size=4",
        "experiment=paper_invivo", "trainer.max_epochs=3", "tolerance=0.05", "stage.methods=[ours]",
        "hydra.sweep.subdir=x",
    ])
    assert common == ["experiment=paper_invivo", "trainer.max_epochs=3", "tolerance=0.05"]
    assert data == ["data=invivo", "data.root=/d", "data.batch_size=4"]
    assert stage_experiment(common, "bottleneck")[0] == "experiment=paper_invivo_bottleneck"
    assert stage_experiment(common, "inpaint")[0] == "experiment=paper_invivo_inpaint"
    assert stage_experiment(common, "baseline")[0] == "experiment=paper_invivo"  # no such file
    assert stage_experiment(["experiment=smoke"], "bottleneck") == ["experiment=smoke"]


# --------------------------------------------------------------------------- real folds


@pytest.fixture(scope="module")
def three_days(tmp_path_factory) -> Path:
    from strasnet.data.generate import generate_dataset

    out = tmp_path_factory.mktemp("cv") / "data"
    return generate_dataset(out, frames=24, seed=11, size=(32, 40), days=3, progress=False)


TINY = ["experiment=smoke", "trainer.max_epochs=1", "trainer.limit_train_batches=2", "trainer.limit_val_batches=1",
        "logger=csv", "~callbacks.rich_progress_bar", "~callbacks.rich_model_summary"]


def multirun_of(logs: Path) -> Path:
    (root,) = list((logs / "cv" / "multiruns").iterdir())
    return root


def assert_no_training_saw_its_test_day(fold_dir: Path, data_root: Path) -> None:
    """From frames.csv and each stage's saved config, independently of the fold's own record."""
    from strasnet.data.format import read_dataset

    res = json.loads((fold_dir / "results.json").read_text())
    held = res["cv"]["held_out_day"]
    records = read_dataset(data_root).records
    all_days = sorted({r.day for r in records})
    assert res["cv"]["training_days"] == [d for d in all_days if d != held]
    assert res["cv"]["test_days"] == [held]
    assert res["cv"]["n_test_frames"] == sum(1 for r in records if r.day == held)
    assert res["n_frames"] == res["cv"]["n_test_frames"]
    for name, run in res["cv"]["runs"].items():
        saved = OmegaConf.load(Path(run["dir"]) / ".hydra" / "config.yaml")
        if name == "inpaint":  # trained on the linked backgrounds only
            folder = Path(saved.data.images)
            day_of = {f"{r.frame:06d}": r.day for r in records}
            days = {day_of[p.stem] for p in folder.iterdir()}
            assert held not in days and days, (name, days)
        else:
            assert str(saved.data.fold) == str(held) and Path(saved.data.root) == data_root.resolve()
    test_cfg = OmegaConf.load(fold_dir / "test" / ".hydra" / "config.yaml")
    assert str(test_cfg.data.fold) == str(held)


def test_one_real_fold_of_one_baseline(tmp_path, make_dataset):
    # random frames (tests/conftest.py): the plumbing is under test here, not the learning
    data = make_dataset(tmp_path / "data", n=18, size=(32, 40), days=3)
    logs = tmp_path / "logs"
    cli("cv", "data=invivo", f"data.root={data}", f"paths.log_dir={logs}", "data.fold=2",
        "stage.methods=[bsup_ks]", *TINY)
    root = multirun_of(logs)
    fold_dir = root / "day_2"
    res = json.loads((fold_dir / "results.json").read_text())
    assert list(res["methods"]) == ["raw_ks", "bsup_ks"] and set(res["cv"]["runs"]) == {"bsup_ks"}
    assert res["cv"]["runs"]["bsup_ks"]["best_ckpt"].startswith(str(fold_dir))
    assert_no_training_saw_its_test_day(fold_dir, data)
    s = json.loads((root / "cv.json").read_text())
    assert s["days"] == ["2"] and s["mean"]["bsup_ks"]["left"]["iou"] == res["methods"]["bsup_ks"]["left"]["iou"]
    assert (fold_dir / "iou.png").is_file() and (fold_dir / "errors.png").is_file()


@pytest.mark.slow
def test_three_day_cross_validation_on_the_smoke_experiment(three_days, tmp_path):
    logs = tmp_path / "logs"
    cli("cv", "data=invivo", f"data.root={three_days}", f"paths.log_dir={logs}", *TINY)
    root = multirun_of(logs)
    s = json.loads((root / "cv.json").read_text())
    assert s["days"] == ["1", "2", "3"]
    methods = ["raw_ks", "bsup_ks", "bsup_soft_ks", "ours"]
    for d in s["days"]:
        fold_dir = root / f"day_{d}"
        assert Path(s["folds"][d]["dir"]) == fold_dir
        assert list(s["folds"][d]["methods"]) == methods
        assert_no_training_saw_its_test_day(fold_dir, three_days)
        res = json.loads((fold_dir / "results.json").read_text())
        assert set(res["cv"]["runs"]) == {"inpaint", "bsup_ks", "bsup_soft_ks", "ours"}
        assert (fold_dir / "qualitative.png").is_file()
    for m in methods:
        for inst in ("left", "right"):
            per_day = [s["folds"][d]["methods"][m][inst]["iou"] for d in s["days"]]
            assert s["mean"][m][inst]["iou"] == pytest.approx(sum(per_day) / 3)
    md = (root / "cv.md").read_text()
    assert "| ours |" in md and "| BSupSoftK_s |" in md and (root / "cv_iou.png").is_file()
    # BSupK_s is the t = 0 baseline, BSupSoftK_s the configured tolerance
    hp = {m: OmegaConf.load(root / "day_1" / m / ".hydra" / "config.yaml").tolerance for m in ("bsup_ks", "bsup_soft_ks")}
    assert hp["bsup_ks"] == 0 and hp["bsup_soft_ks"] == 0.1
