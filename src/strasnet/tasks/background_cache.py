"""x_b and beta's hole mask of every dataset frame, computed once per fit (:class:`BackgroundCache`).

beta is frozen, and x_b depends only on the frame's image and k_s, both fixed per dataset frame:
the first epoch computes them, the later ones (and the bottleneck's validation, if it asks) read
them. The key is the batch's ``frame`` id (unique in a dataset: ``data/validate.py``).

The contract with the DataModules: the cache is valid only while the image is the frame's own.
A batch may carry ``augmented``, a bool or a (B,) bool tensor, True where its image was changed
(photometric augmentation of the train split): those items go through beta at every step and
are neither read from nor written to the cache. A batch without ``frame`` goes through beta whole.

Storage per frame (``xb_cache`` of the bottleneck stage): ``uint8`` (x_b rounded to 1/255; its
known pixels are the 8-bit image, so they stay exact; 1 byte per value), ``float16`` or
``float32`` (the same values as no cache). The hole mask is kept as bool. A frame reads back the
value that was stored, in its first epoch too, so every epoch sees the same x_b.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import torch

from strasnet.errors import UsageError

STORAGES = ("uint8", "float16", "float32")
OFF = "off"

log = logging.getLogger("strasnet")

Backgroundize = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


def augmented_items(value: Any, batch_size: int) -> list[bool]:
    """The batch's ``augmented`` flag per item: absent (None) = none, a bool = all or none."""
    if value is None:
        return [False] * batch_size
    if isinstance(value, torch.Tensor):
        flags = [bool(v) for v in value.reshape(-1).tolist()]
        return flags * batch_size if len(flags) == 1 else flags
    if isinstance(value, (list, tuple)):
        return [bool(v) for v in value]
    return [bool(value)] * batch_size


class BackgroundCache:
    """Frame id -> (x_b (3, H, W), hole (1, H, W)) in memory, as :data:`STORAGES` says."""

    def __init__(self, storage: str = "uint8"):
        if storage not in STORAGES:
            raise UsageError(f"stage.task.xb_cache={storage}: expected {OFF} or one of {', '.join(STORAGES)}")
        self.storage = storage
        self.x_b: dict[int, torch.Tensor] = {}
        self.hole: dict[int, torch.Tensor] = {}
        self.reads = self.computed = self.bypassed = 0  # frames served from memory / by beta / augmented
        self._said_augmented = False

    def __len__(self) -> int:
        return len(self.x_b)

    def clear(self) -> None:
        self.x_b.clear()
        self.hole.clear()
        self.reads = self.computed = self.bypassed = 0

    @property
    def nbytes(self) -> int:
        return sum(t.numel() * t.element_size() for d in (self.x_b, self.hole) for t in d.values())

    def encode(self, x_b: torch.Tensor) -> torch.Tensor:
        """x_b (3, H, W) in [0, 1] as stored."""
        if self.storage == "uint8":
            return x_b.mul(255.0).round_().clamp_(0, 255).to(torch.uint8)
        return x_b.to(getattr(torch, self.storage))

    def decode(self, stored: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
        return stored.to(dtype) / 255.0 if self.storage == "uint8" else stored.to(dtype)

    def backgrounds(self, beta: Backgroundize, x: torch.Tensor, ks: torch.Tensor, frames: torch.Tensor,
                    augmented: Any = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(x_b (B, 3, H, W), hole (B, 1, H, W)) of a batch: images x (B, 3, H, W), k_s (B, n),
        frame ids (B,); ``beta(x, k_s) -> (x_b, hole)`` computes the items not held."""
        ids = [int(f) for f in frames.reshape(-1).tolist()]
        aug = augmented_items(augmented, len(ids))
        if len(aug) != len(ids):
            raise ValueError(f"batch['augmented'] has {len(aug)} flags for {len(ids)} frames")
        if any(aug) and not self._said_augmented:
            log.info("x_b cache: items marked augmented are backgroundized at every step, not cached")
            self._said_augmented = True
        dtype = x.dtype
        x_b = x.new_empty(x.shape)  # (B, 3, H, W)
        hole = x.new_empty((x.shape[0], 1, *x.shape[2:]))  # (B, 1, H, W)
        todo = [i for i, f in enumerate(ids) if aug[i] or f not in self.x_b]
        if todo:
            index = torch.tensor(todo, device=x.device)
            new_xb, new_hole = beta(x[index], ks[index])
            for j, i in enumerate(todo):
                if aug[i]:
                    x_b[i], hole[i] = new_xb[j], new_hole[j]
                else:
                    self.x_b[ids[i]] = self.encode(new_xb[j])
                    self.hole[ids[i]] = new_hole[j] > 0.5
        for i, f in enumerate(ids):
            if not aug[i]:
                x_b[i] = self.decode(self.x_b[f], dtype)
                hole[i] = self.hole[f].to(dtype)
        n_aug = sum(aug)
        self.bypassed += n_aug
        self.computed += len(todo) - n_aug
        self.reads += len(ids) - len(todo)
        return x_b, hole
