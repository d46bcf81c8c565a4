"""The backgroundizer beta (paper, section II-B): x, k_s -> x_b, the image without instruments.

m_s is rendered from k_s with the analytic renderer (the exact robot model, binarised: the
paper's "robot-renderer model equivalent to rho"), expanded to account for the error of k_s,
and the covered part of x is inpainted by a partial-convolution U-Net.

Expansions (``expansion``; the hole is always the union over instruments):

- ``grid``: the paper's a x b grid (a cell is 1 if any pixel of m_s in it is 1);
- ``sampled`` (beyond the paper, its own future work): the union of the masks of k_s and of
  ``uncertainty_samples`` draws of k_s + N(0, sigma^2), sigma the robot's k_s noise model
  (``joints.noise_sigma``), drawn afresh at every call;
- ``box``: the union of the masks at k_s and at a lattice of the box k_s +- t
  (``box_tolerance`` t in normalised joint units, as L_a's tolerance; ``box_levels`` values per
  joint, 2 = the corners); deterministic;
- ``both`` / ``box+grid``: ``sampled`` / ``box`` followed by the grid;
- ``none``: m_s itself (a reference for the leak measurement, ``strasnet.bench.mask_leak``).

``uncertainty`` and ``uncertainty+grid``, the names of strasnet 0.1's checkpoints, are read as
``sampled`` and ``both``.

Frozen (eval mode, as in the bottleneck and the fit score), beta keeps the holes it cut, keyed by
the frame's k_s, up to ``cache_mb`` MiB (least recently used dropped first): a frame's hole is then
rendered once per fit (the unions cost 9 to 17 renders a frame) and the draws of ``sampled`` are
the same every epoch, as beta itself is. Training (the inpainting stage) always cuts afresh.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping
from typing import Any, Sequence

import torch
from torch import nn

from strasnet.errors import UsageError
from strasnet.models.inpaint import PartialConvUNet
from strasnet.render.grid import box_offsets, expand_to_grid, offset_union_mask, uncertainty_union_mask
from strasnet.render.soft import SoftRenderer
from strasnet.robot.config import Robot

EXPANSIONS = ("grid", "sampled", "both", "box", "box+grid", "none")
ALIASES = {"uncertainty": "sampled", "uncertainty+grid": "both"}  # names of older checkpoints
# The options of the expansion an InpaintTask records, with the defaults older files lack.
EXPANSION_DEFAULTS: dict[str, Any] = {
    "grid": [6, 8], "expansion": "grid", "uncertainty_samples": 16, "box_tolerance": 0.1, "box_levels": 2,
}


def canonical_expansion(name: str) -> str:
    """Today's name of an expansion (older names read as their aliases); UsageError if unknown."""
    name = ALIASES.get(name, name)
    if name not in EXPANSIONS:
        known = ", ".join(EXPANSIONS + tuple(ALIASES))
        raise UsageError(f"stage.task.expansion: expected one of {known}; got '{name}'")
    return name


def expansion_options(spec: Mapping[str, Any]) -> dict[str, Any]:
    """The Backgroundizer's expansion keyword arguments from an InpaintTask's hyper-parameters or
    a bottleneck's ``backgroundizer`` block (keys a file lacks take the defaults of strasnet 0.1)."""
    out = {key: spec.get(key, default) for key, default in EXPANSION_DEFAULTS.items()}
    out["grid"] = [int(v) for v in out["grid"]]
    t = out["box_tolerance"]
    out["box_tolerance"] = float(t) if isinstance(t, (int, float)) else [float(v) for v in t]
    return out


