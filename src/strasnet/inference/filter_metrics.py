"""How well a temporal filter does: error against the truth before and after it, and its lag.

:func:`filter_metrics` compares one recording's raw and filtered joints with the truth;
:func:`measure_filters` runs the filters of conf/filter/*.yaml over a generated sequence
(``strasnet generate --sequence``), taking its measured k_s as the raw values and its k as the
truth, clip by clip (the filter is reset at each clip's start).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import yaml

from strasnet.data.format.reader import read_dataset
from strasnet.data.sequence import read_sequence_columns
from strasnet.errors import UserError
from strasnet.evaluation.tables import fmt, md_table
from strasnet.inference.filters import apply_filter, make_filter
from strasnet.paths import CONF_DIR

FILTER_CONF = CONF_DIR / "filter"


def lag_frames(truth: np.ndarray, filtered: np.ndarray, max_shift: int) -> float:
    """The shift s (frames, fractional) for which ``filtered[t + s]`` best matches ``truth[t]``
    (least mean squared difference over the overlap, refined by a parabola through the best
    integer shift and its neighbours); > 0 when the filtered signal runs late."""
    truth, filtered = np.asarray(truth, float), np.asarray(filtered, float)
    shifts = np.arange(-max_shift, max_shift + 1)
    cost = np.empty(len(shifts))
    for i, s in enumerate(shifts):
        a, b = (filtered[s:], truth[: len(truth) - s]) if s >= 0 else (filtered[:s], truth[-s:])
        cost[i] = np.mean((a - b) ** 2)
    i = int(np.argmin(cost))
    if 0 < i < len(cost) - 1:
        c0, c1, c2 = cost[i - 1 : i + 2]
        den = c0 - 2 * c1 + c2
        if den > 0:
            return float(shifts[i] + 0.5 * (c0 - c2) / den)
    return float(shifts[i])


def filter_metrics(times, truth, raw, filtered, names: Sequence[str] | None = None,
                   max_lag_s: float = 1.0) -> dict[str, dict[str, float]]:
    """Per joint: ``mae_raw`` and ``mae_filtered`` (mean absolute error against ``truth``, the
    joint's unit) and ``lag_s`` (:func:`lag_frames` times the median frame interval, searched
    within +- ``max_lag_s`` and at most half the recording). ``times`` (T,) s of one recording
    (one clip), ``truth`` / ``raw`` / ``filtered`` (T, n); ``names`` default ``j0, j1, ...``."""
    times = np.asarray(times, float)
    truth, raw, filtered = (np.asarray(a, float).reshape(len(times), -1) for a in (truth, raw, filtered))
    n = truth.shape[1]
    names = list(names) if names is not None else [f"j{j}" for j in range(n)]
    if len(times) < 3 or len(names) != n:
        raise ValueError(f"filter_metrics needs >= 3 frames and one name per joint ({len(times)} frames, {n} joints)")
    dt = float(np.median(np.diff(times)))
    max_shift = max(1, min(int(round(max_lag_s / dt)), len(times) // 2))
    out = {}
    for j, name in enumerate(names):
        out[name] = {
            "mae_raw": float(np.mean(np.abs(raw[:, j] - truth[:, j]))),
            "mae_filtered": float(np.mean(np.abs(filtered[:, j] - truth[:, j]))),
            "lag_s": lag_frames(truth[:, j], filtered[:, j], max_shift) * dt,
        }
    return out


def load_filter_config(name: str) -> dict:
    """conf/filter/<name>.yaml as a mapping (``name`` and parameters)."""
    path = FILTER_CONF / f"{name.replace('-', '_')}.yaml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in FILTER_CONF.glob("*.yaml")))
        raise UserError(f"filter {name!r}: no {path} (known: {known})")
    return dict(yaml.safe_load(path.read_text(encoding="utf-8")) or {})


def measure_filters(root: str | Path, configs: Mapping[str, Mapping] | None = None) -> dict:
    """{filter label: {joint: {mae_raw, mae_filtered, lag_s}}} on the sequence at ``root``.

    ``configs``: label -> a conf/filter mapping (``name`` + parameters); default the three of
    conf/filter. MAE is over all frames; the lag is the mean of the clips' lags, each clip
    weighted by its frames. The lag of noisy input is itself noisy (the residual noise moves the
    best shift), so ``lag_noise_free_s`` is also given: the lag of the same filter fed k itself,
    i.e. what the filter costs on this motion alone. The filters get no per-frame std (k_s has
    none)."""
    data = read_dataset(root)
    seq = read_sequence_columns(root)
    by_id = {r.frame: r for r in data.records}
    if any(by_id[f].k is None for f in seq.frame):
        raise UserError(f"{root}: every frame needs ground truth k to measure a filter against")
    ks = np.stack([by_id[f].ks for f in seq.frame])  # (N, n)
    k = np.stack([by_id[f].k for f in seq.frame])
    names, kinds = list(data.robot.joints.names), list(data.robot.joints.kinds)
    if configs is None:
        configs = {c: load_filter_config(c) for c in ("none", "one_euro", "kalman")}
    results = {}
    for label, cfg in configs.items():
        filt = make_filter(cfg.get("name", label), cfg, len(names), kinds)
        filtered = apply_filter(filt, seq.time, ks, clips=seq.clip)
        clean = apply_filter(filt, seq.time, k, clips=seq.clip)
        per_clip, per_clip_clean = [], []
        for c in np.unique(seq.clip):
            sel = seq.clip == c
            per_clip.append((sel.sum(), filter_metrics(seq.time[sel], k[sel], ks[sel], filtered[sel], names)))
            per_clip_clean.append(filter_metrics(seq.time[sel], k[sel], k[sel], clean[sel], names))
        weight = np.array([w for w, _ in per_clip], float)
        results[label] = {
            name: {
                "mae_raw": float(np.mean(np.abs(ks[:, j] - k[:, j]))),
                "mae_filtered": float(np.mean(np.abs(filtered[:, j] - k[:, j]))),
                "lag_s": float(np.average([m[name]["lag_s"] for _, m in per_clip], weights=weight)),
                "lag_noise_free_s": float(np.average([m[name]["lag_s"] for m in per_clip_clean], weights=weight)),
            }
            for j, name in enumerate(names)
        }
    return results


def filter_table(results: Mapping, units: Sequence[str] | None = None) -> str:
    """A Markdown table of :func:`measure_filters`'s results: a row per filter and joint."""
    rows = []
    for label, joints in results.items():
        for j, (name, m) in enumerate(joints.items()):
            unit = f" {units[j]}" if units else ""
            rows.append([label, name, fmt(m["mae_raw"], ".3g") + unit, fmt(m["mae_filtered"], ".3g") + unit,
                         fmt(1000 * m["lag_s"], ".0f") + " ms", fmt(1000 * m["lag_noise_free_s"], ".0f") + " ms"])
    head = ["filter", "joint", "MAE raw", "MAE filtered", "lag", "lag, noise-free input"]
    return "\n".join(md_table(head, rows))
