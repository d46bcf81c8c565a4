"""The fit score: how well the predicted joints explain the frame (the autoencoder checks itself).

For a frame x and the regressor's joints k_hat, the bottleneck's own reconstruction path (paper,
section II) rebuilds the frame from the joints alone::

    x_b   = beta(x, k_s)          the frame with the instruments of k_s inpainted away
    m_hat = rho(k_hat)            the instruments the joints say are there
    x_hat = phi(m_hat, x_b)       those instruments painted back onto x_b
    score = L_r(x_hat, x)         per frame: lower = the joints fit the frame better
    relative = L_r(x_hat, x) / L_r(x_b, x)   the same over the background's own loss (``predict``)

The score is exactly the training's reconstruction loss L_r (the perceptual loss with the fit's
own feature network Gamma, or the pixel loss of a fit with ``perceptual_backbone=none``),
evaluated per frame instead of averaged over a batch: the mean of the scores of a batch is the
batch's L_r. Gamma's weights travel in the model file's decoder part (the weights the fit used),
so the score needs no ImageNet file offline and is not silently a different loss from training.

Without measured joints (``ks=None``, e.g. a user's video) beta is fed the prediction k_hat
itself: the hole is then cut where the prediction puts the instruments. A wrong prediction
still scores badly (the real instruments stay in x_b where the hole missed them, and phi paints
instruments where the frame has background), but less sharply than with k_s, whose hole covers
the real instruments; a score computed with k_s and one without are not comparable.

Scores are deterministic: beta's ``sampled`` expansion draws its k_s noise from a fixed seed.

Backends (``backend``, :data:`BACKENDS`): ``float32`` is the training's arithmetic in torch;
``float32-cl`` the same with the networks in channels_last; ``onnx`` the networks after the renders
(:class:`~strasnet.inference.fit_graph.RelativeGraph`: beta's inpainter, phi and Gamma) as one
ONNX Runtime graph in float32, within :data:`~strasnet.inference.fit_graph.ONNX_TOLERANCE` of
float32; ``bf16`` the convolutions of those networks under bfloat16 autocast with channels_last
(the renders and the loss's differences stay float32), within :data:`BF16_BOUND` of float32
(relative; tests/test_fit_score_backends.py measures it on a trained bottleneck) and fast only on
a CPU with native bf16 (AVX-512 BF16 / AMX). ``auto`` measures the candidates of
:func:`candidates` on a probe batch and keeps the fastest whose scores agree with float32's within
its bound (``FitScorer.probe`` says what it saw); psi in float32 (``--float32``) makes the score
float32 too (:func:`fit_backend`). The backend runs :meth:`FitScorer.relative`, what `predict`
writes; :meth:`FitScorer.score` and :meth:`FitScorer.reconstruct` stay in torch (float32, or bf16
for ``bf16``). Without k_s, the one render of the predicted joints serves both beta's hole
(expansions ``grid`` / ``none``) and rho's masks (the analytic rho at beta's size).
"""

from __future__ import annotations

import time
from contextlib import nullcontext
from typing import Any

import torch
from torch import nn

from strasnet.errors import UsageError
from strasnet.inference.decoder_part import build_decoder
from strasnet.inference.fit_graph import ONNX_TOLERANCE, OnnxRelative, RelativeGraph
from strasnet.inference.onnx_export import OnnxUnavailable
from strasnet.inference.runtime import unavailable
from strasnet.losses.perceptual import PerceptualLoss
from strasnet.models.rho import AnalyticRho
from strasnet.robot.config import Robot, robot_from_dict

SEED = 0  # of beta's k_s draws (expansion 'sampled')
BACKENDS = ("auto", "float32", "float32-cl", "onnx", "bf16")
# Largest |score_bf16 - score_float32| / score_float32 of a frame that bf16 is held to. Measured: at
# most 0.022 (95th percentile 0.013, rank correlation with float32's scores 0.9996) on 64 test
# frames of the demo's trained bottleneck at 64 x 80 (beta 32 / 4, phi 16 / 3, EfficientNet-Lite0
# Gamma: the CPU benchmark's decoder), 0.0013 on the tests' tiny fit; far below the spread of the
# scores themselves (0.3 to 1.0 on those frames), which rank frames by their error with a rank
# correlation of about 0.35 (docs/predict.md).
BF16_BOUND = 0.05
BOUND = {"float32": 0.0, "float32-cl": ONNX_TOLERANCE, "onnx": ONNX_TOLERANCE, "bf16": BF16_BOUND}
PROBE_BATCH = 4  # frames of auto's probe (at most predict's batch)
# Timed calls of each candidate after one warm-up call; the fastest counts: on a shared 2-core VM single
# calls varied by up to 40 % (float32-cl 72-119 ms a frame at batch 4), and the median of two let one slow
# call pick a backend 30 % slower at predict's batch (docs/studies/predict-loop-overlap.md)
PROBE_RUNS = 3


