"""The order of the training frames: a function of (seed, epoch) alone, so that a resumed fit
sees, in every epoch, the frames in the order the uninterrupted fit saw them.

:class:`EpochSampler` gives the order that ``DataLoader(shuffle=True, generator=g)`` with ``g``
seeded by ``seed`` gives over consecutive full epochs of one fit (per epoch, from ``g``: the
loader's worker base seed, one ``randperm``, and a second when the epoch's iterator is
exhausted), but rebuilt from the seed for the epoch it is told (``set_epoch``; Lightning calls
it before every training epoch) instead of carried in a generator that a new fit seeds again.
That old stream is reproduced when every epoch's iterator runs to its end (a last, partial
batch); when the training frames divide into whole batches, Lightning ended an epoch without
exhausting the iterator and the old stream drew one permutation fewer, so such fits (the demo's)
see another order than before from their second epoch on.
Pass ``loader_generator`` to the DataLoader: it is put where that epoch's base seed is drawn.
Under DDP, Lightning wraps the sampler and sets the wrapper's epoch; :class:`SamplerEpoch` (a
callback of every fit) sets the wrapped EpochSampler's too.
"""

from __future__ import annotations

from typing import Iterator

import lightning as L
import torch
from torch.utils.data import Sampler


class EpochSampler(Sampler[int]):
    """A permutation of ``range(n)`` per epoch, a function of (``seed``, epoch)."""

    def __init__(self, n: int, seed: int):
        self.n, self.seed, self.epoch = int(n), int(seed), 0
        self.loader_generator = torch.Generator()
        self.set_epoch(0)

    def _generator_at(self, epoch: int) -> torch.Generator:
        """The generator of a fit that started at epoch 0, where it was when ``epoch`` began."""
        g = torch.Generator().manual_seed(self.seed)
        for _ in range(epoch):
            torch.empty((), dtype=torch.int64).random_(generator=g)  # the DataLoader's base seed
            torch.randperm(self.n, generator=g)
            torch.randperm(self.n, generator=g)  # drawn when the epoch's iterator is exhausted
        return g

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)
        self.loader_generator.set_state(self._generator_at(self.epoch).get_state())

    def __iter__(self) -> Iterator[int]:
        g = self._generator_at(self.epoch)
        torch.empty((), dtype=torch.int64).random_(generator=g)  # where the base seed was drawn
        yield from torch.randperm(self.n, generator=g).tolist()
        self.epoch += 1  # a plain loop over epochs (no set_epoch) goes on as the old stream did

    def __len__(self) -> int:
        return self.n


def _inner_samplers(loaders) -> Iterator[EpochSampler]:
    if isinstance(loaders, dict):
        loaders = list(loaders.values())
    for dl in loaders if isinstance(loaders, (list, tuple)) else [loaders]:
        sampler = getattr(dl, "sampler", None)
        inner = getattr(getattr(sampler, "dataset", None), "_sampler", None)  # Lightning's DistributedSamplerWrapper
        if isinstance(inner, EpochSampler):
            yield inner


class SamplerEpoch(L.Callback):
    """Before each training epoch (and before its iterator exists): the epoch of an EpochSampler
    that Lightning wrapped for DDP, which it cannot see."""

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        for sampler in _inner_samplers(trainer.train_dataloader):
            sampler.set_epoch(trainer.current_epoch)
