"""Regressor psi: shapes, head independence, the trunk against torchvision, gradients, weights."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torchvision import models as tvm

from strasnet.models.pretrained import PretrainedWeightsNotFound, load_matching
from strasnet.models.regressor import Regressor, RegressorConfigError

H, W = 64, 80


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


def _images(b: int = 2) -> torch.Tensor:
    return torch.rand(b, 3, H, W)


def _randomise_bn_stats(net: torch.nn.Module) -> None:
    """Non-trivial running statistics, so an eval-mode comparison exercises every BN buffer."""
    g = torch.Generator().manual_seed(1)
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.copy_(0.1 * torch.randn(m.num_features, generator=g))
            m.running_var.copy_(0.5 + torch.rand(m.num_features, generator=g))


def _torchvision_front(net: tvm.ResNet, image: torch.Tensor, cut: str) -> torch.Tensor:
    """torchvision's own ResNet run by hand up to ``cut``, with torchvision's ImageNet preprocessing."""
    tf = tvm.ResNet18_Weights.IMAGENET1K_V1.transforms()  # the statistics torchvision documents
    x = (image - torch.tensor(tf.mean).view(1, 3, 1, 1)) / torch.tensor(tf.std).view(1, 3, 1, 1)
    x = net.maxpool(net.relu(net.bn1(net.conv1(x))))
    for name in ("layer1", "layer2", "layer3", "layer4"):
        x = getattr(net, name)(x)
        if name == cut:
            return x
    raise AssertionError(cut)


@pytest.mark.parametrize(("backbone", "channels"), [("resnet18", 128), ("resnet50", 512)])
def test_output_shape_and_finite(backbone, channels):
    net = Regressor(backbone=backbone)
    x = _images(3)
    out = net(x)
    assert out.shape == (3, 6)
    assert torch.isfinite(out).all()
    assert net.features(x).shape == (3, channels, H // 8, W // 8)  # cut layer2: stride 8


def test_heads_are_independent():
    """Changing the left head's parameters changes left_t, left_r, left_b only."""
    net = Regressor(backbone="resnet18").eval()
    x = _images()
    with torch.no_grad():
        before = net(x)
        for p in net.heads["left"].parameters():
            p.add_(0.05 * torch.randn_like(p))
        after = net(x)
    assert not torch.allclose(before[:, :3], after[:, :3])
    torch.testing.assert_close(before[:, 3:], after[:, 3:], rtol=0, atol=0)


@pytest.mark.parametrize("cut", ["layer1", "layer2", "layer3"])
def test_trunk_equals_torchvision_from_file(tmp_path: Path, cut):
    """Same weights (loaded from a file) -> same features as torchvision's resnet18 run by hand."""
    ref = tvm.resnet18()
    _randomise_bn_stats(ref)
    ref.eval()
    path = tmp_path / "r18.pth"
    torch.save(ref.state_dict(), path)
    net = Regressor(backbone="resnet18", cut=cut, weights=path).eval()
    assert net.weights_source == str(path)
    x = _images()
    with torch.no_grad():
        torch.testing.assert_close(net.features(x), _torchvision_front(ref, x, cut))


def test_resnet50_trunk_equals_torchvision():
    ref = tvm.resnet50()
    _randomise_bn_stats(ref)
    ref.eval()
    net = Regressor(backbone="resnet50", cut="layer2")
    load_matching(net.trunk, ref.state_dict(), "torchvision resnet50")
    net.eval()
    x = _images(1)
    with torch.no_grad():
        torch.testing.assert_close(net.features(x), _torchvision_front(ref, x, "layer2"))


def test_every_parameter_gets_a_gradient():
    net = Regressor(backbone="resnet18").train()
    out = net(_images())
    (out**2).sum().backward()
    for name, p in net.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


