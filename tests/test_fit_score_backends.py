"""The fit score's backends: float32 is exactly the reconstruction path piece by piece (one render
shared by beta and rho, Gamma of x once), float32-cl and ONNX Runtime agree with it within
ONNX_TOLERANCE, bf16 stays within BF16_BOUND of it, the ONNX graph is exported once per model and
then read from the cache, ``auto`` keeps the fastest backend that agrees with float32 and is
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
from strasnet.inference.fit_graph import ONNX_TOLERANCE
from strasnet.inference.fit_score import BF16_BOUND, BOUND, SEED, FitScorer, fit_backend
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
    scorer = FitScorer.from_model(content, backend="float32")
    assert scorer._shared_render()  # the analytic rho and the grid expansion: one render serves both
    assert torch.equal(scorer.relative(x, k_norm), _piece_by_piece(scorer, x, k_norm))


def test_bf16_scores_stay_within_the_bound_of_float32(trained):
    content, x, k_norm = trained
    ref = FitScorer.from_model(content, backend="float32").relative(x, k_norm)
    bf16 = FitScorer.from_model(content, backend="bf16")
    got = bf16.relative(x, k_norm)
    assert bf16.backend == "bf16" and got.dtype == torch.float32 and got.shape == ref.shape
    rel = ((got - ref).abs() / ref.abs()).numpy()
    assert rel.max() <= BF16_BOUND, rel
    assert rel.max() > 0  # bf16 did round something: the bound is not met by running float32
    order = np.argsort(ref.numpy())
    assert np.corrcoef(ref.numpy()[order], got.numpy()[order])[0, 1] > 0.99


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(((a - b).abs() / b.abs()).max())


@pytest.mark.parametrize("backend", ["float32-cl", "onnx"])
def test_exact_backends_agree_with_float32(trained, backend, tmp_path, monkeypatch):
    monkeypatch.setenv("STRASNET_CACHE", str(tmp_path))
    content, x, k_norm = trained
    ref = FitScorer.from_model(content, backend="float32").relative(x, k_norm)
    scorer = FitScorer.from_model(content, backend=backend)
    got = scorer.relative(x, k_norm)
    assert got.dtype == torch.float32 and got.shape == ref.shape
    assert _rel(got, ref) <= ONNX_TOLERANCE
    ks = scorer.denormalise(k_norm.flip(0))  # beta's hole from other joints: the renders differ, the graph is one
    assert _rel(scorer.relative(x, k_norm, ks), FitScorer.from_model(content).relative(x, k_norm, ks)) <= ONNX_TOLERANCE


def test_onnx_graph_is_exported_once_then_read_from_the_cache(trained, tmp_path, monkeypatch):
    monkeypatch.setenv("STRASNET_CACHE", str(tmp_path))
    content = trained[0]
    first = FitScorer.from_model(content, backend="onnx")._onnx.source
    assert first["exported"] and Path(first["onnx"]).parent == tmp_path
    again = FitScorer.from_model(content, backend="onnx")._onnx.source
    assert again == {"onnx": first["onnx"], "exported": False}
    other = {**content, "decoder": {**content["decoder"], "phi": {**content["decoder"]["phi"]}}}
    state = dict(other["decoder"]["phi"]["state"])
    name = next(k for k, v in state.items() if v.is_floating_point())
    state[name] = state[name] + 1.0
    other["decoder"]["phi"]["state"] = state
    changed = FitScorer.from_model(other, backend="onnx")._onnx.source  # other weights: another graph
    assert changed["exported"] and changed["onnx"] != first["onnx"]


def test_auto_keeps_the_fastest_backend_that_agrees_with_float32(trained, tmp_path, monkeypatch):
    monkeypatch.setenv("STRASNET_CACHE", str(tmp_path))
    monkeypatch.setattr(fit_score, "unavailable", lambda backend, device="cpu": "not here" if backend == "bf16" else None)
    content, x, k_norm = trained
    scorer = FitScorer.from_model(content, backend="auto", probe_batch=2)
    probe = scorer.probe
    assert set(probe["measured"]) == {"float32", "float32-cl", "onnx"} and probe["skipped"] == {"bf16": "not here"}
    assert probe["batch"] == 2 and probe["measured"]["float32"]["max_rel_diff"] == 0.0
    accepted = {b: m["ms_per_frame"] for b, m in probe["measured"].items() if m["accepted"]}
    assert all(m["max_rel_diff"] <= BOUND[b] for b, m in probe["measured"].items() if m["accepted"])
    assert scorer.backend == probe["chosen"] == min(accepted, key=accepted.get)
    ref = FitScorer.from_model(content).relative(x, k_norm)
    assert _rel(scorer.relative(x, k_norm), ref) <= BOUND[scorer.backend]


def test_auto_leaves_out_a_backend_that_disagrees(trained, tmp_path, monkeypatch):
    monkeypatch.setenv("STRASNET_CACHE", str(tmp_path))
    monkeypatch.setattr(fit_score, "unavailable", lambda backend, device="cpu": None if backend == "bf16" else "not here")
    monkeypatch.setitem(fit_score.BOUND, "bf16", 0.0)  # bf16 rounds: with no allowance it must be left out
    scorer = FitScorer.from_model(trained[0], backend="auto", probe_batch=2)
    assert scorer.probe["measured"]["bf16"]["accepted"] is False and scorer.backend != "bf16"


def test_fit_backend_is_float32_with_psi_in_float32():
    assert fit_backend("auto", "auto") == "auto" and fit_backend("auto", "bf16-cl") == "auto"
    assert fit_backend("auto", "float32") == "float32"  # --float32: everything in float32
    assert fit_backend("onnx", "float32") == "onnx" and fit_backend("bf16", "auto") == "bf16"
    with pytest.raises(UsageError, match="fit_backend"):
        fit_backend("fp16")
