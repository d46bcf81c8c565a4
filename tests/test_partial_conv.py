"""PartialConv2d against hand-computed cases, a plain convolution and finite differences."""

import pytest
import torch
from torch import nn

from strasnet.models.partial_conv import PartialConv2d


def box(c_in: int = 1, c_out: int = 1, k: int = 3, **kw) -> PartialConv2d:
    """A partial conv with all weights 1 and bias 0: its raw output is the sum of valid pixels."""
    conv = PartialConv2d(c_in, c_out, k, **kw)
    nn.init.ones_(conv.weight)
    if conv.bias is not None:
        nn.init.zeros_(conv.bias)
    return conv


def test_all_valid_borders_are_renormalised_to_the_full_window():
    # 3x3, padding 1, ones input: a window holds 9 / 6 / 4 valid pixels inside / edge / corner, the
    # ratios are 1, 1.5, 2.25, and ratio * sum(valid) = 9 everywhere.
    conv = box(k=3, padding=1)
    out, new_mask = conv(torch.ones(1, 1, 4, 5), torch.ones(1, 1, 4, 5))
    assert torch.allclose(out, torch.full((1, 1, 4, 5), 9.0))
    assert torch.equal(new_mask, torch.ones(1, 1, 4, 5))
    msum = conv.mask_sum(torch.ones(1, 1, 4, 5))[0, 0]
    assert msum[0, 0] == 4 and msum[0, 2] == 6 and msum[2, 2] == 9  # corner, edge, inside


def test_hand_computed_partial_window():
    # 3x3 image with values 1..9, mask keeps the left column only; one output window (no padding):
    # raw = 1 + 4 + 7 = 12 over 3 valid pixels -> 12 * 9 / 3 = 36, plus bias 0.5 once.
    conv = box(k=3, bias=True)
    nn.init.constant_(conv.bias, 0.5)
    x = torch.arange(1.0, 10.0).view(1, 1, 3, 3)
    m = torch.zeros(1, 1, 3, 3)
    m[..., 0] = 1
    out, new_mask = conv(x, m)
    assert out.shape == (1, 1, 1, 1)
    assert out.item() == pytest.approx(36.5)
    assert new_mask.item() == 1.0


def test_window_inside_a_hole_gives_exact_zero_without_bias():
    conv = PartialConv2d(2, 3, 3, padding=1, bias=True)
    nn.init.constant_(conv.bias, 0.7)
    x = torch.randn(1, 2, 9, 9)
    m = torch.ones(1, 1, 9, 9)
    m[..., 2:7, 2:7] = 0  # 5x5 hole: windows centred at 3..5 see only hole pixels
    out, new_mask = conv(x, m)
    assert torch.all(out[..., 3:6, 3:6] == 0.0)
    assert torch.all(new_mask[..., 3:6, 3:6] == 0.0)
    assert torch.all(new_mask[..., 2, 2:7] == 1.0)  # the hole's rim sees valid pixels: updated to 1
    ring = torch.ones(9, 9, dtype=torch.bool)
    ring[3:6, 3:6] = False
    assert torch.equal(new_mask[0, 0].bool(), ring)


def test_equals_plain_conv_with_all_valid_mask_and_no_padding():
    torch.manual_seed(0)
    pconv = PartialConv2d(3, 4, 3, stride=1, padding=0)
    conv = nn.Conv2d(3, 4, 3, padding=0)
    conv.load_state_dict(pconv.state_dict())
    x = torch.randn(2, 3, 7, 8)
    out, new_mask = pconv(x, torch.ones(2, 1, 7, 8))
    assert torch.allclose(out, conv(x), atol=1e-6)
    assert torch.equal(new_mask, torch.ones(2, 1, 5, 6))


@pytest.mark.parametrize("stride,dilation,padding", [(2, 1, 1), (1, 2, 2), (2, 2, 1), ((2, 1), 1, (1, 0))])
def test_stride_and_dilation_match_manual_renormalisation(stride, dilation, padding):
    # Independent truth: plain convolutions of the masked image and of the mask with a ones kernel.
    torch.manual_seed(1)
    pconv = PartialConv2d(2, 3, 3, stride=stride, dilation=dilation, padding=padding)
    x = torch.randn(2, 2, 11, 10)
    m = (torch.rand(2, 1, 11, 10) > 0.4).float()
    out, new_mask = pconv(x, m)
    raw = torch.nn.functional.conv2d(x * m, pconv.weight, None, stride, padding, dilation)
    cnt = torch.nn.functional.conv2d(m, torch.ones(1, 1, 3, 3), None, stride, padding, dilation)
    expect = torch.where(cnt > 0, raw * 9.0 / cnt.clamp(min=1) + pconv.bias.view(1, -1, 1, 1), torch.zeros_like(raw))
    assert out.shape == raw.shape
    assert torch.allclose(out, expect, atol=1e-5)
    assert torch.equal(new_mask, (cnt > 0).float())