def test_imagenet_weights_from_hub_cache(tmp_path: Path, monkeypatch):
    """weights='imagenet' finds torchvision's file name in the hub cache ($TORCH_HOME/hub/checkpoints)."""
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    monkeypatch.setattr(torch.hub, "_hub_dir", None)  # let get_dir() follow TORCH_HOME
    fake = tvm.resnet18().state_dict()  # random values under the real file name
    ckpt = tmp_path / "hub" / "checkpoints" / Path(tvm.ResNet18_Weights.IMAGENET1K_V1.url).name
    ckpt.parent.mkdir(parents=True)
    torch.save(fake, ckpt)
    net = Regressor(backbone="resnet18", weights="imagenet")
    assert Path(net.weights_source) == ckpt
    torch.testing.assert_close(net.trunk.conv1.weight, fake["conv1.weight"])
    torch.testing.assert_close(net.trunk.layer2[1].bn2.running_var, fake["layer2.1.bn2.running_var"])


def test_missing_imagenet_weights_raise_a_clear_error(tmp_path: Path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    monkeypatch.setattr(torch.hub, "_hub_dir", None)
    with pytest.raises(PretrainedWeightsNotFound) as err:
        Regressor(backbone="resnet50", weights="imagenet")
    msg = str(err.value)
    assert str(tmp_path / "hub" / "checkpoints") in msg  # says where to put the file
    assert "resnet50" in msg
    with pytest.raises(PretrainedWeightsNotFound, match="not found"):
        Regressor(backbone="resnet18", weights=tmp_path / "nope.pth")


def test_wrong_backbone_file_is_refused(tmp_path: Path):
    path = tmp_path / "r18.pth"
    torch.save(tvm.resnet18().state_dict(), path)
    with pytest.raises(ValueError, match="r18.pth"):
        Regressor(backbone="resnet50", weights=path)


def test_bad_options_name_the_option():
    with pytest.raises(RegressorConfigError, match="backbone"):
        Regressor(backbone="vgg16")
    with pytest.raises(RegressorConfigError, match="cut"):
        Regressor(backbone="resnet18", cut="layer5")
    with pytest.raises(RegressorConfigError, match="output_range"):
        Regressor(backbone="resnet18", output_range=(0.6, 1.0))
    with pytest.raises(RegressorConfigError, match="instrument_names"):
        Regressor(backbone="resnet18", n_instruments=2, instrument_names=("left",))


@pytest.mark.parametrize("output_range", [None, (-0.25, 1.25)])
def test_heads_start_at_the_centre_of_the_ranges(output_range):
    """With a zero last layer the prediction is the mean configuration, 0.5 in normalised units."""
    net = Regressor(backbone="resnet18", output_range=output_range).eval()
    with torch.no_grad():
        for head in net.heads.values():
            head.fc[-1].weight.zero_()
        out = net(_images())
    torch.testing.assert_close(out, torch.full_like(out, 0.5))


def test_sigmoid_output_stays_in_its_range():
    net = Regressor(backbone="resnet18", output_range=(-0.25, 1.25)).eval()
    with torch.no_grad():
        net.heads["left"].fc[-1].bias.fill_(50.0)
        net.heads["right"].fc[-1].bias.fill_(-50.0)
        out = net(_images())
    assert (out[:, :3] <= 1.25).all() and (out[:, :3] > 1.2).all()
    assert (out[:, 3:] >= -0.25).all() and (out[:, 3:] < -0.2).all()


def test_other_instrument_counts():
    net = Regressor(backbone="resnet18", n_instruments=3, joints_per_instrument=2, head_hidden=32)
    assert net.instrument_names == ("instrument0", "instrument1", "instrument2")
    assert net(_images()).shape == (2, 6)


def test_exportable():
    """torch.export captures the whole net (what the ONNX exporter builds on); ONNX itself if installed."""
    net = Regressor(backbone="resnet18", head_channels=16, head_hidden=16).eval()
    x = _images(1)
    prog = torch.export.export(net, (x,))
    with torch.no_grad():
        torch.testing.assert_close(prog.module()(x), net(x))
    onnx = pytest.importorskip("onnx")
    onnx_prog = torch.onnx.export(net, (x,), dynamo=True)
    onnx.checker.check_model(onnx_prog.model_proto)
