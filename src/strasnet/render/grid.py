"""Expanding the instrument mask m_s to account for the error of k_s (paper, section II-B).

The paper overlays an a x b grid (6 x 8) on m_s and sets a whole cell to 1 when any pixel of m_s
in it is 1; the expanded mask is the hole the backgroundizer inpaints. Cell boundaries are at
``floor(i * H / rows + 0.5)`` (round half up, not Python's round-half-to-even) so a height not
divisible by ``rows`` gives cells whose sizes differ by at most one pixel, spread evenly.

The uncertainty-aware alternatives (DESIGN "beyond the paper", the paper's future work) are unions
of masks rendered at k_s plus offsets (:func:`offset_union_mask`): random draws of its noise model
(:func:`uncertainty_union_mask`) or a lattice of the box k_s +- t (:func:`box_offsets`).
"""

from __future__ import annotations

from collections.abc import Callable

import torch


def cell_index(size: int, cells: int, device: torch.device | None = None) -> torch.Tensor:
    """Cell number of every pixel along one axis: (size,) int64 in [0, cells)."""
    if not 1 <= cells <= size:
        raise ValueError(f"grid: {cells} cells cannot cover {size} pixels (need 1 <= cells <= size)")
    bounds = torch.floor(torch.arange(cells + 1, dtype=torch.float64) * size / cells + 0.5).long()
    pixels = torch.arange(size)
    return (torch.bucketize(pixels, bounds[1:-1], right=True)).to(device)


def expand_to_grid(mask: torch.Tensor, rows: int = 6, cols: int = 8, threshold: float = 0.5) -> torch.Tensor:
    """Grid-expanded union mask: (B, 1 or I, H, W) -> (B, 1, H, W).

    A cell is 1 where any pixel of any instrument's mask in it exceeds ``threshold`` (binary masks:
    is 1). Output dtype is the mask's if floating, float32 otherwise.
    """
    if mask.dim() != 4:
        raise ValueError(f"expand_to_grid: mask must be (B, I, H, W), got {tuple(mask.shape)}")
    b, _, h, w = mask.shape
    dtype = mask.dtype if mask.is_floating_point() else torch.float32
    occupied, cell = occupied_cells(mask, rows, cols, threshold)
    return occupied.gather(1, cell.expand(b, -1)).view(b, 1, h, w).to(dtype)


def occupied_cells(mask: torch.Tensor, rows: int = 6, cols: int = 8,
                   threshold: float = 0.5) -> tuple[torch.Tensor, torch.Tensor]:
    """The grid cells any instrument's mask touches: (B, I, H, W) -> ``(occupied (B, rows * cols)
    float 0 / 1, cell (1, H * W) the cell of every pixel)``."""
    b, _, h, w = mask.shape
    hit = (mask.float() > threshold).any(dim=1)  # (B, H, W) union over instruments
    ri = cell_index(h, rows, mask.device)  # (H,)
    ci = cell_index(w, cols, mask.device)  # (W,)
    cell = (ri[:, None] * cols + ci[None, :]).reshape(1, -1)  # (1, H*W)
    occupied = torch.zeros(b, rows * cols, dtype=torch.float32, device=mask.device)
    return occupied.scatter_reduce(1, cell.expand(b, -1), hit.reshape(b, -1).float(), reduce="amax"), cell


def offset_union_mask(
    k_s: torch.Tensor,
    render: Callable[[torch.Tensor], torch.Tensor],
    offsets: torch.Tensor,
    threshold: float = 0.5,
) -> torch.Tensor:
    """Union over instruments of the masks of k_s and of k_s + every offset: (B, 1, H, W).

    Args:
        k_s: measured joints (B, n), in whatever units ``render`` takes (normalised or physical).
        render: joints (N, n) -> masks (N, I, H, W), e.g. the analytic soft renderer or a trained
            physical module; masks above ``threshold`` count as instrument.
        offsets: (S, n) shared by all frames, or (S, B, n) per frame, in the units of ``k_s``.
    """
    if k_s.dim() != 2:
        raise ValueError(f"offset_union_mask: k_s must be (B, n), got {tuple(k_s.shape)}")
    b, n = k_s.shape
    if offsets.dim() == 2:
        offsets = offsets[:, None].expand(-1, b, -1)
    if offsets.dim() != 3 or offsets.shape[1:] != (b, n):
        raise ValueError(f"offset_union_mask: offsets {tuple(offsets.shape)} must be (S, n) or (S, {b}, {n})")
    draws = torch.cat([k_s[None], k_s[None] + offsets.to(k_s)], 0)  # (S+1, B, n)
    with torch.no_grad():
        masks = render(draws.reshape(-1, n))  # ((S+1) * B, I, H, W)
    hit = (masks > threshold).any(dim=1).view(draws.shape[0], b, *masks.shape[-2:]).any(dim=0)  # (B, H, W)
    return hit[:, None].to(masks.dtype if masks.is_floating_point() else torch.float32)


def uncertainty_union_mask(
    k_s: torch.Tensor,
    render: Callable[[torch.Tensor], torch.Tensor],
    sigma: torch.Tensor,
    n_samples: int = 16,
    threshold: float = 0.5,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Union of the masks of k_s and of ``n_samples`` draws of k_s + N(0, sigma^2): (B, 1, H, W).

    ``sigma`` (n,) is the standard deviation of the noise of k_s in the units of ``k_s``; the draws
    are independent per frame (``generator`` for reproducible ones); see :func:`offset_union_mask`.
    """
    if k_s.dim() != 2 or sigma.shape != k_s.shape[1:]:
        raise ValueError(f"uncertainty_union_mask: k_s {tuple(k_s.shape)} must be (B, n), sigma (n,); got {tuple(sigma.shape)}")
    b, n = k_s.shape
    noise = torch.randn(n_samples, b, n, generator=generator, dtype=k_s.dtype, device=k_s.device)
    return offset_union_mask(k_s, render, noise * sigma.to(k_s), threshold)  # noise (S, B, n)


def box_offsets(half_width: torch.Tensor, groups: list[list[int]], levels: int = 2) -> torch.Tensor:
    """Offsets (L^g, n) of a lattice of the box +- ``half_width`` (n,): ``levels`` evenly spaced
    values in [-h, h] per joint (2: the corners; 3: corners, edge midpoints and centre).

    ``groups`` are the joint indices of each instrument, all of the same length g. An instrument's
    mask depends on its own joints only, so every instrument may take the same lattice point at
    once: the union of the masks over these L^g offsets equals the union over all L^n points of
    the joint box, at L^g renders instead of L^n.
    """
    if levels < 2:
        raise ValueError(f"box_offsets: levels must be >= 2 (2 = the corners), got {levels}")
    sizes = {len(g) for g in groups}
    if len(sizes) != 1:
        raise ValueError(f"box_offsets: every instrument needs as many joints, got groups {groups}")
    g = sizes.pop()
    unit = torch.linspace(-1.0, 1.0, levels, dtype=torch.float64)  # (L,)
    lattice = torch.cartesian_prod(*[unit] * g).reshape(-1, g)  # (L^g, g)
    out = torch.zeros(lattice.shape[0], half_width.shape[0], dtype=torch.float64)
    for idx in groups:
        out[:, idx] = lattice
    return (out * half_width.double().cpu()).to(half_width.dtype)  # (L^g, n)
