"""Temporal filters of per-frame joint predictions (numpy only): none, One-Euro, Kalman.

Every filter holds ``n`` independent joints and has one interface:
``update(t_s, z (n,), std (n,) | None) -> (n,)`` takes the frame's time in seconds (strictly
increasing between resets), the raw joints in physical units (mm, deg, mm) and optionally their
per-frame standard deviation (an ensemble's spread), and returns the filtered joints; ``reset()``
forgets the past (a new clip). A time step longer than ``max_gap_s`` (a dropped stretch of
video, a cut) resets the filter before the frame, which then passes through unfiltered.

- :class:`OneEuroFilter` (Casiez, Roussel, Vogel, CHI 2012): an exponential smoother whose
  cutoff frequency rises with the speed, ``f_c = min_cutoff + beta |dx/dt|``, the speed itself
  smoothed at ``d_cutoff``; per step ``alpha = 1 / (1 + 1 / (2 pi f_c dt))``. Slow motion is
  smoothed strongly (little jitter), fast motion little (little lag). It ignores ``std``.
- :class:`KalmanFilter`: a constant-velocity model per joint (state position, velocity; white
  acceleration of spectral density ``accel_noise^2``), the measurement variance ``std^2`` when
  the frame gives one, else ``measurement_std^2``. A measurement whose normalised innovation
  ``|z - x_pred| / sqrt(S)`` exceeds ``gate`` is rejected as an outlier (the prediction stands);
  after ``max_rejections`` rejections in a row the joint is re-initialised on the measurement
  (it really moved: better to follow than to coast on a stale velocity).
- :class:`NoFilter`: the raw values.

Parameters may be one number for all joints, a list of ``n`` numbers, or a mapping by joint kind
``{t: .., r: .., b: ..}`` (translation mm, rotation deg, bending mm) resolved with ``kinds``;
conf/filter/*.yaml holds the defaults and docs/predict.md ("Temporal filters") their units.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from strasnet.errors import UserError

FILTER_NAMES = ("none", "one-euro", "kalman")


def per_joint(value, n: int, kinds: Sequence[str] | None, name: str) -> np.ndarray:
    """(n,) float64 of a parameter given as a number, a list of ``n`` numbers, or a mapping by kind."""
    if isinstance(value, Mapping):
        if kinds is None:
            raise UserError(f"filter parameter {name}: given per joint kind {dict(value)}, but the joint kinds are unknown")
        missing = sorted({k for k in kinds if k not in value})
        if missing:
            raise UserError(f"filter parameter {name}: no value for joint kind(s) {missing} (given: {sorted(value)})")
        arr = np.array([float(value[k]) for k in kinds], dtype=np.float64)
    else:
        arr = np.full(n, float(value)) if np.ndim(value) == 0 else np.asarray(value, dtype=np.float64).reshape(-1)
        if arr.shape != (n,):
            raise UserError(f"filter parameter {name}: {n} values needed (one per joint), got {arr.size}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise UserError(f"filter parameter {name}: values must be finite and >= 0, got {arr.tolist()}")
    return arr


class _Filter:
    """What every filter shares: the previous time, the gap reset, the input checks."""

    def __init__(self, n: int, max_gap_s: float | None):
        self.n = int(n)
        self.max_gap_s = math.inf if max_gap_s is None else float(max_gap_s)
        self.resets = 0  # resets after a gap, counted (reset() by the caller is not)
        self._t: float | None = None

    def reset(self) -> None:
        """Forget the past: the next update starts afresh."""
        self._t = None

    def _step(self, t_s: float, z) -> tuple[float | None, np.ndarray]:
        """(dt in s, or None when starting afresh; z as (n,) float64)."""
        z = np.asarray(z, dtype=np.float64).reshape(-1)
        if z.shape != (self.n,):
            raise ValueError(f"expected {self.n} joint values, got {z.size}")
        t_s = float(t_s)
        dt = None if self._t is None else t_s - self._t
        if dt is not None and not dt > 0:
            raise ValueError(f"frame times must increase: {t_s} s after {self._t} s (reset() between clips)")
        if dt is not None and dt > self.max_gap_s:
            self.resets += 1
            dt = None
        self._t = t_s
        return dt, z


class NoFilter(_Filter):
    """The raw values, unchanged."""

    def __init__(self, n: int, max_gap_s: float | None = None):
        super().__init__(n, max_gap_s)

    def update(self, t_s: float, z, std=None) -> np.ndarray:
        return self._step(t_s, z)[1].copy()


def smoothing_factor(cutoff_hz, dt_s: float):
    """Exponential smoothing factor of a first-order low-pass of ``cutoff_hz`` sampled every
    ``dt_s``: ``1 / (1 + tau / dt)`` with ``tau = 1 / (2 pi cutoff)`` (Casiez et al., eq. 2)."""
    tau = 1.0 / (2.0 * np.pi * np.asarray(cutoff_hz, dtype=np.float64))
    return 1.0 / (1.0 + tau / dt_s)


class OneEuroFilter(_Filter):
    """The 1-euro filter per joint. ``min_cutoff`` Hz, ``beta`` 1/unit (Hz per unit/s of speed),
    ``d_cutoff`` Hz: each a number or an (n,) array."""

    def __init__(self, n: int, min_cutoff=1.0, beta=0.0, d_cutoff=1.0, max_gap_s: float | None = 0.5):
        super().__init__(n, max_gap_s)
        self.min_cutoff = np.broadcast_to(np.asarray(min_cutoff, float), (self.n,)).copy()
        self.beta = np.broadcast_to(np.asarray(beta, float), (self.n,)).copy()
        self.d_cutoff = np.broadcast_to(np.asarray(d_cutoff, float), (self.n,)).copy()
        if np.any(self.min_cutoff <= 0) or np.any(self.d_cutoff <= 0) or np.any(self.beta < 0):
            raise UserError("one-euro filter: min_cutoff and d_cutoff must be > 0 Hz, beta >= 0")
        self._x = self._dx = None

    def reset(self) -> None:
        super().reset()
        self._x = self._dx = None

    def update(self, t_s: float, z, std=None) -> np.ndarray:
        dt, z = self._step(t_s, z)
        if dt is None or self._x is None:
            self._x, self._dx = z.copy(), np.zeros(self.n)
            return z.copy()
        dx = (z - self._x) / dt  # (n,) unit/s, the raw speed
        a_d = smoothing_factor(self.d_cutoff, dt)
        self._dx = a_d * dx + (1.0 - a_d) * self._dx
        a = smoothing_factor(self.min_cutoff + self.beta * np.abs(self._dx), dt)
        self._x = a * z + (1.0 - a) * self._x
        return self._x.copy()


class KalmanFilter(_Filter):
    """Constant-velocity Kalman filter per joint with innovation gating (module docstring).

    ``measurement_std`` unit: used when ``update`` gets no ``std``; ``accel_noise`` unit/s^1.5:
    the velocity's random walk (its std grows by ``accel_noise`` in one second, process noise
    ``q = accel_noise^2``); ``velocity_std0`` unit/s: the initial velocity's std; ``gate``: the
    largest normalised innovation accepted; ``max_rejections``: rejections in a row before the
    joint is re-initialised. Counters: ``rejected`` (n,) in all, ``reinitialised`` (n,).
    """

    def __init__(self, n: int, measurement_std=1.0, accel_noise=10.0, velocity_std0=10.0, gate: float = 4.0,
                 max_rejections: int = 5, max_gap_s: float | None = 0.5):
        super().__init__(n, max_gap_s)
        self.measurement_std = np.broadcast_to(np.asarray(measurement_std, float), (self.n,)).copy()
        self.q = np.broadcast_to(np.asarray(accel_noise, float), (self.n,)).copy() ** 2
        self.velocity_var0 = np.broadcast_to(np.asarray(velocity_std0, float), (self.n,)).copy() ** 2
        self.gate, self.max_rejections = float(gate), int(max_rejections)
        if np.any(self.measurement_std <= 0) or not self.gate > 0 or self.max_rejections < 1:
            raise UserError("kalman filter: measurement_std > 0, gate > 0 and max_rejections >= 1 needed")
        self.rejected = np.zeros(self.n, np.int64)
        self.reinitialised = np.zeros(self.n, np.int64)
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.x = self.v = None  # (n,) position, velocity
        self._p = np.zeros((3, self.n))  # P00, P01, P11 of each joint's 2 x 2 covariance
        self._streak = np.zeros(self.n, np.int64)

    def _init(self, z: np.ndarray, r: np.ndarray, which: np.ndarray) -> None:
        self.x[which], self.v[which] = z[which], 0.0
        self._p[:, which] = np.stack([r[which], np.zeros(which.sum()), self.velocity_var0[which]])
        self._streak[which] = 0

    def update(self, t_s: float, z, std=None) -> np.ndarray:
        dt, z = self._step(t_s, z)
        r = self.measurement_std ** 2 if std is None else np.maximum(np.asarray(std, float).reshape(-1), 1e-12) ** 2
        if r.shape != (self.n,):
            raise ValueError(f"expected {self.n} standard deviations, got {r.size}")
        if dt is None or self.x is None:
            self.x, self.v = np.empty(self.n), np.empty(self.n)
            self._init(z, r, np.ones(self.n, bool))
            return self.x.copy()
        p00, p01, p11 = self._p
        q = self.q
        # predict: x' = x + v dt; P' = F P F^T + q [[dt^3/3, dt^2/2], [dt^2/2, dt]]
        x = self.x + self.v * dt
        p00 = p00 + 2 * dt * p01 + dt * dt * p11 + q * dt ** 3 / 3
        p01 = p01 + dt * p11 + q * dt * dt / 2
        p11 = p11 + q * dt
        s = p00 + r  # innovation variance
        y = z - x
        accept = np.abs(y) <= self.gate * np.sqrt(s)
        k0, k1 = p00 / s, p01 / s  # Kalman gain
        self.x = np.where(accept, x + k0 * y, x)
        self.v = np.where(accept, self.v + k1 * y, self.v)
        self._p = np.stack([np.where(accept, (1 - k0) * p00, p00), np.where(accept, (1 - k0) * p01, p01),
                            np.where(accept, p11 - k1 * p01, p11)])
        self._streak = np.where(accept, 0, self._streak + 1)
        self.rejected += ~accept
        lost = self._streak >= self.max_rejections
        if lost.any():
            self.reinitialised += lost
            self._init(z, r, lost)
        return self.x.copy()


_PARAMS = {
    "none": {"max_gap_s"},
    "one-euro": {"min_cutoff", "beta", "d_cutoff", "max_gap_s"},
    "kalman": {"measurement_std", "accel_noise", "velocity_std0", "gate", "max_rejections", "max_gap_s"},
}
_SCALARS = {"gate", "max_rejections", "max_gap_s"}  # one value for all joints


def make_filter(name: str, params: Mapping | None, n: int, kinds: Sequence[str] | None = None):
    """The filter ``name`` (``none``, ``one-euro`` / ``one_euro``, ``kalman``) for ``n`` joints of
    ``kinds`` (``robot.joints.kinds``; needed for parameters given per kind). ``params`` are the
    filter's keyword arguments (a ``name`` key, as in conf/filter/*.yaml, is skipped); an unknown
    name or parameter is a one-line :class:`UserError`."""
    key = str(name).replace("_", "-").lower()
    if key not in _PARAMS:
        raise UserError(f"filter {name!r}: unknown; choose one of {', '.join(FILTER_NAMES)}")
    params = {k: v for k, v in dict(params or {}).items() if k != "name"}
    unknown = sorted(set(params) - _PARAMS[key])
    if unknown:
        raise UserError(f"filter {key}: unknown parameter(s) {unknown} (known: {sorted(_PARAMS[key])})")
    if kinds is not None and len(kinds) != n:
        raise ValueError(f"{len(kinds)} joint kinds for {n} joints")
    kw = {k: (v if k in _SCALARS else per_joint(v, n, kinds, k)) for k, v in params.items()}
    if "max_rejections" in kw:
        kw["max_rejections"] = int(kw["max_rejections"])
    cls = {"none": NoFilter, "one-euro": OneEuroFilter, "kalman": KalmanFilter}[key]
    return cls(n, **kw)


def apply_filter(filt, times: np.ndarray, z: np.ndarray, std: np.ndarray | None = None,
                 clips: np.ndarray | None = None) -> np.ndarray:
    """Filter a whole recording: ``times`` (T,) s, ``z`` (T, n), ``std`` (T, n) or None; the filter
    is reset at the start and wherever ``clips`` (T,) changes. Returns (T, n)."""
    out = np.empty((len(times), filt.n))
    filt.reset()
    for i, t in enumerate(times):
        if clips is not None and i > 0 and clips[i] != clips[i - 1]:
            filt.reset()
        out[i] = filt.update(float(t), z[i], None if std is None else std[i])
    return out
