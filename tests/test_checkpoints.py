"""Checkpoints describe themselves and load on their own (``weights_only=True``), a stage or method
that does not match the command is a one-line error, and strasnet 0.1 files still load.

The reference values of the 0.1 files (``tests/data/checkpoints_v0/expected.pt``) were computed by
strasnet 0.1 itself, on the files as they are committed (made by ``strasnet fit experiment=smoke``
at 32 x 40 with a ResNet-18 trunk cut after layer1 and a pixel L_r; optimiser states removed to keep
them small).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from strasnet.cli import app
from strasnet.tasks.baseline import BaselineTask
from strasnet.tasks.bottleneck import BottleneckTask
from strasnet.tasks.checkpoint import CheckpointError, load_regressor, read_checkpoint
from strasnet.tasks.registry import load_task

V0 = Path(__file__).parent / "data" / "checkpoints_v0"
runner = CliRunner()
pytestmark = pytest.mark.filterwarnings("ignore")


def cli(*args: str):
    return runner.invoke(app, list(args))


@pytest.fixture(scope="module")
def runs(tiny_runs):
    return tiny_runs
def test_every_checkpoint_says_what_it_is(runs):
    for method, task in (("bsup_ks", "BaselineTask"), ("bsup_soft_ks", "BaselineTask"), ("ours", "BottleneckTask")):
        meta = torch.load(runs[method]["best_ckpt"], map_location="cpu", weights_only=True)["strasnet"]
        assert meta["task"] == task and meta["method"] == method and meta["format"] == 2
        assert meta["tolerance"] == (0.0 if method == "bsup_ks" else 0.1)
        assert meta["robot"] == "stras" and meta["image_size"] == [32, 40] and meta["strasnet_version"]
    meta = torch.load(runs["inpaint"]["best_ckpt"], map_location="cpu", weights_only=True)["strasnet"]
    assert meta["task"] == "InpaintTask" and "method" not in meta


def test_bottleneck_checkpoint_loads_without_the_inpainting_file(runs, tmp_path):
    """The issue of strasnet 0.1: the bottleneck re-read inpaint_ckpt at construction."""
    ckpt = tmp_path / "ours.ckpt"
    shutil.copy(runs["ours"]["best_ckpt"], ckpt)
    moved = tmp_path / "elsewhere.ckpt"
    inpaint = Path(runs["inpaint"]["best_ckpt"])
    state = torch.load(inpaint, map_location="cpu", weights_only=True)["state_dict"]
    shutil.move(inpaint, moved)
    try:
        task = BottleneckTask.load_from_checkpoint(ckpt, map_location="cpu", weights_only=True).eval()
    finally:
        shutil.move(moved, inpaint)
    for key, value in state.items():  # beta's weights travelled inside the bottleneck's file
        if key.startswith("backgroundizer.inpainter."):
            assert torch.equal(task.model.beta.inpainter.state_dict()[key.removeprefix("backgroundizer.inpainter.")], value)
    x = torch.rand(2, 3, 32, 40)
    ks = task.robot.joints.denormalise(torch.rand(2, 6))
    with torch.no_grad():
        out = task.model(x, ks)
    assert out.k_hat.shape == (2, 6) and out.m_hat.shape == (2, 2, 32, 40)
    assert out.x_b.shape == out.x_hat.shape == (2, 3, 32, 40)
    # psi inside the model is the one evaluation reads (the EMA's average of the fit)
    net, meta = load_regressor(ckpt)
    with torch.no_grad():
        assert torch.equal(net(x), task.model.psi(x))


def test_test_names_the_row_by_the_checkpoint(runs, tmp_path):
    """A t = 0.1 baseline tested with `tolerance=0` on the command line is still BSupSoftK_s."""
    out = tmp_path / "t"
    res = cli("test", "experiment=smoke", "stage=baseline", "data=semisynthetic", f"data.root={runs['data']}",
              "tolerance=0", f"ckpt={runs['bsup_soft_ks']['best_ckpt']}", f"hydra.run.dir={out}")
    assert res.exit_code == 0, res.output
    results = json.loads((out / "results.json").read_text())
    assert list(results["methods"]) == ["raw_ks", "bsup_soft_ks"]
    assert results["sources"]["bsup_soft_ks"]["task"] == "BaselineTask"


@pytest.mark.parametrize(
    "args, expected",
    [
        (["stage=bottleneck", "ckpt={bsup_soft_ks}"],
         "best-000.ckpt is a BSupSoftK_s checkpoint (BaselineTask, t=0.1); stage=bottleneck expects a BottleneckTask"),
        (["stage=baseline", "ckpt={ours}"],
         "best-000.ckpt is an ours checkpoint (BottleneckTask, t=0.1); stage=baseline expects a BaselineTask"),
        (["stage=physical", "ckpt={inpaint}"],
         "best-000.ckpt is an InpaintTask checkpoint; stage=physical expects a PhysicalModuleTask"),
        (["stage=evaluate", "stage.task.methods.ours={bsup_ks}"],
         "best-000.ckpt is a BSupK_s checkpoint (BaselineTask, t=0); stage.task.methods.ours expects an ours checkpoint"),
    ],
)
def test_a_checkpoint_of_another_stage_is_a_one_line_error(runs, tmp_path, args, expected):
    paths = {k: runs[k]["best_ckpt"] for k in ("bsup_ks", "bsup_soft_ks", "ours", "inpaint")}
    res = subprocess.run(
        [sys.executable, "-m", "strasnet.cli", "test", "experiment=smoke", "data=semisynthetic", f"data.root={runs['data']}",
         *(a.format(**paths) for a in args), f"hydra.run.dir={tmp_path / 'r'}"],
        capture_output=True, text=True, timeout=300,
    )
    assert res.returncode == 1, res.stderr[-2000:]
    assert f"error: {expected}" in res.stderr and "Traceback" not in res.stderr, res.stderr[-2000:]


@pytest.mark.parametrize("content", [None, b"", b"not a checkpoint at all\n", "truncated"])
def test_unreadable_checkpoints_name_the_file(tmp_path, content):
    path = tmp_path / "bad.ckpt"
    if content == "truncated":
        path.write_bytes((V0 / "bsup_ks.ckpt").read_bytes()[:5000])
    elif content is not None:
        path.write_bytes(content)
    with pytest.raises(CheckpointError, match=r"checkpoint .*bad\.ckpt: "):
        read_checkpoint(path)


# --------------------------------------------------------------------------- strasnet 0.1 files


def test_v0_regressors_give_the_outputs_of_strasnet_0_1():
    expected = torch.load(V0 / "expected.pt", weights_only=True)
    for method in ("bsup_ks", "ours"):
        net, meta = load_regressor(V0 / f"{method}.ckpt")
        assert meta["method"] == method and meta["format"] == 1
        with torch.no_grad():  # recorded on another CPU: float32 kernels may differ there by an ulp
            torch.testing.assert_close(net(expected["x"]), expected[method], rtol=0, atol=1e-6)


def test_v0_bottleneck_loads_whole_and_reconstructs_as_before():
    expected = torch.load(V0 / "expected.pt", weights_only=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        task = load_task(V0 / "ours.ckpt", expected="BottleneckTask")
    recorded = torch.load(V0 / "ours.ckpt", weights_only=True)["hyper_parameters"]["inpaint_ckpt"]
    if not Path(recorded).is_file():  # the inpainting file the fit read is gone: say what is assumed
        assert any("0.1 defaults" in str(w.message) for w in caught)
    with torch.no_grad():
        out = task.model(expected["x"], expected["ks"])
    # Recorded on another CPU, whose float32 kernels may differ by an ulp. The renderer's sharp
    # sigmoid edge turns an ulp of k_hat (3e-8) into up to ~2e-4 of m_hat at edge pixels; a wrongly
    # loaded psi would move k_hat, and so m_hat, by orders of magnitude more.
    for key, atol in (("k_hat", 1e-6), ("m_hat", 1e-3), ("x_b", 1e-6), ("x_hat", 1e-6)):
        torch.testing.assert_close(getattr(out, key), expected[key], rtol=0, atol=atol, msg=key)
    baseline = load_task(V0 / "bsup_ks.ckpt")
    assert isinstance(baseline, BaselineTask) and baseline.method == "bsup_ks"


def test_v0_checkpoints_test_through_the_cli(tmp_path, make_dataset):
    data = make_dataset(tmp_path / "data")
    out = tmp_path / "eval"
    res = cli("test", "experiment=smoke", "stage=evaluate", "data=semisynthetic", f"data.root={data}",
              f"stage.task.methods.bsup_ks={V0 / 'bsup_ks.ckpt'}", f"stage.task.methods.ours={V0 / 'ours.ckpt'}",
              "stage.task.iou_renderer=analytic", f"hydra.run.dir={out}")
    assert res.exit_code == 0, res.output
    assert list(json.loads((out / "results.json").read_text())["methods"]) == ["raw_ks", "bsup_ks", "ours"]
