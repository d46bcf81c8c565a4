"""The semi-synthetic accuracy benchmark (`strasnet bench accuracy`, `make bench-accuracy`): Table II
on a fixed-seed dataset.

:func:`bench` runs the protocol of :mod:`strasnet.pipeline.protocol` with ``experiment=bench_cpu``
(or an ablation, ``ablation/<name>``) once per training seed (the initialisations, the batch
order, the physical module's pairs), each seed in ``WORK/seed<n>/``, all on one dataset generated
once with the experiment's fixed ``protocol.data_seed`` in ``WORK/data``; then writes
``<name>.json`` and ``.md`` (:func:`strasnet.bench.accuracy_results.report_name`) from every seed
folder there:

- ``results``: the mean over seeds, in the layout of ``results.json``;
- ``per_seed``: each seed's ``results.json`` (also its epochs, label-free best epochs, wall times);
- ``physical_iou``: the learned rho's IoU on its test pairs (mean, and per seed);
- ``wall_s``: seconds per stage and ``total`` for one seed (the slowest seed's figures);
- ``bar``: the targets of the benchmark and whether each was reached (the paper's Table II and
  the bar are in ``conf/paper_table_ii.yaml``).

Seeds run one after the other with torch's default threads (``threads`` to set them);
``parallel`` runs them side by side instead, one process and ``cpu_count // seeds`` threads each
(on a 2-core machine that saves nothing: the bottleneck's step is memory-bound).
``report_only`` rewrites the report from the seed folders. ``carry``: a written report whose
seeds that ``work`` lacks join this one, with where, when and beside what they ran (seeds of one
experiment run in different sessions make one report). ``rerun``: fit only those stages again
in finished seed folders and reuse the rest (:func:`strasnet.pipeline.protocol.run_protocol`);
the report says which, and when.

Nothing here looks at test labels before the final evaluation of each seed: checkpoints are
chosen by each stage's label-free validation monitor, epochs and t are fixed by the experiment
config.

Here: running the seeds; the numbers are :mod:`strasnet.bench.accuracy_results`, the Markdown
:mod:`strasnet.bench.accuracy_report`.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from strasnet.bench.accuracy_report import write_report
from strasnet.bench.accuracy_results import EXPERIMENT, build_report, carried_seeds, collect, report_name
from strasnet.errors import UsageError, UserError
from strasnet.pipeline.protocol import protocol_settings, run_protocol


def run_seed(work: Path, seed: int, experiment: str = EXPERIMENT, rerun: Sequence[str] | None = None) -> dict:
    """One seed of the protocol in ``work/seed<n>`` (only the ``rerun`` stages, if given); returns its results."""
    # A fixed data seed: one dataset in WORK/data for every seed; else each seed's own.
    shared = protocol_settings(experiment).get("data_seed") is not None
    return run_protocol(work / f"seed{seed}", experiment, seed=seed, data_dir=work if shared else None, rerun=rerun)


def run_parallel(work: Path, seeds: Sequence[int], experiment: str, threads: int, rerun: Sequence[str] | None = None) -> None:
    """One child process per seed, ``threads`` torch threads each; waits for all, fails if any did."""
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    procs = {}
    for seed in seeds:
        (work / f"seed{seed}").mkdir(parents=True, exist_ok=True)
        log = open(work / f"seed{seed}" / "bench.log", "w")
        cmd = [sys.executable, "-m", "strasnet.cli", "bench", "accuracy", "--seeds", str(seed), "--work", str(work),
               "--experiment", experiment, "--threads", str(threads), "--no-report",
               *(a for stage in rerun or () for a in ("--rerun", stage))]
        procs[seed] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env), log)
        print(f"seed {seed}: pid {procs[seed][0].pid}, log {log.name}", flush=True)
    failed = []
    for seed, (proc, log) in procs.items():
        if proc.wait() != 0:
            failed.append(seed)
        log.close()
    if failed:
        raise UserError(f"bench accuracy: seed(s) {failed} failed; see {work}/seed<n>/bench.log")


def bench(seeds: Sequence[int] = (0, 1), experiment: str = EXPERIMENT, work: Path | None = None,
        out: Path = Path("reports"), name: str | None = None, parallel: bool = False, threads: int | None = None,
        report: bool = True, alongside: str | None = None, report_only: bool = False, carry: Path | None = None,
        rerun: Sequence[str] | None = None) -> tuple[Path, Path] | None:
    """Run the seeds (unless ``report_only``) in ``work`` (default ``outputs/<name>``) and write the
    report ``out/<name>.{json,md}`` (unless not ``report``); returns its two paths."""
    name = name or report_name(experiment)
    work = Path(work or Path("outputs") / name).resolve()
    if report and not protocol_settings(experiment).get("description"):
        raise UsageError(f"experiment={experiment} has no protocol.description (the report's words for its protocol)")
    seeds = list(seeds)
    if not report_only:
        t0 = time.perf_counter()
        if parallel and len(seeds) > 1:
            threads = threads or max(1, (os.cpu_count() or 1) // len(seeds))
            run_parallel(work, seeds, experiment, threads, rerun)
        else:
            if threads:
                torch.set_num_threads(threads)
            for seed in seeds:
                run_seed(work, seed, experiment, rerun)
        print(f"bench accuracy: seeds {seeds} in {time.perf_counter() - t0:.0f} s", flush=True)
    if not report:
        return None
    per_seed, carried = collect(work, experiment), {}
    if carry:
        extra, carried = carried_seeds(carry, experiment, per_seed)
        per_seed = dict(sorted({**per_seed, **extra}.items()))
    if not per_seed:
        raise UserError(f"bench accuracy: no finished seed of experiment={experiment} under {work}")
    rep = build_report(per_seed, experiment, work, name, carried)
    if alongside:
        rep["alongside"] = alongside
    json_path, md_path = write_report(rep, Path(out), work)
    print(md_path.read_text())
    print(f"wrote {json_path} and {md_path}")
    return json_path, md_path
