"""Photometric augmentation of the train split (strasnet.data.augment): nothing moves, images stay
in [0, 1], draws are a function of (seed, epoch, frame), val / test never change; and the other
two regularisers of psi (head dropout, weight decay) do what they say."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.utils import instantiate
from lightning.fabric.utilities.distributed import DistributedSamplerWrapper

from strasnet.data.augment import AugmentedFrames, EpochKeys, PhotometricAugment, build_augment, frame_generator
from strasnet.data.datamodule import SemiSyntheticDataModule
from strasnet.data.order import SamplerEpoch
from strasnet.errors import UsageError
from strasnet.models.regressor import Regressor
from strasnet.paths import CONF_DIR
from strasnet.robot.config import default_robot
from strasnet.tasks.baseline import BaselineTask

COLOUR_ONLY = dict(blur_sigma=0.0, noise=0.0)
ON = {"enabled": True}


def _blocks(h: int = 24, w: int = 30) -> torch.Tensor:
    """(3, H, W): four flat colour blocks and a bright 3 x 3 square at (15, 7)."""
    img = torch.empty(3, h, w)
    colours = torch.tensor([[0.6, 0.3, 0.2], [0.2, 0.5, 0.4], [0.7, 0.6, 0.5], [0.3, 0.2, 0.6]])
    for i, (ys, xs) in enumerate([(slice(0, h // 2), slice(0, w // 2)), (slice(0, h // 2), slice(w // 2, w)),
                                  (slice(h // 2, h), slice(0, w // 2)), (slice(h // 2, h), slice(w // 2, w))]):
        img[:, ys, xs] = colours[i].view(3, 1, 1)
    img[:, 14:17, 6:9] = torch.tensor([0.95, 0.9, 0.85]).view(3, 1, 1)
    return img


def _classes(img: torch.Tensor) -> np.ndarray:
    """(H, W) label of each pixel's colour: pixels share a label iff their colours are equal."""
    flat = img.permute(1, 2, 0).reshape(-1, 3).numpy()
    _, labels = np.unique(flat.round(6), axis=0, return_inverse=True)
    return labels.reshape(img.shape[1:])


def test_colour_changes_move_nothing():
    img = _blocks()
    aug = PhotometricAugment(**COLOUR_ONLY)
    for frame in range(8):
        out = aug(img.clone(), frame_generator(0, 0, frame))
        assert not torch.allclose(out, img)  # it did change the colours
        assert (_classes(out) == _classes(img)).all()  # equal pixels stay equal, different ones different
    # Brightness and contrast alone are increasing maps of the value: the bright square stays the argmax.
    bc = PhotometricAugment(brightness=0.3, contrast=0.3, saturation=0.0, hue=0.0, **COLOUR_ONLY)
    for frame in range(8):
        grey = bc(img.clone(), frame_generator(1, 0, frame)).mean(0)
        assert divmod(int(grey.argmax()), img.shape[2]) == (14, 6)  # the square's first pixel


def test_blur_keeps_the_centroid_of_a_blob():
    h, w, cy, cx = 40, 50, 17.3, 28.6
    yy, xx = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    blob = torch.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * 2.0**2)).expand(3, h, w).clone()
    blur = PhotometricAugment(brightness=0, contrast=0, saturation=0, hue=0, blur_sigma=2.0, blur_probability=1.0, noise=0)
    out = blur(blob.clone(), frame_generator(0, 0, 3))[0]
    assert out.max() < 0.95  # blurred: the peak of the unit blob fell
    centroid = ((out * yy).sum() / out.sum(), (out * xx).sum() / out.sum())
    assert centroid[0].item() == pytest.approx(cy, abs=0.02) and centroid[1].item() == pytest.approx(cx, abs=0.02)


def test_noise_is_zero_mean_and_at_most_its_std():
    grey = torch.full((3, 64, 80), 0.5)
    aug = PhotometricAugment(brightness=0, contrast=0, saturation=0, hue=0, blur_sigma=0, noise=0.05)
    stds = []
    for frame in range(10):
        out = aug(grey.clone(), frame_generator(0, 0, frame))
        assert out.mean().item() == pytest.approx(0.5, abs=0.003)
        stds.append(out.std().item())
    assert max(stds) <= 0.05 * 1.05 and max(stds) > 0.01  # std drawn in [0, noise]


def test_images_stay_in_the_unit_interval():
    g = torch.Generator().manual_seed(0)
    img = torch.rand(3, 32, 40, generator=g)
    img[:, :8] = 1.0
    img[:, 8:16] = 0.0
    strong = PhotometricAugment(brightness=0.9, contrast=0.9, saturation=0.9, hue=0.5, blur_sigma=2.0,
                                blur_probability=0.5, noise=0.3)
    for frame in range(20):
        out = strong(img.clone(), frame_generator(0, 0, frame))
        assert out.shape == img.shape and out.dtype == img.dtype
        assert out.min() >= 0.0 and out.max() <= 1.0


