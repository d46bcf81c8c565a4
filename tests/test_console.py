"""A fit's console shows strasnet's lines, the progress bars and the model summary: no warning
known to be harmless and no Lightning INFO line (``strasnet --verbose`` shows both); the run's
train.log keeps them either way. Through the real command line, in a child process (its own
stderr, warnings and logging)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from strasnet.console import KNOWN_WARNINGS, QuietConsole

SRC = Path(__file__).resolve().parents[1] / "src"
LIGHTNING_INFO = "GPU available:"  # a line Lightning logs at INFO in every fit
INFERRED = "Trying to infer the `batch_size`"  # every step's log names its batch size: never printed


def fit(run_dir: Path, data: Path, *options: str) -> str:
    """`strasnet [OPTIONS] fit` of a tiny baseline: its stdout and stderr together."""
    env = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    env.pop("STRASNET_VERBOSE", None)
    args = [sys.executable, "-m", "strasnet.cli", *options, "fit", "experiment=smoke", "stage=baseline",
            f"data.root={data}", "logger=csv", "trainer.max_epochs=1", "trainer.limit_train_batches=2",
            "trainer.limit_val_batches=1", "trainer.precision=32", f"hydra.run.dir={run_dir}"]
    res = subprocess.run(args, capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    return res.stdout + res.stderr


def known_in(text: str) -> set[str]:
    return {name for name, pattern in KNOWN_WARNINGS.items() if re.search(pattern, text)}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from conftest import write_random_dataset

    base = tmp_path_factory.mktemp("console")
    data = write_random_dataset(base / "data", n=12)
    return {mode: (fit(base / mode, data, *opts), (base / mode / "train.log").read_text())
            for mode, opts in (("quiet", ()), ("verbose", ("--verbose",)))}


def test_the_console_is_quiet_and_the_log_keeps_everything(runs):
    console, log = runs["quiet"]
    assert "fit done" in console  # strasnet's own lines stay
    assert known_in(console) == set() and LIGHTNING_INFO not in console
    assert "py.warnings" not in console, console  # no other warning either
    assert LIGHTNING_INFO in log and known_in(log)  # e.g. Lightning's LeafSpec deprecation


def test_verbose_shows_what_the_log_has(runs):
    console, log = runs["verbose"]
    assert LIGHTNING_INFO in console
    assert known_in(console) == known_in(log) != set()


def test_the_batch_size_is_never_guessed(runs):
    assert all(INFERRED not in text for pair in runs.values() for text in pair)


def test_the_filter_drops_only_known_warnings_and_lightning_info(monkeypatch):
    import logging

    monkeypatch.delenv("STRASNET_VERBOSE", raising=False)

    def record(name, level, msg):
        return logging.LogRecord(name, level, __file__, 1, msg, None, None)

    quiet = QuietConsole()
    assert not quiet.filter(record("py.warnings", logging.WARNING, "x.py:1: UserWarning: Found 80 module(s) in "
                                   "eval mode at the start of training. This may lead to ..."))
    assert quiet.filter(record("py.warnings", logging.WARNING, "x.py:1: UserWarning: something else"))
    assert not quiet.filter(record("lightning.pytorch.utilities.rank_zero", logging.INFO, "GPU available: False"))
    assert quiet.filter(record("lightning.pytorch.utilities.rank_zero", logging.WARNING, "a real warning"))
    assert quiet.filter(record("strasnet", logging.INFO, "fit done"))
    monkeypatch.setenv("STRASNET_VERBOSE", "1")
    assert quiet.filter(record("lightning.pytorch.utilities.rank_zero", logging.INFO, "GPU available: False"))
