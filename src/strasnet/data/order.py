"""The order of the training frames: a function of (seed, epoch) alone, so that a resumed fit
sees, in every epoch, the frames in the order the uninterrupted fit saw them.

:class:`EpochSampler` is the shuffled order that ``DataLoader(shuffle=True, generator=g)`` with
``g`` seeded by ``seed`` gives over consecutive full epochs of one fit (a worker base seed
drawn from ``g``, then one ``randperm``, and a second when the epoch's iterator is exhausted),
rebuilt from the seed at every ``set_epoch`` (Lightning calls it before each training epoch)
instead of carried in a generator that a new fit would seed again. Share ``generator`` with the
DataLoader so the worker base seeds come from the same stream.
"""

from __future__ import annotations

from typing import Iterator

import torch
from torch.utils.data import Sampler


class EpochSampler(Sampler[int]):
    """A permutation of ``range(n)`` per epoch, a function of (``seed``, epoch)."""

    def __init__(self, n: int, seed: int):
        self.n, self.seed, self.epoch = int(n), int(seed), 0
        self.generator = torch.Generator()
        self.set_epoch(0)

    def set_epoch(self, epoch: int) -> None:
        """Put the generator where a fit that started at epoch 0 had it when ``epoch`` began."""
        self.epoch = int(epoch)
        g = self.generator.manual_seed(self.seed)
        for _ in range(self.epoch):
            torch.empty((), dtype=torch.int64).random_(generator=g)  # the DataLoader's base seed
            torch.randperm(self.n, generator=g)
            torch.randperm(self.n, generator=g)  # drawn when the epoch's iterator is exhausted

    def __iter__(self) -> Iterator[int]:
        yield from torch.randperm(self.n, generator=self.generator).tolist()
        torch.randperm(self.n, generator=self.generator)

    def __len__(self) -> int:
        return self.n
