"""Markdown tables laid out like the paper's Table II (k known) and Table III (masks only)."""

from __future__ import annotations

LABELS = {"raw_ks": "raw k_s", "bsup_ks": "BSupK_s", "bsup_soft_ks": "BSupSoftK_s", "ours": "ours"}
COLUMNS = (("t_mae_mm", "t [mm]", 2), ("r_mae_deg", "r [deg]", 2), ("b_mae_mm", "b [mm]", 2), ("iou", "IoU", 3))


def md_row(cells) -> str:
    """One Markdown table row."""
    return "| " + " | ".join(str(c) for c in cells) + " |"


def md_head(head) -> list[str]:
    """A Markdown table's header row and its separator."""
    return [md_row(head), md_row("---" for _ in head)]


def _cell(entry: dict, key: str, digits: int) -> str:
    v = entry.get(key)
    return "" if v is None else f"{v:.{digits}f}"


def results_table(results: dict) -> list[str]:
    """The Markdown rows of the table: one row per method; per instrument the columns present."""
    methods = results["methods"]
    instruments = list(next(iter(methods.values())).keys())
    present = [c for c in COLUMNS if any(c[0] in methods[m][i] for m in methods for i in instruments)]
    head = ["method"] + [f"{inst} {label}" for inst in instruments for _, label, _ in present]
    lines = md_head(head)
    for m, per_inst in methods.items():
        cells = [_cell(per_inst[i], key, d) for i in instruments for key, _, d in present]
        lines.append(md_row([LABELS.get(m, m)] + cells))
    return lines


def results_markdown(results: dict, title: str | None = None) -> str:
    """A titled Markdown page: what was evaluated, then :func:`results_table`."""
    methods = results["methods"]
    has_k = any(k != "iou" for per in methods.values() for entry in per.values() for k in entry)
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
    return "\n".join(lines) + "\n"
