"""The speed benchmark's report: ``bench-speed.md`` (the machine and its GEMM rates, the trained
models, the goals, the accuracy checks, then one table per part that was run) beside
``bench-speed.json`` (the result dict as it is). The goals', checks' and trained models' sections
are :mod:`strasnet.bench.speed_report_goals`."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from strasnet.bench.speed_psi import format_share
from strasnet.bench.speed_report_goals import check_lines, goal_lines, trained_lines
from strasnet.evaluation.tables import fmt, md_table
from strasnet.result_files import write_pair

NAME = "bench-speed"


def _size(row: dict[str, Any]) -> str:
    return f"{row['height']} x {row['width']}"


def _load(row: dict[str, Any]) -> str:
    return fmt(row["load_1min"], ".1f")


def machine_lines(result: dict[str, Any]) -> list[str]:
    """The report's head: the command, the machine, the load and the timing settings."""
    m, s = result["machine"], result["settings"]
    load, load_end = m["load_average"], m["load_average_end"]
    lines = [
        "# Inference speed of psi, predict and the renderers",
        "",
        f"Written by `{result['command'] or 'strasnet.bench.speed.run_benchmark'}` on {result['date']} "
        f"(`make bench-speed`; {fmt(result.get('total_s', result['wall_s']), '.0f')} s in all, "
        f"{fmt(result['wall_s'], '.0f')} s of checks and measurements).",
        "",
        f"- CPU: {m['cpu']}, {m['cpu_count']} cores seen, torch threads {m['torch_threads']}; native bf16: "
        + (", ".join(m["cpu_bf16"]) or "none (no avx512_bf16 / amx_bf16 in /proc/cpuinfo: torch emulates bf16 on it)")
        + "; int8 dot products (VNNI): " + (", ".join(m.get("cpu_int8") or []) or "none"),
        f"- torch {m['torch']} (built for CUDA {m['cuda'] or 'none'}), Python {m['python']}, {m['platform']}",
        "- devices: " + "; ".join(f"{d}: {name}" for d, name in m["devices"].items()),
    ]
    for device, rates in result["gemm"].items():
        lines.append(f"- {device} GEMM {rates['float32']['n']} x {rates['float32']['n']}, measured in this run "
                     "(the fastest implementation of each format, `bench.speed_gemm`): "
                     + ", ".join(f"{k} {v['gflop_per_s']:.0f} {'GOP' if k == 'int8' else 'GFLOP'}/s"
                                 + (f" ({v['via']})" if v.get("via") else "") for k, v in rates.items()))
    if "opengl" in m:
        lines.append(f"- OpenGL (reference renderer): {m['opengl']}")
    if load:
        end = f", at the end {load_end[0]:.2f}" if load_end else ""
        lines.append(
            f"- load average (1 min) at the start {load[0]:.2f}{end}; the tables' `load` column is the "
            "1-minute load when each row started, this benchmark's own threads included (about the thread "
            "count once it runs): a value well above the core count means other jobs shared the cores"
        )
    busy = m["busy_processes"]
    if busy is not None:
        lines.append("- other processes busy at the start (% of one core over 0.5 s): "
                     + (", ".join(f"{p['name']} ({p['pid']}) {p['cpu_percent']:.0f} %" for p in busy) or "none"))
    lines += [
        f"- timing: warm-up >= 1 call and {s['warmup_s']} s, then the median of up to {s['runs']} calls "
        f"within {s['budget_s']} s (at least one); "
        + (f"a throughput call expected to take over {s['max_call_s']:g} s is left out" if s["max_call_s"] > 0
           else "batch 1 only (no throughput calls)"),
        "",
    ]
    return lines


def _of_format(row: dict[str, Any], gemm: dict[str, dict[str, Any]]) -> str:
    """The row's share of its number format's GEMM rate on its device, with the format named."""
    share = format_share(row, gemm.get(row["device"]) or {})
    return f"{fmt(100 * share, '.0f')} % ({row['format']})" if share is not None else "-"


def regressor_lines(result: dict[str, Any]) -> list[str]:
    """The table of psi: per regressor, device, size and backend, latency and throughput, GFLOP,
    fraction of the GEMM rates, and the joints' largest difference to float32."""
    batch = result["regressors"][0]["batch"]
    head = ["regressor", "parameters", "device", "size", "backend", "weights", "GFLOP / frame", "latency ms (batch 1)",
            "frames / s", "GFLOP/s", "of its format's GEMM", "of float32 GEMM", f"images / s (batch {batch})",
            "max abs d vs float32", "accuracy check", "load"]
    rows = ([f"{r['name']} ({r['backbone']} / {r['cut'] or 'default'})", f"{fmt(r['parameters_M'])} M", r["device"],
             _size(r), r["runner"], r.get("weights", "random"), fmt(r["gflop_per_frame"]),
             f"{fmt(r['latency_ms'], '.1f')} (n={r['latency_runs']})",
             fmt(r["frames_per_s"], ".1f"), fmt(r["gflop_per_s"], ".0f"), _of_format(r, result.get("gemm") or {}),
             f"{fmt(100 * r['fraction_of_float32_gemm'], '.0f')} %",
             f"{fmt(r['throughput_images_per_s'], '.1f')} (n={r['batch_runs']})" if r["batch_ms"] else "-",
             fmt(r["max_abs_diff_vs_float32"], ".1e"), _verdict(r.get("check")), _load(r)]
            for r in result["regressors"])
    skipped = [r for r in result["regressors"] if r["batch_skipped"]]
    note = []
    if skipped:
        limit = result["settings"]["max_call_s"]
        note = ["Throughput left out ('-'): " + ("batch 1 only." if limit <= 0 else
                f"one batch of {batch} was expected to take over {limit:g} s (latency x {batch})."), ""]
    return [
        "## Regressor psi (eval, `torch.inference_mode`)",
        "",
        f"The paper: about {result['paper_ms_per_image']:.0f} ms per image at 570 x 760 on one V100 "
        "(ResNet-50 cut after layer2 and two heads). `weights`: trained (the model checked for accuracy, "
        "its int8 row on the checked int8 file) or random (the time does not depend on them); "
        "GFLOP from `torch.utils.flop_counter.FlopCounterMode` (2 per multiply-add); GFLOP/s and the "
        "fractions at batch 1 (`of its format's GEMM`: of the GEMM rate of the backend's number "
        "format, above); `max abs d`: the normalised joints' largest difference to float32 on "
        "one image (random weights: psi settled to behave like a trained one, `bench.speed_psi.settle`), "
        "an indication only; `accuracy check`: the trained model's check of that backend, which is what "
        "decides whether it counts for a goal.",
        "",
        *md_table(head, rows),
        "",
        *note,
    ]


