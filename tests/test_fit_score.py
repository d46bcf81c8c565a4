"""The model file's decoder part (`strasnet export --with-decoder`) and the fit score: the same
reconstruction as the task's bottleneck from the file alone, the training's L_r per frame, and a
lower score for the true joints than for wrong ones where an analytic setup makes that certain."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torch import nn
from typer.testing import CliRunner

import strasnet.losses.perceptual as perceptual
from strasnet.cli import app
from strasnet.inference.fit_score import FitScorer
from strasnet.inference.model_file import export_model, load_model
from strasnet.losses.perceptual import PerceptualLoss
from strasnet.models.backgroundizer import Backgroundizer
from strasnet.models.rho import AnalyticRho
from strasnet.robot.config import default_robot
from strasnet.tasks.bottleneck import BottleneckTask
from strasnet.tasks.checkpoint import CheckpointError
from strasnet.tasks.registry import load_task

pytestmark = pytest.mark.filterwarnings("ignore")
TINY_PSI = {"backbone": "resnet18", "cut": "layer1", "weights": None, "head_channels": 8, "head_hidden": [8, 8]}


def _frames(robot, b=3, size=(32, 40), seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(b, 3, *size, generator=g)
    ks = torch.as_tensor(robot.joints.denormalise(torch.rand(b, robot.n_joints, generator=g).numpy()), dtype=torch.float32)
    return x, ks


def test_with_decoder_round_trip_from_the_file_alone(tiny_runs, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(Path(tiny_runs["ours"]["best_ckpt"]).parent, run / "checkpoints")
    ckpt = run / "checkpoints" / Path(tiny_runs["ours"]["best_ckpt"]).name
    res = CliRunner().invoke(app, ["export", str(ckpt), str(tmp_path / "m.pt"), "--with-decoder"])
    assert res.exit_code == 0, res.output
    task = load_task(ckpt)
    x, ks = _frames(task.robot)
    with torch.no_grad():
        expected = task.model(x, ks)
        expected_lr = task.loss_r(expected.x_hat, x)
    shutil.rmtree(run)  # no checkpoint, no run folder: the file alone
    content = torch.load(tmp_path / "m.pt", map_location="cpu", weights_only=True)
    assert content["version"] == 1 and content["decoder"]["phi"]["base"] == 4
    psi, _, content = load_model(tmp_path / "m.pt")
    scorer = FitScorer.from_model(content)
    with torch.no_grad():
        k_hat = psi(x)
    assert torch.equal(k_hat, expected.k_hat)
    x_b, m_hat, x_hat = scorer.reconstruct(x, k_hat, ks)
    assert torch.equal(x_b, expected.x_b) and torch.equal(m_hat, expected.m_hat) and torch.equal(x_hat, expected.x_hat)
    scores = scorer.score(x, k_hat, ks)
    assert scores.shape == (3,) and torch.allclose(scores.mean(), expected_lr, rtol=1e-5, atol=0)
    with pytest.raises(ValueError, match=r"must be \(B, 3, 32, 40\)"):
        scorer.score(torch.rand(1, 3, 64, 80), k_hat[:1])


def test_gamma_travels_in_the_file_and_no_imagenet_file_is_read(tmp_path, monkeypatch):
    """A bottleneck with a perceptual L_r (EfficientNet-Lite0 features; here its random network, as
    a fit with perceptual_weights=null trains against): the file carries Gamma, scoring reads no
    weights file, and the per-frame scores average to the task's own L_r."""
    robot = default_robot()
    task = BottleneckTask(robot.to_dict(), [32, 40], regressor=TINY_PSI, decoder_base=4, decoder_depth=2,
                          perceptual_backbone="efficientnet_lite0", perceptual_weights=None,
                          backgroundizer={"base": 8, "depth": 2, "grid": [6, 8], "expansion": "uncertainty"}).eval()
    torch.save({"hyper_parameters": dict(task.hparams), "state_dict": task.state_dict(), "strasnet": task.describe()},
               tmp_path / "b.ckpt")
    export_model(tmp_path / "b.ckpt", tmp_path / "m.pt", with_decoder=True)

    real = perceptual.resolve_weights

    def no_files(backbone, weights):  # resolve_weights(_, None) is "no file" and reads nothing
        if weights is not None:
            raise AssertionError(f"the fit score asked for a pretrained-weights file ({weights})")
        return real(backbone, weights)

    monkeypatch.setattr(perceptual, "resolve_weights", no_files)
    psi, _, content = load_model(tmp_path / "m.pt")
    assert content["decoder"]["loss_r"]["weights"] is None  # says the fit's Gamma was random
    scorer = FitScorer.from_model(content)
    x, ks = _frames(robot)
    torch.manual_seed(0)  # beta's uncertainty expansion samples k_s noise; the scorer seeds 0 too
    with torch.no_grad():
        out = task.model(x, ks)
        expected = task.loss_r(out.x_hat, x)
    s = scorer.score(x, out.k_hat, ks)
    assert torch.allclose(s.mean(), expected, rtol=1e-5, atol=0)
    assert torch.equal(s, scorer.score(x, out.k_hat, ks))  # deterministic despite the sampling
    assert scorer.loss.extractor is not None
    for key, value in task.loss_r.state_dict().items():
        assert torch.equal(scorer.loss.state_dict()[key], value)


