"""A fit killed at a step and resumed ends as the uninterrupted fit (docs/reliability.md):
same metrics, bit-identical tensors in last.ckpt, the metric history continued; SIGTERM and
SIGINT stop it cleanly (exit 143 / 130, fit.json "interrupted", a usable last.ckpt).

The fits are real `strasnet fit` processes on a tiny dataset; the signal is sent by the fit to
itself at a given step (tests/helpers/kill.py), as a scheduler or a user would.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

HERE = Path(__file__).parent
# 4 epochs of 4 steps (27 train frames, batch 8); the EMA and the CSV history included.
FIT = ["fit", "stage=baseline", "experiment=smoke", "trainer.max_epochs=4", "logger=csv",
       "~callbacks.rich_progress_bar", "~callbacks.rich_model_summary"]


def fit(*args: str, kill: dict | None = None) -> subprocess.CompletedProcess:
    extra = [f"+callbacks.kill.{k}={v}" for k, v in (kill or {}).items()]
    if kill:
        extra.insert(0, "+callbacks.kill._target_=helpers.kill.KillAt")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE.parent / "src"), str(HERE)])}
    return subprocess.run([sys.executable, "-m", "strasnet.cli", *FIT, *args, *extra], capture_output=True,
                          text=True, timeout=600, env=env)


# Left out of the comparison: best_k_models (paths of files: they name the run) and ModelCheckpoint's
# current_score, the score of its last improvement, which Lightning's ModelCheckpoint.load_state_dict
# does not restore (lightning 2.6): a fit resumed after its last improvement holds None there. It
# decides nothing after a resume (best_model_score and kth_value are restored and compared).
SKIPPED_KEYS = ("best_k_models", "current_score")


def tensors(obj, prefix="") -> dict[str, torch.Tensor]:
    """Every tensor of a checkpoint by its path, but for SKIPPED_KEYS."""
    if isinstance(obj, dict):
        return {k: v for key, val in obj.items() if str(key) not in SKIPPED_KEYS
                for k, v in tensors(val, f"{prefix}/{key}").items()}
    if isinstance(obj, (list, tuple)):
        return {k: v for i, val in enumerate(obj) for k, v in tensors(val, f"{prefix}/{i}").items()}
    return {prefix: obj} if isinstance(obj, torch.Tensor) else {}


def compare(a: Path, b: Path) -> tuple[int, float]:
    """(number of tensors, largest absolute difference) between two runs' last.ckpt; fails on
    differing metrics or tensor sets."""
    ta = tensors(torch.load(a / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True))
    tb = tensors(torch.load(b / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True))
    assert ta.keys() == tb.keys()
    worst = max(((x.double() - tb[k].double()).abs().max().item() if x.numel() else 0.0) for k, x in ta.items())
    ja, jb = (json.loads((r / "fit.json").read_text()) for r in (a, b))
    assert ja["metrics"] == jb["metrics"] and ja["global_step"] == jb["global_step"]
    assert ja["best_score"] == jb["best_score"] and Path(ja["best_ckpt"]).name == Path(jb["best_ckpt"]).name
    return len(ta), worst


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    sys.path.insert(0, str(HERE))
    from conftest import write_random_dataset

    root = tmp_path_factory.mktemp("resume")
    ds = write_random_dataset(root / "ds", n=40, days=1)
    res = fit(f"data.root={ds}", f"hydra.run.dir={root / 'A'}")
    assert res.returncode == 0, res.stderr[-3000:]
    return root, ds


@pytest.mark.parametrize("kill", [
    {"step": 14, "signum": int(signal.SIGKILL)},  # mid-epoch 3
    {"step": 8, "signum": int(signal.SIGKILL), "when": "write"},  # while the epoch-1 checkpoint is written
], ids=["sigkill-mid-epoch", "sigkill-during-checkpoint-write"])
def test_a_killed_fit_resumes_to_the_same_weights(uninterrupted, kill):
    root, ds = uninterrupted
    run = root / f"B-{kill['step']}-{kill.get('when', 'batch')}"
    res = fit(f"data.root={ds}", f"hydra.run.dir={run}", kill=kill)
    assert res.returncode == -signal.SIGKILL
    torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)  # loads
    res = fit(f"data.root={ds}", f"resume={run}")
    assert res.returncode == 0, res.stderr[-3000:]
    n, worst = compare(root / "A", run)
    assert n > 200 and worst == 0.0
    assert (run / "csv" / "metrics.csv").read_text() == (root / "A" / "csv" / "metrics.csv").read_text()
    names = sorted(p.name for p in (run / "checkpoints").iterdir())
    assert names == sorted(p.name for p in (root / "A" / "checkpoints").iterdir())  # no stale best-*, no .tmp


@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)], ids=["sigterm", "sigint"])
def test_sigterm_and_sigint_stop_cleanly_and_resume(uninterrupted, signum, code):
    root, ds = uninterrupted
    run = root / f"T-{int(signum)}"
    res = fit(f"data.root={ds}", f"hydra.run.dir={run}", kill={"step": 10, "signum": int(signum)})
    assert res.returncode == code, res.stderr[-3000:]
    assert "Traceback" not in res.stderr
    assert f"error: fit interrupted by {signal.Signals(signum).name} at step 10" in res.stderr
    summary = json.loads((run / "fit.json").read_text())
    assert summary["status"] == "interrupted" and summary["global_step"] == 10
    last = torch.load(summary["last_ckpt"], map_location="cpu", weights_only=True)
    assert last["global_step"] == 8  # the end of epoch 1
    res = fit(f"data.root={ds}", "resume=auto", f"hydra.run.dir={run}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert json.loads((run / "fit.json").read_text())["status"] == "finished"
    assert compare(root / "A", run)[1] == 0.0


def test_a_fresh_fit_refuses_a_folder_with_another_fits_checkpoints(uninterrupted):
    root, ds = uninterrupted
    res = fit(f"data.root={ds}", f"hydra.run.dir={root / 'A'}")
    assert res.returncode == 1 and "already holds checkpoints of another fit" in res.stderr
    assert "resume=auto" in res.stderr and "Traceback" not in res.stderr


def test_sigterm_during_cv_stops_the_fold_cleanly(tmp_path):
    from strasnet.data.generate import generate_dataset

    data = generate_dataset(tmp_path / "data", frames=24, seed=11, size=(32, 40), days=3, progress=False)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE.parent / "src"), str(HERE)])}
    res = subprocess.run(
        [sys.executable, "-m", "strasnet.cli", "cv", "data=invivo", f"data.root={data}", "experiment=smoke",
         "trainer.max_epochs=1", "trainer.limit_train_batches=2", "trainer.limit_val_batches=1", "logger=csv",
         "~callbacks.rich_progress_bar", "~callbacks.rich_model_summary", f"hydra.sweep.dir={tmp_path / 'cv'}",
         "+callbacks.kill._target_=helpers.kill.KillAt", "+callbacks.kill.step=1", "+callbacks.kill.signum=15"],
        capture_output=True, text=True, timeout=600, env=env)
    assert res.returncode == 143 and "Traceback" not in res.stderr, res.stderr[-3000:]
    assert "error: fit interrupted by SIGTERM at step 1" in res.stderr
    (summary,) = list((tmp_path / "cv").rglob("fit.json"))
    assert json.loads(summary.read_text())["status"] == "interrupted"


def test_a_sigint_that_lands_in_a_destructor_still_stops_the_fit():
    """Raised where it lands, a KeyboardInterrupt inside ``__del__`` is printed and swallowed;
    during a fit the SIGINT only marks itself pending, the Interruption callback raises it at the
    next batch boundary, and a second SIGINT raises at once."""
    from strasnet.errors import signals_to_lightning, sigint_pending
    from strasnet.tasks.interrupt import Interruption

    class SignalsWhenCollected:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGINT)

    callback = Interruption()
    # what was there before comes back (a shell's background job starts with SIGINT ignored)
    before = signal.getsignal(signal.SIGINT)
    with signals_to_lightning():
        callback.on_train_batch_start(None, None, None, 0)  # nothing pending: returns
        SignalsWhenCollected()  # collected at once: the signal arrives inside __del__
        assert sigint_pending[0]
        with pytest.raises(KeyboardInterrupt):
            callback.on_train_batch_start(None, None, None, 1)
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
    assert not sigint_pending[0] and signal.getsignal(signal.SIGINT) is before
