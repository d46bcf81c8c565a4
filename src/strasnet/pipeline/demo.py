"""The main job on the embedded default (`make demo`): the protocol of
:mod:`strasnet.pipeline.protocol` with ``experiment=demo`` (a small semi-synthetic dataset, both
frozen stages, both baselines and the bottleneck), then the Table II-style result of all of them."""

from __future__ import annotations

from pathlib import Path

from rich.table import Table

from strasnet.evaluation.tables import LABELS, metric_columns
from strasnet.pipeline.protocol import console, run_protocol


def print_table(results: dict, title: str) -> None:
    methods = results["methods"]
    instruments = list(next(iter(methods.values())))
    table = Table(title=title)
    columns = metric_columns(methods)
    table.add_column("method")
    for inst in instruments:
        for key, label, _ in columns:
            table.add_column(f"{inst} {label}", justify="right")
    for m, per in methods.items():
        cells = [f"{per[i][k]:.{d}f}" if k in per[i] else "-" for i in instruments for k, _, d in columns]
        table.add_row(LABELS.get(m, m), *cells)
    console.print(table)


def run_demo(out: Path, frames: int | None = None, size: tuple[int, int] | None = None, seed: int = 0) -> dict:
    out = Path(out).resolve()
    results = run_protocol(out, "demo", seed=seed, frames=frames, size=size)
    h, w = results["image_size"]
    print_table(results, f"strasnet demo: {results['dataset']} test split, {h} x {w}")
    console.print(f"results: {out / 'results.json'} and {out / 'results.md'}")
    return results
