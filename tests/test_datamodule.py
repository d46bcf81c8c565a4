"""DataModules: batch contents, resizing, folds, and refusal of a broken dataset before training."""

from __future__ import annotations

from pathlib import Path

import cv2
import lightning as L
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from strasnet.data.datamodule import (
    InVivoDataModule,
    PhantomDataModule,
    SemiSyntheticDataModule,
    StrasDataModule,
)
from strasnet.data.format import DatasetError, read_dataset

CONF = Path(__file__).resolve().parents[1] / "conf" / "data"


def _one_batch(loader):
    return next(iter(loader))


def test_batch_keys_shapes_dtypes(tiny_dataset):
    dm = SemiSyntheticDataModule(tiny_dataset, batch_size=4, shuffle=False)
    dm.setup("fit")
    b = _one_batch(dm.train_dataloader())
    assert set(b) == {
        "image", "ks", "ks_norm", "k", "k_norm", "has_k", "masks", "has_masks", "frame", "day", "augmented"
    }
    assert b["image"].shape == (4, 3, 32, 40) and b["image"].dtype == torch.float32
    assert 0.0 <= b["image"].min() and b["image"].max() <= 1.0
    for key in ("ks", "ks_norm", "k", "k_norm"):
        assert b[key].shape == (4, 6) and b[key].dtype == torch.float32
    assert b["masks"].shape == (4, 2, 32, 40) and b["masks"].dtype == torch.float32
    assert set(torch.unique(b["masks"]).tolist()) <= {0.0, 1.0}
    assert b["has_k"].dtype == torch.bool and b["has_k"].all() and b["has_masks"].all()
    assert b["frame"].dtype == torch.int64 and isinstance(b["day"], list)

    # Values against the files on disk (independent decoding with cv2, BGR -> RGB by hand).
    data = read_dataset(tiny_dataset)
    rec = {r.frame: r for r in data.records}[int(b["frame"][0])]
    bgr = cv2.imread(str(tiny_dataset / rec.image))
    rgb = torch.from_numpy(bgr[..., ::-1].copy()).permute(2, 0, 1)  # (3, H, W)
    torch.testing.assert_close(b["image"][0], rgb / 255.0)
    torch.testing.assert_close(b["ks"][0], torch.tensor(rec.ks, dtype=torch.float32))
    lo, hi = data.robot.joints.lower, data.robot.joints.upper
    k_norm = torch.tensor((rec.k - lo) / (hi - lo), dtype=torch.float32)
    torch.testing.assert_close(b["k_norm"][0], k_norm)
    mask = cv2.imread(str(tiny_dataset / rec.masks[1]), cv2.IMREAD_GRAYSCALE)
    torch.testing.assert_close(b["masks"][0, 1], torch.from_numpy(mask / 255.0).float())
    assert b["day"][0] == rec.day


def test_resize_and_camera(tiny_dataset):
    dm = SemiSyntheticDataModule(tiny_dataset, batch_size=2, image_size=(16, 24), shuffle=False)
    assert dm.image_size == (16, 24)
    dm.setup("fit")
    b = _one_batch(dm.train_dataloader())
    assert b["image"].shape == (2, 3, 16, 24) and b["masks"].shape == (2, 2, 16, 24)
    assert set(torch.unique(b["masks"]).tolist()) <= {0.0, 1.0}  # nearest keeps masks binary
    data = read_dataset(tiny_dataset)
    rec = {r.frame: r for r in data.records}[int(b["frame"][1])]
    ref = cv2.resize(data.read_image(rec), (24, 16), interpolation=cv2.INTER_AREA)
    torch.testing.assert_close(b["image"][1], torch.from_numpy(ref).permute(2, 0, 1) / 255.0)
    mask0 = data.read_masks(rec)[0].astype(np.uint8)
    ref_m = cv2.resize(mask0, (24, 16), interpolation=cv2.INTER_NEAREST)
    torch.testing.assert_close(b["masks"][1, 0], torch.from_numpy(ref_m).float())
    cam = dm.camera
    assert (cam.height, cam.width) == (16, 24)
    assert cam.fx == pytest.approx(dm.robot.camera.fx * 24 / 760)
    # Native size when none is given.
    assert SemiSyntheticDataModule(tiny_dataset).image_size == (32, 40)


def test_masks_only_dataset(tmp_path, make_dataset):
    root = make_dataset(tmp_path / "ph", n=12, days=1, with_k=False, with_masks="test")
    dm = PhantomDataModule(root, batch_size=12)
    dm.setup("fit")
    b = _one_batch(dm.train_dataloader())
    assert not b["has_k"].any() and (b["k"] == 0).all() and (b["k_norm"] == 0).all()
    assert not b["has_masks"].any() and (b["masks"] == 0).all()
    t = _one_batch(dm.test_dataloader())
    assert t["has_masks"].all() and not t["has_k"].any() and t["masks"].sum() > 0
    # The semi-synthetic module needs k everywhere.
    with pytest.raises(DatasetError, match="lack ground truth k"):
        SemiSyntheticDataModule(root).setup("fit")


