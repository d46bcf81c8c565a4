"""Timing one call (:func:`time_calls`): a warm-up, then the median of timed calls within a budget.

A warm-up of at least one call, continued up to ``warmup_s`` seconds (CUDA kernels, cuDNN's
algorithm search, the allocator's first blocks), then up to ``runs`` timed calls, stopping early
once ``budget_s`` seconds have been spent (at least one call). The median is robust to the spikes
other people's jobs cause on a shared machine. On CUDA every call is bracketed by
``torch.cuda.synchronize``.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import torch


def time_calls(
    fn: Callable[[], Any],
    device: str = "cpu",
    runs: int = 30,
    budget_s: float = 4.0,
    warmup_s: float = 0.5,
) -> dict[str, float | int]:
    """Warm up, then time ``fn`` up to ``runs`` times within ``budget_s`` seconds (at least once).

    Returns ``median_ms``, ``min_ms``, ``runs`` (timed calls) and ``warmup_calls``.
    """
    if runs < 1 or budget_s < 0 or warmup_s < 0:
        raise ValueError(f"time_calls: runs={runs} must be >= 1, budget_s={budget_s} and warmup_s={warmup_s} >= 0")
    cuda = torch.device(device).type == "cuda"
    sync = (lambda: torch.cuda.synchronize(device)) if cuda else (lambda: None)
    start, n_warm = time.perf_counter(), 0
    while n_warm < 1 or (time.perf_counter() - start < warmup_s and n_warm < 100):
        fn()
        sync()
        n_warm += 1
    times: list[float] = []
    while len(times) < runs and (not times or sum(times) < budget_s):
        sync()
        t0 = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t0)
    return {
        "median_ms": 1e3 * statistics.median(times),
        "min_ms": 1e3 * min(times),
        "runs": len(times),
        "warmup_calls": n_warm,
    }
