"""KinematicPairsDataModule: fresh analytic pairs every epoch, or one pool rendered once (and cached)."""

from __future__ import annotations

import torch

from strasnet.data.pairs import KinematicPairsDataModule
from strasnet.render.soft import SoftRenderer
from strasnet.robot.config import default_robot


def _pairs(**kwargs) -> KinematicPairsDataModule:
    dm = KinematicPairsDataModule(default_robot().to_dict(), (24, 32), train_size=40, val_size=8, test_size=8,
                                  batch_size=16, **kwargs)
    dm.setup("fit")
    return dm


def _epoch(dm: KinematicPairsDataModule) -> tuple[torch.Tensor, torch.Tensor]:
    ks, ms = [], []
    for batch in dm.train_dataloader():
        batch = dm.on_after_batch_transfer(batch, 0)
        ks.append(batch["k"])
        ms.append(batch["masks"])
    return torch.cat(ks), torch.cat(ms)


def _sorted(k: torch.Tensor) -> torch.Tensor:
    return k[torch.argsort(k[:, 0])]


def test_fresh_pairs_change_every_epoch_and_a_pool_does_not(tmp_path):
    robot = default_robot()
    soft = SoftRenderer(robot, 24, 32)
    torch.manual_seed(0)
    fresh = _pairs()
    k1, _ = _epoch(fresh)
    k2, _ = _epoch(fresh)
    assert k1.shape == (40, robot.n_joints) and not torch.allclose(_sorted(k1), _sorted(k2))

    pool = _pairs(fresh=False, cache_dir=str(tmp_path))
    (k1, m1), (k2, _) = _epoch(pool), _epoch(pool)
    assert torch.equal(_sorted(k1), _sorted(k2))  # the same 40 pairs, reshuffled
    assert not torch.equal(k1, k2)
    assert torch.equal(m1, soft.hard(k1).float())  # masks of the analytic renderer, for the pool's own k
    assert len(list(tmp_path.glob("pairs-train-*.npz"))) == 1

    again = _pairs(fresh=False, cache_dir=str(tmp_path))
    assert torch.equal(again.train_set.k, pool.train_set.k) and torch.equal(again.train_set.masks, pool.train_set.masks)
