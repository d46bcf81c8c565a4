"""Markdown tables laid out like the paper's Table II (k known) and Table III (masks only).

Every Markdown table of the project is written through :func:`md_head` and :func:`md_row`. The
columns of a results table come from the results' own keys (:func:`metric_columns`): an
instrument's entry of results.json looks like ``{"t_mae_mm": 2.1, "r_mae_deg": 9.0, ..., "iou": 0.7}``,
where a mean absolute error is keyed ``<kind>_mae_<unit>`` (see ``JointSpace.metric_key``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

from strasnet.robot.config import split_metric_key

LABELS = {"raw_ks": "raw k_s", "bsup_ks": "BSupK_s", "bsup_soft_ks": "BSupSoftK_s", "ours": "ours",
          "oracle_k": "oracle_k"}
RAW, ORACLE = "raw_ks", "oracle_k"  # the two ends of the achievable gain
IOU_KEY, IOU_LABEL, IOU_DIGITS = "iou", "IoU", 3
MAE_DIGITS = 2

Column = tuple[str, str, int]  # (results key, header label, decimals)


mae_kind_unit = split_metric_key  # a MAE key -> (kind, unit), None for other keys


def column_of(key: str) -> Column | None:
    """The column of one results key: MAE ``"<kind> [<unit>]"`` with 2 decimals, IoU with 3;
    None for a key that is neither."""
    if key == IOU_KEY:
        return IOU_KEY, IOU_LABEL, IOU_DIGITS
    parts = mae_kind_unit(key)
    return None if parts is None else (key, f"{parts[0]} [{parts[1]}]", MAE_DIGITS)


def metric_columns(methods: Mapping[str, Mapping[str, Mapping[str, float]]]) -> list[Column]:
    """The columns of ``methods`` (method -> instrument -> metrics): every MAE or IoU key that any
    entry holds, in the order first seen."""
    keys = dict.fromkeys(k for per_inst in methods.values() for entry in per_inst.values() for k in entry)
    return [c for c in map(column_of, keys) if c is not None]


def mae_key(entry: Mapping[str, float], kind: str) -> str | None:
    """The key of joint kind ``kind``'s MAE in one instrument's entry (``"t"`` -> ``"t_mae_mm"``)."""
    return next((k for k in entry if (p := mae_kind_unit(k)) is not None and p[0] == kind), None)


def md_row(cells: Iterable) -> str:
    """One Markdown table row."""
    return "| " + " | ".join(str(c) for c in cells) + " |"


def md_head(head: Iterable) -> list[str]:
    """A Markdown table's header row and its separator."""
    head = list(head)
    return [md_row(head), md_row("---" for _ in head)]


def md_table(head: Iterable, rows: Iterable[Iterable]) -> list[str]:
    """The lines of a whole Markdown table: header, separator, one line per row."""
    return [*md_head(head), *(md_row(r) for r in rows)]


