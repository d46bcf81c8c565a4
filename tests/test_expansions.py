"""beta's hole-mask expansions (models/backgroundizer.py): sampled, both, box, their names, the cache."""

import itertools

import numpy as np
import pytest
import torch

from strasnet.errors import UsageError
from strasnet.models.backgroundizer import Backgroundizer, canonical_expansion, expansion_options
from strasnet.render.grid import box_offsets, expand_to_grid, offset_union_mask
from strasnet.render.soft import SoftRenderer
from strasnet.robot.config import default_robot

SIZE = (24, 30)


@pytest.fixture(scope="module")
def robot():
    return default_robot()


@pytest.fixture(scope="module")
def ks(robot):
    g = torch.Generator().manual_seed(1)
    lo, span = torch.tensor(robot.joints.lower), torch.tensor(robot.joints.span)
    return (lo + torch.rand(3, robot.n_joints, generator=g, dtype=torch.float64) * span).float()  # (3, n) physical


def beta(robot, expansion, **kw):
    return Backgroundizer(robot, SIZE, None, expansion=expansion, **kw)  # hole_mask needs no inpainter


def plain(robot, ks):
    return SoftRenderer(robot, *SIZE).hard(ks).any(1, keepdim=True).float()  # (B, 1, H, W)


def test_names_and_aliases():
    assert canonical_expansion("uncertainty") == "sampled" and canonical_expansion("uncertainty+grid") == "both"
    with pytest.raises(UsageError, match="stage.task.expansion.*'dilate'"):
        canonical_expansion("dilate")
    # an inpainting checkpoint of strasnet 0.1 records only grid and expansion
    opts = expansion_options({"grid": [6, 8], "expansion": "uncertainty"})
    assert opts == {"grid": [6, 8], "expansion": "uncertainty", "uncertainty_samples": 16, "box_tolerance": 0.1,
                    "box_levels": 2}
    assert Backgroundizer(default_robot(), SIZE, None, **opts).expansion == "sampled"


def test_sampled_with_sigma_zero_is_the_plain_mask(robot, ks):
    for name, reference in (("sampled", "none"), ("both", "grid")):
        b = beta(robot, name).train()  # training: no cache, fresh draws
        b.sigma.zero_()
        assert torch.equal(b.hole_mask(ks), beta(robot, reference).train().hole_mask(ks))
    assert torch.equal(beta(robot, "none").hole_mask(ks), plain(robot, ks))


def test_box_contains_the_ks_mask_and_is_it_at_zero_width(robot, ks):
    m_s = plain(robot, ks)
    assert m_s.sum() > 0
    for levels in (2, 3):
        hole = beta(robot, "box", box_tolerance=0.1, box_levels=levels).hole_mask(ks)
        assert torch.all(hole >= m_s) and hole.sum() > m_s.sum()
    assert torch.equal(beta(robot, "box", box_tolerance=0.0).hole_mask(ks), m_s)
    grid = beta(robot, "box+grid").hole_mask(ks)
    assert torch.equal(grid, expand_to_grid(beta(robot, "box").hole_mask(ks), 6, 8))


def test_box_lattice_per_instrument_equals_the_full_joint_lattice(robot, ks):
    # Every instrument taking the same corner at once (2^3 renders) gives the union of all 2^6
    # corners of the joint box, because an instrument's mask depends on its own joints only.
    renderer = SoftRenderer(robot, *SIZE)
    half = torch.tensor(0.15 * robot.joints.span, dtype=torch.float32)
    groups = [robot.joints.of_instrument(n) for n in robot.instrument_names]
    shared = box_offsets(half, groups, levels=2)
    assert shared.shape == (8, robot.n_joints)
    full = torch.tensor(list(itertools.product((-1.0, 1.0), repeat=robot.n_joints))) * half  # (64, n)
    render = lambda k: renderer.hard(k).float()  # noqa: E731
    assert torch.equal(offset_union_mask(ks, render, shared), offset_union_mask(ks, render, full))
    three = box_offsets(half, groups, levels=3)
    assert three.shape == (27, robot.n_joints) and bool((three == 0).all(1).any())  # the centre is a point


def test_frozen_beta_keeps_each_frames_hole(robot, ks):
    b = beta(robot, "sampled").eval()
    first = b.hole_mask(ks)
    assert torch.equal(b.hole_mask(ks[[2, 0]]), first[[2, 0]])  # by k_s, whatever the batch
    b.train()
    fresh = [b.hole_mask(ks) for _ in range(3)]
    assert not all(torch.equal(f, first) for f in fresh)  # training draws afresh
    g = beta(robot, "grid", cache_mb=0.001).eval()  # room for one frame: older ones are dropped
    assert g.cache_frames == 1
    assert torch.equal(g.hole_mask(ks), beta(robot, "grid").train().hole_mask(ks))
    assert len(g._holes) == len(ks)  # a batch larger than the room is kept whole, then trimmed
    g.hole_mask(ks[:1])
    assert len(g._holes) == 1


