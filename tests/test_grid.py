"""Grid expansion of instrument masks: hand-computed case and properties."""

import pytest
import torch

from strasnet.render.grid import cell_index, expand_to_grid, uncertainty_union_mask


def test_cell_boundaries_round_half_up():
    # H = 7, rows = 6: boundaries floor(i * 7 / 6 + 0.5) = 0, 1, 2, 4, 5, 6, 7
    assert cell_index(7, 6).tolist() == [0, 1, 2, 2, 3, 4, 5]
    # W = 10, cols = 4: boundaries 0, 3 (2.5 rounds up), 5, 8 (7.5 up), 10
    assert cell_index(10, 4).tolist() == [0, 0, 0, 1, 1, 2, 2, 2, 3, 3]
    assert cell_index(12, 6).tolist() == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5]


def test_hand_computed_two_instruments():
    # 6 x 8 image, 2 x 2 grid (cells rows 0-2 / 3-5, cols 0-3 / 4-7). Instrument 0 touches the top
    # left cell with one pixel, instrument 1 the bottom right cell: those cells become 1.
    m = torch.zeros(1, 2, 6, 8)
    m[0, 0, 2, 3] = 1
    m[0, 1, 5, 4] = 1
    out = expand_to_grid(m, rows=2, cols=2)
    expect = torch.zeros(1, 1, 6, 8)
    expect[..., :3, :4] = 1
    expect[..., 3:, 4:] = 1
    assert torch.equal(out, expect)


def test_properties_on_random_masks_with_indivisible_size():
    g = torch.Generator().manual_seed(0)
    m = (torch.rand(3, 2, 57, 76, generator=g) > 0.999).float()
    m[0] = 0  # an empty frame stays empty
    out = expand_to_grid(m, rows=6, cols=8)
    assert out.shape == (3, 1, 57, 76)
    assert torch.all(out >= m.amax(1, keepdim=True))  # covers every instrument pixel
    assert torch.all(out[0] == 0)
    assert set(out.unique().tolist()) <= {0.0, 1.0}
    ri, ci = cell_index(57, 6), cell_index(76, 8)
    for r in range(6):
        for c in range(8):
            cell = out[:, 0][:, ri == r][:, :, ci == c]  # (B, h_cell, w_cell)
            assert torch.all(cell == cell[:, :1, :1])  # constant on each cell
            hit = m[:, :, ri == r][..., ci == c].flatten(1).amax(1)
            assert torch.equal(cell[:, 0, 0], hit)  # 1 exactly where any pixel was 1


def test_dtypes_and_bad_grids():
    m = torch.zeros(1, 1, 10, 10, dtype=torch.bool)
    m[0, 0, 0, 0] = True
    out = expand_to_grid(m, rows=2, cols=2)
    assert out.dtype == torch.float32 and out[0, 0, :5, :5].all() and out.sum() == 25
    with pytest.raises(ValueError, match="cells"):
        expand_to_grid(torch.zeros(1, 1, 4, 10), rows=6, cols=8)


def test_uncertainty_union_covers_every_sample():
    # A toy renderer: a one-pixel-wide column at x = round(k[0]).
    def render(k):
        x = torch.arange(20.0)
        return (torch.abs(x - k[:, :1].round()) < 0.5).float()[:, None, None, :].expand(-1, 1, 4, 20)

    k = torch.tensor([[10.0]])
    union = uncertainty_union_mask(k, render, torch.tensor([2.0]), n_samples=64, generator=torch.Generator().manual_seed(0))
    cols = union[0, 0, 0].nonzero().flatten().tolist()
    # the same draws by hand: k_s itself and 64 samples of N(k_s, 2^2), each a column
    draws = 10.0 + 2.0 * torch.randn(64, 1, 1, generator=torch.Generator().manual_seed(0))
    assert cols == sorted({10} | {int(v) for v in draws.flatten().round().tolist()})
    assert len(cols) > 5 and torch.all(union[0, 0] == union[0, 0, :1])  # spread, full columns
    zero = uncertainty_union_mask(k, render, torch.tensor([0.0]), n_samples=8)
    assert zero[0, 0, 0].nonzero().flatten().tolist() == [10]
