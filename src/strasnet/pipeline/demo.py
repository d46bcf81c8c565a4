"""The main job on the embedded default (`make demo`): a small semi-synthetic dataset, both frozen
stages, both baselines and the bottleneck, then the Table II-style result of all of them.

Every stage runs through the same entry points as `strasnet fit` / `strasnet test`, with
``experiment=demo``; their run folders sit under ``OUT/runs``. Model selection is label-free
(see the tasks); the test split is read once, by the final evaluation.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from strasnet.pipeline.runner import run_stage

console = Console(width=150)  # the results table is wide; never fold it


def _dataset(out: Path, frames: int, size: tuple[int, int], seed: int) -> Path:
    from strasnet.data.generate import generate_dataset
    from strasnet.data.preview import write_preview
    from strasnet.data.validate import check_data_report

    root = out / "data"
    from strasnet.data.validate import validate_dataset

    if root.exists() and not validate_dataset(root):
        console.print(f"[green]reusing the valid dataset in {root}")
    else:
        generate_dataset(root, frames=frames, seed=seed, size=size, days=1, overwrite=True)
    if check_data_report(root, kind="semisynthetic")[0]:
        raise SystemExit(f"the generated dataset {root} does not validate")
    write_preview(root, root / "preview.png")
    return root


def print_table(results: dict, title: str) -> None:
    from strasnet.evaluation.tables import COLUMNS, LABELS

    methods = results["methods"]
    instruments = list(next(iter(methods.values())))
    table = Table(title=title)
    table.add_column("method")
    for inst in instruments:
        for key, label, _ in COLUMNS:
            table.add_column(f"{inst} {label}", justify="right")
    for m, per in methods.items():
        cells = [f"{per[i][k]:.{d}f}" if k in per[i] else "-" for i in instruments for k, _, d in COLUMNS]
        table.add_row(LABELS.get(m, m), *cells)
    console.print(table)


def run_demo(out: Path, frames: int = 600, size: tuple[int, int] = (64, 80), seed: int = 0) -> dict:
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    runs = out / "runs"
    shutil.rmtree(runs, ignore_errors=True)  # every stage is trained afresh; no stale checkpoints
    wall: dict[str, float] = {}
    t0 = time.perf_counter()
    root = _dataset(out, frames, size, seed)
    wall["dataset"] = time.perf_counter() - t0

    common = ["experiment=demo", f"data.image_size=[{size[0]},{size[1]}]", f"seed={seed}"]

    def fit(name: str, overrides: list[str]) -> dict:
        t = time.perf_counter()
        console.rule(f"[bold]fit {name}")
        summary = run_stage("fit", [*common, *overrides], runs / name)
        wall[name] = time.perf_counter() - t
        return summary

    # The learned rho is reported, not used: the bottleneck runs with the exact analytic renderer
    # (physical=analytic), so the demo gives it a short schedule of its own.
    physical = fit("physical", ["stage=physical", "data.train_size=4096", "trainer.max_epochs=6"])
    phys_test = run_stage("test", [*common, "stage=physical", f"ckpt={physical['best_ckpt']}"], runs / "physical_test")
    inpaint = fit("inpaint", ["stage=inpaint", f"data.root={root}"])
    data = ["data=semisynthetic", f"data.root={root}"]
    bsup = fit("bsup_ks", ["stage=baseline", *data, "tolerance=0"])
    bsup_soft = fit("bsup_soft_ks", ["stage=baseline", *data])
    ours = fit("ours", ["stage=bottleneck", *data, f"stage.task.inpaint_ckpt={inpaint['best_ckpt']}"])

    t = time.perf_counter()
    methods = {"bsup_ks": bsup, "bsup_soft_ks": bsup_soft, "ours": ours}
    results = run_stage(
        "test",
        [*common, "stage=evaluate", *data, *(f"stage.task.methods.{m}={s['best_ckpt']}" for m, s in methods.items())],
        runs / "test",
    )
    wall["test"] = time.perf_counter() - t
    wall["total"] = time.perf_counter() - t0
    results["physical_module"] = {"iou": phys_test.get("iou"), "instruments": phys_test.get("instruments")}
    results["wall_s"] = {k: round(v, 1) for k, v in wall.items()}
    (out / "results.json").write_text(json.dumps(results, indent=2))
    md = (runs / "test" / "results.md").read_text()
    md += f"\nPhysical module (learned rho) IoU on its test pairs: {phys_test.get('iou', float('nan')):.3f}\n"
    md += "\nWall time [s]: " + ", ".join(f"{k} {v:.0f}" for k, v in results["wall_s"].items()) + "\n"
    (out / "results.md").write_text(md)
    shutil.copy(runs / "test" / "per_frame.csv", out / "per_frame.csv")
    print_table(results, f"strasnet demo: {root} test split, {size[0]} x {size[1]}")
    console.print(f"results: {out / 'results.json'} and {out / 'results.md'}")
    return results
