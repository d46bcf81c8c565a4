"""The bottleneck's training step on the CPU: `strasnet bench train-step` (``make bench-train-step``,
:func:`bench`) prints the tables and writes ``reports/bench-train-step.{json,md}``.

One step as ``BottleneckTask.training_step`` takes it, without Lightning around it: a batch of 16
through beta (frozen), psi (EfficientNet-Lite0 / block4, as ``conf/regressor/``), rho (the
analytic renderer), phi (UU-net, base 16, depth 3) and the perceptual loss (EfficientNet-Lite0
features), one backward, gradient clipping and both Adam steps; beta is the inpainting stage's
default U-Net (base 32, depth 4). Random weights and images: the arithmetic does not depend on
them. Variants: float32 or bf16 autocast (Lightning's ``bf16-mixed``), contiguous or
channels_last weights (``trainer.channels_last``), beta at every step or x_b from the cache
(``stage.task.xb_cache``). Parts of the step (each network's forward + backward, and the forward
of the target image's features, which a cache could save) are timed for each precision and format.

Timing: every row is called once to warm up (which also fills the x_b cache), then the rows are
timed in rounds, each round timing every row of a size once, so that a burst of other jobs on
shared cores slows all rows alike; the median and the minimum over the rounds are reported. The
load and the busiest other processes are recorded at the start and at the end.
"""

from __future__ import annotations

import statistics
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Sequence

import torch

from strasnet.bench.machine import busy_processes, cpu_model, load_averages, versions
from strasnet.bench.speed_parts import regressor_spec
from strasnet.bench.speed_gemm import GEMM_N, gemm_rates
from strasnet.errors import UsageError
from strasnet.evaluation.tables import fmt, md_table
from strasnet.inference.runtime import cpu_bf16_flags
from strasnet.result_files import write_pair
from strasnet.robot.config import default_robot
from strasnet.tasks.bottleneck import BottleneckTask

NAME = "bench-train-step"
SIZES = ((64, 80), (128, 160))
BATCH = 16
PRECISIONS = {"float32": False, "bf16-mixed": True}  # name -> bf16 autocast
VARIANTS = [f"{p}{'-cl' if cl else ''}{' + x_b cache' if xb else ''}"
            for xb in (False, True) for p in PRECISIONS for cl in (False, True)]
PARTS = ("beta (frozen, no grad)", "psi forward + backward", "rho forward + backward", "phi forward + backward",
         "perceptual loss forward + backward", "perceptual features of x (forward, no grad)")
BETA = {"base": 32, "depth": 4, "grid": [6, 8], "expansion": "grid"}  # conf/stage/inpaint.yaml's defaults


def build_task(size: tuple[int, int], channels_last: bool) -> tuple[BottleneckTask, list[torch.optim.Optimizer]]:
    """The bottleneck of ``experiment=bench_cpu`` at ``size``, random psi, in train mode, and its optimisers."""
    torch.manual_seed(0)
    task = BottleneckTask(default_robot().to_dict(), size, decoder_base=16, decoder_depth=3,
                          regressor=regressor_spec("efficientnet_lite0"), backgroundizer=dict(BETA))
    task.loss_r.load_pretrained()
    task.train()
    if channels_last:
        task.to(memory_format=torch.channels_last)  # what tasks.precision.ChannelsLast does
    opts = [torch.optim.Adam(net.parameters(), lr=1e-5) for net in (task.model.psi, task.model.phi)]
    return task, opts


def make_batch(task: BottleneckTask, size: tuple[int, int], batch: int = BATCH) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(1)
    ks_norm = torch.rand(batch, task.robot.n_joints, generator=g)  # (B, n)
    return {"image": torch.rand(batch, 3, *size, generator=g), "ks_norm": ks_norm,
            "ks": task.robot.joints.denormalise(ks_norm), "frame": torch.arange(batch)}


def step_fn(task: BottleneckTask, opts: list, batch: dict, bf16: bool, cached: bool) -> Callable[[], None]:
    """One training step: ``step_losses``, one backward, clipping and both optimiser steps."""
    if not cached:  # no frame ids: beta at every step
        batch = {k: v for k, v in batch.items() if k != "frame"}

    def step() -> None:
        for opt in opts:
            opt.zero_grad(set_to_none=True)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss_both = task.step_losses(batch)[3]
        loss_both.backward()
        for opt in opts:
            torch.nn.utils.clip_grad_norm_([p for g in opt.param_groups for p in g["params"]], 1.0)
            opt.step()

    return step


