"""What every figure shares: fixed sizes (``FIGSIZE`` x ``DPI``, so that reports line up), the
colour and label of each method, and saving a matplotlib ``Figure`` (no pyplot state is used)."""

from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure

from strasnet.evaluation.tables import LABELS

DPI = 100
FIGSIZE = {"errors": (12.0, 7.0), "iou": (10.0, 4.5), "cv": (12.0, 4.5), "sweep": (9.0, 4.5)}
COLORS = {"raw_ks": "#8c8c8c", "bsup_ks": "#e08a2c", "bsup_soft_ks": "#c9b12b", "ours": "#2f6fb5",
          "oracle_k": "#3a9a4a"}


def figure_px(kind: str) -> tuple[int, int]:
    """(width, height) in pixels of the figures of fixed size."""
    w, h = FIGSIZE[kind]
    return round(w * DPI), round(h * DPI)


def color(method: str, i: int) -> str:
    """The colour of ``method`` (the ``i``-th drawn): its own, else matplotlib's cycle."""
    return COLORS.get(method, f"C{i % 10}")


def label(method: str) -> str:
    """The name of ``method`` in figures and tables (``bsup_ks`` -> ``BSupK_s``)."""
    return LABELS.get(method, method)


def save(fig: Figure, out: str | Path) -> Path:
    """Write ``fig`` to ``out`` at ``DPI`` (its folder created if needed); returns the path."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI)
    return out
