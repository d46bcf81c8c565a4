"""Perceptual loss, pretrained-weights lookup and the inpainting loss.

Independent truths: torchvision's category names and a natural photograph for the EfficientNet
weights, state-dict round trips for VGG files, hand-computed values for the loss terms.
"""

from pathlib import Path

import cv2
import pytest
import torch
import torch.nn.functional as F

from strasnet.losses.inpaint import InpaintingLoss, hole_tv
from strasnet.losses.perceptual import PerceptualLoss, VGG16_LAYERS
from strasnet.models.pretrained import (
    EFFICIENTNET_LITE_MEAN,
    EFFICIENTNET_LITE_STD,
    PretrainedWeightsNotFound,
    build_efficientnet_lite0,
    efficientnet_lite0_file,
    read_state_dict,
    resolve_weights,
)


@pytest.fixture(scope="module")
def effnet_loss() -> PerceptualLoss:
    return PerceptualLoss("efficientnet_lite0")


@pytest.fixture
def empty_hub(tmp_path, monkeypatch) -> Path:
    """A torch hub cache with nothing in it; returns its checkpoints folder."""
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    return tmp_path / "torch" / "hub" / "checkpoints"


def images(seed: int = 0, b: int = 2, h: int = 32, w: int = 40) -> torch.Tensor:
    return torch.rand(b, 3, h, w, generator=torch.Generator().manual_seed(seed))


def fake_vgg_file(path: Path) -> dict[str, torch.Tensor]:
    """A torchvision-style VGG-16 file: random ``features.*`` up to relu3_3 and a classifier entry."""
    from torchvision.models.vgg import cfgs, make_layers

    torch.manual_seed(5)
    feats = make_layers(cfgs["D"])[:16]
    state = {f"features.{k}": v for k, v in feats.state_dict().items()}
    state["classifier.6.bias"] = torch.zeros(1000)  # extra entries of the real file are ignored
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(state, path)
    return state


# --- the feature network -------------------------------------------------------------------------


def test_feature_network_is_frozen_and_stays_in_eval(effnet_loss):
    loss = effnet_loss.train()
    assert loss.training and not loss.extractor.training
    assert all(not m.training for m in loss.extractor.modules())
    assert all(not p.requires_grad for p in loss.extractor.parameters())
    pred = images(1).requires_grad_(True)
    loss(pred, images(2)).backward()
    assert all(p.grad is None for p in loss.extractor.parameters())
    assert pred.grad is not None and pred.grad.abs().sum() > 0  # gradient reaches the image


@pytest.mark.parametrize("backbone", ["efficientnet_lite0", "none"])
def test_zero_for_identical_positive_otherwise(backbone, effnet_loss):
    loss = effnet_loss if backbone != "none" else PerceptualLoss("none")
    x = images(3)
    assert loss(x, x.clone()).item() == 0.0
    assert loss(x, images(4)).item() > 0
    assert loss(x, (x + 0.05).clamp(0, 1)).item() < loss(x, images(4)).item()


def test_pixel_option_is_plain_mse_or_l1():
    a, b = images(5), images(6)
    assert torch.allclose(PerceptualLoss("none")(a, b), F.mse_loss(a, b))
    assert torch.allclose(PerceptualLoss("none", pixel="l1")(a, b), F.l1_loss(a, b))


def test_pixel_weight_adds_the_mean_absolute_pixel_difference(effnet_loss):
    a, b = images(9), images(10)
    with_pixels = PerceptualLoss("efficientnet_lite0", pixel_weight=50.0)
    with_pixels.load_state_dict(effnet_loss.state_dict())
    expect = effnet_loss(a, b) + 50.0 * (a - b).abs().mean()
    assert torch.allclose(with_pixels(a, b), expect, rtol=1e-5)
    # by hand, without features: 0.2 everywhere -> mse 0.04 + 3 * 0.2
    x = torch.zeros(2, 3, 4, 4)
    assert PerceptualLoss("none", pixel_weight=3.0)(x + 0.2, x).item() == pytest.approx(0.04 + 0.6)
    with pytest.raises(ValueError, match="pixel_weight"):
        PerceptualLoss("none", pixel_weight=-1.0)


def test_layers_and_weights_combine_per_layer_mse(effnet_loss):
    a, b = images(7), images(8)
    fa, fb = effnet_loss.features(a), effnet_loss.features(b)
    assert [f.shape[1:] for f in fa] == [(16, 16, 20), (24, 8, 10), (40, 4, 5)]  # strides 2, 4, 8
    expect = sum(F.mse_loss(x, y) for x, y in zip(fa, fb)) / 3
    assert torch.allclose(effnet_loss(a, b), expect, rtol=1e-5)