def part_fns(task: BottleneckTask, batch: dict, bf16: bool) -> dict[str, Callable[[], None]]:
    """Each part of the step on its own (forward + backward of one network, inputs detached)."""
    model, x, ks = task.model, batch["image"], batch["ks"]
    with torch.no_grad():
        x_b = model.backgroundize(x, ks)
        k = model.psi(x).detach().requires_grad_(True)  # (B, n)
        m = model.rho(k).detach()  # (B, I, H, W)
        y = model.phi(m, x_b).detach().requires_grad_(True)  # (B, 3, H, W)

    def autocast(fn: Callable[[], Any]) -> Callable[[], None]:
        def run() -> None:
            task.zero_grad(set_to_none=True)
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                out = fn()
            if out is not None:
                (out if out.dim() == 0 else out.float().sum()).backward()
        return run

    return dict(zip(PARTS, [
        autocast(lambda: (model.background(x, ks), None)[1]),
        autocast(lambda: model.psi(x)),
        autocast(lambda: model.rho(k)),
        autocast(lambda: model.phi(m, x_b)),
        autocast(lambda: task.loss_r(y, x)),
        autocast(lambda: (task.loss_r.target_features(x), None)[1]),
    ]))


def time_rounds(rows: dict[str, Callable[[], None]], rounds: int, budget_s: float, log: Callable[[str], None]) -> dict:
    """Warm up every row once, then time them in interleaved rounds (at least one, then until
    ``rounds`` or ``budget_s`` seconds); per row its median and minimum in ms."""
    for fn in rows.values():
        fn()
    times: dict[str, list[float]] = {name: [] for name in rows}
    start = time.perf_counter()
    for r in range(rounds):
        for name, fn in rows.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(1e3 * (time.perf_counter() - t0))
        log(f"  round {r + 1}: {time.perf_counter() - start:.0f} s, load {load_averages()}")
        if time.perf_counter() - start > budget_s:
            break
    return {name: {"median_ms": statistics.median(t), "min_ms": min(t), "runs": len(t)} for name, t in times.items()}


def run(sizes=SIZES, rounds: int = 5, budget_s: float = 300.0, parts: bool = True, threads: int = 2,
        gemm_n: int = GEMM_N, log: Callable[[str], None] = print, command: str | None = None) -> dict[str, Any]:
    """Every size's step rows (and parts), as one JSON-ready dict."""
    torch.set_num_threads(threads)
    started = time.perf_counter()
    machine = {"cpu": cpu_model(), "cpu_bf16": cpu_bf16_flags(), "torch_threads": torch.get_num_threads(),
               "versions": versions(("torch", "lightning")), "load_average": load_averages(),
               "busy_processes": busy_processes()}
    gemm = gemm_rates("cpu", n=gemm_n, formats=("float32", "bf16"), runs=5, budget_s=2.0, warmup_s=0.2)
    steps, part_rows, cache_bytes = [], [], {}
    for size in sizes:
        log(f"{size[0]} x {size[1]}: building")
        tasks = {cl: build_task(size, cl) for cl in (False, True)}
        batch = make_batch(tasks[False][0], size)
        rows: dict[str, Callable[[], None]] = {}
        for name in VARIANTS:
            cl, cached = "-cl" in name, "cache" in name
            task, opts = tasks[cl]
            rows[name] = step_fn(task, opts, batch, PRECISIONS[name.split("-cl")[0].split(" ")[0]], cached)
        if parts:
            for p, bf16 in PRECISIONS.items():
                for cl in (False, True):
                    for part, fn in part_fns(tasks[cl][0], batch, bf16).items():
                        rows[f"{p}{'-cl' if cl else ''} | {part}"] = fn
        timed = time_rounds(rows, rounds, budget_s, log)
        task = tasks[False][0]
        cache_bytes[f"{size[0]}x{size[1]}"] = task.backgrounds.nbytes // max(1, len(task.backgrounds))
        for name, t in timed.items():
            entry = {"height": size[0], "width": size[1], "batch": BATCH, **t}
            if " | " in name:
                variant, part = name.split(" | ")
                part_rows.append({**entry, "variant": variant, "part": part})
            else:
                steps.append({**entry, "variant": name})
    machine.update(load_average_end=load_averages(), busy_processes_end=busy_processes())
    return {"command": command, "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "wall_s": time.perf_counter() - started, "machine": machine, "gemm": gemm,
            "settings": {"batch": BATCH, "threads": threads, "rounds": rounds, "budget_s_per_size": budget_s,
                         "psi": "efficientnet_lite0 / block4", "phi": "UUNet base 16 depth 3",
                         "perceptual": "efficientnet_lite0 block0, block2, block4", "beta": BETA},
            "xb_cache_bytes_per_frame": cache_bytes, "steps": steps, "parts": part_rows}


