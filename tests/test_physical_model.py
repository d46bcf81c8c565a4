"""The learned physical module rho: shapes, range, gradients, and that it can fit (k, m) pairs."""

import math

import pytest
import torch

from strasnet.models.physical import PhysicalModule, architecture_of, default_depth
from strasnet.models.rho import build_rho
from strasnet.robot.config import default_robot


def bar_masks(k: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """Toy renderer: instrument 0 a vertical bar at x ~ k[0], instrument 1 a horizontal one at y ~ k[3]."""
    xs, ys = torch.arange(w).float(), torch.arange(h).float()
    left = (torch.abs(xs[None] - k[:, :1] * (w - 1)) < 3).float()[:, None, :].expand(-1, h, -1)
    right = (torch.abs(ys[None] - k[:, 3:4] * (h - 1)) < 2).float()[:, :, None].expand(-1, -1, w)
    return torch.stack([left, right], 1)  # (B, 2, H, W)


@pytest.mark.parametrize("h,w", [(64, 80), (37, 51), (570, 760)])
def test_seed_size_and_depth(h, w):
    net = PhysicalModule(height=h, width=w, base_channels=4, max_channels=16)
    d = default_depth(h, w)
    assert net.depth == d and max(net.seed_hw) <= 8
    assert net.seed_hw == (math.ceil(h / 2**d), math.ceil(w / 2**d))
    assert net.seed_hw[0] * 2**d >= h and net.seed_hw[1] * 2**d >= w


@pytest.mark.parametrize("h,w", [(64, 80), (37, 51)])
def test_shapes_and_range(h, w):
    torch.manual_seed(0)
    net = PhysicalModule(n_joints=6, n_instruments=2, height=h, width=w, base_channels=8)
    m = net(torch.rand(3, 6))
    assert m.shape == (3, 2, h, w)
    assert torch.all(m > 0) and torch.all(m < 1)
    assert torch.allclose(net.logits(torch.zeros(1, 6)).sigmoid(), net(torch.zeros(1, 6)))


@pytest.mark.parametrize("h,w,s", [(128, 160, 2), (37, 51, 2), (64, 80, 4)])
def test_subpixel_stack_works_at_a_fraction_of_the_size(h, w, s):
    net = PhysicalModule(height=h, width=w, base_channels=4, max_channels=16, subpixel=s)
    inner = (math.ceil(h / s), math.ceil(w / s))
    assert net.depth == default_depth(*inner)
    assert net.seed_hw == (math.ceil(inner[0] / 2**net.depth), math.ceil(inner[1] / 2**net.depth))
    assert net(torch.rand(2, 6)).shape == (2, 2, h, w)
    assert net.body[-1].upscale_factor == s and net.body[-2].out_channels == 2 * s * s


def test_subpixel_cells_map_onto_their_instrument_and_pixel():
    """Hand-set last convolution: channel c of the stack's output is the constant c, so the
    masks' logits at (i, j) must read instrument * s^2 + (i mod s) * s + (j mod s) (PixelShuffle's layout)."""
    s, h, w = 2, 8, 12
    net = PhysicalModule(height=h, width=w, base_channels=4, max_channels=8, subpixel=s)
    last = net.body[-2]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.arange(last.out_channels, dtype=torch.float32))
    out = net.logits(torch.rand(1, 6))[0]
    i, j = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    for inst in range(2):
        assert torch.equal(out[inst], (inst * s * s + (i % s) * s + (j % s)).float())


def test_learned_rho_is_rebuilt_from_the_recorded_architecture():
    robot = default_robot()
    net = PhysicalModule(n_joints=robot.n_joints, n_instruments=len(robot.instruments), height=24, width=32,
                         base_channels=4, max_channels=8, subpixel=2)
    hparams = {"base_channels": 4, "max_channels": 8, "subpixel": 2, "lr": 1e-3}
    assert architecture_of(hparams) == {"base_channels": 4, "max_channels": 8, "subpixel": 2}
    rho = build_rho("learned", robot, (24, 32), architecture=architecture_of(hparams))
    rho.net.load_state_dict(net.state_dict())  # same layers, same shapes
    net.eval()
    k = torch.rand(3, robot.n_joints)
    assert torch.equal(rho(k), net(k))
    old = build_rho("learned", robot, (24, 32), architecture={"base_channels": 4, "max_channels": 8})
    assert old.net.subpixel == 1  # files from before subpixel: the full-resolution stack
    assert not old.net.per_instrument  # and from before per_instrument: one stack for the whole k