def test_bad_options_are_refused():
    with pytest.raises(ValueError, match="backbone"):
        PerceptualLoss("alexnet")
    with pytest.raises(ValueError, match="relu9_9"):
        PerceptualLoss("vgg16", layers=["relu9_9"], weights=None)


# --- pretrained weights -------------------------------------------------------------------------


def test_missing_vgg_weights_raise_a_clear_error(empty_hub):
    with pytest.raises(PretrainedWeightsNotFound) as err:
        PerceptualLoss("vgg16")  # weights='imagenet' by default: never a silent random network
    msg = str(err.value)
    assert str(empty_hub / "vgg16-397923af.pth") in msg
    assert "https://download.pytorch.org/models/vgg16-397923af.pth" in msg
    assert "TORCH_HOME" in msg and "weights=" in msg


def test_fake_vgg_file_in_hub_cache_is_loaded(empty_hub):
    state = fake_vgg_file(empty_hub / "vgg16-397923af.pth")
    loss = PerceptualLoss("vgg16")
    assert loss.weights_source == str(empty_hub / "vgg16-397923af.pth")
    got = loss.extractor.body.state_dict()
    assert len(got) == 14  # 7 convolutions up to relu3_3
    body = loss.extractor.body
    assert all(isinstance(body[i], torch.nn.ReLU) for n, i in VGG16_LAYERS.items() if i < len(body))
    assert isinstance(body[-1], torch.nn.ReLU) and len(body) == VGG16_LAYERS["relu3_3"] + 1
    for k, v in got.items():
        assert torch.equal(v, state[f"features.{k}"]), k
    # the features are those of the loaded convolutions: relu1_1 by hand
    x = images(9, b=1)
    xn = (x - loss.extractor.mean) / loss.extractor.std
    relu11 = F.relu(F.conv2d(xn, state["features.0.weight"], state["features.0.bias"], padding=1))
    assert torch.allclose(PerceptualLoss("vgg16", layers=["relu1_1"]).features(x)[0], relu11, atol=1e-5)


def test_vgg_explicit_path_and_wrong_file(tmp_path):
    path = tmp_path / "my_vgg.pth"
    fake_vgg_file(path)
    loss = PerceptualLoss("vgg16", layers=["relu2_2"], weights=path)
    assert len(loss.extractor.body) == VGG16_LAYERS["relu2_2"] + 1
    torch.save({"features.0.weight": torch.zeros(64, 3, 3, 3)}, tmp_path / "partial.pth")
    with pytest.raises(ValueError, match="partial.pth"):
        PerceptualLoss("vgg16", weights=tmp_path / "partial.pth")
    with pytest.raises(PretrainedWeightsNotFound, match="nowhere.pth"):
        PerceptualLoss("vgg16", weights=tmp_path / "nowhere.pth")


def test_random_network_only_when_asked_and_it_warns():
    with pytest.warns(UserWarning, match="RANDOM"):
        loss = PerceptualLoss("vgg16", layers=["relu1_2"], weights=None)
    assert loss.weights_source is None


def test_resolve_weights_for_resnets(empty_hub):
    assert resolve_weights("resnet50", None) is None
    with pytest.raises(PretrainedWeightsNotFound, match="resnet50-0676ba61.pth"):
        resolve_weights("resnet50", "imagenet")
    empty_hub.mkdir(parents=True)
    (empty_hub / "resnet50-11ad3fa6.pth").write_bytes(b"")  # the V2 file alone is accepted
    assert resolve_weights("resnet50", "imagenet") == empty_hub / "resnet50-11ad3fa6.pth"
    (empty_hub / "resnet50-0676ba61.pth").write_bytes(b"")  # V1 (torchvision's default) first
    assert resolve_weights("resnet50", "imagenet") == empty_hub / "resnet50-0676ba61.pth"
    with pytest.raises(PretrainedWeightsNotFound, match="resnet18-f37072fd.pth"):
        resolve_weights("resnet18", "imagenet")
    with pytest.raises(ValueError, match="no ImageNet weights known"):
        resolve_weights("alexnet", "imagenet")


