"""The protocol's equal compute: every regressor gets the same epochs of psi training.

``protocol.budget`` is the epochs of psi every regressor trains, each with its own cosine schedule
over its whole budget and its checkpoint chosen by its own label-free criterion. Ours' warm start
counts in it: ``protocol.ours_warm`` epochs of a fit of its own with the loss of
``protocol.ours_init`` (BSupSoftK_s or BSupK_s), then ``budget - ours_warm`` epochs of the
bottleneck from that fit's chosen psi. The baselines train ``budget`` epochs.

The ceiling, oracle_k, trains to the convergence of its validation loss against k
(``protocol.ceiling``): one cosine schedule over ``max_epochs`` epochs, stopped by Lightning's
``EarlyStopping`` once ``patience`` epochs in a row bring no new best, and never before the
budget (``trainer.min_epochs``). A ceiling that reaches ``max_epochs`` without being stopped was
still improving; :func:`compute_table` says so.
"""

from __future__ import annotations

from strasnet.errors import UsageError
from strasnet.evaluation.tables import md_table

WARM = "ours_warm"  # the fit of ours' warm start
SCHEDULE_KEYS = ("trainer.max_epochs", "trainer.min_epochs", "trainer.max_steps", "trainer.max_time")


def budget_of(settings: dict) -> int:
    """``protocol.budget``, checked: a whole number of epochs >= 1."""
    budget = settings.get("budget")
    if not isinstance(budget, int) or isinstance(budget, bool) or budget < 1:
        raise UsageError(f"protocol.budget: expected the regressors' epochs of psi (an integer >= 1), got {budget!r}")
    return budget


def warm_epochs(settings: dict) -> int:
    """``protocol.ours_warm``: the epochs of ours' warm start, 0 when ours starts from the trunk."""
    budget, init, warm = budget_of(settings), settings.get("ours_init"), settings.get("ours_warm") or 0
    if init is None:
        if warm:
            raise UsageError(f"protocol.ours_warm={warm} needs protocol.ours_init (the warm start's loss)")
        return 0
    if not isinstance(warm, int) or not 1 <= warm < budget:
        raise UsageError(f"protocol.ours_warm: with ours_init={init}, expected the warm start's epochs, "
                         f"1 .. budget - 1 = {budget - 1}, got {warm!r}")
    return warm


def ceiling_of(settings: dict) -> dict:
    """``protocol.ceiling`` ({max_epochs, patience}), checked against the budget."""
    budget, ceiling = budget_of(settings), settings.get("ceiling") or {}
    cap, patience = ceiling.get("max_epochs"), ceiling.get("patience")
    if not isinstance(cap, int) or cap < budget:
        raise UsageError(f"protocol.ceiling.max_epochs: expected an integer >= protocol.budget = {budget}, got {cap!r}")
    if not isinstance(patience, int) or patience < 1:
        raise UsageError(f"protocol.ceiling.patience: expected an integer >= 1, got {patience!r}")
    return {"max_epochs": cap, "patience": patience}


def epoch_overrides(settings: dict) -> dict[str, list[str]]:
    """The epoch overrides of each regressor's fit (``bsup_ks``, ``bsup_soft_ks``, ``ours_warm``,
    ``ours``, ``oracle_k``) under the budget; ``ours_warm`` only where ours has a warm start."""
    budget, warm, ceiling = budget_of(settings), warm_epochs(settings), ceiling_of(settings)
    for name in ("regressors", "ours", "oracle"):
        for override in settings.get(name) or []:
            if override.split("=")[0].lstrip("+~") in SCHEDULE_KEYS:
                raise UsageError(f"protocol.{name}: '{override}' - the regressors' epochs are protocol.budget, "
                                 "ours_warm and ceiling, so that every method trains the same budget")
    stop = ("+callbacks.early_stopping={_target_:lightning.pytorch.callbacks.EarlyStopping,"
            f"monitor:'val/select',mode:min,patience:{ceiling['patience']},min_delta:0.0}}")
    out = {
        "bsup_ks": [f"trainer.max_epochs={budget}"],
        "bsup_soft_ks": [f"trainer.max_epochs={budget}"],
        "ours": [f"trainer.max_epochs={budget - warm}"],
        "oracle_k": [f"trainer.max_epochs={ceiling['max_epochs']}", f"+trainer.min_epochs={budget}", stop],
    }
    if warm:
        out[WARM] = [f"trainer.max_epochs={warm}"]
    return out


def compute_table(fits: dict[str, dict], wall: dict[str, float], settings: dict) -> dict[str, dict]:
    """Each regressor's training: epochs of psi, psi's optimiser steps (one a training batch, for
    the bottleneck as for the baselines), wall seconds, and for ours its warm start, for the
    ceiling whether the patience rule stopped it (``converged``).

    ``fits``: the fit summaries by key (``epochs`` and ``train_batches`` of `run_fit`); ``wall``:
    seconds by key. Ours' row is its warm start and its bottleneck fit together."""
    table = {}
    for key in ("bsup_ks", "bsup_soft_ks", "ours", "oracle_k"):
        s = fits[key]
        row = {"epochs": s.get("epochs"), "steps": s.get("train_batches"), "wall_s": round(wall.get(key, 0.0), 1)}
        if key == "ours" and WARM in fits:
            w = fits[WARM]
            row.update(warm_epochs=w.get("epochs"), bottleneck_epochs=s.get("epochs"))
            row["epochs"] = _add(w.get("epochs"), s.get("epochs"))
            row["steps"] = _add(w.get("train_batches"), s.get("train_batches"))
            row["wall_s"] = round(wall.get(WARM, 0.0) + wall.get(key, 0.0), 1)
        if key == "oracle_k":
            row["max_epochs"] = ceiling_of(settings)["max_epochs"]
            row["converged"] = bool(s.get("stopped_early"))
        table[key] = row
    return table


def _add(a: int | None, b: int | None) -> int | None:
    return None if a is None or b is None else a + b


def compute_markdown(table: dict[str, dict], labels: dict[str, str]) -> list[str]:
    """The table of each regressor's training (psi): epochs, steps, seconds, and what they were."""
    return md_table(["regressor", "epochs of psi", "psi steps", "wall [s]", ""], compute_rows(table, labels))


def compute_rows(table: dict[str, dict], labels: dict[str, str]) -> list[list]:
    """One row a regressor of :func:`compute_table`: label, epochs, steps, seconds, a note."""
    rows = []
    for key, row in table.items():
        note = ""
        if "warm_epochs" in row:
            note = f"{row['warm_epochs']} epochs of its warm start + {row['bottleneck_epochs']} of the bottleneck"
        if key == "oracle_k":
            note = ("stopped by its patience rule: converged" if row["converged"] else
                    f"reached its cap of {row['max_epochs']} epochs still improving: not a converged ceiling")
        rows.append([labels.get(key, key), row["epochs"], row["steps"], f"{row['wall_s']:.0f}", note])
    return rows
