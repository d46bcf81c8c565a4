"""The order of the training frames is a function of (seed, epoch) (strasnet.data.order)."""

from __future__ import annotations

import torch
from lightning.fabric.utilities.distributed import DistributedSamplerWrapper
from torch.utils.data import DataLoader

from strasnet.data.order import EpochSampler, SamplerEpoch


def _epochs(make_loader, n_epochs, set_epoch=True):
    out = []
    for e in range(n_epochs):
        loader = make_loader()
        if set_epoch:
            loader.sampler.set_epoch(e)
        out.append([i for b in loader for i in b.tolist()])
    return out


def test_the_order_is_the_shuffled_loaders_and_a_function_of_the_epoch():
    for n, batch in ((13, 4), (12, 4)):
        ref = DataLoader(list(range(n)), batch_size=batch, shuffle=True, generator=torch.Generator().manual_seed(5))
        before = [[i for b in ref for i in b.tolist()] for _ in range(4)]
        sampler = EpochSampler(n, 5)
        loader = DataLoader(list(range(n)), batch_size=batch, sampler=sampler, generator=sampler.loader_generator)
        fresh = [[i for b in loader for i in b.tolist()] for _ in range(4)]  # no set_epoch: a plain loop
        assert fresh == before
        # a new sampler (a resumed fit) told the epoch gives that epoch's order
        for e in (3, 1, 2):
            again = EpochSampler(n, 5)
            again.set_epoch(e)
            assert list(again) == before[e]


def test_a_sampler_wrapped_for_ddp_is_told_the_epoch():
    sampler = EpochSampler(10, 0)
    wrapped = DistributedSamplerWrapper(sampler, num_replicas=2, rank=0, shuffle=False)
    loader = DataLoader(list(range(10)), batch_size=5, sampler=wrapped)

    class Trainer:
        train_dataloader = loader
        current_epoch = 3

    SamplerEpoch().on_train_epoch_start(Trainer(), None)
    expected = EpochSampler(10, 0)
    expected.set_epoch(3)
    assert sampler.epoch == 3 and list(wrapped) == list(expected)[0::2]