def test_draws_are_a_function_of_seed_epoch_and_frame():
    img, aug = _blocks(), PhotometricAugment()
    a = aug(img.clone(), frame_generator(3, 1, 5))
    torch.testing.assert_close(aug(img.clone(), frame_generator(3, 1, 5)), a, rtol=0, atol=0)
    for other in ((4, 1, 5), (3, 2, 5), (3, 1, 6)):
        assert not torch.allclose(aug(img.clone(), frame_generator(*other)), a)


def _train_batches(root, epochs=(0, 1), **kw):
    dm = SemiSyntheticDataModule(root, batch_size=4, **kw)
    dm.setup("fit")
    loader = dm.train_dataloader()
    out = []
    for e in epochs:
        loader.sampler.set_epoch(e)  # as Lightning does before every epoch
        out += list(loader)
    return dm, out


def test_train_split_only_and_reproducible(tiny_dataset):
    raw, raw_batches = _train_batches(tiny_dataset)
    dm, batches = _train_batches(tiny_dataset, augment={**ON, "noise": 0.05})
    assert not any(b["augmented"].any() for b in raw_batches)  # off by default
    assert all(b["augmented"].all() for b in batches)
    raw_image = {(e, int(f)): im for e in (0, 1) for b in raw_batches[e * 2:(e + 1) * 2] for f, im in zip(b["frame"], b["image"])}
    for e in (0, 1):
        for b in batches[e * 2:(e + 1) * 2]:
            for f, im in zip(b["frame"], b["image"]):
                assert not torch.allclose(im, raw_image[(e, int(f))])
                assert im.min() >= 0 and im.max() <= 1
    # Same frames, same order, same k / k_s / masks: only the image changed.
    for b, r in zip(batches, raw_batches):
        for key in ("frame", "ks", "k", "masks"):
            torch.testing.assert_close(b[key], r[key])
    # The same frame looks different in another epoch.
    first = {int(f): im for b in batches[:2] for f, im in zip(b["frame"], b["image"])}
    second = {int(f): im for b in batches[2:] for f, im in zip(b["frame"], b["image"])}
    assert all(not torch.allclose(first[f], second[f]) for f in first)
    # Reproducible: a second module with the same seed, and one worker process, give the same
    # batches (the key carries the epoch into the worker); another seed does not.
    _, again = _train_batches(tiny_dataset, augment={**ON, "noise": 0.05}, num_workers=1)
    for a, b in zip(batches, again):
        torch.testing.assert_close(a["image"], b["image"], rtol=0, atol=0)
    _, seeded = _train_batches(tiny_dataset, augment={**ON, "noise": 0.05}, seed=1)
    assert not torch.allclose(torch.cat([b["image"] for b in seeded]).sort(0).values,
                              torch.cat([b["image"] for b in batches]).sort(0).values)
    # Validation, test and predict frames are never changed.
    for name in ("val_dataloader", "test_dataloader", "predict_dataloader"):
        for b, r in zip(getattr(dm, name)(), getattr(raw, name)()):
            assert not b["augmented"].any()
            torch.testing.assert_close(b["image"], r["image"], rtol=0, atol=0)


def test_keys_survive_lightnings_ddp_wrapper():
    """Each DDP process wraps its own EpochKeys; SamplerEpoch reaches it through the wrapper."""
    ranks = [DistributedSamplerWrapper(EpochKeys(10, seed=0), num_replicas=2, rank=r, shuffle=False) for r in (0, 1)]
    for wrapper in ranks:
        trainer = type("T", (), {"current_epoch": 3, "train_dataloader": type("D", (), {"sampler": wrapper})()})()
        SamplerEpoch().on_train_epoch_start(trainer, None)  # sets the wrapped EpochKeys' epoch
    keys = [k for w in ranks for k in w]
    assert sorted(i for i, _ in keys) == list(range(10)) and {e for _, e in keys} == {3}


def test_config_group_mirrors_the_code(tmp_path):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        off = compose("config", [f"paths.root_dir={tmp_path}", "stage=baseline"])
        on = compose("config", [f"paths.root_dir={tmp_path}", "stage=baseline", "data=phantom",
                                "data/augment=photometric", "data.augment.noise=0.01"])
    assert off.data.augment.enabled is False and instantiate(off.data).augment is None
    assert instantiate(on.data).augment == PhotometricAugment(noise=0.01)  # the YAML's values are the code's defaults
    with pytest.raises(UsageError, match="data.augment: unknown key"):
        build_augment({**ON, "sharpness": 0.1})
    with pytest.raises(UsageError, match="data.augment.hue"):
        build_augment({**ON, "hue": 0.7})


