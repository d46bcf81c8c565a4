"""L_r weighed per instrument by its own area (stage.task.instrument_balance).

Independent truths: hand-computed weights on a 2 x 2 grid, the grid expansion of
``render.grid.expand_to_grid`` one instrument at a time, per-layer mean squared differences
computed by hand from the feature maps.
"""

import pytest
import torch
import torch.nn.functional as F

from strasnet.errors import UsageError
from strasnet.losses.instrument_balance import cells_to_regions, instrument_balance_weight, instrument_cells
from strasnet.losses.perceptual import PerceptualLoss
from strasnet.render.grid import expand_to_grid

from test_bottleneck_step import tiny_task_and_batch


def two_instruments() -> torch.Tensor:
    """One 8 x 8 frame on a 2 x 2 grid: instrument 0 in the top-left cell (a quarter of the
    frame), instrument 1 across both bottom cells (half of it)."""
    regions = torch.zeros(1, 2, 8, 8)
    regions[0, 0, :4, :4] = 1
    regions[0, 1, 4:, :] = 1
    return regions


def test_each_instrument_gets_an_equal_share_by_hand():
    w = instrument_balance_weight(two_instruments(), 1.0)[0, 0]
    # balance 1: each instrument's region carries half the weight, spread over its own pixels
    assert torch.allclose(w[:4, :4], torch.full((4, 4), 2.0))  # 0.5 of 64 over 16 pixels
    assert torch.allclose(w[4:, :], torch.full((4, 8), 1.0))  # 0.5 of 64 over 32 pixels
    assert torch.equal(w[:4, 4:], torch.zeros(4, 4))
    half = instrument_balance_weight(two_instruments(), 0.5)[0, 0]
    assert torch.allclose(half, 0.5 + 0.5 * w)
    assert torch.allclose(half.mean(), torch.tensor(1.0))


def test_absent_instruments_and_the_papers_mean():
    regions = two_instruments()
    regions[0, 1] = 0  # instrument 1 out of view: instrument 0 carries the whole share
    w = instrument_balance_weight(regions, 1.0)[0, 0]
    assert torch.allclose(w[:4, :4], torch.full((4, 4), 4.0)) and w[4:].abs().sum() == 0
    none = instrument_balance_weight(torch.zeros(3, 2, 8, 8), 0.7)
    assert torch.equal(none, torch.ones(3, 1, 8, 8))
    assert torch.equal(instrument_balance_weight(two_instruments(), 0.0), torch.ones(1, 1, 8, 8))
    with pytest.raises(ValueError, match="balance"):
        instrument_balance_weight(two_instruments(), 1.5)


def test_cells_are_the_grid_expansion_of_each_instrument_alone():
    masks = torch.rand(5, 2, 37, 53, generator=torch.Generator().manual_seed(0)) > 0.97
    regions = cells_to_regions(instrument_cells(masks, 6, 8), 37, 53)
    expect = torch.cat([expand_to_grid(masks[:, i:i + 1], 6, 8) for i in range(2)], dim=1)
    assert torch.equal(regions, expect)


def test_weighted_pixel_loss_by_hand():
    loss = PerceptualLoss("none")
    a, b = torch.rand(2, 3, 8, 8), torch.rand(2, 3, 8, 8)
    w = instrument_balance_weight(two_instruments().expand(2, -1, -1, -1), 0.5)
    expect = ((a - b).square().mean(1, keepdim=True) * w).flatten(1).mean(1)
    assert torch.allclose(loss.per_frame(a, b, w), expect)
    assert torch.allclose(loss(a, b, w), expect.mean())
    assert torch.allclose(loss(a, b, torch.ones(2, 1, 8, 8)), F.mse_loss(a, b))
    # only the weighted pixels count: a difference outside every region is worth 1 - balance
    c = a.clone()
    c[:, :, :4, 4:] += 0.5  # the top-right cell, no instrument
    full = instrument_balance_weight(two_instruments().expand(2, -1, -1, -1), 1.0)
    assert torch.allclose(loss(c, a, full), torch.tensor(0.0))
    with pytest.raises(ValueError, match="weight must be"):
        loss(a, b, torch.ones(2, 3, 8, 8))


def test_weighted_features_by_hand():
    loss = PerceptualLoss("efficientnet_lite0")
    g = torch.Generator().manual_seed(1)
    a, b = torch.rand(2, 3, 32, 40, generator=g), torch.rand(2, 3, 32, 40, generator=g)
    w = torch.rand(2, 1, 32, 40, generator=g) * 2
    fa, fb = loss.features(a), loss.features(b)
    expect = sum(((x - y).square().mean(1, keepdim=True) * F.adaptive_avg_pool2d(w, x.shape[-2:])).flatten(1).mean(1)
                 for x, y in zip(fa, fb)) / 3
    assert torch.allclose(loss.per_frame(a, b, w), expect, rtol=1e-5)
    assert torch.allclose(loss(a, b, torch.ones(2, 1, 32, 40)), loss(a, b), rtol=1e-5)


def test_the_task_weighs_its_training_loss_and_renders_each_ks_once(tmp_path, monkeypatch):
    task, batch, _ = tiny_task_and_batch(tmp_path, instrument_balance=0.5)
    renders = []
    hard = task.eval_renderer.hard
    monkeypatch.setattr(task.eval_renderer, "hard", lambda k: renders.append(len(k)) or hard(k))
    w = task.reconstruction_weight(batch["ks"])
    regions = torch.cat([expand_to_grid(hard(batch["ks"])[:, i:i + 1], *task.model.beta.grid) for i in range(2)], 1)
    assert torch.allclose(w, instrument_balance_weight(regions, 0.5))
    assert torch.allclose(w.flatten(1).mean(1), torch.ones(4, dtype=w.dtype))
    assert torch.equal(task.reconstruction_weight(batch["ks"]), w) and renders == [4]  # kept, not rendered again
    l_a, l_r, loss_psi, _ = task.step_losses(batch)
    out = task.model(batch["image"], batch["ks"])
    assert torch.allclose(l_r, task.loss_r(out.x_hat, batch["image"], w))
    plain, _, _ = tiny_task_and_batch(tmp_path)
    assert plain.reconstruction_weight(batch["ks"]) is None
    with pytest.raises(UsageError, match="instrument_balance"):
        tiny_task_and_batch(tmp_path, instrument_balance=1.5)
