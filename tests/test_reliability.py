"""What strasnet promises when things go wrong (docs/reliability.md), held by a corpus of bad
inputs (tests/data/bad_inputs.yaml) run through the real command line in this process, and by
fits killed on purpose (tests/test_resume.py).

Every bad input must give: the exit code of the corpus, `error: ...` naming the culprit, no
traceback, and no run folder or output left behind.
"""

from __future__ import annotations

import csv
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from helpers.cli import strasnet

CORPUS = yaml.safe_load((Path(__file__).parent / "data" / "bad_inputs.yaml").read_text())
SMOKE = ["experiment=smoke", "logger=csv", "~callbacks.rich_progress_bar", "~callbacks.rich_model_summary",
         "trainer.max_epochs=1", "trainer.limit_train_batches=1", "trainer.limit_val_batches=1"]


def assert_clean(code: int, text: str, expected: int, culprit: str) -> None:
    assert code == expected, text[-3000:]
    assert "Traceback" not in text, text[-3000:]
    if expected:
        assert culprit in text, text[-3000:]
        errors = [ln for ln in text.splitlines() if ln.startswith("error:")]
        assert len(errors) <= 1, text[-3000:]


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    sys.path.insert(0, str(Path(__file__).parent))
    from conftest import write_random_dataset

    root = tmp_path_factory.mktemp("good")
    return {"ds": write_random_dataset(root / "ds", n=12), "ds1": write_random_dataset(root / "ds1", n=12, days=1),
            "root": root}


def edited_dataset(good_ds: Path, case: dict, dest: Path) -> Path:
    shutil.copytree(good_ds, dest)
    frames = dest / "frames.csv"
    if "cell" in case:
        row, col, value = case["cell"]
        rows = list(csv.reader(frames.open(newline="")))
        rows[row][rows[0].index(col)] = value
        with frames.open("w", newline="") as f:
            csv.writer(f).writerows(rows)
    if "csv" in case:
        lines = frames.read_text().splitlines()
        frames.write_text("\n".join(lines[:-1] + [case["csv"]]))
    if "file" in case:
        rel, text = case["file"]
        (dest / rel).unlink()
        if text is not None:
            (dest / rel).write_text(text)
    if "split" in case:
        src, to = case["split"]
        rows = list(csv.reader(frames.open(newline="")))
        j = rows[0].index("split")
        for r in rows[1:]:
            r[j] = to if r[j] == src else r[j]
        with frames.open("w", newline="") as f:
            csv.writer(f).writerows(rows)
    return dest


@pytest.mark.parametrize("case", CORPUS["datasets"], ids=[c["id"] for c in CORPUS["datasets"]])
def test_a_bad_dataset_is_named_by_check_data_fit_and_test(good, tmp_path, case):
    ds = edited_dataset(good["ds"], case, tmp_path / "ds")
    code, text = strasnet("check-data", str(ds))
    expected = case.get("check_data", 1)
    assert code == expected and "Traceback" not in text, text[-3000:]
    if expected:
        assert case["culprit"] in text, text[-3000:]
    run = tmp_path / "run"
    code, text = strasnet("fit", "stage=baseline", f"data.root={ds}", f"hydra.run.dir={run}", *SMOKE)
    assert_clean(code, text, case.get("fit", 1), case["culprit"])
    if case.get("fit", 1):
        assert not run.exists(), sorted(p.name for p in run.rglob("*"))  # no stub run folder
    if "test" in case:
        ckpt = next((run / "checkpoints").glob("best-*.ckpt"))
        code, text = strasnet("test", "stage=baseline", f"ckpt={ckpt}", f"data.root={ds}",
                              f"hydra.run.dir={tmp_path / 'test'}", *SMOKE)
        assert_clean(code, text, case["test"], case["culprit"])
        assert not (tmp_path / "test").exists()


@pytest.fixture(scope="module")
def checkpoints(good):
    root = good["root"] / "ckpts"
    for stage, extra in (("baseline", [f"data.root={good['ds']}"]),
                         ("physical", ["data.train_size=16", "data.val_size=8", "data.test_size=8"])):
        code, text = strasnet("fit", f"stage={stage}", f"hydra.run.dir={root / stage}", *SMOKE, *extra)
        assert code == 0, text[-3000:]
    good_ckpt = root / "baseline" / "checkpoints" / "last.ckpt"
    made = {"missing": root / "missing.ckpt", "empty": root / "empty.ckpt", "truncated": root / "truncated.ckpt",
            "text": root / "text.ckpt", "other-stage": root / "physical" / "checkpoints" / "last.ckpt"}
    made["empty"].write_bytes(b"")
    made["truncated"].write_bytes(good_ckpt.read_bytes()[:5000])
    made["text"].write_text("epoch=3 step=12\n")
    return made


@pytest.mark.parametrize("case", CORPUS["checkpoints"], ids=[c["id"] for c in CORPUS["checkpoints"]])
def test_a_bad_checkpoint_is_named_by_test_and_by_resume(good, checkpoints, tmp_path, case):
    path = checkpoints[case["make"]]
    for cmd, key in (("test", "ckpt"), ("fit", "resume")):
        run = tmp_path / cmd
        code, text = strasnet(cmd, "stage=baseline", f"{key}={path}", f"data.root={good['ds']}",
                              f"hydra.run.dir={run}", *SMOKE)
        assert_clean(code, text, 1, case["culprit"])
        assert str(path.name) in text, text[-2000:]
        assert not run.exists()


