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
        for p in net.heads["instrument0"].parameters():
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


@pytest.mark.parametrize("kwargs", [
    {"backbone": "resnet18"},
    {"backbone": "efficientnet_lite0", "weights": "imagenet", "head_channels": 32, "head_hidden": 16},
], ids=["resnet18", "efficientnet_lite0"])
def test_every_parameter_gets_a_gradient(kwargs):
    net = Regressor(**kwargs).train()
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
        net.heads["instrument0"].fc[-1].bias.fill_(50.0)
        net.heads["instrument1"].fc[-1].bias.fill_(-50.0)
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


# -- EfficientNet-Lite0: the offline pretrained trunk ------------------------------------------


def _efficientnet_front(image: torch.Tensor, n_blocks: int) -> torch.Tensor:
    """The packaged EfficientNet-Lite0 (ImageNet weights) run by hand: TF-Lite preprocessing on
    0..255 values, its stem and its first ``n_blocks`` MBConv blocks, eval mode."""
    from strasnet.models.pretrained import build_efficientnet_lite0

    ref = build_efficientnet_lite0("imagenet").eval()
    x = (image * 255.0 - 127.0) / 128.0  # TF-Lite EfficientNet-Lite input: (pixel - 127) / 128
    x = ref._swish(ref._bn0(ref._conv_stem(x)))  # the package's stem activation (ReLU6 for lite)
    for block in ref._blocks[:n_blocks]:
        x = block(x)
    return x


@pytest.mark.parametrize(("cut", "n_blocks", "channels", "stride"), [("block4", 5, 40, 8), ("block10", 11, 112, 16)])
def test_efficientnet_trunk_equals_packaged_network(cut, n_blocks, channels, stride):
    """Same input -> same features as the packaged network's own stem + blocks; the heads adapt."""
    net = Regressor(backbone="efficientnet_lite0", cut=cut, weights="imagenet").eval()
    x = _images()
    with torch.no_grad():
        feat = net.features(x)
        # The two normalisations round differently in float32 (~1e-7 on the input), which the
        # ImageNet-trained blocks amplify to ~2e-5 on features of order 1-10; a wrong statistic or
        # weight would be off by orders of magnitude more.
        torch.testing.assert_close(feat, _efficientnet_front(x, n_blocks), rtol=1e-4, atol=1e-4)
    assert feat.shape == (2, channels, H // stride, W // stride)
    assert net.heads["instrument0"].convs[0][0].in_channels == channels  # trunk_channels drives the heads


def test_efficientnet_default_cut_is_stride_8_block4():
    net = Regressor(backbone="efficientnet_lite0")
    assert net.cut == "block4" and net.weights_source is None  # weights=None: random init
    assert len(net.trunk._blocks) == 5
    assert net.features(_images(1)).shape == (1, 40, H // 8, W // 8)
    assert Regressor(backbone="resnet18").cut == "layer2"  # ResNets keep their default


def test_efficientnet_imagenet_weights_are_the_packaged_file():
    from strasnet.models.pretrained import efficientnet_lite0_file, read_state_dict

    path = efficientnet_lite0_file()
    net = Regressor(backbone="efficientnet_lite0", weights="imagenet")
    assert Path(net.weights_source) == path
    state = read_state_dict(path)
    torch.testing.assert_close(net.trunk._conv_stem.weight, state["_conv_stem.weight"])
    torch.testing.assert_close(net.trunk._blocks[4]._depthwise_conv.weight, state["_blocks.4._depthwise_conv.weight"])
    torch.testing.assert_close(net.trunk._blocks[3]._bn1.running_var, state["_blocks.3._bn1.running_var"])
    random = Regressor(backbone="efficientnet_lite0", weights=None)
    assert not torch.allclose(random.trunk._conv_stem.weight, state["_conv_stem.weight"])
    # An explicit path to the same file gives the same trunk.
    by_path = Regressor(backbone="efficientnet_lite0", weights=path)
    torch.testing.assert_close(by_path.trunk.state_dict(), net.trunk.state_dict())


def test_efficientnet_refuses_a_resnet_file(tmp_path: Path):
    path = tmp_path / "r18.pth"
    torch.save(tvm.resnet18().state_dict(), path)
    with pytest.raises(ValueError, match="r18.pth"):
        Regressor(backbone="efficientnet_lite0", weights=path)


@pytest.mark.parametrize(("h", "w"), [(64, 80), (571, 761)])
def test_efficientnet_output_shapes(h, w):
    """TF "SAME" padding: every stride-2 stage gives ceil(n / 2), odd sizes included."""
    net = Regressor(backbone="efficientnet_lite0", head_channels=16, head_hidden=16).eval()
    x = torch.rand(1, 3, h, w)
    with torch.no_grad():
        feat, out = net.features(x), net(x)
    hs, ws = h, w
    for _ in range(3):
        hs, ws = -(-hs // 2), -(-ws // 2)
    assert feat.shape == (1, 40, hs, ws)
    assert out.shape == (1, 6) and torch.isfinite(out).all()


def test_input_normalisation_is_per_backbone():
    """ResNets: torchvision's ImageNet mean / std; EfficientNet-Lite: TF-Lite's (x - 127) / 128."""
    tf = tvm.ResNet50_Weights.IMAGENET1K_V1.transforms()
    x = _images()
    resnet = Regressor(backbone="resnet18")
    torch.testing.assert_close(resnet.mean.flatten(), torch.tensor(tf.mean))
    torch.testing.assert_close(resnet.std.flatten(), torch.tensor(tf.std))
    eff = Regressor(backbone="efficientnet_lite0").eval()
    torch.testing.assert_close(eff.mean.flatten(), torch.full((3,), 127.0 / 255.0))
    torch.testing.assert_close(eff.std.flatten(), torch.full((3,), 128.0 / 255.0))
    with torch.no_grad():
        torch.testing.assert_close(eff.features(x), eff.trunk((x * 255.0 - 127.0) / 128.0))
    for net in (resnet, eff):  # statistics are fixed by the backbone, not learned or saved
        assert "mean" not in net.state_dict() and "std" not in net.state_dict()


def test_efficientnet_bad_cut_names_the_option():
    with pytest.raises(RegressorConfigError, match="cut"):
        Regressor(backbone="efficientnet_lite0", cut="layer2")
    with pytest.raises(RegressorConfigError, match="cut"):
        Regressor(backbone="resnet18", cut="block4")


def test_efficientnet_exportable():
    net = Regressor(backbone="efficientnet_lite0", head_channels=16, head_hidden=16).eval()
    x = _images(1)
    prog = torch.export.export(net, (x,))
    with torch.no_grad():
        torch.testing.assert_close(prog.module()(x), net(x))