def to_markdown(result: dict[str, Any]) -> str:
    m, g = result["machine"], result["gemm"]
    busy = lambda procs: ", ".join(f"{p['name']} {p['cpu_percent']:.0f} %" for p in procs or []) or "none"  # noqa: E731
    lines = ["# The bottleneck's training step on the CPU", "",
             f"Written by `{result['command'] or 'strasnet.bench.speed_train.run'}` on {result['date']} "
             f"({fmt(result['wall_s'], '.0f')} s). Batch {result['settings']['batch']}, {result['settings']['threads']} torch "
             f"threads, median (min) of {result['settings']['rounds']} interleaved rounds.", "",
             f"- CPU: {m['cpu']}; native bf16: {', '.join(m['cpu_bf16']) or 'none (torch emulates bf16)'}",
             f"- {g['float32']['n']} x {g['float32']['n']} GEMM: float32 {g['float32']['gflop_per_s']:.0f} GFLOP/s, "
             f"bf16 {g['bf16']['gflop_per_s']:.0f} GFLOP/s",
             f"- load average at the start {m['load_average']}, at the end {m['load_average_end']}",
             f"- busy at the start: {busy(m['busy_processes'])}; at the end: {busy(m['busy_processes_end'])}",
             f"- x_b cache (uint8): {result['xb_cache_bytes_per_frame']} bytes per frame", ""]
    for h, w in sorted({(s["height"], s["width"]) for s in result["steps"]}):
        rows = [s for s in result["steps"] if (s["height"], s["width"]) == (h, w)]
        base = next((s for s in rows if s["variant"] == "float32"), None)
        ratio = lambda s, key: fmt(s[key] / base[key]) if base else "-"  # noqa: E731
        lines += [f"## Step at {h} x {w}", ""]
        lines += md_table(["variant", "ms (median)", "ms (min)", "median / float32's", "min / float32's"],
                          [[s["variant"], fmt(s["median_ms"], ".0f"), fmt(s["min_ms"], ".0f"), ratio(s, "median_ms"),
                            ratio(s, "min_ms")] for s in rows])
        parts = [p for p in result["parts"] if (p["height"], p["width"]) == (h, w)]
        if parts:
            variants = list(dict.fromkeys(p["variant"] for p in parts))
            cell = {(p["part"], p["variant"]): f"{fmt(p['median_ms'], '.0f')} ({fmt(p['min_ms'], '.0f')})" for p in parts}
            lines += ["", f"Parts at {h} x {w}, ms, median (min):", ""]
            lines += md_table(["part", *variants], [[part, *(cell[part, v] for v in variants)]
                                                    for part in dict.fromkeys(p["part"] for p in parts)])
        lines.append("")
    return "\n".join(lines)


def write_report(result: dict[str, Any], out: str | Path = "reports") -> tuple[Path, Path]:
    """``OUT/bench-train-step.{json,md}`` (:func:`strasnet.result_files.write_pair`)."""
    return write_pair(out, NAME, result, to_markdown(result))


def parse_sizes(sizes: Sequence[str]) -> list[tuple[int, int]]:
    """``["64x80", "128x160"]`` -> ``[(64, 80), (128, 160)]``."""
    out = []
    for size in sizes:
        parts = size.lower().split("x")
        if len(parts) != 2 or not all(v.isdigit() and int(v) > 0 for v in parts):
            raise UsageError(f"--sizes: '{size}' is not HxW (e.g. 64x80)")
        out.append((int(parts[0]), int(parts[1])))
    return out


def bench(sizes: Sequence[str] = tuple(f"{h}x{w}" for h, w in SIZES), rounds: int = 5, budget_s: float = 300.0,
          threads: int = 2, parts: bool = True, gemm_n: int = GEMM_N, out: str | Path = "reports",
          command: str | None = None) -> tuple[Path, Path]:
    """`strasnet bench train-step`: :func:`run` at ``sizes`` (``HxW``), the report in ``out``, the
    tables printed; returns the report's paths."""
    result = run(parse_sizes(sizes), rounds, budget_s, parts, threads, gemm_n, command=command)
    paths = write_report(result, out)
    print(to_markdown(result))
    return paths
