"""The label-free criteria a regression task logs every validation epoch under ``val/crit/<name>``,
and the one of them it logs as ``val/select`` (what the checkpoint monitors): ``stage.task.select``.

All are lower-is-better and read no ground truth (docs/criteria.md has the list, which task has
which and why). :class:`ValidationCriteria` accumulates them over the validation batches
(torchmetrics states: correct under DDP) and turns them into one value each at the epoch's end;
the early-stopping ones (``<base>_rise``, :class:`~strasnet.evaluation.criteria.UntilRise`) and
the bottleneck's decoder copies frozen at a fixed epoch (:class:`FrozenCopies`) keep a state
across epochs, which goes into the fit's checkpoint so a resumed fit continues it.
"""

from __future__ import annotations

import copy
import math
from typing import Any, Iterable, Mapping

import torch
from torch import nn
from torchmetrics import Metric

from strasnet.errors import UsageError
from strasnet.evaluation.criteria import MaskAgreement, UntilRise

# Every regressor (k_hat against k_s); the bottleneck adds reconstruction and foreground ones.
KS_MEANS = ("select", "loss_a", "mse_ks", "mae_ks")
RISES = {"loss_a_rise": "loss_a", "mse_ks_rise": "mse_ks"}
DEFAULTS = {"fg_threshold": 0.1, "frozen_epochs": [0, 1], "rise_min_delta": 0.0}


def criteria_settings(spec: Mapping[str, Any] | None) -> dict[str, Any]:
    """``stage.task.criteria`` with its defaults filled in; an unknown key is a UsageError."""
    spec = dict(spec or {})
    unknown = sorted(set(spec) - set(DEFAULTS))
    if unknown:
        raise UsageError(f"stage.task.criteria: unknown key(s) {unknown}; known: {sorted(DEFAULTS)}")
    out = {**DEFAULTS, **spec}
    out["frozen_epochs"] = sorted({int(e) for e in (out["frozen_epochs"] or [])})
    out["fg_threshold"], out["rise_min_delta"] = float(out["fg_threshold"]), float(out["rise_min_delta"])
    return out


class WeightedMean(Metric):
    """Mean of per-batch values weighted by batch size; NaN and inf are kept (a NaN loss is a
    finding, not something to drop)."""

    full_state_update = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, value: torch.Tensor, weight: int) -> None:
        self.total += value.detach().double() * weight
        self.count += float(weight)

    def compute(self) -> torch.Tensor:
        return self.total / self.count if float(self.count) > 0 else torch.tensor(math.nan, dtype=torch.float64)


class ValidationCriteria(nn.Module):
    """Per-epoch label-free criteria: batch means, pooled mask agreements, and early stopping.

    Args:
        means: names of criteria that are batch means of a loss (``add(name, value, n)``).
        agreements: ``{name: kind}``: a :class:`MaskAgreement` each (``agree(name, pred, ref)``);
            kind ``"iou"`` logs ``1 - IoU`` under ``name``, ``"dice"`` ``1 - soft Dice``.
        rise_min_delta: see :class:`UntilRise`; one per entry of :data:`RISES`.
    """

    def __init__(self, means: Iterable[str], agreements: Mapping[str, tuple[str, str]], rise_min_delta: float = 0.0):
        super().__init__()
        self.means = nn.ModuleDict({m: WeightedMean() for m in means})
        # name -> (agreement state, "iou" | "dice"); two names may read one state.
        self.kinds = dict(agreements)
        self.agreements = nn.ModuleDict({state: MaskAgreement() for state, _ in self.kinds.values()})
        self.rises = {name: UntilRise(rise_min_delta) for name, base in RISES.items() if base in self.means}

    @property
    def names(self) -> list[str]:
        return [*self.means, *self.kinds, *self.rises]

    def add(self, name: str, value: torch.Tensor, n: int) -> None:
        self.means[name].update(value, n)

    def agree(self, state: str, pred: torch.Tensor, ref: torch.Tensor) -> None:
        self.agreements[state].update(pred, ref)

    def compute(self, advance: bool = True) -> dict[str, float]:
        """Every criterion of the epoch, then reset. ``advance=False`` (a sanity check) leaves the
        early-stopping states alone and reports what they would give."""
        out = {name: float(m.compute()) for name, m in self.means.items()}
        agreed = {state: a.compute() for state, a in self.agreements.items()}
        for name, (state, kind) in self.kinds.items():
            out[name] = 1.0 - agreed[state][kind]
        for name, rise in self.rises.items():
            if advance:
                out[name] = rise.step(out[RISES[name]])
            else:
                out[name] = copy.deepcopy(rise).step(out[RISES[name]])
        for m in (*self.means.values(), *self.agreements.values()):
            m.reset()
        return out

    def state(self) -> dict[str, Any]:
        return {name: r.state_dict() for name, r in self.rises.items()}

    def load_state(self, state: Mapping[str, Any]) -> None:
        for name, r in self.rises.items():
            if name in state:
                r.load_state_dict(state[name])


def check_select(select: str, names: Iterable[str]) -> str:
    """``stage.task.select`` must name a criterion this task logs."""
    names = list(names)
    if select not in names:
        raise UsageError(f"stage.task.select: '{select}' is not a criterion of this stage; expected one of {names}")
    return select


class FrozenCopies:
    """Copies of a module frozen at the validation of fixed epochs (not parameters of the task:
    they are no part of its ``state_dict``, are never trained or averaged, and travel in the fit's
    checkpoint under their own key).

    ``take(module, epoch)`` copies ``module`` as it is now (during validation: the EMA weights) if
    ``epoch`` is one of ``epochs`` and no copy of it exists yet.
    """

    def __init__(self, epochs: Iterable[int]):
        self.epochs = sorted({int(e) for e in epochs})
        self.copies: dict[int, nn.Module] = {}

    def take(self, module: nn.Module, epoch: int) -> None:
        if epoch in self.epochs and epoch not in self.copies:
            self.copies[epoch] = copy.deepcopy(module).eval().requires_grad_(False)

    def items(self, device: torch.device) -> list[tuple[int, nn.Module]]:
        return [(e, m.to(device)) for e, m in sorted(self.copies.items())]

    def state(self) -> dict[int, dict[str, torch.Tensor]]:
        return {e: {k: v.detach().cpu() for k, v in m.state_dict().items()} for e, m in self.copies.items()}

    def load_state(self, state: Mapping[int, Mapping[str, torch.Tensor]], like: nn.Module) -> None:
        """Rebuild the copies from :meth:`state`, each shaped like ``like`` (the live module)."""
        self.copies = {}
        for e, sd in state.items():
            m = copy.deepcopy(like).eval().requires_grad_(False)
            m.load_state_dict(sd)
            self.copies[int(e)] = m
