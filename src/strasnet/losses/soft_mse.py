"""The paper's auxiliary loss L_a, a mean squared error that ignores errors inside a tolerance.

Eq. (1) of the paper: L_a = 1/n sum_i max((k_s,i - k_hat,i)^2 - t^2, 0). The measured joints k_s
are wrong by an unknown offset of the order of t; inside that band L_a is flat, so it tells the
regressor where the solution probably lies without pulling it onto the wrong k_s. t = 0 is the
plain MSE (the BSupK_s baseline).

Units: k_hat, k_s and t are in *normalised* joint units (the robot's joint ranges mapped to
[0, 1]); :func:`tolerance_physical` converts t back to mm / deg for reports. A tolerance can also
be given in multiples of each joint's measurement noise (``tolerance_unit: noise``, the robot's
``joints.noise_sigma``): :func:`tolerance_per_joint` turns either form into normalised units.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

Tolerance = float | Sequence[float] | np.ndarray | torch.Tensor
REDUCTIONS = ("mean", "sum", "none")
# What a tolerance t counts in: ``range``, a fraction of each joint's range (the paper's normalised
# units); ``noise``, multiples of each joint's noise sigma (robot ``joints.noise_sigma``).
TOLERANCE_UNITS = ("range", "noise")


def tolerance_per_joint(tolerance: float, unit: str, joint_space) -> np.ndarray:
    """``tolerance`` in ``unit`` (:data:`TOLERANCE_UNITS`) -> normalised units per joint, (n,).

    ``noise``: t_j = tolerance * sigma_j / span_j, so that every joint accepts the same share of
    its measurement error (with one normalised t, a joint whose noise is small against its range
    is barely supervised: STRAS's right translation has sigma 0.083 of its range, the left ones
    0.21). Every joint then needs a noise sigma > 0 in the robot config."""
    if unit not in TOLERANCE_UNITS:
        raise ValueError(f"tolerance_unit: expected one of {', '.join(TOLERANCE_UNITS)}, got {unit!r}")
    if not float(tolerance) >= 0:
        raise ValueError(f"tolerance: must be >= 0, got {tolerance!r}")
    span = np.asarray(joint_space.span, dtype=np.float64)
    if unit == "range":
        return np.full(span.shape, float(tolerance))
    sigma = np.asarray(joint_space.noise_sigma, dtype=np.float64)
    missing = [n for n, v in zip(joint_space.names, sigma) if not v > 0]
    if missing and float(tolerance) > 0:
        raise ValueError(f"tolerance_unit=noise needs robot.joints.noise_sigma > 0 for every joint; "
                         f"missing or 0: {', '.join(missing)}")
    return float(tolerance) * sigma / span


def _check_shape(t: torch.Tensor, n: int, who: str) -> None:
    if t.dim() > 1 or (t.dim() == 1 and t.shape[0] not in (1, n)):
        raise ValueError(
            f"{who}: tolerance of shape {tuple(t.shape)} must be a scalar or one value per joint ({n})"
        )


def _tolerance_tensor(tolerance: Tolerance, ref: torch.Tensor) -> torch.Tensor:
    """t as a tensor on ref's dtype / device; a scalar or one value per joint (last dim of ref)."""
    t = torch.as_tensor(tolerance, dtype=ref.dtype, device=ref.device)
    _check_shape(t, ref.shape[-1], "soft_mse")
    if bool((t < 0).any()):  # a host sync on GPU; SoftMSELoss checks once, at construction
        raise ValueError(f"soft_mse: tolerance must be >= 0, got {t.tolist()}")
    return t


def _reduce(terms: torch.Tensor, reduction: str) -> torch.Tensor:
    if reduction == "mean":
        return terms.mean()
    if reduction == "sum":
        return terms.sum()
    return terms


def soft_mse(
    k_hat: torch.Tensor, k_s: torch.Tensor, tolerance: Tolerance = 0.0, reduction: str = "mean"
) -> torch.Tensor:
    """L_a of predictions ``k_hat`` against measured ``k_s``, both (..., n) normalised.

    ``tolerance`` is a float or a per-joint (n,) vector. The hinge is a ReLU, whose gradient is
    exactly zero on the band's edge as well as inside it. ``reduction='none'`` gives the
    per-element terms (..., n), e.g. to log the loss per joint.
    """
    _check_inputs(k_hat, k_s, reduction, "soft_mse")
    t = _tolerance_tensor(tolerance, k_hat)
    return _reduce(torch.relu((k_s - k_hat) ** 2 - t**2), reduction)  # terms (..., n)


def _check_inputs(k_hat: torch.Tensor, k_s: torch.Tensor, reduction: str, who: str) -> None:
    if k_hat.shape != k_s.shape:
        raise ValueError(f"{who}: k_hat {tuple(k_hat.shape)} and k_s {tuple(k_s.shape)} differ")
    if reduction not in REDUCTIONS:
        raise ValueError(f"{who}: reduction={reduction!r}; choose one of {list(REDUCTIONS)}")


class SoftMSELoss(nn.Module):
    """Module form of :func:`soft_mse`; the tolerance is a buffer, so it follows ``.to(device)``."""

    tolerance: torch.Tensor

    def __init__(self, tolerance: Tolerance = 0.0, reduction: str = "mean") -> None:
        super().__init__()
        t = torch.as_tensor(tolerance, dtype=torch.float32).clone()
        if t.dim() > 1 or bool((t < 0).any()):
            raise ValueError(f"SoftMSELoss: tolerance={tolerance!r}; need a scalar or per-joint values >= 0")
        if reduction not in REDUCTIONS:
            raise ValueError(f"SoftMSELoss: reduction={reduction!r}; choose one of {list(REDUCTIONS)}")
        self.register_buffer("tolerance", t)
        self.reduction = reduction

    def forward(self, k_hat: torch.Tensor, k_s: torch.Tensor) -> torch.Tensor:
        _check_inputs(k_hat, k_s, self.reduction, "SoftMSELoss")
        _check_shape(self.tolerance, k_hat.shape[-1], "SoftMSELoss")
        t = self.tolerance.to(k_hat.dtype)  # validated >= 0 at construction: no per-step host sync
        return _reduce(torch.relu((k_s - k_hat) ** 2 - t**2), self.reduction)  # terms (..., n)

    def extra_repr(self) -> str:
        return f"tolerance={self.tolerance.tolist()}, reduction={self.reduction!r}"


def tolerance_physical(tolerance: Tolerance, joint_space) -> np.ndarray:
    """The tolerance in physical units per joint, t * span (mm, deg, mm ...), shape (n,).

    ``joint_space`` is a :class:`strasnet.robot.config.JointSpace` (anything with ``.span``).
    A normalised tolerance is a fraction of each joint's range, so one scalar t means different
    physical tolerances for translation, rotation and bending; reports should show these.
    """
    span = np.asarray(joint_space.span, dtype=np.float64)  # (n,)
    t = tolerance.detach().cpu().numpy() if isinstance(tolerance, torch.Tensor) else np.asarray(tolerance)
    t = t.astype(np.float64)
    if t.ndim > 1 or (t.ndim == 1 and t.shape[0] not in (1, span.shape[0])):
        raise ValueError(
            f"tolerance_physical: tolerance of shape {t.shape} must be a scalar or one value per joint "
            f"({span.shape[0]})"
        )
    return np.broadcast_to(t, span.shape) * span
