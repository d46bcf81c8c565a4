"""Per-joint uncertainty: ensemble of model files, photometric test-time augmentation."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from strasnet.errors import UsageError
from strasnet.inference.model_file import load_model
from strasnet.inference.uncertainty import Ensemble, MismatchedModels, PhotometricTTA

pytestmark = pytest.mark.filterwarnings("ignore")


def _model(tiny_runs, method: str) -> Path:
    return Path(tiny_runs[method]["output_dir"]) / "model.pt"


def _span(robot):
    return torch.as_tensor(robot.joints.upper - robot.joints.lower, dtype=torch.float32)


def test_two_identical_models_have_no_spread(tiny_runs, tmp_path):
    shutil.copy(_model(tiny_runs, "ours"), tmp_path / "copy.pt")
    ens = Ensemble([_model(tiny_runs, "ours"), tmp_path / "copy.pt"])
    mean, std = ens.predict(torch.rand(4, 3, 32, 40))
    assert std.shape == (4, 6) and torch.equal(std, torch.zeros_like(std))
    psi, robot, _ = load_model(tmp_path / "copy.pt")
    with torch.no_grad():
        k = psi(torch.zeros(1, 3, 32, 40))
    assert torch.allclose(ens.predict(torch.zeros(1, 3, 32, 40))[0], torch.as_tensor(robot.joints.lower, dtype=torch.float32) + k * _span(robot))


def test_two_different_models_spread_as_computed_by_hand(tiny_runs):
    a, b = _model(tiny_runs, "bsup_ks"), _model(tiny_runs, "bsup_soft_ks")
    x = torch.rand(5, 3, 32, 40, generator=torch.Generator().manual_seed(0))
    psi_a, robot, _ = load_model(a)
    psi_b, _, _ = load_model(b)
    with torch.no_grad():
        ka, kb = psi_a(x), psi_b(x)  # (5, 6) normalised
    mean, std = Ensemble([a, b]).predict(x)
    span, lower = _span(robot), torch.as_tensor(robot.joints.lower, dtype=torch.float32)
    # sample std of two values: |a - b| / sqrt(2); in physical units times each joint's range
    assert (std > 0).float().mean() > 0.5  # two different fits (a joint that both clamp to a bound agrees)
    assert torch.allclose(std, (ka - kb).abs() / 2**0.5 * span, rtol=1e-5, atol=1e-6)
    assert torch.allclose(mean, lower + (ka + kb) / 2 * span, rtol=1e-5, atol=1e-5)


def test_tta_spread_is_the_std_over_the_variants(tiny_runs):
    path = _model(tiny_runs, "ours")
    psi, robot, _ = load_model(path)
    tta = PhotometricTTA([("brightness", 0.7), ("gamma", 1.5)])
    x = torch.rand(3, 3, 32, 40) * 0.8
    with torch.no_grad():
        preds = torch.stack([psi(x), psi((x * 0.7).clamp(0, 1)), psi(x ** 1.5)])  # (3 variants, B, n)
    _, std = Ensemble([path], tta=tta).predict(x)
    assert torch.allclose(std, preds.std(0) * _span(robot), rtol=1e-4, atol=1e-6)


def test_tta_is_photometric_only():
    """Every variant is pointwise (up to per-image statistics): it commutes with any rearrangement of
    the pixels, so no instrument moves; the first variant is the frame itself."""
    tta = PhotometricTTA()
    g = torch.Generator().manual_seed(0)
    x = torch.rand(2, 3, 24, 30, generator=g)
    perm = torch.randperm(24 * 30, generator=g)

    def shuffle(img):  # (..., 3, H, W): the same rearrangement of pixels in every channel
        flat = img.flatten(-2)
        return flat[..., perm].reshape(img.shape)

    out = tta(x)  # (T, 2, 3, H, W)
    assert out.shape == (len(tta), 2, 3, 24, 30) and len(tta) == 8
    assert torch.equal(out[0], x) and out.min() >= 0 and out.max() <= 1
    assert torch.allclose(tta(shuffle(x)), shuffle(out), atol=1e-6)
    assert all(not torch.equal(v, x) for v in out[1:])  # every variant changes the appearance
    with pytest.raises(UsageError, match="unknown variant 'flip'"):
        PhotometricTTA([("flip", 1.0)])


def test_models_that_do_not_match_are_refused_in_one_line(tiny_runs, tmp_path):
    good = _model(tiny_runs, "ours")
    content = torch.load(good, weights_only=True)
    content["image_size"] = [64, 80]
    torch.save(content, tmp_path / "big.pt")
    with pytest.raises(MismatchedModels, match=r"big.pt: image size 64x80, but .*model.pt has 32x40") as e:
        Ensemble([good, tmp_path / "big.pt"])
    assert "\n" not in str(e.value)
    content = torch.load(good, weights_only=True)
    content["joints"]["upper"][1] += 1.0
    torch.save(content, tmp_path / "ranges.pt")
    with pytest.raises(MismatchedModels, match="ranges.pt: joint ranges"):
        Ensemble([good, tmp_path / "ranges.pt"])
    with pytest.raises(UsageError, match="one model file and no TTA give no spread"):
        Ensemble([good])


# ---------------------------------------------------------------- the measurement


def _ranks(v):
    return np.argsort(np.argsort(v)).astype(float)


def test_the_measurement_against_hand_computed_statistics(tiny_runs, tmp_path):
    from strasnet.bench.uncertainty import measure
    from strasnet.bench.uncertainty_report import write_report
    from strasnet.inference.model_file import export_model

    export_model(tiny_runs["ours"]["best_ckpt"], tmp_path / "ours.pt", with_decoder=True)
    models = [tmp_path / "ours.pt", _model(tiny_runs, "bsup_soft_ks")]
    report = measure(models, tiny_runs["data"], split="train", batch_size=8)
    pf = report["per_frame"]
    assert report["frames"] == 16 and len(pf["fit_score"]) == 16 and set(report["scores"]) == set(
        ["ensemble_std", "tta_std", "fit_score_ks", "fit_score", "fit_score_relative"])
    # the error the first model's scores are judged against: mean |k_hat - k| over joints, normalised
    psi, robot, _ = load_model(tmp_path / "ours.pt")
    from strasnet.data.format.reader import read_dataset

    ds = read_dataset(tiny_runs["data"])
    rec = ds.select(split="train", has_k=True)[0]
    x = torch.from_numpy(ds.read_image(rec)).permute(2, 0, 1)[None].float() / 255
    with torch.no_grad():
        k_hat = psi(x)[0].numpy()
    assert np.allclose(pf["error_single"][0], np.abs(k_hat - robot.joints.normalise(rec.k)), atol=1e-5)
    for name, row in report["scores"].items():
        error = np.mean(pf["error_ensemble" if name == "ensemble_std" else "error_single"], axis=1)
        score = np.asarray(pf[name])
        score = score.mean(1) if score.ndim == 2 else score
        rho = np.corrcoef(_ranks(score), _ranks(error))[0, 1]  # Spearman: Pearson of the ranks (no ties)
        assert row["spearman"] == pytest.approx(rho, abs=1e-6), name
        trusted = error[np.argsort(score, kind="stable")[:13]].mean()  # ceil(0.8 * 16) = 13 frames
        assert row["error_trusted"] == pytest.approx(trusted) and row["error_all"] == pytest.approx(error.mean())
        assert row["error_oracle"] <= min(row["error_trusted"], row["error_all"]) + 1e-12
    paths = write_report(report, tmp_path / "reports")
    assert [p.name for p in paths] == ["bench-uncertainty.json", "bench-uncertainty.md"]
    assert "| `fit_score_ks` | first model |" in paths[1].read_text()


def test_make_bench_uncertainty_passes_models_and_data():
    root = Path(__file__).parent.parent
    res = subprocess.run(["make", "-n", "bench-uncertainty", "MODELS=a.pt b.pt", "DATA=d", f"VENV={root / 'nowhere'}"],
                         cwd=root, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "strasnet bench uncertainty --models a.pt --models b.pt --data d --split test --out reports" in res.stdout