def fit_backend(choice: str, backend: str = "auto") -> str:
    """The fit score's backend from predict's ``fit_backend`` and psi's ``backend``: ``auto``
    with psi in float32 (``--float32``) is float32, everything else as chosen."""
    if choice not in BACKENDS:
        raise UsageError(f"fit_backend must be one of {', '.join(BACKENDS)}, got {choice!r}")
    return "float32" if choice == "auto" and backend == "float32" else choice


def candidates(device: str | torch.device = "cpu") -> tuple[list[str], dict[str, str]]:
    """The backends ``auto`` measures here, and those it leaves out with the reason (ONNX Runtime
    or its exporter not installed, no native bf16)."""
    tried, skipped = ["float32", "float32-cl"], {}
    for backend in ("onnx", "bf16"):
        reason = unavailable(backend, device)
        if reason is None:
            tried.append(backend)
        else:
            skipped[backend] = reason
    return tried, skipped


class FitScorer(nn.Module):
    """``relative(x, k_hat_norm, ks=None) -> (B,)``: the fit score of every frame under its
    predicted joints (``score``: L_r alone). Built from a model file's content with
    :meth:`from_model`, or from the parts (any rho, beta, phi and loss with the bottleneck's
    interfaces)."""

    def __init__(self, robot: Robot, rho: nn.Module, beta: nn.Module, phi: nn.Module, loss: PerceptualLoss,
                 backend: str = "float32", probe_batch: int = PROBE_BATCH):
        super().__init__()
        self.robot = robot
        self.rho, self.beta, self.phi, self.loss = rho, beta, phi, loss
        self.eval().requires_grad_(False)
        object.__setattr__(self, "graph", RelativeGraph(beta.inpainter, phi, loss))  # the same networks, not a copy
        self.probe: dict[str, Any] | None = None
        self._onnx: OnnxRelative | None = None  # built at the first switch to onnx, kept when auto's probe moves on
        if backend == "auto":
            self.choose(probe_batch)
        else:
            self.set_backend(backend)

    @classmethod
    def from_model(cls, content: dict[str, Any], where: str = "", backend: str = "float32",
                   probe_batch: int = PROBE_BATCH) -> "FitScorer":
        """From a model file's content (``load_model(path)[2]``) that carries the decoder part;
        otherwise a one-line error saying how to write one."""
        robot = robot_from_dict(content["robot"])
        return cls(robot, *build_decoder(content, robot, where), backend=backend, probe_batch=probe_batch)

    @property
    def size(self) -> tuple[int, int]:
        return self.beta.renderer.height, self.beta.renderer.width

    def set_backend(self, backend: str) -> "FitScorer":
        """One of :data:`BACKENDS` but ``auto`` (module docstring); the networks' memory format follows."""
        if backend not in BACKENDS[1:]:
            raise UsageError(f"FitScorer: backend must be one of {', '.join(BACKENDS[1:])}, got {backend!r}")
        if backend == "onnx" and self._onnx is None:
            self._onnx = OnnxRelative(self.graph, self.size, len(self.robot.instruments))
        self.backend = backend
        fmt = torch.channels_last if backend in ("float32-cl", "bf16") else torch.contiguous_format
        for net in (self.beta.inpainter, self.phi, self.loss):
            net.to(memory_format=fmt)
        return self

    def choose(self, probe_batch: int = PROBE_BATCH) -> "FitScorer":
        """``auto``: every candidate timed on a probe of ``probe_batch`` random frames and joints
        (the fastest of :data:`PROBE_RUNS` calls), the fastest kept whose scores agree with
        float32's within its :data:`BOUND`."""
        tried, skipped = candidates()
        g = torch.Generator().manual_seed(0)
        h, w = self.size
        x = torch.rand(max(1, probe_batch), 3, h, w, generator=g)
        k = 0.25 + 0.5 * torch.rand(x.shape[0], self.robot.n_joints, generator=g)  # inside the ranges
        measured: dict[str, dict[str, Any]] = {}
        reference, best = None, None
        for backend in tried:
            try:
                self.set_backend(backend)
            except OnnxUnavailable as e:
                skipped[backend] = str(e)
                continue
            except Exception as e:  # noqa: BLE001 - an optional path that fails to build is left out, not fatal
                if backend != "onnx":
                    raise
                skipped[backend] = f"the ONNX export failed: {type(e).__name__}: {(str(e).strip().splitlines() or [''])[0][:200]}"
                continue
            out = self.relative(x, k)  # warm-up, and the scores compared with float32's
            reference = out if reference is None else reference  # float32 comes first
            times = []
            for _ in range(PROBE_RUNS):
                t0 = time.perf_counter()
                self.relative(x, k)
                times.append(time.perf_counter() - t0)
            deviation = float(((out - reference).abs() / reference.abs().clamp_min(1e-12)).max())
            ms = 1e3 * min(times) / x.shape[0]
            measured[backend] = {"ms_per_frame": round(ms, 3), "max_rel_diff": deviation,
                                 "accepted": deviation <= BOUND[backend]}
            if backend == "onnx":
                measured[backend]["graph"] = self._onnx.source
            if measured[backend]["accepted"] and (best is None or ms < measured[best]["ms_per_frame"]):
                best = backend
        self.set_backend(best)
        self.probe = {"batch": int(x.shape[0]), "runs": PROBE_RUNS, "measured": measured, "skipped": skipped,
                      "chosen": best}
        return self

    def _numbers(self, x: torch.Tensor):
        return torch.autocast(x.device.type, dtype=torch.bfloat16) if self.backend == "bf16" else nullcontext()

    def _shared_render(self) -> bool:
        """Whether rho's masks and beta's hole come from one render of the same joints."""
        rho, beta = self.rho, self.beta
        if not isinstance(rho, AnalyticRho) or beta.expansion not in ("grid", "none"):
            return False
        a, b = rho.renderer, beta.renderer
        return (a.height, a.width, a.distortion, a.camera) == (b.height, b.width, b.distortion, b.camera)

    def train(self, mode: bool = True) -> "FitScorer":
        return super().train(False)  # frozen: BatchNorm statistics are the fit's

    def denormalise(self, k_norm: torch.Tensor) -> torch.Tensor:
        return self.robot.joints.denormalise(k_norm)

    def _masks(self, x: torch.Tensor, k_hat_norm: torch.Tensor, ks: torch.Tensor | None):
        """(m_hat (B, I, H, W), beta's hole (B, 1, H, W)) of the frames x (B, 3, H, W) in [0, 1]
        under k_hat_norm (B, n) normalised; ``ks`` (B, n) physical units, or None to cut beta's
        hole at k_hat (module docstring). The renders, in float32."""
        n = self.robot.n_joints
        if x.dim() != 4 or x.shape[1] != 3 or tuple(x.shape[-2:]) != self.size:
            raise ValueError(f"FitScorer: x must be (B, 3, {self.size[0]}, {self.size[1]}) in [0, 1] (the model's "
                             f"size), got {tuple(x.shape)}")
        if k_hat_norm.shape != (x.shape[0], n):
            raise ValueError(f"FitScorer: k_hat_norm must be ({x.shape[0]}, {n}), got {tuple(k_hat_norm.shape)}")
        k_hat_norm = k_hat_norm.to(x)
        if ks is None and self._shared_render():  # beta is fed k_hat: one render for both
            renderer = self.rho.renderer
            sd = renderer.signed_distance(self.rho.joints.denormalise(k_hat_norm))  # (B, I, H, W) px
            return torch.sigmoid(-renderer.sharpness * sd), self.beta.hole_of_masks(sd < 0)  # = rho(k_hat), hole
        ks = self.denormalise(k_hat_norm) if ks is None else ks.to(x)
        with torch.random.fork_rng(devices=[x.device] if x.is_cuda else []):
            torch.manual_seed(SEED)
            hole = self.beta.hole_mask(ks)  # (B, 1, H, W)
        return self.rho(k_hat_norm), hole

    @torch.no_grad()
    def reconstruct(self, x: torch.Tensor, k_hat_norm: torch.Tensor, ks: torch.Tensor | None = None):
        """(x_b, m_hat, x_hat) of frames x (B, 3, H, W) in [0, 1] under joints k_hat_norm (B, n)
        normalised; ``ks`` (B, n) physical units, or None to feed beta k_hat (module docstring)."""
        m_hat, hole = self._masks(x, k_hat_norm, ks)
        with self._numbers(x):
            x_b = self.beta.inpainter.inpaint(x, hole).float()  # = beta(x, ks)
            x_hat = self.phi(m_hat, x_b).float()  # (B, 3, H, W)
        return x_b, m_hat, x_hat

    @torch.no_grad()
    def score(self, x: torch.Tensor, k_hat_norm: torch.Tensor, ks: torch.Tensor | None = None) -> torch.Tensor:
        """(B,) L_r of each frame's reconstruction; lower = better fit."""
        _, _, x_hat = self.reconstruct(x, k_hat_norm, ks)
        with self._numbers(x):
            return self.loss.per_frame(x_hat, x)

    @torch.no_grad()
    def relative(self, x: torch.Tensor, k_hat_norm: torch.Tensor, ks: torch.Tensor | None = None) -> torch.Tensor:
        """(B,) L_r(x_hat, x) / L_r(x_b, x): the reconstruction's loss over that of the background
        alone, what `strasnet predict` writes as the fit score. L_r of a frame depends on its
        content (texture, light, how much instrument it shows) as much as on the joints; the
        ratio asks how much of the frame the predicted instruments explain: near 0 when phi's
        instruments restore what beta removed, near (or above) 1 when they do not. On the
        demo's held-out frames it ranked frames by their true error with Spearman 0.35 against
        -0.14 for L_r itself (docs/predict.md). Run by the scorer's backend."""
        m_hat, hole = self._masks(x, k_hat_norm, ks)
        if self.backend == "onnx":
            return self._onnx(x, m_hat, hole)
        with self._numbers(x):
            return self.graph(x, m_hat, hole)
