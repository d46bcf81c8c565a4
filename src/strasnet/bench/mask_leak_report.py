"""The mask-leak benchmark's statistics and report (``reports/mask-leak.{json,md}``): per expansion,
the leak (share of true instrument pixels outside the hole) over frames, its tail and worst
frames, per instrument, and the share of the image masked. The measurement is
:mod:`strasnet.bench.mask_leak`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from strasnet.evaluation.tables import fmt, md_table
from strasnet.result_files import write_pair

ABOUT = {
    "m(k)": "the mask at the true joints k, not expanded: the renderer's own disagreement with the true masks",
    "none": "m_s, the mask at k_s, not expanded",
    "grid": "the paper's: every grid cell m_s touches",
    "sampled": "union of the masks at k_s and at draws of k_s + N(0, sigma^2), sigma the k_s noise model",
    "both": "sampled, then the grid",
    "box": "union of the masks at k_s and at a lattice of the box k_s +- t",
    "box+grid": "box, then the grid",
}

NAME = "mask-leak"  # the report's file stem (--name / NAME= gives another)


def leak_stats(leak: torch.Tensor) -> dict[str, float | None]:
    """Mean, median, 95th percentile and maximum of per-frame leaks (N,), and the share of frames
    that leak at all / more than 10 % of their instrument pixels; None for no frame."""
    if leak.numel() == 0:
        return dict.fromkeys(("mean", "median", "p95", "max", "frames_leaking", "frames_over_10pct"))
    return {
        "mean": float(leak.mean()),
        "median": float(leak.median()),
        "p95": float(torch.quantile(leak, 0.95)),
        "max": float(leak.max()),
        "frames_leaking": float((leak > 0).double().mean()),
        "frames_over_10pct": float((leak > 0.1).double().mean()),
    }


def summarise(raw: dict[str, Any], worst: int = 5) -> dict[str, dict[str, Any]]:
    """Per row of ``raw["per_frame"]``: leak statistics of the union and per instrument, the
    pooled leak (leaked pixels over all frames / instrument pixels over all frames), the area,
    and the ``worst`` frames."""
    frames = torch.tensor(raw["frames"])
    out = {}
    for row, pf in raw["per_frame"].items():
        leaked = torch.tensor(pf["leaked"], dtype=torch.float64)  # (N, 1 + I)
        total = torch.tensor(pf["total"], dtype=torch.float64)
        area = torch.tensor(pf["area"], dtype=torch.float64)  # (N,)
        seen = total[:, 0] > 0
        leak = leaked[seen, 0] / total[seen, 0]  # (N_seen,)
        order = torch.argsort(leak, descending=True, stable=True)[:worst]
        per_instrument = {}
        for i, name in enumerate(raw["instruments"], start=1):
            vis = total[:, i] > 0
            per_instrument[name] = {"frames": int(vis.sum()), **leak_stats(leaked[vis, i] / total[vis, i]),
                                    "pooled": float(leaked[vis, i].sum() / total[vis, i].sum()) if vis.any() else None}
        out[row] = {
            "frames": int(seen.sum()),
            **leak_stats(leak),
            "pooled": float(leaked[seen, 0].sum() / total[seen, 0].sum()) if seen.any() else None,
            "area_mean": float(area.mean()),
            "area_p95": float(torch.quantile(area, 0.95)),
            "worst": [{"frame": int(f), "leak": float(v)} for f, v in zip(frames[seen][order], leak[order])],
            "per_instrument": per_instrument,
            "ms_per_frame": raw["ms_per_frame"][row],
        }
    return out


def _pct(v: float | None) -> str:
    """A share in per cent with one decimal (``-`` for none)."""
    return fmt(None if v is None else 100 * v, ".1f")


def _options(name: str, kw: dict[str, Any]) -> str:
    kind = kw["expansion"]
    parts = []
    if kind in ("sampled", "both"):
        parts.append(f"{kw['uncertainty_samples']} draws")
    if kind.startswith("box"):
        t = kw["box_tolerance"]
        t = f"{t:g}" if isinstance(t, (int, float)) else "[" + ", ".join(f"{v:.3g}" for v in t) + "]"
        parts.append(f"t = {t}, {kw['box_levels']} levels")
    if kind in ("grid", "both", "box+grid"):
        parts.append(f"grid {kw['grid'][0]} x {kw['grid'][1]}")
    return "; ".join(parts)


def markdown(report: dict[str, Any]) -> str:
    s = report["summary"]
    sources = report["truth_source"]
    n_masks, n_k = sources.count("masks"), sources.count("k")
    h, w = report["image_size"]
    lines = [
        "# Instrument leak of beta's hole masks",
        "",
        f"Dataset `{report['data']}`, split `{report['split']}`: {len(sources)} frames ({n_masks} with the "
        f"dataset's true masks, {n_k} rendered at the true k), at {h} x {w} (beta's image size), "
        f"renderer: {report['renderer']}, draws seeded {report['seed']}.",
        "",
        "Leak: the share of a frame's true instrument pixels outside the hole (they stay in x_b); "
        "statistics over the frames with instrument pixels, `pooled` = all leaked pixels / all instrument "
        "pixels. Area: the share of the image inside the hole. Percentages. ms / frame: wall time of the hole "
        f"on this CPU, {report['torch_threads']} torch thread(s), whatever else ran.",
        "",
    ]
    head = ["expansion", "options", "leak mean", "median", "p95", "max", "pooled", "frames leaking", "frames > 10 %",
            "area mean", "area p95", "ms / frame"]
    keys = ("mean", "median", "p95", "max", "pooled", "frames_leaking", "frames_over_10pct", "area_mean", "area_p95")
    lines += md_table(head, ([f"`{row}`", _options(row, report["expansions"][row]) if row in report["expansions"] else "",
                              *(_pct(r[k]) for k in keys), fmt(r["ms_per_frame"], ".1f")] for row, r in s.items()))
    lines += ["", "Per instrument (its own pixels, over the frames where it is visible):", ""]
    lines += md_table(["expansion", "instrument", "frames", "leak mean", "p95", "max", "pooled"],
                      ([f"`{row}`", name, q["frames"], *(_pct(q[k]) for k in ("mean", "p95", "max", "pooled"))]
                       for row, r in s.items() for name, q in r["per_instrument"].items()))
    lines += ["", "Worst frames (frame id: leak %):", ""]
    for row, r in s.items():
        lines.append(f"- `{row}`: " + ", ".join(f"{x['frame']}: {_pct(x['leak'])}" for x in r["worst"]))
    lines += ["", "Expansions:", ""]
    for row in s:
        base = report["expansions"][row]["expansion"] if row in report["expansions"] else row
        lines.append(f"- `{row}`: {ABOUT.get(base, base)}")
    return "\n".join(lines) + "\n"


def write_report(report: dict[str, Any], out: str | Path, name: str = NAME) -> list[Path]:
    """``OUT/<name>.{json,md}`` (:func:`strasnet.result_files.write_pair`)."""
    return list(write_pair(out, name, report, markdown(report)))