class Backgroundizer(nn.Module):
    def __init__(
        self,
        robot: Robot,
        image_size: Sequence[int],
        inpainter: PartialConvUNet,
        grid: Sequence[int] = (6, 8),
        expansion: str = "grid",
        uncertainty_samples: int = 16,
        box_tolerance: float | Sequence[float] = 0.1,
        box_levels: int = 2,
        cache_mb: float = 64.0,
    ):
        super().__init__()
        self.robot = robot
        self.grid = (int(grid[0]), int(grid[1]))
        self.expansion = canonical_expansion(expansion)
        self.uncertainty_samples = int(uncertainty_samples)
        self.renderer = SoftRenderer(robot, int(image_size[0]), int(image_size[1]))
        self.inpainter = inpainter
        joints = robot.joints
        self.register_buffer("sigma", torch.as_tensor(joints.noise_sigma, dtype=torch.float32), persistent=False)
        t = torch.as_tensor(box_tolerance, dtype=torch.float32).expand(robot.n_joints)  # (n,) normalised
        if bool((t < 0).any()):
            raise UsageError(f"stage.task.box_tolerance must be >= 0, got {t.tolist()}")
        half = t * torch.as_tensor(joints.span, dtype=torch.float32)  # (n,) physical (mm, deg)
        groups = [joints.of_instrument(name) for name in robot.instrument_names]
        self.register_buffer("box", box_offsets(half, groups, int(box_levels)), persistent=False)  # (L^3, n)
        self.cache_frames = int(cache_mb * 2**20 // (int(image_size[0]) * int(image_size[1])))  # bool holes
        self._holes: OrderedDict[bytes, torch.Tensor] = OrderedDict()  # k_s bytes -> (H, W) bool

    def _render(self, k: torch.Tensor) -> torch.Tensor:
        return self.renderer.hard(k).float()  # (N, I, H, W)

    @torch.no_grad()
    def hole_mask(self, ks: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """k_s (B, n) physical -> expanded hole mask (B, 1, H, W), 1 = to inpaint.

        ``generator`` makes the draws of ``sampled`` / ``both`` reproducible (a CPU generator) and
        bypasses the cache."""
        if self.training or generator is not None or self.cache_frames < 1:
            return self._cut(ks, generator)
        keys = [row.tobytes() for row in ks.detach().float().cpu().numpy()]
        todo = [i for i, key in enumerate(keys) if key not in self._holes]
        if todo:
            for i, hole in zip(todo, self._cut(ks[todo])[:, 0] > 0.5):
                self._holes[keys[i]] = hole
        for key in keys:
            self._holes.move_to_end(key)
        holes = torch.stack([self._holes[key] for key in keys])[:, None].to(ks.device)  # (B, 1, H, W)
        while len(self._holes) > max(self.cache_frames, len(keys)):
            self._holes.popitem(last=False)
        return holes.float()

    def _cut(self, ks: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """The expanded hole of every frame, rendered: (B, n) -> (B, 1, H, W) float."""
        kind = self.expansion.removesuffix("+grid")
        if kind in ("grid", "none"):
            return self.hole_of_masks(self._render(ks))
        if kind in ("sampled", "both"):
            sigma = self.sigma.to(ks)
            if generator is None:
                union = uncertainty_union_mask(ks, self._render, sigma, self.uncertainty_samples)
            else:  # draws on the generator's device (CPU), then moved
                noise = torch.randn(self.uncertainty_samples, *ks.shape, generator=generator, dtype=ks.dtype)
                union = offset_union_mask(ks, self._render, noise.to(ks) * sigma)
        else:  # box
            union = offset_union_mask(ks, self._render, self.box.to(ks))
        grid = self.expansion in ("grid", "both", "box+grid")
        return expand_to_grid(union, *self.grid) if grid else union

    def hole_of_masks(self, masks: torch.Tensor) -> torch.Tensor:
        """The hole of expansions ``grid`` and ``none`` from the binary masks (B, I, H, W) of k_s
        (``renderer.hard(k_s)``, or masks already rendered at k_s): (B, 1, H, W) float."""
        if self.expansion not in ("grid", "none"):
            raise ValueError(f"Backgroundizer.hole_of_masks: expansion {self.expansion!r} cuts its hole from more "
                             "renders than the masks of k_s")
        union = masks.float().amax(1, keepdim=True)  # (B, 1, H, W)
        return expand_to_grid(union, *self.grid) if self.expansion == "grid" else union

    def forward(self, image: torch.Tensor, ks: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """image (B, 3, H, W) in [0, 1], k_s (B, n) -> x_b (B, 3, H, W), hole (B, 1, H, W)."""
        hole = self.hole_mask(ks)
        return self.inpainter.inpaint(image, hole), hole
