"""`strasnet bench ...`: the benchmarks of :mod:`strasnet.bench` as subcommands (``make bench-*``
calls them). Each is a thin wrapper; the benchmark modules are imported when a command runs, so
that `strasnet --help` stays fast. A list option is given once per value (`--seeds 0 --seeds 1`).
"""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional, Tuple

import typer

from strasnet.cli.app import app

bench_app = typer.Typer(
    name="bench",
    help="Benchmarks: accuracy (Table II), its ceiling, speed, the training step, uncertainty scores, "
    "checkpoint criteria, beta's mask leak. Each writes <name>.json and <name>.md.",
    no_args_is_help=True,
)
app.add_typer(bench_app, name="bench")

STAGES = ("physical", "inpaint", "bsup_ks", "bsup_soft_ks", "ours_warm", "ours", "oracle_k")  # the protocol's fits
ALONGSIDE = typer.Option(None, "--alongside", help="What else ran on the machine meanwhile (said in the report).")


def said(ctx: typer.Context, leave_out: tuple[str, ...] = ("alongside",)) -> str:
    """The command as run, for the report: `strasnet bench <name>` and every option given a value
    other than its default (``leave_out`` apart)."""
    def plain(value):
        return tuple(value) if isinstance(value, (list, tuple)) else value

    words = ["strasnet", "bench", ctx.info_name or ""]
    for param in ctx.command.params:
        value = ctx.params.get(param.name)
        if param.name in leave_out or plain(value) in (None, ()) or plain(value) == plain(param.default):
            continue
        if getattr(param, "is_flag", False):
            words.append(param.opts[0] if value else (param.secondary_opts or param.opts)[0])
        elif getattr(param, "multiple", False):
            words += [w for v in value for w in (param.opts[0], str(v))]
        elif isinstance(value, (tuple, list)):
            words += [param.opts[0], *map(str, value)]
        else:
            words += [param.opts[0], str(value)]
    return " ".join(words)


@bench_app.command()
def accuracy(
    seeds: List[int] = typer.Option([0, 1], "--seeds", help="Training seeds, one after the other (default 0 and 1)."),
    experiment: str = typer.Option("bench_cpu", "--experiment", help="bench_cpu, or an ablation: ablation/<name>."),
    work: Optional[Path] = typer.Option(None, "--work", help="Seed folders (default outputs/<name>)."),
    out: Path = typer.Option(Path("reports"), "--out", help="Where the report goes."),
    name: Optional[str] = typer.Option(None, "--name", help="The report's file stem (default bench-accuracy for "
                                       "bench_cpu, else bench-accuracy-<experiment, / as ->)."),
    parallel: bool = typer.Option(False, "--parallel", help="Run the seeds side by side."),
    threads: Optional[int] = typer.Option(None, "--threads", min=1, help="Torch threads per seed."),
    no_report: bool = typer.Option(False, "--no-report", help="Run, write no report."),
    alongside: Optional[str] = ALONGSIDE,
    report_only: bool = typer.Option(False, "--report-only", help="Rewrite the report from the seed folders."),
    carry: Optional[Path] = typer.Option(None, "--carry", metavar="REPORT_JSON", help="A written report of the same "
                                         "experiment: its seeds missing under --work join this report."),
    rerun: List[str] = typer.Option([], "--rerun", metavar="STAGE", help="Fit only this stage again in finished seed "
                                    f"folders (repeat for several: {', '.join(STAGES)})."),
) -> None:
    """Table II on a fixed semi-synthetic dataset: every stage per seed, then the mean, the bar, the curves."""
    bad = [s for s in rerun if s not in STAGES]
    if bad:
        raise typer.BadParameter(f"{', '.join(bad)}: expected stages among {', '.join(STAGES)}", param_hint="--rerun")
    from strasnet.bench.accuracy import bench

    bench(seeds, experiment, work, out, name, parallel, threads, not no_report, alongside, report_only, carry,
          rerun or None)


@bench_app.command()
def ceiling(
    ctx: typer.Context,
    report: Path = typer.Option(Path("reports/bench-accuracy.json"), "--report", help="The accuracy report."),
    epochs: int = typer.Option(66, "--epochs", min=1, help="Epochs of the longer oracle."),
    seeds: List[int] = typer.Option([], "--seeds", help="Seeds to run (default: the report's)."),
    work: Path = typer.Option(Path("outputs/bench-ceiling"), "--work", help="Dataset and seed folders."),
    out: Path = typer.Option(Path("reports"), "--out", help="Where the report goes."),
    name: str = typer.Option("bench-ceiling", "--name", help="The report's file stem."),
    alongside: Optional[str] = ALONGSIDE,
) -> None:
    """The ceiling trained longer: the accuracy report's oracle_k fitted more epochs, every method against it."""
    from strasnet.bench.ceiling import bench

    bench(report, epochs, seeds or None, work, out, name, alongside, command=said(ctx))


