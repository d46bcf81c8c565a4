"""The partial-convolution inpainting U-Net: shapes, gradients, and blindness to hole content."""

import pytest
import torch

from strasnet.render.grid import expand_to_grid
from strasnet.models.inpaint import PartialConvUNet


def holes(b: int, h: int, w: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    m = torch.zeros(b, 2, h, w)
    for i in range(b):  # one blob per instrument, then the paper's 6 x 8 grid expansion
        y, x = torch.randint(0, h - 3, (2,), generator=g), torch.randint(0, w - 3, (2,), generator=g)
        m[i, 0, y[0] : y[0] + 3, x[0] : x[0] + 3] = 1
        m[i, 1, y[1] : y[1] + 3, x[1] : x[1] + 3] = 1
    return expand_to_grid(m, 6, 8)


@pytest.mark.parametrize("h,w", [(64, 80), (37, 51), (20, 29)])
def test_shapes_at_odd_sizes_and_finite(h, w):
    torch.manual_seed(0)
    net = PartialConvUNet(base=8, depth=4)
    image, hole = torch.rand(2, 3, h, w), holes(2, h, w)
    out = net(image, hole)
    assert out.shape == (2, 3, h, w)
    assert torch.isfinite(out).all()
    x_b = net.inpaint(image, hole)
    assert x_b.shape == (2, 3, h, w) and x_b.min() >= 0 and x_b.max() <= 1


def test_widths_follow_liu_et_al():
    net = PartialConvUNet(base=64, depth=8)
    kernels = [b.conv.kernel_size[0] for b in net.encoder]
    widths = [b.conv.out_channels for b in net.encoder]
    assert kernels == [7, 5, 5, 3, 3, 3, 3, 3]
    assert widths == [64, 128, 256, 512, 512, 512, 512, 512]
    assert [b.conv.out_channels for b in net.decoder] == [3, 64, 128, 256, 512, 512, 512, 512]
    assert net.encoder[0].bn is None and net.decoder[0].bn is None and net.decoder[0].act is None


def test_every_parameter_gets_a_gradient():
    torch.manual_seed(1)
    net = PartialConvUNet(base=8, depth=4)
    image, hole = torch.rand(2, 3, 40, 48), holes(2, 40, 48)
    net(image, hole).square().mean().backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


@pytest.mark.parametrize("train", [True, False])
def test_output_does_not_depend_on_hole_content(train):
    # The key property of partial convolutions: hole pixels are multiplied by an exact zero.
    torch.manual_seed(2)
    net = PartialConvUNet(base=8, depth=4).train(train)
    image, hole = torch.rand(2, 3, 45, 61), holes(2, 45, 61, seed=3)
    other = torch.where(hole.bool(), torch.rand_like(image) * 50 - 25, image)
    assert not torch.equal(image, other)
    assert torch.equal(net(image, hole), net(other, hole))


def test_compose_keeps_known_pixels():
    image, out = torch.rand(1, 3, 12, 16), torch.rand(1, 3, 12, 16)
    hole = holes(1, 12, 16)
    comp = PartialConvUNet.compose(image, out, hole)
    known = ~hole.bool().expand_as(image)
    assert torch.equal(comp[known], image[known])
    assert torch.equal(comp[~known], out[~known])


def test_known_pixels_change_the_output():
    # Sanity counterpart of the hole test: the network does read the valid pixels.
    torch.manual_seed(4)
    net = PartialConvUNet(base=8, depth=3).eval()
    image, hole = torch.rand(1, 3, 32, 40), holes(1, 32, 40)
    other = torch.where(hole.bool(), image, 1.0 - image)
    assert not torch.allclose(net(image, hole), net(other, hole))


def test_frozen_encoder_bn_keeps_running_statistics():
    net = PartialConvUNet(base=8, depth=3, freeze_encoder_bn=True).train()
    bn = net.encoder[1].bn
    before = bn.running_mean.clone()
    net(torch.rand(2, 3, 32, 40), holes(2, 32, 40))
    assert not bn.training and torch.equal(bn.running_mean, before)
    assert net.decoder[1].bn.training


def test_bad_input_is_refused():
    net = PartialConvUNet(base=4, depth=2)
    with pytest.raises(ValueError, match="hole mask"):
        net(torch.rand(1, 3, 16, 16), torch.zeros(1, 2, 16, 16))