def _verdict(check: dict[str, Any] | None) -> str:
    if not check:
        return "-"
    if check.get("reference"):
        return "reference"
    return {True: "passed", False: "**failed**", None: "not checked"}[check.get("passed")]


def loop_lines(result: dict[str, Any]) -> list[str]:
    """The table of whole loops (e.g. ``strasnet predict``), with each part's own frames / s."""
    parts = list(dict.fromkeys(p for r in result["loops"] for p in (r.get("parts_frames_per_s") or {})))
    head = ["loop", "backend", "device", "input size", "model size", "frames", "seconds", "frames / s",
            *(f"{p} f/s" for p in parts), "start-up s", "load"]

    def part(r, p):
        return fmt((r.get("parts_frames_per_s") or {}).get(p), ".0f")

    rows = ([r["name"], r["backend"] or "-", r["device"], _size(r),
             " x ".join(map(str, r["model_size"])) if r.get("model_size") else "-", r["frames"], fmt(r["seconds"]),
             fmt(r["frames_per_s"], ".1f"), *(part(r, p) for p in parts), fmt(r.get("startup_s")), _load(r)]
            for r in result["loops"])
    note = ("`strasnet predict` on generated clips (mp4, decoded with PyAV), model file: "
            f"{result.get('loop_model') or '`--predict-model`'}; the default settings unless the name says otherwise "
            "(batch 16, backend auto, One-Euro filter, no overlay, no fit score); frames / s of the loop over the "
            "frames end to end, after the start-up (loading the model file, choosing the backend); a part's f/s is "
            "frames over the seconds spent in it (predictions.json's `speed`): parts that overlap can each be "
            "faster than the whole, parts in sequence add up.") if any(r["name"].startswith("predict")
                                                                       for r in result["loops"]) else ""
    return ["## Whole loops", "", *([note, ""] if note else []), *md_table(head, rows), ""]


def soft_lines(result: dict[str, Any]) -> list[str]:
    """The table of the analytic soft renderer."""
    head = ["device", "size", "batch", "forward ms / batch", "forward + backward ms / batch", "forward ms / frame", "load"]
    rows = ([r["device"], _size(r), r["batch"], f"{fmt(r['forward_ms'], '.1f')} (n={r['forward_runs']})",
             f"{fmt(r['forward_backward_ms'], '.1f')} (n={r['forward_backward_runs']})",
             fmt(r["forward_ms_per_frame"], ".1f"), _load(r)] for r in result["soft_renderer"])
    return ["## Analytic soft renderer (random joints)", "", *md_table(head, rows), ""]


def reference_lines(result: dict[str, Any]) -> list[str]:
    """The table of the VTK reference renderer."""
    head = ["size", "supersample", "ms / frame", "frames / s", "frames timed", "load"]
    rows = ([_size(r), r["supersample"], fmt(r["ms_per_frame"], ".1f"), fmt(r["frames_per_s"], ".1f"), r["frames"], _load(r)]
            for r in result["reference_renderer"])
    return [
        "## Reference renderer (VTK off-screen; shaded image and masks read back, one frame per call)",
        "",
        *md_table(head, rows),
        "",
    ]


def to_markdown(result: dict[str, Any]) -> str:
    """The report: the machine, then one table per part (only those that were run)."""
    lines = machine_lines(result) + trained_lines(result)
    if result["goals"]:
        lines += goal_lines(result)
    if result.get("checks"):
        lines += check_lines(result)
    if result["regressors"]:
        lines += regressor_lines(result)
    if result["loops"]:
        lines += loop_lines(result)
    if result["soft_renderer"]:
        lines += soft_lines(result)
    if result["reference_renderer"]:
        lines += reference_lines(result)
    return "\n".join(lines)


def write_reports(result: dict[str, Any], out_dir: str | os.PathLike = "reports") -> tuple[Path, Path]:
    """``bench-speed.json`` and ``bench-speed.md`` in ``out_dir`` (:func:`strasnet.result_files.write_pair`)."""
    return write_pair(out_dir, NAME, result, to_markdown(result))