def test_per_channel_mask_uses_the_full_window():
    # Channel 0 fully valid, channel 1 fully hole: with all weights 1 the output is the sum over
    # channel 0 scaled by (2 * 9) / 9 = 2.
    conv = box(c_in=2, k=3)
    x = torch.ones(1, 2, 3, 3)
    m = torch.stack([torch.ones(3, 3), torch.zeros(3, 3)])[None]
    out, new_mask = conv(x, m)
    assert out.item() == pytest.approx(18.0)
    assert new_mask.shape == (1, 1, 1, 1) and new_mask.item() == 1.0


def test_parts_equal_the_per_channel_mask_they_stand_for():
    # forward_parts([(a, ma), (b, mb)]) is forward(cat(a, b), cat(ma expanded, mb expanded)): the
    # same output, new mask and gradients, here with a hand case too: all weights 1, a 3x3 window
    # on 2 + 1 channels of ones, part a valid in its left column only (3 pixels x 2 channels), part
    # b all valid (9): raw 6 + 9 = 15 over 15 valid entries of 27 -> 15 * 27 / 15 = 27.
    conv = box(c_in=3, k=3)
    ma = torch.zeros(1, 1, 3, 3)
    ma[..., 0] = 1
    out, new_mask = conv.forward_parts([(torch.ones(1, 2, 3, 3), ma), (torch.ones(1, 1, 3, 3), torch.ones(1, 1, 3, 3))])
    assert out.item() == pytest.approx(27.0) and new_mask.item() == 1.0

    torch.manual_seed(4)
    conv = PartialConv2d(5, 4, 3, stride=2, padding=1, bias=True)
    a = torch.randn(2, 3, 9, 10, requires_grad=True)
    b = torch.randn(2, 2, 9, 10, requires_grad=True)
    ma, mb = ((torch.rand(2, 1, 9, 10) > p).float() for p in (0.4, 0.7))
    got, got_mask = conv.forward_parts([(a, ma), (b, mb)])
    (got * torch.linspace(-1, 1, got.numel()).view_as(got)).sum().backward()
    grads = [t.grad.clone() for t in (a, b, conv.weight, conv.bias)]
    for t in (a, b, conv.weight, conv.bias):
        t.grad = None
    mask = torch.cat([ma.expand(-1, 3, -1, -1), mb.expand(-1, 2, -1, -1)], 1)
    want, want_mask = conv(torch.cat([a, b], 1), mask)
    (want * torch.linspace(-1, 1, want.numel()).view_as(want)).sum().backward()
    assert torch.allclose(got, want, atol=1e-6) and torch.equal(got_mask, want_mask)
    for g, t in zip(grads, (a, b, conv.weight, conv.bias)):
        assert torch.allclose(g, t.grad, atol=1e-6)
    with pytest.raises(ValueError, match="channels"):
        conv.forward_parts([(a, ma)])
    with pytest.raises(ValueError, match="must be"):
        conv.forward_parts([(a, torch.ones(2, 3, 9, 10)), (b, mb)])


def test_output_ignores_hole_content():
    torch.manual_seed(2)
    conv = PartialConv2d(3, 5, 5, padding=2)
    x = torch.randn(1, 3, 12, 12)
    m = (torch.rand(1, 1, 12, 12) > 0.5).float()
    x2 = torch.where(m.bool(), x, torch.randn_like(x) * 100)
    assert torch.equal(conv(x, m)[0], conv(x2, m)[0])


def test_gradcheck_float64():
    torch.manual_seed(3)
    conv = PartialConv2d(2, 2, 3, stride=2, padding=1).double()
    x = torch.randn(1, 2, 6, 5, dtype=torch.float64, requires_grad=True)
    m = (torch.rand(1, 1, 6, 5) > 0.5).double()

    def f(inp, weight, bias):
        return torch.func.functional_call(conv, {"weight": weight, "bias": bias}, (inp, m))[0]

    w = conv.weight.detach().clone().requires_grad_(True)
    b = conv.bias.detach().clone().requires_grad_(True)
    assert torch.autograd.gradcheck(f, (x, w, b))


def test_bad_inputs_are_refused():
    conv = PartialConv2d(3, 4, 3, padding=1)
    with pytest.raises(ValueError, match="channels"):
        conv(torch.zeros(1, 3, 8, 8), torch.ones(1, 2, 8, 8))
    with pytest.raises(ValueError, match="does not match"):
        conv(torch.zeros(1, 3, 8, 8), torch.ones(1, 1, 8, 7))
    with pytest.raises(ValueError, match="padding_mode"):
        PartialConv2d(3, 4, 3, padding=1, padding_mode="reflect")