@bench_app.command()
def speed(
    ctx: typer.Context,
    sizes: Optional[str] = typer.Option(None, "--sizes", help="HxW,HxW,... (default 570x760,128x160,64x80)."),
    regressors: str = typer.Option("resnet50,efficientnet_lite0", "--regressors",
                                   help="Names of conf/regressor/*.yaml, comma-separated (resnet18 too)."),
    backends: Optional[str] = typer.Option(None, "--backends", help="psi's backends, comma-separated (default "
                                           "float32,float32-cl,bf16,bf16-cl,onnx,onnx-int8; bf16-model-cl too)."),
    trained: Optional[str] = typer.Option(None, "--trained", metavar="NAME=MODEL,...", help="Trained model files "
                                          "(strasnet export) of regressors, e.g. resnet50=a.pt,efficientnet_lite0=b.pt: "
                                          "timed at their size and checked for accuracy instead of the ones the "
                                          "benchmark fits (oracle_k at 570x760, cached under --work)."),
    check_data: Optional[Path] = typer.Option(None, "--check-data", help="A dataset with true joints and masks at "
                                              "the trained models' size whose test split the accuracy check reads "
                                              "(default: the benchmark's generated one)."),
    no_train: bool = typer.Option(False, "--no-train", help="No trained models, no accuracy check: random weights "
                                  "everywhere, only float32 counts for a psi goal."),
    train_frames: int = typer.Option(300, "--train-frames", min=20, help="Frames of the generated dataset."),
    train_epochs: int = typer.Option(2, "--train-epochs", min=1, help="Epochs of each trained model's fit."),
    check_frames: Optional[int] = typer.Option(None, "--check-frames", min=1, help="Test frames the check reads "
                                               "(default: the whole test split)."),
    work: Path = typer.Option(Path("outputs/bench-speed"), "--work", help="Trained models, their dataset, int8 "
                              "files and the loops' model."),
    models: Optional[str] = typer.Option(None, "--models", help="More model files (strasnet export), comma-separated, "
                                         "timed at their own size (not checked)."),
    predict_model: Optional[str] = typer.Option(None, "--predict-model", help="The model file whose whole "
                                                "`strasnet predict` loop is timed on generated clips (default: the "
                                                "CPU benchmark's model at 128x160 with its decoder)."),
    devices: Optional[str] = typer.Option(None, "--devices", help="cpu,cuda (default: cpu, and cuda when available)."),
    parts: Optional[str] = typer.Option(None, "--parts", help="regressors,loops,soft,reference (default all)."),
    batch: int = typer.Option(16, "--batch", min=1, help="Throughput and soft-renderer batch."),
    latency_only: bool = typer.Option(False, "--latency-only", help="psi at batch 1 only (no throughput calls)."),
    max_call_s: float = typer.Option(10.0, "--max-call-s", help="Leave out a throughput call expected to take longer."),
    quick: bool = typer.Option(False, "--quick", help="The goals' rows only: 570x760, float32 / float32-cl / bf16-cl / "
                               "onnx / onnx-int8, batch 1, 1 s each, and the predict loops."),
    runs: int = typer.Option(20, "--runs", min=1, help="Most timed calls per measurement."),
    budget_s: Optional[float] = typer.Option(None, "--budget-s", min=0, help="Seconds of timed calls per measurement "
                                             "(default 2)."),
    warmup_s: float = typer.Option(0.5, "--warmup-s", min=0, help="Seconds of warm-up calls, at least one."),
    gemm_n: int = typer.Option(2048, "--gemm-n", min=1, help="Size of the GEMM whose float32 / bf16 / int8 rates are "
                               "reported."),
    threads: Optional[int] = typer.Option(None, "--threads", min=1, help="Torch CPU threads (default: torch's)."),
    out: Path = typer.Option(Path("reports"), "--out", help="Folder of bench-speed.json / .md."),
) -> None:
    """Inference speed of psi (per backend, each checked for accuracy on a trained model), of predict and of the
    two renderers, on the CPU and CUDA when present, against the speed goals."""
    from strasnet.bench.speed_command import bench

    bench(sizes, regressors, backends, models, predict_model, trained, check_data, no_train, train_frames, train_epochs,
          check_frames, work, devices, parts, batch, latency_only, max_call_s, quick, runs, budget_s, warmup_s, gemm_n,
          threads, out, command=said(ctx))


