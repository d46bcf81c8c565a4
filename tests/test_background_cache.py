"""The x_b cache (tasks/background_cache.py): beta runs once per frame, the cached losses are those
of beta at every step, and augmented items are never served from memory."""

from __future__ import annotations

import pytest
import torch

from strasnet.errors import UsageError
from strasnet.robot.config import default_robot
from strasnet.tasks.background_cache import BackgroundCache, augmented_items
from strasnet.tasks.bottleneck import BottleneckTask
from strasnet.tasks.inpaint import InpaintTask

SIZE = (32, 40)


class CountingBeta:
    """A stand-in beta: x_b = a fixed function of (x, k_s), counting the frames it is asked for."""

    def __init__(self):
        self.frames = 0

    def __call__(self, x, ks):
        self.frames += x.shape[0]
        x_b = (x * 0.7 + 0.1 * ks[:, :1, None, None].tanh()).clamp(0, 1)  # (B, 3, H, W)
        return x_b, (x[:, :1] > 0.5).float()  # (B, 1, H, W)


def test_augmented_flags_per_item():
    assert augmented_items(None, 3) == [False] * 3
    assert augmented_items(True, 2) == [True, True]
    assert augmented_items(torch.tensor([True, False]), 2) == [True, False]
    assert augmented_items(torch.tensor(False), 2) == [False, False]


@pytest.mark.parametrize("storage, tol", [("float32", 0.0), ("float16", 2 ** -11), ("uint8", 0.5 / 255 + 1e-7)])
def test_each_frame_is_computed_once_and_read_back_within_its_storage(storage, tol):
    g = torch.Generator().manual_seed(0)
    x, ks = torch.rand(6, 3, *SIZE, generator=g), torch.rand(6, 6, generator=g)
    frames = torch.tensor([10, 11, 12, 13, 14, 15])
    beta, cache = CountingBeta(), BackgroundCache(storage)
    exact_xb, exact_hole = CountingBeta()(x, ks)
    first, hole = cache.backgrounds(beta, x[:4], ks[:4], frames[:4])
    assert beta.frames == 4
    order = torch.tensor([5, 1, 3, 4, 0])  # another epoch, shuffled, two new frames
    again, hole2 = cache.backgrounds(beta, x[order], ks[order], frames[order])
    assert beta.frames == 6 and len(cache) == 6 and (cache.reads, cache.computed) == (3, 6)
    assert (again - exact_xb[order]).abs().max() <= tol
    assert torch.equal(hole2, exact_hole[order])
    # every epoch sees the same x_b of a frame, the first one included
    assert torch.equal(again[[1, 2, 4]], first[[1, 3, 0]])
    if storage == "uint8":  # 8-bit image values are stored exactly
        u8 = torch.randint(0, 256, (1, 3, *SIZE), generator=g).float() / 255
        same = BackgroundCache("uint8").backgrounds(lambda a, b: (a, a[:, :1]), u8, ks[:1], frames[:1])[0]
        assert torch.equal(same, u8)


def test_augmented_items_always_go_through_beta_and_are_not_stored():
    g = torch.Generator().manual_seed(1)
    x, ks, frames = torch.rand(4, 3, *SIZE, generator=g), torch.rand(4, 6, generator=g), torch.arange(4)
    beta, cache = CountingBeta(), BackgroundCache("float32")
    cache.backgrounds(beta, x, ks, frames)  # the frames' own images
    brighter = (x * 1.3).clamp(0, 1)  # the same frames, photometrically augmented (items 0 and 2)
    augmented = torch.tensor([True, False, True, False])
    x_in = torch.where(augmented[:, None, None, None], brighter, x)
    out, _ = cache.backgrounds(beta, x_in, ks, frames, augmented)
    assert beta.frames == 4 + 2 and cache.bypassed == 2
    assert torch.equal(out, CountingBeta()(x_in, ks)[0])  # the augmented images' x_b, not the stored ones
    assert torch.equal(cache.x_b[0], CountingBeta()(x[:1], ks[:1])[0][0])  # the store keeps the frame's own