def fmt(value, spec: str = ".2f", missing: str = "-") -> str:
    """The project's one number formatter for tables: ``value`` by the format ``spec`` (``".3f"``,
    ``"+.2f"``, ``".4g"``, ``".0%"``), ``missing`` for None, NaN or +-inf (and for what is not a number)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return missing
    return format(v, spec) if math.isfinite(v) else missing


def _cell(entry: Mapping, key: str, digits: int) -> str:
    return fmt(entry.get(key), f".{digits}f", missing="")


def results_table(results: Mapping) -> list[str]:
    """The Markdown rows of the table: one row per method; per instrument the columns present."""
    methods = results["methods"]
    instruments = list(next(iter(methods.values())).keys())
    present = metric_columns(methods)
    head = ["method"] + [f"{inst} {label}" for inst in instruments for _, label, _ in present]
    rows = ([LABELS.get(m, m)] + [_cell(per_inst[i], key, d) for i in instruments for key, _, d in present]
            for m, per_inst in methods.items())
    return md_table(head, rows)


def results_markdown(results: dict, title: str | None = None) -> str:
    """A titled Markdown page: what was evaluated, then :func:`results_table`."""
    methods = results["methods"]
    has_k = any(k != IOU_KEY for per in methods.values() for entry in per.values() for k in entry)
    lines = [
        f"# {title or 'Results'} ({'Table II' if has_k else 'Table III'} layout)",
        "",
        f"Dataset: {results.get('dataset') or '-'}, split {results.get('split', 'test')}, "
        f"{results.get('n_frames', '?')} frames at {results['image_size'][0]} x {results['image_size'][1]}; "
        f"MAE in physical units (lower is better), IoU of the re-projected masks rendered by the "
        f"{results.get('iou_renderer', 'reference')} renderer (higher is better).",
        "",
        *results_table(results),
    ]
    if ORACLE in methods and RAW in methods:
        lines += ["", *gain_share_markdown(results)]
    return "\n".join(lines) + "\n"


# -- the share of the achievable gain ---------------------------------------------------------
# The least gain raw k_s -> oracle that a share is read against: this fraction of raw k_s's error
# (of 1 - its IoU for IoU). Below it the denominator is noise (an oracle 0.0003 mm better than raw
# made a share of -131075 % at 128 x 160) and the metric counts as not reachable at this size.
MIN_GAIN = 0.05


def gain_share(raw: float, method: float, oracle: float, higher_is_better: bool) -> float | None:
    """``(raw - method) / (raw - oracle)`` for an error, ``(method - raw) / (oracle - raw)`` for a
    score: 1 = the oracle's result, 0 = no better than the measured k_s. None where the oracle
    does not beat raw k_s by :data:`MIN_GAIN` (nothing to gain at this size), or where a value is
    missing (None or not finite, as a result file read back holds it)."""
    if any(v is None or not math.isfinite(v) for v in (raw, method, oracle)):
        return None
    gain = (oracle - raw) if higher_is_better else (raw - oracle)
    room = (1.0 - raw) if higher_is_better else raw
    if not gain > MIN_GAIN * room:
        return None
    return ((method - raw) if higher_is_better else (raw - method)) / gain


def gain_shares(results: Mapping) -> dict[str, dict[str, dict[str, float | None]]]:
    """Per method other than raw k_s and the oracle, per instrument and metric: its
    :func:`gain_share`. Empty when the results have no ``oracle_k`` row."""
    methods = results["methods"]
    if ORACLE not in methods or RAW not in methods:
        return {}
    raw, oracle = methods[RAW], methods[ORACLE]
    return {
        m: {inst: {key: gain_share(raw[inst][key], v, oracle[inst][key], key == IOU_KEY)
                   for key, v in entry.items() if key in raw[inst] and key in oracle[inst]}
            for inst, entry in per_inst.items()}
        for m, per_inst in methods.items() if m not in (RAW, ORACLE)
    }


def unreachable(results: Mapping) -> list[str]:
    """``"<instrument> <metric>"`` wherever the oracle does not beat raw k_s (by :data:`MIN_GAIN`)."""
    methods = results["methods"]
    raw, oracle = methods[RAW], methods[ORACLE]
    return [f"{inst} {key}" for inst in oracle for key in oracle[inst] if key in raw[inst]
            and gain_share(raw[inst][key], raw[inst][key], oracle[inst][key], key == IOU_KEY) is None]


def gain_share_markdown(results: Mapping) -> list[str]:
    """The table of :func:`gain_shares` in percent, and where the oracle does not beat raw k_s."""
    shares = gain_shares(results)
    instruments = list(results["methods"][RAW])
    present = metric_columns(results["methods"])
    head = ["method"] + [f"{inst} {label}" for inst in instruments for _, label, _ in present]
    rows = ([LABELS.get(m, m)] + [percent(per[i].get(key)) for i in instruments for key, _, _ in present]
            for m, per in shares.items())
    lost = unreachable(results)
    return [
        f"Share of the achievable gain, raw k_s -> {LABELS[ORACLE]} (psi trained on the true k, a ceiling, "
        "not a method): (raw - method) / (raw - oracle) in %, 100 % = the oracle's result.",
        "",
        *md_table(head, rows),
        "",
        unreachable_sentence(lost),
    ]


def unreachable_sentence(lost: list[str]) -> str:
    """The sentence under a table of gain shares: where the oracle does not beat raw k_s."""
    if not lost:
        return "The oracle beats raw k_s everywhere."
    return (f"The oracle does not beat raw k_s by {100 * MIN_GAIN:.0f} % of raw's error (of 1 - IoU) on: "
            + ", ".join(lost) + " (no share there).")


def percent(share: float | None) -> str:
    """A share of the gain in whole percent (``"95 %"``), ``"-"`` without one."""
    return "-" if share is None else fmt(100 * share, ".0f") + " %"