@pytest.mark.parametrize("case", CORPUS["arguments"], ids=[c["id"] for c in CORPUS["arguments"]])
def test_a_bad_argument_names_the_option(good, tmp_path, case):
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "keep.txt").write_text("mine")
    file = tmp_path / "a-file"
    file.write_text("not a folder")
    names = {"out": str(tmp_path / "out"), "busy": str(busy), "file": str(file), "ds": str(good["ds"]),
             "ds1": str(good["ds1"])}
    args = [a.format(**names) for a in case["args"]]
    if args[0] in ("fit", "test", "cv"):
        args.append(f"hydra.run.dir={tmp_path / 'run'}")
        if args[0] == "cv":
            args[-1] = f"hydra.sweep.dir={tmp_path / 'run'}"
    code, text = strasnet(*args)
    assert_clean(code, text, case["code"], case["culprit"].format(**names))
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == ["a-file", "busy"], left  # no output, no run folder, no hidden temporary folder
    assert sorted(p.name for p in busy.iterdir()) == ["keep.txt"]


def test_debug_shows_the_traceback(good, tmp_path, monkeypatch):
    monkeypatch.setenv("STRASNET_DEBUG", "1")
    with pytest.raises(Exception, match="is not a folder"):
        strasnet("fit", "stage=baseline", f"data.root={tmp_path / 'none'}", f"hydra.run.dir={tmp_path / 'run'}", *SMOKE)


def _generate(out: Path, frames: int) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1] / "src"), "PYVISTA_OFF_SCREEN": "true"}
    return subprocess.Popen([sys.executable, "-m", "strasnet.cli", "generate", str(out), "--frames", str(frames),
                             "--size", "16x20", "--no-preview"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, env=env)


def _wait_for_frames(parent: Path, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if any(len(list((t / "images").glob("*.png"))) >= 2 for t in parent.glob(".out.tmp-*")):
            return
        time.sleep(0.05)
    raise AssertionError(f"generate wrote no frame (rc={proc.poll()})")


def test_sigterm_during_generate_leaves_nothing_and_sigkill_leftovers_are_cleaned(tmp_path):
    proc = _generate(tmp_path / "out", 5000)
    _wait_for_frames(tmp_path, proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143 and "error: interrupted by SIGTERM" in err and "Traceback" not in err, err
    assert list(tmp_path.iterdir()) == []
    proc = _generate(tmp_path / "out", 5000)
    _wait_for_frames(tmp_path, proc)
    proc.kill()
    proc.communicate(timeout=60)
    assert [p.name.split("-")[0] for p in tmp_path.iterdir()] == [".out.tmp"]  # what SIGKILL leaves
    code, text = strasnet("generate", str(tmp_path / "out"), "--frames", "3", "--size", "16x20", "--no-preview")
    assert code == 0, text
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # the next writer removed it


def test_a_multirun_starts_from_a_plain_shell(good, tmp_path):
    """hydra.sweep.dir's default goes through paths.root_dir, which once needed Hydra's config
    before the launcher had it: `strasnet fit -m` and `strasnet cv` failed unless given a folder."""
    env = {k: v for k, v in os.environ.items() if k != "STRASNET_ROOT"}
    env["PYTHONPATH"] = str(Path(__file__).parents[1] / "src")
    res = subprocess.run([sys.executable, "-m", "strasnet.cli", "fit", "-m", "stage=baseline", f"data.root={good['ds']}",
                          *SMOKE, "tolerance=0.1,0.2"], cwd=tmp_path, capture_output=True, text=True, env=env,
                         timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    (sweep,) = list((tmp_path / "logs" / "fit" / "multiruns").iterdir())
    assert (sweep / "0" / "fit.json").is_file() and (sweep / "1" / "fit.json").is_file()


def test_a_programming_error_keeps_its_traceback():
    from strasnet.cli import describe_error
    from strasnet.data.format import DatasetError
    from strasnet.errors import Interrupted, UsageError

    assert describe_error(RuntimeError("a bug")) is None and describe_error(KeyError("x")) is None
    assert describe_error(TypeError("a bug")) is None and describe_error(ValueError("a bug")) is None
    assert describe_error(DatasetError("/d", "frames.csv row 3: bad")) == ("/d: frames.csv row 3: bad", 1)
    assert describe_error(UsageError("--size 0x0: ...")) == ("--size 0x0: ...", 2)
    assert describe_error(Interrupted(signal.SIGTERM))[1] == 143
    assert describe_error(OSError(28, "No space left on device", "/full/x.png")) == (
        "/full/x.png: No space left on device", 1)


def test_a_full_disk_during_a_checkpoint_save_is_one_line_and_leaves_no_partial_file(good, tmp_path, monkeypatch):
    import torch

    def full(obj, f, *args, **kwargs):
        f.write(b"partial")
        raise OSError(28, "No space left on device", str(getattr(f, "name", "")))

    monkeypatch.setattr(torch, "save", full)
    run = tmp_path / "run"
    code, text = strasnet("fit", "stage=baseline", f"data.root={good['ds']}", f"hydra.run.dir={run}", *SMOKE)
    assert_clean(code, text, 1, "No space left on device")
    assert not list(run.rglob("*.tmp-*")) and not list(run.rglob("*.ckpt"))
    assert (run / "train.log").is_file() and (run / "csv" / "metrics.csv").is_file()  # training began: kept
