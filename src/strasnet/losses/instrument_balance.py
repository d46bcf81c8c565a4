"""A spatial weight for L_r that gives every instrument the same say, whatever its size.

L_r is a mean over the image, so an instrument counts in it by the pixels it covers: a small, far
instrument moves the loss by a few per cent per sigma of its joints where a large one moves it by
a fifth (docs/studies/right-instrument.md). The weight map of :func:`instrument_balance_weight`
keeps a share ``1 - balance`` of the plain mean and splits the share ``balance`` equally between the
instruments present in the frame, each spread over its own region (the grid cells that its
silhouette at k_s touches, :func:`instrument_cells`: the grid of beta's hole). Its mean over
every frame is 1, so the loss keeps its scale against L_a; ``balance = 0`` is the paper's L_r.

The regions come from k_s, not from the labels: the hole is cut there because the true
instrument lies within it.
"""

from __future__ import annotations

import torch

from strasnet.render.grid import cell_index, occupied_cells


def instrument_cells(masks: torch.Tensor, rows: int, cols: int) -> torch.Tensor:
    """The cells of a ``rows`` x ``cols`` grid (beta's, :func:`~strasnet.render.grid.expand_to_grid`)
    that each instrument's silhouette touches: (B, I, H, W) binary masks -> (B, I, rows, cols) bool."""
    b, i, h, w = masks.shape
    occupied, _ = occupied_cells(masks.reshape(b * i, 1, h, w), rows, cols)
    return occupied.view(b, i, rows, cols) > 0


def cells_to_regions(cells: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(B, I, rows, cols) cells -> (B, I, H, W) float regions, 1 on every pixel of a marked cell."""
    rows, cols = cells.shape[-2:]
    ri, ci = cell_index(height, rows, cells.device), cell_index(width, cols, cells.device)
    return cells[:, :, ri][:, :, :, ci].float()


def instrument_balance_weight(regions: torch.Tensor, balance: float) -> torch.Tensor:
    """Per-pixel weights (B, 1, H, W) of mean 1 in every frame.

    ``regions`` (B, I, H, W) in {0, 1}: where each instrument is. A frame's weight is
    ``(1 - balance) + balance * mean_i(region_i / share_i)`` over the instruments present in it
    (``share_i``: the fraction of the frame that region_i covers), so that each instrument's
    region carries ``balance / n_present`` of the frame's total weight; a frame without any
    instrument gets 1 everywhere.
    """
    if not 0.0 <= balance <= 1.0:
        raise ValueError(f"instrument balance must be in [0, 1], got {balance}")
    regions = regions.float()
    share = regions.flatten(2).mean(2)  # (B, I)
    present = share > 0
    n = present.sum(1)  # (B,)
    per = regions / share.clamp_min(1e-12)[..., None, None]  # each region's mean over the frame: 1
    per = per.sum(1, keepdim=True) / n.clamp_min(1)[:, None, None, None]  # (B, 1, H, W)
    per = torch.where((n > 0)[:, None, None, None], per, torch.ones_like(per))
    return (1.0 - balance) + balance * per