def test_per_instrument_rho_is_rebuilt_from_the_recorded_architecture():
    robot = default_robot()
    hparams = {"base_channels": 4, "max_channels": 8, "subpixel": 2, "per_instrument": True}
    assert architecture_of(hparams) == hparams
    net = PhysicalModule(n_joints=robot.n_joints, n_instruments=len(robot.instruments), height=24, width=32, **hparams)
    rho = build_rho("learned", robot, (24, 32), architecture=architecture_of(hparams))
    rho.net.load_state_dict(net.state_dict())
    net.eval()
    k = torch.rand(3, robot.n_joints)
    assert rho.net.per_instrument and torch.equal(rho(k), net(k))


def test_per_instrument_masks_are_the_shared_stack_on_each_instruments_own_joints():
    """Instrument i's mask is the one-channel stack applied to (its 3 joints, one-hot of i): the
    other instrument's joints do not move it, and the two masks come from the same weights."""
    torch.manual_seed(3)
    net = PhysicalModule(height=20, width=24, base_channels=4, max_channels=16, subpixel=2, per_instrument=True).eval()
    assert net.fc[0].in_features == 3 + 2 and net.body[-2].out_channels == 1 * 2 * 2
    k = torch.rand(4, 6)
    out = net.logits(k)
    assert out.shape == (4, 2, 20, 24)
    moved = k.clone()
    moved[:, 3:] = torch.rand(4, 3)  # the right instrument's joints only
    again = net.logits(moved)
    assert torch.equal(again[:, 0], out[:, 0]) and not torch.allclose(again[:, 1], out[:, 1])
    for i in range(2):  # by hand: the rows of instrument i through the stack
        rows = torch.cat([k[:, 3 * i:3 * i + 3], torch.nn.functional.one_hot(torch.full((4,), i), 2).float()], 1)
        seed = net.fc(rows).view(4, net.seed_channels, *net.seed_hw)
        assert torch.allclose(net.body(seed)[:, 0, :20, :24], out[:, i], atol=1e-6)


def test_per_instrument_needs_as_many_joints_per_instrument():
    with pytest.raises(ValueError, match="per_instrument"):
        PhysicalModule(n_joints=5, n_instruments=2, height=16, width=16, per_instrument=True)


@pytest.mark.parametrize("s,per_instrument", [(1, False), (2, False), (2, True)])
def test_every_parameter_gets_a_gradient(s, per_instrument):
    torch.manual_seed(1)
    net = PhysicalModule(height=37, width=51, base_channels=8, subpixel=s, per_instrument=per_instrument)
    k = torch.rand(4, 6)
    torch.nn.functional.binary_cross_entropy_with_logits(net.logits(k), bar_masks(k, 37, 51)).backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


@pytest.fixture
def one_thread():
    """Training loops on the shared 2-core machine run 10-100x faster without intra-op threads."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.mark.parametrize("per_instrument", [False, True])
def test_overfits_four_pairs(one_thread, per_instrument):
    torch.manual_seed(2)
    h, w = 32, 40
    k = torch.tensor([[0.1, 0.5, 0.5, 0.2, 0.5, 0.5], [0.4, 0.1, 0.9, 0.8, 0.3, 0.1],
                      [0.7, 0.9, 0.2, 0.5, 0.7, 0.6], [0.9, 0.3, 0.6, 0.1, 0.9, 0.9]])  # fmt: skip
    target = bar_masks(k, h, w)
    net = PhysicalModule(height=h, width=w, base_channels=8, max_channels=64, per_instrument=per_instrument)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    losses = []
    for _ in range(120):
        opt.zero_grad()
        loss = torch.nn.functional.binary_cross_entropy_with_logits(net.logits(k), target)
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.2 * losses[0]
    net.eval()
    with torch.no_grad():
        pred = net(k) > 0.5
    iou = (pred & target.bool()).sum() / (pred | target.bool()).sum()
    assert iou > 0.8, (iou, losses[::20])


def test_bad_joints_are_refused():
    net = PhysicalModule(height=16, width=16, base_channels=4)
    with pytest.raises(ValueError, match="normalised joints"):
        net(torch.rand(2, 5))
