"""The speed benchmark's report: ``bench-speed.md`` (the machine, then one table per part that
was run) beside ``bench-speed.json`` (the result dict as it is)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from strasnet.evaluation.tables import md_table


def _size(row: dict[str, Any]) -> str:
    return f"{row['height']} x {row['width']}"


def _load(row: dict[str, Any]) -> str:
    load = row.get("load_1min")
    return "-" if load is None else f"{load:.1f}"


def machine_lines(result: dict[str, Any]) -> list[str]:
    """The report's head: the command, the machine, the load and the timing settings."""
    m, s = result["machine"], result["settings"]
    load = m.get("load_average")
    load_end = m.get("load_average_end")
    lines = [
        "# Inference speed of psi and the renderers",
        "",
        f"Written by `{result.get('command') or 'strasnet.bench.speed.run_benchmark'}` on {result['date']} "
        f"(`make bench-speed`; {result.get('wall_s', 0):.0f} s).",
        "",
        f"- CPU: {m['cpu']}, {m['cpu_count']} cores seen, torch threads {m['torch_threads']}",
        f"- torch {m['torch']} (built for CUDA {m['cuda'] or 'none'}), Python {m['python']}, {m['platform']}",
        "- devices: " + "; ".join(f"{d}: {name}" for d, name in m["devices"].items()),
    ]
    if "opengl" in m:
        lines.append(f"- OpenGL (reference renderer): {m['opengl']}")
    if load:
        end = f", at the end {load_end[0]:.2f}" if load_end else ""
        lines.append(
            f"- load average (1 min) at the start {load[0]:.2f}{end}; the tables' `load` column is the "
            "1-minute load when each row started, this benchmark's own threads included (about the thread "
            "count once it runs): a value well above the core count means other jobs shared the cores"
        )
    lines += [
        f"- timing: warm-up >= 1 call and {s['warmup_s']} s, then the median of up to {s['runs']} calls "
        f"within {s['budget_s']} s (at least one); {s['dtype']}",
        "",
    ]
    return lines


def regressor_lines(result: dict[str, Any]) -> list[str]:
    """The table of psi: latency and throughput per regressor, device and size."""
    batch = result["regressors"][0]["batch"]
    head = ["regressor", "trunk", "parameters", "device", "size", "latency ms (batch 1)", "frames / s",
            f"ms / batch of {batch}", f"images / s (batch {batch})", "load"]
    rows = ([r["name"], f"{r['backbone']} / {r['cut'] or 'default'}", f"{r['parameters_M']:.2f} M", r["device"],
             _size(r), f"{r['latency_ms']:.1f} (n={r['latency_runs']})", f"{r['frames_per_s']:.1f}",
             f"{r['batch_ms']:.0f} (n={r['batch_runs']})", f"{r['throughput_images_per_s']:.1f}", _load(r)]
            for r in result["regressors"])
    return [
        "## Regressor psi (eval, `torch.inference_mode`)",
        "",
        f"The paper: about {result['paper_ms_per_image']:.0f} ms per image at 570 x 760 on one V100 "
        "(ResNet-50 cut after layer2 and two heads). Random weights (the time does not depend on them).",
        "",
        *md_table(head, rows),
        "",
    ]


def soft_lines(result: dict[str, Any]) -> list[str]:
    """The table of the analytic soft renderer."""
    head = ["device", "size", "batch", "forward ms / batch", "forward + backward ms / batch", "forward ms / frame", "load"]
    rows = ([r["device"], _size(r), r["batch"], f"{r['forward_ms']:.1f} (n={r['forward_runs']})",
             f"{r['forward_backward_ms']:.1f} (n={r['forward_backward_runs']})", f"{r['forward_ms_per_frame']:.1f}",
             _load(r)] for r in result["soft_renderer"])
    return ["## Analytic soft renderer (random joints)", "", *md_table(head, rows), ""]


def reference_lines(result: dict[str, Any]) -> list[str]:
    """The table of the VTK reference renderer."""
    head = ["size", "supersample", "ms / frame", "frames / s", "frames timed", "load"]
    rows = ([_size(r), r["supersample"], f"{r['ms_per_frame']:.1f}", f"{r['frames_per_s']:.1f}", r["frames"], _load(r)]
            for r in result["reference_renderer"])
    return [
        "## Reference renderer (VTK off-screen; shaded image and masks read back, one frame per call)",
        "",
        *md_table(head, rows),
        "",
    ]


def to_markdown(result: dict[str, Any]) -> str:
    """The report: the machine, then one table per part (only those that were run)."""
    lines = machine_lines(result)
    if result["regressors"]:
        lines += regressor_lines(result)
    if result["soft_renderer"]:
        lines += soft_lines(result)
    if result["reference_renderer"]:
        lines += reference_lines(result)
    return "\n".join(lines)


def write_reports(result: dict[str, Any], out_dir: str | os.PathLike = "reports") -> tuple[Path, Path]:
    """``bench-speed.json`` and ``bench-speed.md`` in ``out_dir`` (created if needed)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    json_path, md_path = out / "bench-speed.json", out / "bench-speed.md"
    json_path.write_text(json.dumps(result, indent=2) + "\n")
    md_path.write_text(to_markdown(result))
    return json_path, md_path
