"""Run `strasnet fit` / `strasnet test` in-process with a fixed run folder, and read back what
the run wrote (fit.json, results.json). Each call composes its configuration afresh."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Sequence


def run_stage(entry: str, overrides: Sequence[str], run_dir: str | Path) -> dict:
    """`strasnet <entry> <overrides> hydra.run.dir=<run_dir>`; returns fit.json or results.json."""
    from strasnet.train import invoke

    run_dir = Path(run_dir).resolve()
    argv = sys.argv
    try:
        invoke(entry, [*overrides, f"hydra.run.dir={run_dir}"])
    finally:
        sys.argv = argv
    out = run_dir / ("fit.json" if entry == "fit" else "results.json")
    if not out.exists():
        raise RuntimeError(f"strasnet {entry} {' '.join(overrides)}: no {out.name} in {run_dir}")
    return json.loads(out.read_text())
