"""The protocol's equal compute: every regressor gets the same epochs of psi training.

``protocol.budget`` is the epochs of psi every regressor trains, each with its own cosine schedule
over its whole budget and its checkpoint chosen by its own label-free criterion. Ours' warm start
counts in it: ``protocol.ours_warm`` epochs of a fit of its own with the loss of
``protocol.ours_init`` (BSupSoftK_s or BSupK_s), then ``budget - ours_warm`` epochs of the
bottleneck from that fit's chosen psi. The baselines train ``budget`` epochs.

``protocol.converge`` ({max_epochs, patience}; null: off) is the other fair protocol: every
label-free regressor (BSupK_s, BSupSoftK_s, ours' bottleneck after its warm start) trains to the
convergence of its own label-free ``val/select``, at least the budget, on one cosine schedule over
``max_epochs`` epochs of psi, stopped once ``patience`` epochs in a row bring no new best; the
report gives the epochs each used.

The ceiling, oracle_k, trains to the convergence of its validation loss against k
(``protocol.ceiling``): one cosine schedule over ``max_epochs`` epochs, stopped by
:class:`~strasnet.tasks.callbacks.PatienceStopping` (Lightning's ``EarlyStopping``) once
``patience`` epochs in a row bring no new best, and never before the longest of the other
regressors (``trainer.min_epochs``: the budget, or under ``converge`` the
most epochs any of them used). A fit that reaches ``max_epochs`` without being stopped was still
improving; :func:`compute_table` says so.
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


def convergence_of(settings: dict) -> dict | None:
    """``protocol.converge`` ({max_epochs, patience}) checked against the budget; None when off."""
    converge = settings.get("converge")
    if converge is None:
        return None
    cap, patience = (converge or {}).get("max_epochs"), (converge or {}).get("patience")
    budget = budget_of(settings)
    if not isinstance(cap, int) or cap < budget:
        raise UsageError(f"protocol.converge.max_epochs: expected an integer >= protocol.budget = {budget}, got {cap!r}")
    if not isinstance(patience, int) or patience < 1:
        raise UsageError(f"protocol.converge.patience: expected an integer >= 1, got {patience!r}")
    return {"max_epochs": cap, "patience": patience}


def early_stopping(patience: int) -> str:
    """The override that stops a fit once ``patience`` epochs in a row bring no new best of its
    ``val/select``, at or past ``trainer.min_epochs`` (:class:`~strasnet.tasks.callbacks.PatienceStopping`)."""
    return ("+callbacks.early_stopping={_target_:strasnet.tasks.callbacks.PatienceStopping,"
            f"monitor:'val/select',mode:min,patience:{patience},min_delta:0.0}}")


def epoch_overrides(settings: dict) -> dict[str, list[str]]:
    """The epoch overrides of each regressor's fit (``bsup_ks``, ``bsup_soft_ks``, ``ours_warm``,
    ``ours``, ``oracle_k``) under the budget, or under ``protocol.converge``; ``ours_warm`` only
    where ours has a warm start. The ceiling's are those before any fit (see :func:`ceiling_overrides`)."""
    budget, warm, converge = budget_of(settings), warm_epochs(settings), convergence_of(settings)
    for name in ("regressors", "ours", "oracle"):
        for override in settings.get(name) or []:
            if override.split("=")[0].lstrip("+~") in SCHEDULE_KEYS:
                raise UsageError(f"protocol.{name}: '{override}' - the regressors' epochs are protocol.budget, "
                                 "ours_warm, converge and ceiling, so that every method trains the same budget")

    def train(epochs: int) -> list[str]:  # `epochs` of psi, or to convergence from there
        if converge is None:
            return [f"trainer.max_epochs={epochs}"]
        return [f"trainer.max_epochs={converge['max_epochs'] - (budget - epochs)}", f"+trainer.min_epochs={epochs}",
                early_stopping(converge["patience"])]

    out = {"bsup_ks": train(budget), "bsup_soft_ks": train(budget), "ours": train(budget - warm),
           "oracle_k": ceiling_overrides(settings, budget)}
    if warm:
        out[WARM] = [f"trainer.max_epochs={warm}"]
    return out


def ceiling_overrides(settings: dict, longest: int) -> list[str]:
    """oracle_k's epoch overrides: to its patience rule, never before ``longest`` epochs (the most
    any other regressor trained), its cap raised to that where it is lower."""
    ceiling = ceiling_of(settings)
    return [f"trainer.max_epochs={max(ceiling['max_epochs'], longest)}", f"+trainer.min_epochs={longest}",
            early_stopping(ceiling["patience"])]


def compute_table(fits: dict[str, dict], wall: dict[str, float], settings: dict) -> dict[str, dict]:
    """Each regressor's training: epochs of psi, psi's optimiser steps (one a training batch, for
    the bottleneck as for the baselines), wall seconds, and for ours its warm start, for the
    ceiling whether the patience rule stopped it (``converged``).

    ``fits``: the fit summaries by key (``epochs`` and ``train_batches`` of `run_fit`); ``wall``:
    seconds by key. Ours' row is its warm start and its bottleneck fit together."""
    table, converge = {}, convergence_of(settings)
    for key in ("bsup_ks", "bsup_soft_ks", "ours", "oracle_k"):
        s = fits[key]
        row = {"epochs": s.get("epochs"), "steps": s.get("train_batches"), "wall_s": round(wall.get(key, 0.0), 1)}
        if key == "ours" and WARM in fits:
            w = fits[WARM]
            row.update(warm_epochs=w.get("epochs"), bottleneck_epochs=s.get("epochs"))
            row["epochs"] = _add(w.get("epochs"), s.get("epochs"))
            row["steps"] = _add(w.get("train_batches"), s.get("train_batches"))
            row["wall_s"] = round(wall.get(WARM, 0.0) + wall.get(key, 0.0), 1)
        if key == "oracle_k":  # its cap is raised to the longest method's epochs where shorter
            row["max_epochs"] = max(ceiling_of(settings)["max_epochs"], row["epochs"] or 0)
        elif converge is not None:
            row["max_epochs"] = converge["max_epochs"]
        if "max_epochs" in row:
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
        notes = []
        if "warm_epochs" in row:
            notes.append(f"{row['warm_epochs']} epochs of its warm start + {row['bottleneck_epochs']} of the bottleneck")
        if "converged" in row:
            what = "a converged ceiling" if key == "oracle_k" else "converged"
            if row["converged"]:
                notes.append("stopped by its patience rule: converged")
            elif (row["epochs"] or 0) >= row["max_epochs"]:
                notes.append(f"reached its cap of {row['max_epochs']} epochs still improving: not {what}")
            else:
                notes.append(f"ended before its cap of {row['max_epochs']} epochs, not by its patience rule")
        note = "; ".join(notes)
        rows.append([labels.get(key, key), row["epochs"], row["steps"], f"{row['wall_s']:.0f}", note])
    return rows
