"""Decoder phi (UU-net): shapes at awkward sizes, gradients to the mask, every parameter, overfit."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from strasnet.models.decoder import UUNet


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


def _pair(b: int, h: int, w: int, mask_channels: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.rand(b, mask_channels, h, w), torch.rand(b, 3, h, w)


@pytest.mark.parametrize(("h", "w", "depth"), [(33, 47, 4), (64, 80, 4), (17, 23, 3), (21, 19, 2)])
def test_shapes_at_sizes_not_divisible_by_2_pow_depth(h, w, depth):
    net = UUNet(base=4, depth=depth)
    mask, x_b = _pair(2, h, w)
    out = net(mask, x_b)
    assert out.shape == (2, 3, h, w)
    assert torch.isfinite(out).all()
    assert (out >= 0).all() and (out <= 1).all()  # sigmoid output, an image in [0, 1]


def test_default_network_runs():
    mask, x_b = _pair(1, 64, 80)
    assert UUNet()(mask, x_b).shape == (1, 3, 64, 80)


def test_gradient_reaches_the_mask():
    """d x_hat / d m_hat is the regressor's only path to the reconstruction signal: it must be non-zero."""
    net = UUNet(base=4, depth=3)
    mask, x_b = _pair(2, 24, 32)
    mask.requires_grad_(True)
    net(mask, x_b).sum().backward()
    assert mask.grad is not None
    assert torch.isfinite(mask.grad).all()
    for i in range(mask.shape[1]):  # every instrument's channel carries signal
        assert mask.grad[:, i].abs().sum() > 0


def test_output_depends_on_the_mask():
    net = UUNet(base=4, depth=3).eval()
    mask, x_b = _pair(1, 24, 32)
    with torch.no_grad():
        a = net(mask, x_b)
        b = net(torch.zeros_like(mask), x_b)
    assert (a - b).abs().max() > 1e-4


def test_every_parameter_gets_a_gradient():
    net = UUNet(base=4, depth=3).train()
    mask, x_b = _pair(2, 24, 32)
    (net(mask, x_b) ** 2).mean().backward()
    for name, p in net.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


def test_group_norm_makes_samples_independent_of_the_batch():
    net = UUNet(base=8, depth=2, norm="group").train()
    mask, x_b = _pair(3, 20, 28)
    together = net(mask, x_b)
    alone = net(mask[:1], x_b[:1])
    torch.testing.assert_close(together[:1], alone)


def test_overfits_two_pairs():
    """A tiny UU-net learns to paint the masked instruments onto x_b (L1 drops by a large factor)."""
    h, w = 24, 32
    mask = torch.zeros(2, 2, h, w)
    mask[0, 0, 4:20, 3:9] = 1  # left tool of sample 0
    mask[0, 1, 6:22, 20:26] = 1  # right tool of sample 0
    mask[1, 0, 2:12, 5:15] = 1
    mask[1, 1, 10:24, 18:30] = 1
    # Smooth backgrounds, like inpainted mucosa (a white-noise x_b would mostly test copying noise).
    x_b = F.interpolate(0.3 + 0.4 * torch.rand(2, 3, 3, 4), size=(h, w), mode="bilinear", align_corners=False)
    colours = torch.tensor([[0.05, 0.05, 0.1], [0.9, 0.85, 0.8]]).view(2, 3, 1, 1)  # dark / metallic
    target = x_b * (1 - mask.amax(dim=1, keepdim=True))
    for i in range(2):
        target = target + mask[:, i : i + 1] * colours[i]
    net = UUNet(base=16, depth=2)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    with torch.no_grad():
        start = F.l1_loss(net(mask, x_b), target).item()
    for _ in range(50):
        opt.zero_grad()
        loss = F.l1_loss(net(mask, x_b), target)
        loss.backward()
        opt.step()
    with torch.no_grad():
        end = F.l1_loss(net(mask, x_b), target).item()  # same batch, batch statistics: the overfit
    net.eval()  # running statistics still lag the last steps (BN momentum 0.1), hence a looser bound
    with torch.no_grad():
        end_eval = F.l1_loss(net(mask, x_b), target).item()
    # measured over seeds 0-4: start 0.18-0.20, end 0.010-0.016 (x11-20), end_eval x7-9
    assert end < start / 8, (start, end)
    assert end_eval < start / 4, (start, end_eval)


def test_bad_inputs_are_named():
    net = UUNet(base=4, depth=3)
    with pytest.raises(ValueError, match="mask"):
        net(torch.rand(1, 3, 16, 16), torch.rand(1, 3, 16, 16))
    with pytest.raises(ValueError, match="x_b"):
        net(torch.rand(1, 2, 16, 16), torch.rand(1, 1, 16, 16))
    with pytest.raises(ValueError, match="differ"):
        net(torch.rand(1, 2, 16, 16), torch.rand(1, 3, 16, 18))
    with pytest.raises(ValueError, match="2\\*\\*depth"):
        net(torch.rand(1, 2, 7, 16), torch.rand(1, 3, 7, 16))
    with pytest.raises(ValueError, match="norm"):
        UUNet(norm="layer")
