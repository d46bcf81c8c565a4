"""Shared fixtures: tiny datasets written with the real writer (``strasnet.data.format``).

``make_dataset(root, n=12, size=(32, 40), days=2, with_k=True, with_masks=True)`` writes random
images, rectangular masks and kinematics (k uniform in the robot's ranges, k_s = k + the robot's
noise) and returns the root. ``tiny_dataset`` is one such dataset in ``tmp_path``.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

# One intra-op thread for the whole suite and the CLI subprocesses it starts: on a 2-core machine
# with anything else running, torch's 2 threads contend and a test runs 10-20x slower (measured:
# the same smoke fit took 137 s with 2 threads under load and 8.6 s with 1).
os.environ.setdefault("OMP_NUM_THREADS", "1")
# The fit score's ONNX graphs (strasnet.inference.fit_graph) are cached for the suite's run only,
# never in the user's cache; the CLI subprocesses inherit it.
os.environ["STRASNET_CACHE"] = tempfile.mkdtemp(prefix="strasnet-test-cache-")
atexit.register(shutil.rmtree, os.environ["STRASNET_CACHE"], True)

from pathlib import Path  # noqa: E402
from typing import Sequence

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from strasnet.data.format import DatasetWriter, make_meta  # noqa: E402
from strasnet.robot.config import Robot, default_robot  # noqa: E402

torch.set_num_threads(1)

# Split of the j-th frame of a day: every day with 3 or more frames has train, val and test.
SPLIT_CYCLE = ("train", "val", "test", "train", "train", "train")


def write_random_dataset(
    root: str | Path,
    n: int = 12,
    size: tuple[int, int] = (32, 40),
    days: int | Sequence[int | str] = 2,
    with_k: bool = True,
    with_masks: bool | str = True,
    seed: int = 0,
    robot: Robot | None = None,
    overwrite: bool = False,
    name: str = "tiny",
) -> Path:
    """Write a random dataset; ``days`` is a count (days 1..days) or the day labels.

    ``with_masks``: True for every frame, ``"test"`` for test frames only, False for none. Frames
    are spread over the days in contiguous blocks; each day's frames cycle through SPLIT_CYCLE.
    """
    robot = robot or default_robot()
    rng = np.random.default_rng(seed)
    labels = list(range(1, days + 1)) if isinstance(days, int) else list(days)
    h, w = size
    lo, hi = robot.joints.lower, robot.joints.upper
    meta = make_meta(name, robot, size, source={"generator": "tests/conftest.py", "seed": seed})
    per_day = np.array_split(np.arange(n), len(labels))
    with DatasetWriter(root, meta, overwrite=overwrite) as writer:
        for day, frames in zip(labels, per_day):
            for j, _ in enumerate(frames):
                split = SPLIT_CYCLE[j % len(SPLIT_CYCLE)]
                image = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
                k = rng.uniform(lo, hi)
                ks = k + rng.normal(size=k.shape) * robot.joints.noise_sigma
                masks = None
                if with_masks is True or (with_masks == "test" and split == "test"):
                    masks = np.zeros((len(robot.instruments), h, w), dtype=bool)
                    for m in masks:
                        y0, x0 = rng.integers(0, h // 2), rng.integers(0, w // 2)
                        dy, dx = rng.integers(2, h // 2), rng.integers(2, w // 2)
                        m[y0 : y0 + dy, x0 : x0 + dx] = True
                writer.add(image, ks, day, split, k=k if with_k else None, masks=masks)
    return Path(root)


@pytest.fixture
def make_dataset():
    """Factory: ``make_dataset(root, n=12, size=(32, 40), days=2, with_k=True, with_masks=True,
    seed=0, robot=None)`` -> root Path."""
    return write_random_dataset


@pytest.fixture
def tiny_dataset(tmp_path, make_dataset) -> Path:
    """A 12-frame, 32 x 40, two-day dataset with k and masks everywhere."""
    return make_dataset(tmp_path / "tiny")


# Tiny fits through the real CLI, shared by the checkpoint and model-file tests (one per session).
TINY_FIT = ["experiment=smoke", "trainer.max_epochs=1", "trainer.limit_train_batches=2", "trainer.limit_val_batches=1",
            "regressor.cut=layer1", "regressor.head_channels=8", "regressor.head_hidden=[8,8]"]


def _fit(run_dir: Path, *overrides: str) -> dict:
    import json

    from typer.testing import CliRunner

    from strasnet.cli import app

    res = CliRunner().invoke(app, ["fit", *TINY_FIT, *overrides, f"hydra.run.dir={run_dir}"])
    assert res.exit_code == 0, res.output
    return json.loads((run_dir / "fit.json").read_text())


@pytest.fixture(scope="session")
def tiny_runs(tmp_path_factory) -> dict:
    """fit.json of an inpainting stage, BSupK_s, BSupSoftK_s (t = 0.1) and ours on a random
    24-frame dataset (``data``), each in its own run folder under ``base``."""
    base = tmp_path_factory.mktemp("runs")
    data = write_random_dataset(base / "data", n=24)
    d = ["data=semisynthetic", f"data.root={data}"]
    inpaint = _fit(base / "inpaint", "stage=inpaint", f"data.images={data / 'images'}", "data.root=null",
                   "stage.task.base=8", "stage.task.depth=2", "stage.task.w_perceptual=0")
    out = {"data": data, "base": base, "inpaint": inpaint}
    out["bsup_ks"] = _fit(base / "bsup_ks", "stage=baseline", *d, "tolerance=0")
    out["bsup_soft_ks"] = _fit(base / "bsup_soft_ks", "stage=baseline", *d, "tolerance=0.1")
    out["ours"] = _fit(base / "ours", "stage=bottleneck", *d, f"stage.task.inpaint_ckpt={inpaint['best_ckpt']}",
                       "stage.task.decoder_base=4", "stage.task.decoder_depth=2", "stage.task.perceptual_backbone=none")
    return out


@pytest.fixture(scope="session")
def smoke_bench(tmp_path_factory) -> Path:
    """One seed (3) of the protocol on the smoke experiment through the accuracy benchmark, its
    report written beside the seed folder: ``<work>/seed3/`` and ``<work>/rep/bench-accuracy.*``.
    Read-only for its users (the end-to-end benchmark test, the ceiling's tests)."""
    from strasnet.bench import accuracy

    work = tmp_path_factory.mktemp("smoke_bench")
    accuracy.bench(seeds=[3], experiment="smoke", work=work, out=work / "rep", name="bench-accuracy")
    return work
