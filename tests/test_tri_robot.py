"""A robot that is not STRAS needs only a YAML: ``tests/data/robots/tri.yaml`` (three instruments
with their own sections, exits and ranges, a camera of its own) through the generator, the checker,
the DataModule and both renderers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from typer.testing import CliRunner

from strasnet.cli import app
from strasnet.data.datamodule import SemiSyntheticDataModule
from strasnet.data.format import read_dataset
from strasnet.render.reference import ReferenceRenderer
from strasnet.render.soft import SoftRenderer
from strasnet.robot.config import load_robot

TRI = Path(__file__).parent / "data" / "robots" / "tri.yaml"
SIZE = (32, 40)
runner = CliRunner()


@pytest.fixture(scope="module")
def spec() -> dict:
    """The YAML as written (read without strasnet)."""
    return yaml.safe_load(TRI.read_text())


@pytest.fixture(scope="module")
def robot():
    return load_robot(TRI)


@pytest.fixture(scope="module")
def tri_dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("tri") / "ds"
    res = runner.invoke(
        app,
        ["generate", str(root), "--robot", str(TRI), "--frames", "12", "--size", "x".join(map(str, SIZE)),
         "--days", "2", "--seed", "5"],
    )
    assert res.exit_code == 0, res.output
    return root


def test_the_yaml_is_not_stras(spec, robot):
    names = [inst["name"] for inst in spec["instruments"]]
    assert robot.instrument_names == tuple(names) and len(names) == 3
    assert robot.n_joints == 9
    assert (robot.camera.width, robot.camera.height) == (spec["camera"]["width"], spec["camera"]["height"])
    assert len({len(inst.sections) for inst in robot.instruments}) > 1  # layouts differ


def test_generated_dataset_passes_check_data(tri_dataset):
    res = runner.invoke(app, ["check-data", str(tri_dataset), "--kind", "semisynthetic"])
    assert res.exit_code == 0, res.output
    assert (tri_dataset / "preview.png").is_file()


def test_columns_are_named_after_the_yamls_instruments(tri_dataset, spec):
    header = (tri_dataset / "frames.csv").read_text().splitlines()[0].split(",")
    names = [inst["name"] for inst in spec["instruments"]]
    ks = [c for c in header if c.startswith("ks_")]
    assert ks == [f"ks_{n}_{j}" for n in names for j in ("t", "r", "b")]
    assert [c for c in header if c.startswith("mask_")] == [f"mask_{n}" for n in names]


def test_every_frame_has_one_mask_per_instrument(tri_dataset, robot):
    ds = read_dataset(tri_dataset)
    assert ds.robot.instrument_names == robot.instrument_names
    for rec in ds.records:
        masks = ds.read_masks(rec)
        assert masks.shape == (3, *SIZE)
    in_view = yaml.safe_load((tri_dataset / "meta.yaml").read_text())["source"]["in_view"]
    assert set(in_view) == set(robot.instrument_names) and min(in_view.values()) > 0.5


def test_semisynthetic_datamodule_batches(tri_dataset):
    dm = SemiSyntheticDataModule(tri_dataset, batch_size=4, image_size=(24, 30))
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["k"].shape == batch["ks"].shape == batch["k_norm"].shape == (4, 9)
    assert batch["masks"].shape == (4, 3, 24, 30)
    assert batch["image"].shape == (4, 3, 24, 30)
    assert dm.camera.width == 30 and dm.camera.height == 24


def _mean_iou(a: np.ndarray, b: np.ndarray) -> float:
    inter, union = (a & b).sum((-2, -1)), (a | b).sum((-2, -1))
    return float((inter[union > 0] / union[union > 0]).mean())


# Measured mean IoU (12 configurations, 48 x 64): 0.9989 without distortion, 0.9865 with (the
# same as STRAS: tests/test_render_soft.py).
@pytest.mark.parametrize("distortion, floor", [(False, 0.98), (True, 0.97)])
def test_soft_renderer_agrees_with_reference(robot, distortion, floor):
    rng = np.random.default_rng(21)
    k = robot.joints.lower + rng.random((12, robot.n_joints)) * robot.joints.span
    with ReferenceRenderer(robot, 48, 64, distortion=distortion, supersample=1) as ref:
        expected = ref.render_batch(k).masks
    got = SoftRenderer(robot, 48, 64, distortion=distortion).hard(torch.from_numpy(k).float()).numpy()
    assert expected.shape == got.shape == (12, 3, 48, 64)
    assert _mean_iou(expected, got) >= floor