def test_a_full_cache_keeps_what_it_holds_and_sends_the_rest_through_beta():
    g = torch.Generator().manual_seed(3)
    x, ks, frames = torch.rand(3, 3, *SIZE, generator=g), torch.rand(3, 6, generator=g), torch.arange(3)
    per_frame = 4 * SIZE[0] * SIZE[1]  # uint8 x_b (3 bytes a pixel) and the bool hole
    beta, cache = CountingBeta(), BackgroundCache("uint8", max_bytes=2 * per_frame)
    first, _ = cache.backgrounds(beta, x, ks, frames)
    again, _ = cache.backgrounds(beta, x, ks, frames)
    assert len(cache) == 2 and cache.nbytes == 2 * per_frame and beta.frames == 3 + 1
    assert torch.equal(first, again)
    assert torch.equal(again[2], CountingBeta()(x[2:], ks[2:])[0][0])  # not held: beta's own value


def test_unknown_storage_is_a_usage_error():
    with pytest.raises(UsageError, match="xb_cache"):
        BackgroundCache("int4")


def bottleneck(tmp_path, xb_cache: str) -> BottleneckTask:
    torch.manual_seed(0)
    robot = default_robot().to_dict()
    inpaint = InpaintTask(robot, SIZE, base=8, depth=2, w_perceptual=0.0)
    ckpt = tmp_path / "i.ckpt"
    torch.save({"hyper_parameters": dict(inpaint.hparams), "state_dict": inpaint.state_dict(),
                "strasnet": inpaint.describe()}, ckpt)
    task = BottleneckTask(robot, SIZE, inpaint_ckpt=str(ckpt), xb_cache=xb_cache,
                          regressor={"backbone": "resnet18", "cut": "layer1", "head_channels": 8, "head_hidden": [8, 8]},
                          decoder_base=4, decoder_depth=2, perceptual_weights=None)
    task.setup("fit")
    return task.train()


@pytest.mark.filterwarnings("ignore:PerceptualLoss")
def test_cached_losses_equal_the_uncached_ones(tmp_path):
    tasks = {c: bottleneck(tmp_path, c) for c in ("off", "float32", "uint8")}
    calls = []
    for c, task in tasks.items():
        task.load_state_dict(tasks["off"].state_dict())
        task.model.beta.register_forward_hook(lambda m, i, o, c=c: calls.append((c, i[0].shape[0])))
    g = torch.Generator().manual_seed(2)
    ks_norm = torch.rand(8, 6, generator=g)
    frames = {"image": torch.rand(8, 3, *SIZE, generator=g), "ks_norm": ks_norm,
              "ks": tasks["off"].robot.joints.denormalise(ks_norm), "frame": torch.arange(100, 108)}
    losses = {c: [] for c in tasks}
    for epoch in range(2):
        for half in (slice(0, 4), slice(4, 8)) if epoch == 0 else (slice(2, 6), slice(6, 8)):
            batch = {k: v[half] for k, v in frames.items()}
            for c, task in tasks.items():
                losses[c].append(torch.stack(task.step_losses(batch)).detach())
    ref = torch.stack(losses["off"])  # (batches, 4): L_a, L_r, loss_psi, loss_both
    assert torch.allclose(torch.stack(losses["float32"]), ref, rtol=1e-5, atol=1e-7)
    assert torch.allclose(torch.stack(losses["uint8"]), ref, rtol=1e-3)
    # beta: 4 batches every step without the cache, the 8 frames once with it
    assert sum(n for c, n in calls if c == "off") == 4 + 4 + 4 + 2
    assert sum(n for c, n in calls if c == "uint8") == 8


@pytest.mark.filterwarnings("ignore")
def test_the_datamodules_batches_keep_the_contract(tmp_path, tiny_dataset):
    """Frames of the real DataModule: cached when recorded, through beta at every step when the
    train split is augmented (data.augment), and the losses those of beta at every step."""
    from strasnet.data.datamodule import SemiSyntheticDataModule

    tasks = {c: bottleneck(tmp_path, c) for c in ("off", "float32")}
    tasks["float32"].load_state_dict(tasks["off"].state_dict())
    for augment in (None, {"enabled": True, "brightness": 0.3, "noise": 0.02}):
        dm = SemiSyntheticDataModule(tiny_dataset, batch_size=4, image_size=SIZE, augment=augment)
        dm.setup("fit")
        batch = next(iter(dm.train_dataloader()))
        assert torch.equal(batch["augmented"], torch.full((4,), augment is not None))
        cache = tasks["float32"].backgrounds
        cache.clear()
        losses = [torch.stack(tasks["float32"].step_losses(batch)).detach() for _ in range(2)]
        assert (cache.reads, len(cache)) == ((0, 0) if augment else (4, 4))  # the second step read them
        ref = torch.stack(tasks["off"].step_losses(batch)).detach()
        for got in losses:
            assert torch.allclose(got, ref, rtol=1e-5, atol=1e-7)