def test_augmented_frames_accept_a_plain_index(tiny_dataset):
    dm = SemiSyntheticDataModule(tiny_dataset, augment=ON)
    dm.setup("fit")
    assert isinstance(dm.train_set, AugmentedFrames)
    torch.testing.assert_close(dm.train_set[2]["image"], dm.train_set[(2, 0)]["image"], rtol=0, atol=0)


# -- head dropout and weight decay ---------------------------------------------------------------
def test_head_dropout_is_active_in_training_only():
    torch.manual_seed(0)
    net = Regressor(backbone="resnet18", cut="layer1", head_channels=8, head_hidden=(16, 16), head_dropout=0.5)
    plain = Regressor(backbone="resnet18", cut="layer1", head_channels=8, head_hidden=(16, 16))
    plain.load_state_dict(net.state_dict())  # dropout adds no parameter: the same keys
    x = torch.rand(4, 3, 32, 40)
    net.eval(), plain.eval()
    torch.testing.assert_close(net(x), net(x), rtol=0, atol=0)
    torch.testing.assert_close(net(x), plain(x), rtol=0, atol=0)  # eval: no dropout at all
    net.train(), plain.train()
    for m in list(net.modules()) + list(plain.modules()):  # batch statistics out of the way
        if isinstance(m, torch.nn.BatchNorm2d):
            m.eval()
    assert not torch.allclose(net(x), net(x))  # a fresh mask every call
    torch.testing.assert_close(plain(x), plain(x), rtol=0, atol=0)  # p = 0: no randomness


@pytest.mark.parametrize("decoupled", [False, True])
def test_weight_decay_reaches_the_optimiser(decoupled):
    """One step on a zero loss: AdamW shrinks every weight by lr * wd; Adam's L2 term is a gradient
    wd * p, which its first normalised step turns into a move of lr against the sign of p."""
    task = BaselineTask(default_robot().to_dict(), (32, 40), weight_decay=0.1, decoupled_weight_decay=decoupled,
                        lr=1e-3, regressor={"backbone": "resnet18", "cut": "layer1", "head_channels": 8,
                                            "head_hidden": [8, 8]})
    opt = task.configure_optimizers()["optimizer"]
    assert type(opt) is (torch.optim.AdamW if decoupled else torch.optim.Adam)
    assert opt.param_groups[0]["weight_decay"] == 0.1
    p = task.psi.heads["left"].fc[0].weight
    before = p.detach().clone()
    opt.zero_grad()
    (0 * sum(q.sum() for q in task.psi.parameters())).backward()
    opt.step()
    g = 0.1 * before  # Adam's L2 gradient; its first step is lr * m_hat / (sqrt(v_hat) + eps) = lr * g / (|g| + eps)
    expected = before * (1 - 1e-3 * 0.1) if decoupled else before - 1e-3 * g / (g.abs() + 1e-8)
    torch.testing.assert_close(p.detach(), expected, rtol=0, atol=1e-7)


def test_one_weight_decay_for_the_three_regressors(tmp_path):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfgs = [compose("config", [f"paths.root_dir={tmp_path}", f"stage={s}", "weight_decay=0.03",
                                   "decoupled_weight_decay=true", "regressor.head_dropout=0.2"])
                for s in ("baseline", "bottleneck")]
    for cfg in cfgs:
        assert cfg.stage.task.weight_decay == 0.03 and cfg.stage.task.decoupled_weight_decay is True
        assert cfg.stage.task.regressor.head_dropout == 0.2


# -- a fit with augmentation on ------------------------------------------------------------------
def test_a_fit_with_augmentation_learns(tmp_path, make_dataset):
    from typer.testing import CliRunner

    from strasnet.cli import app

    data = make_dataset(tmp_path / "data", n=48, days=1)
    run = tmp_path / "run"
    res = CliRunner().invoke(app, ["fit", "experiment=smoke", "stage=baseline", "tolerance=0", f"data.root={data}",
                                   "data/augment=photometric", "regressor.head_dropout=0.1", "weight_decay=1e-4",
                                   "trainer.max_epochs=4", f"hydra.run.dir={run}"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    summary = json.loads((run / "fit.json").read_text())
    ckpt = torch.load(summary["best_ckpt"], weights_only=True)
    assert ckpt["datamodule_hyper_parameters"]["augment"]["enabled"] is True
    import csv

    with open(Path(run) / "csv" / "metrics.csv") as f:
        loss = [float(r["train/loss_a_epoch"]) for r in csv.DictReader(f) if r.get("train/loss_a_epoch")]
    assert len(loss) == 4 and loss[-1] < loss[0], loss
