"""The semi-synthetic accuracy benchmark (`make bench-accuracy`): Table II on a fixed-seed dataset.

``python -m strasnet.bench.accuracy --seeds 0 1`` runs the protocol of
:mod:`strasnet.pipeline.protocol` with ``experiment=bench_cpu`` once per training seed (the
initialisations, the batch order, the physical module's pairs), each seed in ``WORK/seed<n>/``, all
on one dataset generated once with the experiment's fixed ``protocol.data_seed`` in ``WORK/data``;
then writes ``reports/bench-accuracy.json`` and ``.md`` (``--name`` sets the stem) from every seed folder there:

- ``results``: the mean over seeds, in the layout of ``results.json``;
- ``per_seed``: each seed's ``results.json`` (also its epochs, label-free best epochs, wall times);
- ``physical_iou``: the learned rho's IoU on its test pairs (mean, and per seed);
- ``wall_s``: seconds per stage and ``total`` for one seed (the slowest seed's figures);
- ``bar``: the targets of the benchmark and whether each was reached (the paper's Table II and
  the bar are in ``conf/paper_table_ii.yaml``).

Seeds run one after the other with torch's default threads (``--threads`` to set them).
``--parallel`` runs them side by side instead, one process and ``cpu_count // seeds`` threads each;
on a 2-core machine that saves nothing (the bottleneck's step is memory-bound and took twice as
long with two seeds side by side). ``--report-only`` rewrites the report from the seed folders.
``--carry REPORT.json`` adds the seeds of a report written before (its ``per_seed``) that
``--work`` lacks, with where, when and beside what they ran: seeds of one experiment run in
different sessions (outputs/ does not outlive one) make one report.
``--rerun STAGE ...`` fits only those stages again in finished seed folders and reuses the rest
(:func:`strasnet.pipeline.protocol.run_protocol`); the report says which, and when.

Nothing here looks at test labels before the final evaluation of each seed: checkpoints are
chosen by each stage's label-free validation monitor, epochs and t are fixed by the experiment
config.

Here: running the seeds and the command line; the numbers are :mod:`strasnet.bench.accuracy_results`,
the Markdown :mod:`strasnet.bench.accuracy_report`.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from strasnet.bench.accuracy_report import write_report
from strasnet.bench.accuracy_results import EXPERIMENT, NAME, build_report, carried_seeds, collect
from strasnet.errors import InputError
from strasnet.pipeline.protocol import FITS, protocol_settings, run_protocol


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
        cmd = [sys.executable, "-m", "strasnet.bench.accuracy", "--seeds", str(seed), "--work", str(work),
               "--experiment", experiment, "--threads", str(threads), "--no-report", *(["--rerun", *rerun] if rerun else [])]
        procs[seed] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env), log)
        print(f"seed {seed}: pid {procs[seed][0].pid}, log {log.name}", flush=True)
    failed = []
    for seed, (proc, log) in procs.items():
        if proc.wait() != 0:
            failed.append(seed)
        log.close()
    if failed:
        raise SystemExit(f"bench-accuracy: seed(s) {failed} failed; see {work}/seed<n>/bench.log")


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m strasnet.bench.accuracy", description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--experiment", default=EXPERIMENT)
    p.add_argument("--work", type=Path, default=Path("outputs/bench-accuracy"), help="seed folders")
    p.add_argument("--out", type=Path, default=Path("reports"), help="where the report goes")
    p.add_argument("--name", default=NAME, help="the report's file stem (its Makefile target)")
    p.add_argument("--parallel", action="store_true", help="run the seeds side by side")
    p.add_argument("--threads", type=int, default=None, help="torch threads per seed")
    p.add_argument("--no-report", action="store_true", help="run, write no report")
    p.add_argument("--alongside", default=None, help="what else ran on the machine meanwhile (said in the report)")
    p.add_argument("--report-only", action="store_true", help="rewrite the report from the seed folders")
    p.add_argument("--carry", type=Path, default=None, metavar="REPORT_JSON",
                   help="a written report of the same experiment: its seeds missing under --work join this report")
    p.add_argument("--rerun", nargs="+", choices=FITS, default=None, metavar="STAGE",
                   help=f"fit only these stages again in finished seed folders ({', '.join(FITS)})")
    args = p.parse_args(argv)
    work = args.work.resolve()
    threads = args.threads
    if not args.report_only:
        t0 = time.perf_counter()
        if args.parallel and len(args.seeds) > 1:
            threads = threads or max(1, (os.cpu_count() or 1) // len(args.seeds))
            run_parallel(work, args.seeds, args.experiment, threads, args.rerun)
        else:
            if threads:
                torch.set_num_threads(threads)
            for seed in args.seeds:
                run_seed(work, seed, args.experiment, args.rerun)
        print(f"bench-accuracy: seeds {args.seeds} in {time.perf_counter() - t0:.0f} s", flush=True)
    if args.no_report:
        return 0
    per_seed, carried = collect(work, args.experiment), {}
    if args.carry:
        try:
            extra, carried = carried_seeds(args.carry, args.experiment, per_seed)
        except InputError as e:
            raise SystemExit(f"bench-accuracy: {e}") from None
        per_seed = dict(sorted({**per_seed, **extra}.items()))
    if not per_seed:
        raise SystemExit(f"bench-accuracy: no finished seed of experiment={args.experiment} under {work}")
    report = build_report(per_seed, args.experiment, work, args.name, carried)
    if args.alongside:
        report["alongside"] = args.alongside
    json_path, md_path = write_report(report, args.out, work)
    print(md_path.read_text())
    print(f"wrote {json_path} and {md_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
