"""The mask-leak benchmark (bench/mask_leak.py): hand cases of the leak, the grid's no-leak
property, and the report on tiny datasets written with the real writer."""

import json

import numpy as np
import pytest
import torch

from strasnet.bench.mask_leak import ORACLE, bench, leak_of, measure, parse_expansion
from strasnet.data.format.reader import read_dataset
from strasnet.errors import InputError, UsageError
from strasnet.render.grid import expand_to_grid
from strasnet.render.soft import SoftRenderer
from strasnet.robot.config import default_robot


def test_leak_hand_cases():
    truth = torch.zeros(1, 2, 4, 5, dtype=torch.bool)
    truth[0, 0, 1, 1:3] = True  # instrument 0: 2 pixels
    truth[0, 1, 2:4, 4] = True  # instrument 1: 2 pixels
    full, empty = torch.ones(1, 1, 4, 5), torch.zeros(1, 1, 4, 5)
    leaked, total = leak_of(full, truth)
    assert leaked.tolist() == [[0, 0, 0]] and total.tolist() == [[4, 2, 2]]
    leaked, total = leak_of(empty, truth)
    assert (leaked / total).tolist() == [[1.0, 1.0, 1.0]]
    part = empty.clone()
    part[0, 0, 1, 1] = 1  # covers one pixel of instrument 0
    part[0, 0, 0, 0] = 1  # and one pixel of background
    leaked, total = leak_of(part, truth)
    assert (leaked / total).tolist() == [[0.75, 0.5, 1.0]]


def test_grid_expansion_never_leaks_its_own_mask():
    g = torch.Generator().manual_seed(0)
    for rows, cols, size in ((6, 8, (64, 80)), (6, 8, (57, 76)), (3, 5, (20, 31))):
        truth = torch.rand(4, 2, *size, generator=g) > 0.995  # (B, I, H, W) scattered pixels
        leaked, total = leak_of(expand_to_grid(truth.float(), rows, cols), truth)
        assert total[:, 0].sum() > 0 and leaked.sum() == 0


def test_expansion_options_parse():
    robot = default_robot()
    kw = parse_expansion("box:t=2sigma:levels=3", robot)
    assert kw["expansion"] == "box" and kw["box_levels"] == 3
    assert kw["box_tolerance"] == pytest.approx((2 * robot.joints.noise_sigma / robot.joints.span).tolist())
    assert parse_expansion("uncertainty:n=4", robot)["uncertainty_samples"] == 4  # old name, read as sampled
    assert parse_expansion("uncertainty", robot)["expansion"] == "sampled"
    with pytest.raises(UsageError, match="box:q=1"):
        parse_expansion("box:q=1", robot)
    with pytest.raises(UsageError, match="'x' is not a number"):
        parse_expansion("box:t=x", robot)


def test_report_with_the_datasets_masks(tmp_path, make_dataset):
    root = make_dataset(tmp_path / "d", n=24, size=(24, 30))  # rectangles as true masks, 4 test frames
    report = measure(root, "test", ["none", "grid", "box", "sampled:n=2"], batch_size=3)
    ds = read_dataset(root)
    recs = ds.select(split="test")
    assert report["frames"] == [r.frame for r in recs] and set(report["truth_source"]) == {"masks"}
    # the leak of the plain k_s mask, by hand from the files and the renderer
    renderer = SoftRenderer(ds.robot, 24, 30)
    leaks = []
    for r in recs:
        truth = ds.read_masks(r).any(0)  # (H, W)
        hole = renderer.hard(torch.tensor(r.ks[None], dtype=torch.float32))[0].any(0).numpy()
        leaks.append((truth & ~hole).sum() / truth.sum())
    s = report["summary"]
    assert s["none"]["mean"] == pytest.approx(float(np.mean(leaks)))
    assert s["none"]["max"] == pytest.approx(float(np.max(leaks)))
    assert s["none"]["worst"][0]["leak"] == pytest.approx(float(np.max(leaks)))
    for wider in ("grid", "box", "sampled:n=2"):  # every expansion contains m_s
        assert s[wider]["mean"] <= s["none"]["mean"] + 1e-12 and s[wider]["area_mean"] >= s["none"]["area_mean"]
    assert set(s["none"]["per_instrument"]) == {"left", "right"}
    bench(root, expansions=["none", "grid"], out=tmp_path / "rep")
    md = (tmp_path / "rep" / "mask-leak.md").read_text()
    assert "| `grid` | grid 6 x 8 |" in md and "| `m(k)` |" in md
    assert json.loads((tmp_path / "rep" / "mask-leak.json").read_text())["summary"]["grid"]["frames"] == 4
    bench(root, expansions=["grid"], out=tmp_path / "rep", name="leak-b")
    assert json.loads((tmp_path / "rep" / "leak-b.json").read_text())["summary"]["grid"]["frames"] == 4
    assert (tmp_path / "rep" / "mask-leak.md").read_text() == md  # the first report is left alone


def test_truth_rendered_at_k_without_masks(tmp_path, make_dataset):
    root = make_dataset(tmp_path / "d", n=12, size=(24, 30), with_masks=False)
    report = measure(root, "test", ["grid"])
    assert set(report["truth_source"]) == {"k"}
    oracle = report["summary"][ORACLE]  # the truth itself: it leaks nothing
    assert oracle["max"] == 0.0 and oracle["frames_leaking"] == 0.0
    with pytest.raises(InputError, match="no 'nosuch' frame"):
        bench(root, split="nosuch", out=tmp_path / "rep")