def test_seeded_draws_are_reproducible(robot, ks):
    b = beta(robot, "sampled", uncertainty_samples=4).eval()
    one = b.hole_mask(ks, generator=torch.Generator().manual_seed(3))
    two = b.hole_mask(ks, generator=torch.Generator().manual_seed(3))
    assert torch.equal(one, two) and torch.all(one >= plain(robot, ks))


def test_box_options_travel_from_the_inpaint_fit_to_the_bottleneck(tmp_path, make_dataset):
    # stage=inpaint records the expansion and its options; the bottleneck's frozen beta cuts the same hole.
    from strasnet.hydra_app import run_stage
    from strasnet.tasks.checkpoint import read_checkpoint

    data = make_dataset(tmp_path / "data", n=12, size=(32, 40))
    tiny = ["experiment=smoke", "trainer.max_epochs=1", "trainer.limit_train_batches=1", "trainer.limit_val_batches=1",
            "tolerance=0.05"]
    inpaint = run_stage("fit", [*tiny, "stage=inpaint", f"data.images={data / 'images'}", "data.root=null",
                                "stage.task.base=4", "stage.task.depth=2", "stage.task.w_perceptual=0",
                                "stage.task.expansion=box", "stage.task.box_levels=3"], tmp_path / "inpaint")
    hp = read_checkpoint(inpaint["best_ckpt"])["hyper_parameters"]
    assert (hp["expansion"], hp["box_tolerance"], hp["box_levels"]) == ("box", 0.05, 3)  # t from the global tolerance
    ours = run_stage("fit", [*tiny, "stage=bottleneck", "data=semisynthetic", f"data.root={data}",
                             f"stage.task.inpaint_ckpt={inpaint['best_ckpt']}", "regressor.cut=layer1",
                             "regressor.head_channels=8", "regressor.head_hidden=[8,8]", "stage.task.decoder_base=4",
                             "stage.task.decoder_depth=2", "stage.task.perceptual_backbone=none"], tmp_path / "ours")
    spec = read_checkpoint(ours["best_ckpt"])["hyper_parameters"]["backgroundizer"]
    assert spec == {"base": 4, "depth": 2, "grid": [6, 8], "expansion": "box", "uncertainty_samples": 16,
                    "box_tolerance": 0.05, "box_levels": 3}
    # stage.task.expansion replaces the checkpoint's hole for this fit (the other options stay)
    other = run_stage("fit", [*tiny, "stage=bottleneck", "data=semisynthetic", f"data.root={data}",
                              f"stage.task.inpaint_ckpt={inpaint['best_ckpt']}", "stage.task.expansion=uncertainty",
                              "regressor.cut=layer1", "regressor.head_channels=8", "regressor.head_hidden=[8,8]",
                              "stage.task.decoder_base=4", "stage.task.decoder_depth=2",
                              "stage.task.perceptual_backbone=none"], tmp_path / "other")
    assert read_checkpoint(other["best_ckpt"])["hyper_parameters"]["backgroundizer"] == {**spec, "expansion": "sampled"}


def test_a_bottleneck_expansion_with_an_unknown_name_fails_before_fitting():
    from strasnet.tasks.bottleneck import BottleneckTask

    with pytest.raises(UsageError, match="stage.task.expansion.*'dilate'"):
        BottleneckTask(default_robot().to_dict(), SIZE, expansion="dilate", perceptual_backbone="none")


def test_a_box_tolerance_in_noise_units_is_recorded_per_joint_in_range_units():
    # tolerance_unit=noise reaches stage=inpaint as box_tolerance_unit; the checkpoint records the
    # per-joint normalised box (t * sigma / range), which is what a bottleneck's beta reads.
    from strasnet.tasks.inpaint import InpaintTask

    robot = default_robot()
    task = InpaintTask(robot.to_dict(), SIZE, base=4, depth=2, w_perceptual=0, expansion="box",
                       box_tolerance=0.5, box_tolerance_unit="noise")
    expected = 0.5 * robot.joints.noise_sigma / robot.joints.span
    assert task.hparams["box_tolerance_unit"] == "range"
    np.testing.assert_allclose(task.hparams["box_tolerance"], expected)
    ks = robot.joints.denormalise(torch.full((2, 6), 0.5))
    torch.testing.assert_close(task.backgroundizer.hole_mask(ks),
                               beta(robot, "box", box_tolerance=expected.tolist()).hole_mask(ks))
    with pytest.raises(UsageError, match="box_tolerance_unit=noise takes a scalar box_tolerance"):
        InpaintTask(robot.to_dict(), (32, 40), base=4, depth=2, w_perceptual=0, box_tolerance=[0.1] * 6,
                    box_tolerance_unit="noise")