def test_splits_and_val_fraction(tiny_dataset):
    dm = StrasDataModule(tiny_dataset, batch_size=32)
    dm.setup()
    data = read_dataset(tiny_dataset)
    frames = lambda ds: sorted(r.frame for r in ds.records)  # noqa: E731
    assert frames(dm.train_set) == sorted(r.frame for r in data.select("train"))
    assert frames(dm.val_set) == sorted(r.frame for r in data.select("val"))
    assert frames(dm.test_set) == sorted(r.frame for r in data.select("test"))
    dm2 = StrasDataModule(tiny_dataset, val_fraction=0.25, seed=3)
    dm2.setup()
    assert len(dm2.train_set) == 6 and len(dm2.val_set) == 2 + 2
    assert not set(frames(dm2.train_set)) & set(frames(dm2.val_set))
    dm3 = StrasDataModule(tiny_dataset, val_fraction=0.25, seed=3)
    dm3.setup()
    assert frames(dm3.val_set) == frames(dm2.val_set)  # seeded


def test_shuffle_is_seeded(tiny_dataset):
    def order(seed):
        dm = StrasDataModule(tiny_dataset, batch_size=8, seed=seed)
        dm.setup()
        return torch.cat([b["frame"] for b in dm.train_dataloader()]).tolist()

    assert order(0) == order(0)
    assert sorted(order(0)) == sorted(order(1))


def test_invivo_fold_holds_the_day_out(tmp_path, make_dataset):
    days = ["d1", "d2", "d3"]
    root = make_dataset(tmp_path / "iv", n=24, days=days, with_k=False, with_masks="test")
    dm = InVivoDataModule(root, batch_size=4, fold="d2")
    assert dm.days == ["d1", "d2", "d3"]
    dm.setup("fit")
    data = read_dataset(root)
    day_of = {r.frame: r.day for r in data.records}
    train_days = {day_of[r.frame] for r in dm.train_set.records}
    assert train_days == {"d1", "d3"}
    assert {day_of[r.frame] for r in dm.val_set.records} == {"d1", "d3"}
    test = dm.test_set.records
    assert test and all(r.day == "d2" and r.has_masks for r in test)
    assert len(test) == len(data.select(day="d2", has_masks=True))
    batch_days = {d for b in dm.test_dataloader() for d in b["day"]}
    assert batch_days == {"d2"}
    assert {int(f) for b in dm.predict_dataloader() for f in b["frame"]} == {r.frame for r in test}
    with pytest.raises(ValueError, match=r"fold='d9'.*days"):
        InVivoDataModule(root, fold="d9").setup("fit")


def test_integer_fold_from_string(tmp_path, make_dataset):
    root = make_dataset(tmp_path / "iv", n=12, days=2, with_k=False, with_masks="test")
    dm = InVivoDataModule(root, fold="2")  # as a command line override may give it
    dm.setup()
    assert {r.day for r in dm.test_set.records} == {2}
    assert {r.day for r in dm.train_set.records} == {1}


def test_invivo_cv_needs_masked_test_frames_every_day(tmp_path, make_dataset):
    root = make_dataset(tmp_path / "iv", n=4, days=2, with_k=False, with_masks="test")
    with pytest.raises(DatasetError, match="day 1 has no test frame with masks"):
        InVivoDataModule(root, fold=1).setup("fit")


class _Recorder(L.LightningModule):
    def __init__(self):
        super().__init__()
        self.layer = torch.nn.Linear(6, 1)
        self.steps = 0

    def training_step(self, batch, batch_idx):
        self.steps += 1
        return self.layer(batch["ks_norm"]).pow(2).mean()

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


def _trainer():
    return L.Trainer(
        max_epochs=1, accelerator="cpu", logger=False, enable_checkpointing=False,
        enable_progress_bar=False, enable_model_summary=False,
    )


def test_setup_fails_before_training_on_a_corrupted_dataset(tiny_dataset):
    (tiny_dataset / "images/000002.png").write_bytes(b"broken")
    (tiny_dataset / "masks/000003_left.png").write_bytes(b"broken too")
    model = _Recorder()
    with pytest.raises(DatasetError) as err:
        _trainer().fit(model, datamodule=SemiSyntheticDataModule(tiny_dataset))
    assert model.steps == 0
    assert len(err.value.problems) == 2
    assert "images/000002.png" in str(err.value) and "masks/000003_left.png" in str(err.value)


def test_fit_runs_on_a_good_dataset(tiny_dataset):
    model = _Recorder()
    dm = SemiSyntheticDataModule(tiny_dataset, batch_size=4)
    _trainer().fit(model, datamodule=dm)
    assert model.steps == 2  # 8 train frames / 4


@pytest.mark.parametrize("name, cls", [
    ("semisynthetic", SemiSyntheticDataModule),
    ("phantom", PhantomDataModule),
    ("invivo", InVivoDataModule),
])
def test_hydra_configs_instantiate(tmp_path, name, cls):
    from hydra.utils import instantiate

    data = OmegaConf.load(CONF / f"{name}.yaml")
    data.pop("defaults")  # Hydra's: the data/augment group (tests/test_augment.py composes it)
    cfg = OmegaConf.create({"paths": {"data_dir": str(tmp_path)}, "seed": 7, "data": data})
    dm = instantiate(cfg.data)
    assert type(dm) is cls
    assert dm.seed == 7  # the training seed sets the shuffle order
    assert dm.root.parent == tmp_path and dm.image_size == (64, 80)
    assert dm.num_workers == 0 and dm.batch_size >= 1
