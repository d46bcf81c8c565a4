"""Expanding the instrument mask m_s to account for the error of k_s (paper, section II-B).

The paper overlays an a x b grid (6 x 8) on m_s and sets a whole cell to 1 when any pixel of m_s
in it is 1; the expanded mask is the hole the backgroundizer inpaints. Cell boundaries are at
``floor(i * H / rows + 0.5)`` (round half up, not Python's round-half-to-even) so a height not
divisible by ``rows`` gives cells whose sizes differ by at most one pixel, spread evenly.

``uncertainty_union_mask`` is the uncertainty-aware alternative (DESIGN "beyond the paper"): the
union of the masks rendered from samples of k_s plus its noise model.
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
    hit = (mask.float() > threshold).any(dim=1)  # (B, H, W) union over instruments
    ri = cell_index(h, rows, mask.device)  # (H,)
    ci = cell_index(w, cols, mask.device)  # (W,)
    cell = (ri[:, None] * cols + ci[None, :]).expand(b, h, w).reshape(b, -1)  # (B, H*W)
    occupied = torch.zeros(b, rows * cols, dtype=torch.float32, device=mask.device)
    occupied = occupied.scatter_reduce(1, cell, hit.reshape(b, -1).float(), reduce="amax")  # (B, rows*cols)
    return occupied.gather(1, cell).view(b, 1, h, w).to(dtype)


def uncertainty_union_mask(
    k_s: torch.Tensor,
    render: Callable[[torch.Tensor], torch.Tensor],
    sigma: torch.Tensor,
    n_samples: int = 16,
    threshold: float = 0.5,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Union of the masks of k_s and of ``n_samples`` draws of k_s + N(0, sigma^2): (B, 1, H, W).

    Args:
        k_s: measured joints (B, n), in whatever units ``render`` takes (normalised or physical).
        render: joints (N, n) -> masks (N, I, H, W), e.g. the analytic soft renderer or a trained
            physical module; masks above ``threshold`` count as instrument.
        sigma: (n,) standard deviation of the noise of k_s, in the units of ``k_s``.
        n_samples: noisy draws per frame, beside k_s itself.
        generator: for reproducible draws.
    """
    if k_s.dim() != 2 or sigma.shape != k_s.shape[1:]:
        raise ValueError(f"uncertainty_union_mask: k_s {tuple(k_s.shape)} must be (B, n), sigma (n,); got {tuple(sigma.shape)}")
    b, n = k_s.shape
    noise = torch.randn(n_samples, b, n, generator=generator, dtype=k_s.dtype, device=k_s.device)
    draws = torch.cat([k_s[None], k_s[None] + noise * sigma.to(k_s)], 0)  # (S+1, B, n)
    with torch.no_grad():
        masks = render(draws.reshape(-1, n))  # ((S+1) * B, I, H, W)
    hit = (masks > threshold).any(dim=1).view(n_samples + 1, b, *masks.shape[-2:]).any(dim=0)  # (B, H, W)
    return hit[:, None].to(masks.dtype if masks.is_floating_point() else torch.float32)
