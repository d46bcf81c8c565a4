"""The main job on the embedded default (`make demo`): the protocol of
:mod:`strasnet.pipeline.protocol` with ``experiment=demo`` (a small semi-synthetic dataset, both
frozen stages, both baselines, the bottleneck and the oracle_k ceiling), the Table II-style result
of all of them with each method's share of the achievable gain, and
then what a user does with the trained model: a generated clip at the endoscope's 570 x 760
(``strasnet generate --sequence``), ``strasnet predict`` of the bottleneck's model file on it,
``overlay.mp4`` and ``predictions.csv`` in the demo folder."""

from __future__ import annotations

from pathlib import Path

from rich.table import Table

from strasnet.data.sequence import generate_sequence
from strasnet.evaluation.paired import LEVEL, paired_cells, verdict_counts
from strasnet.evaluation.tables import (LABELS, ORACLE, fmt, gain_shares, metric_columns, percent, unreachable,
                                       unreachable_sentence)
from strasnet.inference.predict import run_predict
from strasnet.pipeline.budget import compute_rows
from strasnet.pipeline.protocol import console, run_protocol
from strasnet.hydra_app import compose_config

# The demo's clip: one of 4 s at 25 frames/s at STRAS's own image size, k_s noise correlated over
# 0.2 s (a measurement drifts a little from frame to frame, as a cable-driven robot's does).
CLIP = {"clips": 1, "seconds": 4.0, "fps": 25.0, "noise_tau": 0.2, "size": (570, 760)}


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
        cells = [fmt(per[i].get(k), f".{d}f") for i in instruments for k, _, d in columns]
        table.add_row(LABELS.get(m, m), *cells)
    console.print(table)
    print_shares(results, instruments, columns)
    print_paired(results, instruments, columns)
    print_compute(results)


def print_compute(results: dict) -> None:
    """Each regressor's training of psi as run: the equal budget, and whether the ceiling converged."""
    compute = results.get("compute")
    if not compute:
        return
    table = Table(title="equal compute: each regressor's training of psi")
    for name in ("regressor", "epochs", "psi steps", "wall [s]", ""):
        table.add_column(name, justify="left" if name in ("regressor", "") else "right")
    for row in compute_rows(compute, LABELS):
        table.add_row(*(str(c) for c in row))
    console.print(table)


def print_shares(results: dict, instruments: list[str], columns: list) -> None:
    """Each method's share of the achievable gain raw k_s -> oracle_k (nothing without the oracle)."""
    shares = gain_shares(results)
    if not shares:
        return
    table = Table(title=f"share of the achievable gain raw k_s -> {LABELS[ORACLE]} (100 % = the oracle)")
    table.add_column("method")
    for inst in instruments:
        for key, label, _ in columns:
            table.add_column(f"{inst} {label}", justify="right")
    for m, per in shares.items():
        cells = [percent(per[i].get(k)) for i in instruments for k, _, _ in columns]
        table.add_row(LABELS.get(m, m), *cells)
    console.print(table)
    console.print(unreachable_sentence(unreachable(results)))


RICH_MARK = {"better": "green", "worse": "red", "even": "default"}


def print_paired(results: dict, instruments: list[str], columns: list) -> None:
    """Ours less each baseline frame by frame with its bootstrap interval: which gaps the test
    frames tell apart (green: ours ahead, red: behind, plain: not told apart)."""
    paired = results.get("paired")
    if not paired:
        return
    frames = next(c["frames"] for per in paired.values() for cells in per.values() for c in cells.values())
    table = Table(title="ours less each baseline, frame by frame")
    table.add_column("joint / IoU")
    keys = [k for k, _, _ in columns]
    cells = {}
    for base, per in paired.items():  # one column a baseline, one row an instrument's metric
        table.add_column(f"against {LABELS.get(base, base)}", justify="right")
        cells[base] = paired_cells(per, instruments, keys, lambda text, v: f"[{RICH_MARK[v]}]{text}[/]")
    labels = [f"{inst} {label}" for inst in instruments for _, label, _ in columns]
    for i, label in enumerate(labels):
        table.add_row(label, *(c[i] for c in cells.values()))
    console.print(table)
    n = verdict_counts(paired)
    console.print(f"Each cell: the mean over the {frames} test frames and, in brackets, its "
                  f"{100 * LEVEL:.0f} % bootstrap interval; ours ahead beyond the interval in {n['better']} of "
                  f"{sum(n.values())} comparisons, behind in {n['worse']}, not told apart by these frames in {n['even']}.")


def run_demo(out: Path, frames: int | None = None, size: tuple[int, int] | None = None, seed: int = 0) -> dict:
    out = Path(out).resolve()
    results = run_protocol(out, "demo", seed=seed, frames=frames, size=size)
    h, w = results["image_size"]
    print_table(results, f"strasnet demo: {results['dataset']} test split, {h} x {w}")
    console.print(f"results: {out / 'results.json'} and {out / 'results.md'}")
    results["predict"] = predict_clip(out, results["model_files"]["ours"], seed)
    return results


def predict_clip(out: Path, model: str, seed: int) -> dict:
    """Generate the demo's clip in ``out``/sequence and predict it with ``model``: writes
    ``out``/predictions.csv, predictions.json and overlay.mp4; returns the summary."""
    console.rule("[bold]predict on a generated clip")
    clip = generate_sequence(out / "sequence", seed=seed + 1000, overwrite=True, progress=False, **CLIP)
    summary = run_predict([model], clip, out, compose_config("predict", []), overlay=out / "overlay.mp4")
    speed = summary["speed"]
    console.print(f"predicted {summary['frames']} frames of {clip} at {speed['frames_per_s']} frames/s "
                  f"({summary['backend']}); wrote {out / 'predictions.csv'} and {out / 'overlay.mp4'}")
    for note in summary["notes"]:
        console.print(f"note: {note}")
    metrics = summary.get("filter_metrics")
    if metrics:
        joints = metrics["mean_over_clips"]
        console.print("filter " + summary["filter"]["name"] + ": MAE raw -> filtered against k, lag: " + ", ".join(
            f"{j} {m['mae_raw']:.2f} -> {m['mae_filtered']:.2f} {metrics['units'][j]} ({1e3 * m['lag_s']:.0f} ms)"
            for j, m in joints.items()))
    return summary