def test_per_frame_loss_is_each_frame_alone():
    pred, target = torch.rand(4, 3, 16, 20), torch.rand(4, 3, 16, 20)
    for loss in (PerceptualLoss("none"), PerceptualLoss("none", pixel="l1"), PerceptualLoss("none", pixel_weight=5.0)):
        per = loss.per_frame(pred, target)
        assert torch.allclose(per.mean(), loss(pred, target))
        assert torch.allclose(per[2], loss(pred[2:3], target[2:3]))


def test_a_baseline_has_no_decoder(tiny_runs, tmp_path):
    out = tmp_path / "m.pt"
    res = subprocess.run([sys.executable, "-m", "strasnet.cli", "export", tiny_runs["bsup_ks"]["best_ckpt"], str(out),
                          "--with-decoder"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 1, res.stderr
    assert "--with-decoder:" in res.stderr and "only a BottleneckTask checkpoint" in res.stderr
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1 and not out.exists()


def test_a_model_file_without_decoder_stays_valid_but_has_no_fit_score(tiny_runs, tmp_path):
    path = export_model(tiny_runs["ours"]["best_ckpt"], tmp_path / "plain.pt")  # version 1, no decoder
    _, _, content = load_model(path)
    assert "decoder" not in content and content["version"] == 1
    with pytest.raises(CheckpointError, match="carries no decoder.*--with-decoder") as e:
        FitScorer.from_model(content, str(path))
    assert "\n" not in str(e.value) and str(path) in str(e.value)


# ---------------------------------------------------------------- an analytic bottleneck

BACK, TOOL = 0.2, 0.9  # grey levels of the background and of the instruments


class PerfectInpainter(nn.Module):
    """Knows the background is uniform: fills the hole with it."""

    def inpaint(self, image, hole):
        return image * (1 - hole) + BACK * hole


class Compositor(nn.Module):
    """phi that paints the masks' instruments onto x_b: exact for this scene."""

    def forward(self, m_hat, x_b):
        u = m_hat.amax(1, keepdim=True)  # (B, 1, H, W)
        return x_b * (1 - u) + TOOL * u


def test_the_true_joints_fit_better_than_wrong_ones():
    robot, size = default_robot(), (48, 64)
    rho = AnalyticRho(robot, size, sharpness=8.0)
    beta = Backgroundizer(robot, size, PerfectInpainter(), grid=(6, 8))
    scorer = FitScorer(robot, rho, beta, Compositor(), PerceptualLoss("none"))
    k_true = torch.full((1, robot.n_joints), 0.5)
    u = rho.renderer.hard(torch.as_tensor(robot.joints.denormalise(k_true.numpy()))).float().amax(1, keepdim=True)
    assert u.mean() > 0.02  # the instruments are in view
    x = (BACK * (1 - u) + TOOL * u).expand(1, 3, *size)  # the frame the true joints make
    k_wrong = k_true.clone()
    k_wrong[0, robot.joints.kinds.index("t")] += 0.3  # one instrument pushed in by 30 % of its range
    k_wrong[0, [i for i, kind in enumerate(robot.joints.kinds) if kind == "r"]] += 0.25  # both rolled
    ks = torch.as_tensor(robot.joints.denormalise(k_true.numpy()), dtype=torch.float32)
    for given in (ks, None):  # with the measured joints, and with beta fed the prediction
        true, wrong = scorer.score(x, k_true, given), scorer.score(x, k_wrong, given)
        assert true.item() < 0.1 * wrong.item(), (given, true, wrong)
        # predict's score, over the background's own loss: near 0 for the true joints, not for wrong ones
        rel_true, rel_wrong = scorer.relative(x, k_true, given), scorer.relative(x, k_wrong, given)
        assert rel_true.item() < 0.05 and rel_wrong.item() > 0.3, (given, rel_true, rel_wrong)


def test_a_bottleneck_fit_writes_its_model_file_with_the_decoder(tiny_runs):
    """<run>/model.pt of a bottleneck fit carries rho, beta and phi: predict's fit score works from it."""
    _, _, content = load_model(tiny_runs["ours"]["model_file"])
    assert "decoder" in content
    scorer = FitScorer.from_model(content)
    x = torch.rand(2, 3, 32, 40)
    assert scorer.relative(x, torch.full((2, 6), 0.5)).shape == (2,)
    for baseline in ("bsup_ks", "bsup_soft_ks"):
        assert "decoder" not in load_model(tiny_runs[baseline]["model_file"])[2]
