"""The fit score's arithmetic: float32 is exactly the reconstruction path piece by piece (one render
shared by beta and rho, Gamma of x once), bf16 stays within BF16_BOUND of it, and ``auto`` is
float32 whenever psi runs in float32."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

import strasnet.inference.fit_score as fit_score
from strasnet.data.format import read_dataset
from strasnet.data.frames import image_batch
from strasnet.errors import UsageError
from strasnet.inference.fit_score import BF16_BOUND, SEED, FitScorer, fit_precision
from strasnet.inference.model_file import load_model

pytestmark = pytest.mark.filterwarnings("ignore")


@pytest.fixture(scope="module")
def trained(tiny_runs):
    """A short bottleneck fit's model file, its psi and the frames of its dataset."""
    psi, robot, content = load_model(Path(tiny_runs["ours"]["model_file"]))
    ds = read_dataset(tiny_runs["data"])
    x = image_batch([ds.read_image(r) for r in sorted(ds.records, key=lambda r: r.frame)], content["image_size"])
    with torch.no_grad():
        k_norm = psi(x)
    return content, x, k_norm


def _piece_by_piece(scorer: FitScorer, x, k_norm) -> torch.Tensor:
    """L_r(x_hat, x) / L_r(x_b, x) with beta, rho, phi and L_r called one by one, as trained."""
    with torch.no_grad(), torch.random.fork_rng():
        torch.manual_seed(SEED)
        x_b, _ = scorer.beta(x, scorer.denormalise(k_norm))
        x_hat = scorer.phi(scorer.rho(k_norm), x_b)
        return scorer.loss.per_frame(x_hat, x) / scorer.loss.per_frame(x_b, x).clamp_min(1e-12)


def test_float32_is_the_reconstruction_path_exactly(trained):
    content, x, k_norm = trained
    scorer = FitScorer.from_model(content, precision="float32")
    assert scorer._shared_render()  # the analytic rho and the grid expansion: one render serves both
    assert torch.equal(scorer.relative(x, k_norm), _piece_by_piece(scorer, x, k_norm))


def test_bf16_scores_stay_within_the_bound_of_float32(trained):
    content, x, k_norm = trained
    ref = FitScorer.from_model(content, precision="float32").relative(x, k_norm)
    bf16 = FitScorer.from_model(content, precision="bf16")
    got = bf16.relative(x, k_norm)
    assert bf16.precision == "bf16" and got.dtype == torch.float32 and got.shape == ref.shape
    rel = ((got - ref).abs() / ref.abs()).numpy()
    assert rel.max() <= BF16_BOUND, rel
    assert rel.max() > 0  # bf16 did round something: the bound is not met by running float32
    order = np.argsort(ref.numpy())
    assert np.corrcoef(ref.numpy()[order], got.numpy()[order])[0, 1] > 0.99


def test_auto_is_float32_with_psi_in_float32_or_without_native_bf16(monkeypatch):
    monkeypatch.setattr(fit_score, "native_bf16", lambda device="cpu": True)
    assert fit_precision("auto", "auto") == "bf16" and fit_precision("auto", "bf16-cl") == "bf16"
    assert fit_precision("auto", "float32") == "float32"  # --float32: everything in float32
    assert fit_precision("float32", "auto") == "float32" and fit_precision("bf16", "float32") == "bf16"
    monkeypatch.setattr(fit_score, "native_bf16", lambda device="cpu": False)
    assert fit_precision("auto", "auto") == "float32"
    with pytest.raises(UsageError, match="fit_precision"):
        fit_precision("fp16")