def test_efficientnet_weights_classify_a_photograph():
    """Real ImageNet weights: Grace Hopper's portrait (matplotlib sample data) is a uniform."""
    import matplotlib
    from torchvision.models import VGG16_Weights

    photo = Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"
    if not photo.is_file():
        pytest.skip(f"no sample photograph at {photo}")
    rgb = cv2.cvtColor(cv2.imread(str(photo)), cv2.COLOR_BGR2RGB)  # (600, 512, 3)
    h, w = rgb.shape[:2]
    s = min(h, w)
    crop = rgb[(h - s) // 2 : (h - s) // 2 + s, (w - s) // 2 : (w - s) // 2 + s]
    x = torch.from_numpy(cv2.resize(crop, (224, 224), interpolation=cv2.INTER_AREA)).permute(2, 0, 1)[None] / 255.0
    mean, std = torch.tensor(EFFICIENTNET_LITE_MEAN).view(1, 3, 1, 1), torch.tensor(EFFICIENTNET_LITE_STD).view(1, 3, 1, 1)
    net = build_efficientnet_lite0("imagenet").eval()
    with torch.no_grad():
        prob = net((x - mean) / std).softmax(1)[0]
    names = VGG16_Weights.IMAGENET1K_V1.meta["categories"]  # ImageNet-1k order, shared by all
    top5 = [names[i] for i in prob.topk(5).indices]
    assert top5[0] == "military uniform", top5
    assert {"suit", "Windsor tie", "bow tie", "bulletproof vest"} & set(top5[1:]), top5
    # and a uniform grey image is nothing in particular
    with torch.no_grad():
        grey = net(torch.zeros(1, 3, 224, 224)).softmax(1).max()
    assert grey < prob.max()


def test_perceptual_features_use_the_packaged_weights(effnet_loss):
    state = read_state_dict(efficientnet_lite0_file())
    assert torch.equal(effnet_loss.extractor.stem[0].weight, state["_conv_stem.weight"])
    assert torch.equal(effnet_loss.extractor.blocks[4]._project_conv.weight, state["_blocks.4._project_conv.weight"])
    assert torch.equal(effnet_loss.extractor.stem[1].running_var, state["_bn0.running_var"])


# --- inpainting loss ----------------------------------------------------------------------------


def test_inpainting_loss_terms_by_hand():
    target = images(10, b=1, h=6, w=8)
    hole = torch.zeros(1, 1, 6, 8)
    hole[..., 2:4, 3:6] = 1  # 6 of 48 pixels
    out = target + 0.5 * hole - 0.2 * (1 - hole)  # error 0.5 in the hole, 0.2 outside
    loss = InpaintingLoss(perceptual=PerceptualLoss("none"), valid=1, hole=6, perceptual_weight=0.05, style=0, tv=0.1)
    t = loss(out, target, hole)
    assert t["hole"].item() == pytest.approx(0.5 * 6 / 48)
    assert t["valid"].item() == pytest.approx(0.2 * 42 / 48)
    comp = target + 0.5 * hole
    assert t["perceptual"].item() == pytest.approx((F.mse_loss(out, target) + F.mse_loss(comp, target)).item())
    assert t["tv"].item() == pytest.approx(hole_tv(comp, hole).item())
    expect = t["valid"] + 6 * t["hole"] + 0.05 * t["perceptual"] + 0.1 * t["tv"]
    assert t["loss"].item() == pytest.approx(expect.item())
    assert "style" not in t


def test_hole_tv_counts_pairs_touching_the_hole():
    img = torch.zeros(1, 1, 3, 3)
    img[..., 1, 1] = 1.0  # a bright centre
    hole = torch.zeros(1, 1, 3, 3)
    hole[..., 1, 1] = 1
    assert hole_tv(img, hole).item() == pytest.approx(4 / 12)  # 4 pairs of difference 1, 12 pairs
    hole_corner = torch.zeros(1, 1, 3, 3)
    hole_corner[..., 0, 0] = 1
    assert hole_tv(img, hole_corner).item() == 0.0  # the corner's pairs are flat


def test_inpainting_loss_zero_for_perfect_output_and_gradients(effnet_loss):
    target = images(11)
    hole = torch.zeros(2, 1, 32, 40)
    hole[..., 8:20, 10:30] = 1
    loss = InpaintingLoss(perceptual=effnet_loss, style=1.0)
    perfect = loss(target.clone(), target, hole)
    assert all(perfect[k].item() == pytest.approx(0.0, abs=1e-7) for k in ("valid", "hole", "perceptual", "style"))
    assert perfect["tv"].item() == pytest.approx(hole_tv(target, hole).item())  # TV is the image's own
    out = images(12).requires_grad_(True)
    t = loss(out, target, hole)
    assert set(t) == {"valid", "hole", "perceptual", "style", "tv", "loss"}
    assert all(v.item() > 0 for v in t.values())
    t["loss"].backward()
    assert out.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="need a perceptual network"):
        InpaintingLoss(perceptual=None)
