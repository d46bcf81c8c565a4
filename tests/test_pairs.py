"""KinematicPairsDataModule: fresh analytic pairs every epoch, or one pool rendered once (and cached)."""

from __future__ import annotations

import torch

from strasnet.data.pairs import KinematicPairsDataModule
from strasnet.render.soft import SoftRenderer
from strasnet.robot.config import default_robot


def _robot_dict() -> dict:
    return default_robot().to_dict()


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
    size = (24, 32)
    robot = default_robot()
    soft = SoftRenderer(robot, *size)
    torch.manual_seed(0)
    fresh = KinematicPairsDataModule(_robot_dict(), size, train_size=40, val_size=8, test_size=8, batch_size=16)
    fresh.setup("fit")
    k1, _ = _epoch(fresh)
    k2, _ = _epoch(fresh)
    assert k1.shape == (40, robot.n_joints) and not torch.allclose(_sorted(k1), _sorted(k2))

    pool = KinematicPairsDataModule(_robot_dict(), size, train_size=40, val_size=8, test_size=8, batch_size=16,
                                    fresh=False, cache_dir=str(tmp_path))
    pool.setup("fit")
    (k1, m1), (k2, m2) = _epoch(pool), _epoch(pool)
    assert torch.equal(_sorted(k1), _sorted(k2))  # the same 40 pairs, reshuffled
    assert not torch.equal(k1, k2)
    assert torch.equal(m1, soft.hard(k1).float())  # masks of the analytic renderer, for the pool's own k
    assert len(list(tmp_path.glob("pairs-train-*.npz"))) == 1

    again = KinematicPairsDataModule(_robot_dict(), size, train_size=40, val_size=8, test_size=8, batch_size=16,
                                     fresh=False, cache_dir=str(tmp_path))
    again.setup("fit")
    assert torch.equal(again.train_set.k, pool.train_set.k) and torch.equal(again.train_set.masks, pool.train_set.masks)
