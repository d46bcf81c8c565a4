"""x_b and beta's hole mask of every dataset frame, computed once per fit (:class:`BackgroundCache`).

beta is frozen, and x_b depends only on the frame's image and k_s, both fixed per dataset frame:
the first epoch computes them, the later ones (and the bottleneck's validation, if it asks) read
them. The key is the batch's ``frame`` id (unique in a dataset: ``data/validate.py``).

The contract with the DataModules: the cache is valid only while the image is the frame's own.
A batch may carry ``augmented``, a bool or a (B,) bool tensor, True where its image was changed
(photometric augmentation of the train split): those items go through beta at every step and
are neither read from nor written to the cache. A batch without ``frame`` goes through beta whole.

Storage per frame (``xb_cache`` of the bottleneck stage), in host memory: ``uint8`` (x_b rounded
to 1/255; its known pixels are the 8-bit image, so they stay exact; 1 byte per value),
``float16`` or ``float32`` (the same values as no cache). The hole mask is kept as bool. A frame
reads back the value that was stored, in its first epoch too, so every epoch sees the same x_b.
``xb_cache_max_gb`` bounds the memory (at 570 x 760 a frame takes 1.7 MB in uint8).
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
    """Frame id -> (x_b (3, H, W), hole (1, H, W)) in host memory, as :data:`STORAGES` says, up to
    ``max_bytes`` (frames beyond it go through beta at every step; said once in the log)."""

    def __init__(self, storage: str = "uint8", max_bytes: float = float("inf")):
        if storage not in STORAGES:
            raise UsageError(f"stage.task.xb_cache={storage}: expected {OFF} or one of {', '.join(STORAGES)}")
        if not max_bytes > 0:
            raise UsageError(f"stage.task.xb_cache_max_gb: expected a size > 0, got {max_bytes / 1e9:g} GB")
        self.storage, self.max_bytes = storage, max_bytes
        self.x_b: dict[int, torch.Tensor] = {}
        self.hole: dict[int, torch.Tensor] = {}
        self.nbytes = 0
        self.reads = self.computed = self.bypassed = 0  # frames served from memory / by beta / augmented
        self._said: set[str] = set()

    def __len__(self) -> int:
        return len(self.x_b)

    def clear(self) -> None:
        self.x_b.clear()
        self.hole.clear()
        self.nbytes = self.reads = self.computed = self.bypassed = 0

    def _say_once(self, what: str, line: str) -> None:
        if what not in self._said:
            log.info("x_b cache: %s", line)
            self._said.add(what)

    def encode(self, x_b: torch.Tensor) -> torch.Tensor:
        """x_b (3, H, W) in [0, 1] as stored."""
        if self.storage == "uint8":
            return x_b.mul(255.0).round_().clamp_(0, 255).to(torch.uint8)
        return x_b.to(getattr(torch, self.storage))

    def decode(self, stored: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
        return stored.to(dtype) / 255.0 if self.storage == "uint8" else stored.to(dtype)

    def _store(self, frame: int, x_b: torch.Tensor, hole: torch.Tensor) -> bool:
        x_b, hole = self.encode(x_b).cpu(), (hole > 0.5).cpu()
        size = x_b.numel() * x_b.element_size() + hole.numel()
        if self.nbytes + size > self.max_bytes:
            self._say_once("full", f"full at {self.nbytes / 1e9:.2f} GB ({len(self)} frames): "
                                   "the others go through beta")
            return False
        self.x_b[frame], self.hole[frame] = x_b, hole
        self.nbytes += size
        return True

    def backgrounds(self, beta: Backgroundize, x: torch.Tensor, ks: torch.Tensor, frames: torch.Tensor,
                    augmented: Any = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(x_b (B, 3, H, W), hole (B, 1, H, W)) of a batch: images x (B, 3, H, W), k_s (B, n),
        frame ids (B,); ``beta(x, k_s) -> (x_b, hole)`` computes the items not held."""
        ids = [int(f) for f in frames.reshape(-1).tolist()]
        aug = augmented_items(augmented, len(ids))
        if len(aug) != len(ids):
            raise ValueError(f"batch['augmented'] has {len(aug)} flags for {len(ids)} frames")
        if any(aug):
            self._say_once("augmented", "items marked augmented are backgroundized at every step, not cached")
        x_b = x.new_empty(x.shape)  # (B, 3, H, W)
        hole = x.new_empty((x.shape[0], 1, *x.shape[2:]))  # (B, 1, H, W)
        todo = [i for i, f in enumerate(ids) if aug[i] or f not in self.x_b]
        self.reads += len(ids) - len(todo)
        if todo:
            new_xb, new_hole = beta(x[torch.tensor(todo, device=x.device)], ks[torch.tensor(todo, device=ks.device)])
            for j, i in enumerate(todo):
                if aug[i] or not self._store(ids[i], new_xb[j], new_hole[j]):
                    x_b[i], hole[i] = new_xb[j], new_hole[j]
            self.bypassed += sum(aug)
            self.computed += len(todo) - sum(aug)
        held = [i for i, f in enumerate(ids) if not aug[i] and f in self.x_b]  # read back: the first epoch too
        if held:
            index = torch.tensor(held, device=x.device)
            x_b[index] = self.decode(torch.stack([self.x_b[ids[i]] for i in held]).to(x.device), x.dtype)
            hole[index] = torch.stack([self.hole[ids[i]] for i in held]).to(x.device, x.dtype)
        return x_b, hole