@bench_app.command("train-step")
def train_step(
    ctx: typer.Context,
    sizes: List[str] = typer.Option(["64x80", "128x160"], "--sizes", help="HxW, once per size (default 64x80 and 128x160)."),
    rounds: int = typer.Option(5, "--rounds", min=1, help="Interleaved timing rounds."),
    budget_s: float = typer.Option(300.0, "--budget-s", help="Per size: no new round after this many seconds."),
    threads: int = typer.Option(2, "--threads", min=1, help="Torch CPU threads."),
    no_parts: bool = typer.Option(False, "--no-parts", help="The whole steps only."),
    gemm_n: int = typer.Option(2048, "--gemm-n", min=1, help="Size of the GEMM whose float32 / bf16 rates are reported."),
    out: Path = typer.Option(Path("reports"), "--out", help="Folder of bench-train-step.{json,md}."),
) -> None:
    """The bottleneck's training step on the CPU: float32 / bf16, channels_last, the x_b cache, per network."""
    from strasnet.bench.speed_train import bench

    bench(sizes, rounds, budget_s, threads, not no_parts, gemm_n, out, command=said(ctx))


@bench_app.command()
def uncertainty(
    models: List[Path] = typer.Option(..., "--models", help="A model file (strasnet export); once per file."),
    data: Path = typer.Option(..., "--data", help="A dataset with ground-truth joints k."),
    split: str = typer.Option("test", "--split"),
    no_tta: bool = typer.Option(False, "--no-tta", help="Skip the test-time augmentation score."),
    batch_size: int = typer.Option(16, "--batch-size", min=1),
    device: str = typer.Option("cpu", "--device"),
    max_frames: Optional[int] = typer.Option(None, "--max-frames", min=1),
    out: Path = typer.Option(Path("reports"), "--out", help="Where the report goes."),
) -> None:
    """How well each uncertainty score (ensemble std, TTA std, fit score) ranks frames by their true error."""
    from strasnet.bench.uncertainty import bench

    bench(models, data, split, not no_tta, batch_size, device, max_frames, out)


@bench_app.command()
def criteria(
    runs: List[Path] = typer.Option(..., "--runs", help="A run folder (csv/metrics.csv) or a folder of them; once per path."),
    out: Path = typer.Option(Path("reports"), "--out", help="Where <name>.{json,md} go."),
    name: str = typer.Option("criteria-study", "--name", help="The report's file name (without suffix)."),
) -> None:
    """How well each label-free checkpoint criterion ranks a fit's epochs by the validation ground truth."""
    if not name or Path(name).name != name:
        raise typer.BadParameter(f"{name!r}: a file name without folders (it is written under --out)", param_hint="--name")
    from strasnet.bench.criteria import bench

    bench(runs, out, name)


@bench_app.command("mask-leak")
def mask_leak(
    data: Path = typer.Option(..., "--data", help="A dataset with true masks or true joints k."),
    split: str = typer.Option("test", "--split"),
    expansions: List[str] = typer.Option(["none", "grid", "sampled", "both", "box", "box+grid"], "--expansions",
                                         help="An expansion, optionally with options (sampled:n=64, "
                                         "box:t=2sigma:levels=3); once per expansion."),
    size: Optional[Tuple[int, int]] = typer.Option(None, "--size", metavar="H W", help="beta's image size (default: "
                                                   "the dataset's)."),
    seed: int = typer.Option(0, "--seed", help="Of the sampled expansions' draws."),
    batch_size: int = typer.Option(32, "--batch-size", min=1),
    max_frames: Optional[int] = typer.Option(None, "--max-frames", min=1),
    out: Path = typer.Option(Path("reports"), "--out", help="Where <name>.{json,md} go."),
    name: str = typer.Option("mask-leak", "--name", help="The report's file name (a second dataset's beside the first)."),
) -> None:
    """How much of the true instruments each of beta's hole-mask expansions leaves outside the hole."""
    from strasnet.bench.mask_leak import bench

    bench(data, split, expansions, size, seed, batch_size, max_frames, out, name)
