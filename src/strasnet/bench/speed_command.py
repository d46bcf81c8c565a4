"""`strasnet bench speed` (``make bench-speed``): the options as the command takes them, what the
run needs before it (the trained models, the predict loops' model), the run
(:func:`strasnet.bench.speed.run_benchmark`) and the report.

With no options: the trained models of the two psi goals are made (or reused) under ``--work``
(:mod:`strasnet.bench.speed_trained`; ``--trained NAME=PATH`` gives one instead, ``--no-train``
times random weights alone, when only float32 counts), their backends checked for accuracy, every
regressor, size and backend timed, the predict loops timed on the CPU benchmark's model at
128 x 160 with its decoder (``strasnet.bench.speed_model``; ``--predict-model`` gives another),
then both renderers. ``--quick``: the goals' rows alone (570 x 760, batch 1, 1 s each, and the
loops).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import torch

from strasnet.bench.speed import PARTS, PSI_BACKENDS, REGRESSORS, SIZES, WORK, run_benchmark
from strasnet.bench.speed_goals import GOALS, OVERLAY_MODEL
from strasnet.bench.speed_parts import BATCH
from strasnet.bench.speed_model import bench_model_file
from strasnet.bench.speed_predict import predict_loops
from strasnet.bench.speed_gemm import GEMM_N
from strasnet.bench.speed_report import to_markdown, write_reports
from strasnet.bench.speed_trained import EPOCHS, FRAMES, SIZE, parse_trained, trained_models
from strasnet.errors import UsageError

# --quick: the rows of the goals alone, at batch 1
QUICK = {"sizes": [SIZE], "parts": ["regressors", "loops"],
         "backends": ["float32", "float32-cl", "bf16-cl", "onnx", "onnx-int8"], "budget_s": 1.0, "latency_only": True}
GOAL_REGRESSORS = tuple(dict.fromkeys(g["name"] for g in GOALS if g["part"] == "psi"))


def parse_size(text: str) -> tuple[int, int]:
    """``'570x760'`` (height x width) -> (570, 760)."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise UsageError(f"--sizes: '{text}' is not HEIGHTxWIDTH (e.g. 570x760)") from None
    if h < 4 or w < 4:
        raise UsageError(f"--sizes: '{text}' is smaller than 4 x 4")
    return h, w


def csv_list(text: str | None) -> list[str] | None:
    """``'a, b,c'`` -> ``['a', 'b', 'c']``; None stays None."""
    return None if text is None else [v.strip() for v in text.split(",") if v.strip()]


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def to_train(regressors: list[str], sizes: list[tuple[int, int]], given: dict[str, Path]) -> list[str]:
    """The regressors that get a trained model: those given one, and the psi goals' regressors when
    the goals' size is timed."""
    return [r for r in regressors if r in given or (r in GOAL_REGRESSORS and SIZE in [tuple(s) for s in sizes])]


def loop_model(predict_model: str | Path | None, work: Path) -> tuple[Path | None, str]:
    """The predict loops' model file and where it comes from (None, with why, when there is none)."""
    if predict_model is not None:
        if not Path(predict_model).is_file():
            raise UsageError(f"--predict-model {predict_model}: no such model file")
        return Path(predict_model), "--predict-model"
    h, w = OVERLAY_MODEL
    return bench_model_file(work / f"bench_model_{h}x{w}.pt", size=OVERLAY_MODEL), \
        f"the CPU benchmark's model at {h} x {w} (strasnet.bench.speed_model)"


def bench(sizes: str | None = None, regressors: str = ",".join(REGRESSORS), backends: str | None = None,
          models: str | None = None, predict_model: str | None = None, trained: str | None = None,
          check_data: str | None = None, no_train: bool = False, train_frames: int = FRAMES,
          train_epochs: int = EPOCHS, check_frames: int | None = None, work: str | Path = WORK,
          devices: str | None = None, parts: str | None = None, batch: int = BATCH, latency_only: bool = False,
          max_call_s: float = 10.0, quick: bool = False, runs: int = 20, budget_s: float | None = None,
          warmup_s: float = 0.5, gemm_n: int = GEMM_N, threads: int | None = None, out: str | Path = "reports",
          command: str | None = None) -> tuple[Path, Path]:
    """`strasnet bench speed`: the options as the command takes them (comma-separated lists,
    None for the default or ``--quick``'s), the run, the report in ``out``; returns its paths."""
    started = time.perf_counter()
    preset = QUICK if quick else {}
    given_opts = {"sizes": None if sizes is None else [parse_size(v) for v in csv_list(sizes)],
                  "parts": csv_list(parts), "budget_s": budget_s, "backends": csv_list(backends)}
    pick = lambda key, default: given_opts[key] if given_opts[key] is not None else preset.get(key, default)  # noqa: E731
    if threads is not None:
        torch.set_num_threads(threads)
    work = Path(work)
    names = csv_list(regressors) or []
    chosen_sizes, chosen_parts = pick("sizes", list(SIZES)), pick("parts", list(PARTS))
    given = parse_trained(trained, names)
    if no_train and given:
        raise UsageError("--no-train and --trained: choose one")
    made: dict[str, Any] = {"models": {}, "dataset": None, "seconds": None}
    if "regressors" in chosen_parts and not no_train:
        t0 = time.perf_counter()
        want = to_train(names, chosen_sizes, given)
        made["models"], made["dataset"] = trained_models(want, given, work / "trained", check_data, SIZE, train_frames,
                                                         train_epochs, log=_log)
        made["seconds"] = round(time.perf_counter() - t0, 1)
    loops, loop_source = [], None
    if "loops" in chosen_parts:
        model, loop_source = loop_model(predict_model, work)
        _log(f"predict loops: {loop_source}" + (f": {model}" if model else ""))
        loops = predict_loops(model, log=_log) if model else []
    cudnn_was = torch.backends.cudnn.benchmark
    torch.backends.cudnn.benchmark = True  # fixed sizes: let cuDNN pick its fastest algorithms
    try:
        result = run_benchmark(
            sizes=chosen_sizes, regressors=names, devices=csv_list(devices), parts=chosen_parts, batch=batch,
            runs=runs, budget_s=pick("budget_s", 2.0), warmup_s=warmup_s, backends=pick("backends", list(PSI_BACKENDS)),
            models=csv_list(models) or [], loops=loops, gemm_n=gemm_n,
            trained={n: m["model"] for n, m in made["models"].items()},
            check_data=(made["dataset"] or {}).get("data"), check_frames=check_frames, work=work / "int8",
            max_call_s=0.0 if (latency_only or preset.get("latency_only")) else max_call_s, log=_log, command=command)
    finally:
        torch.backends.cudnn.benchmark = cudnn_was
    result["trained"] = made
    result["loop_model"] = loop_source
    result["total_s"] = time.perf_counter() - started
    json_path, md_path = write_reports(result, out)
    print(to_markdown(result))
    print(f"wrote {json_path} and {md_path}")
    return json_path, md_path
