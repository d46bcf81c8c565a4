"""ADAPTER (one place, to switch at merge): the two functions the speed benchmark calls that live
in other modules, imported where those modules are present.

- :func:`check_backends`: ``strasnet.inference.acceptance.check_backends`` (the accuracy check of
  each backend on a trained model's test split; its result's shape is that module's);
- :func:`bench_model_file`: ``strasnet.bench.speed_model.bench_model_file`` (the CPU benchmark's
  model file at a size, with its decoder: the overlay goal's model).

At merge: import both directly where they are used (``bench.speed_check``, ``bench.speed``) and
remove this file. Until then an absent module is a :class:`Pending` error the benchmark reports
(the check's backends then do not count; no overlay loop is timed).
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any


class Pending(RuntimeError):
    """The module that holds the function is not in this checkout."""


def check_backends(model: str | Path, data: str | Path, split: str = "test", backends: Any = None,
                   int8: str | Path | None = None, frames: int | None = None, device: str = "cpu",
                   log: Any = None) -> dict[str, Any]:
    """``strasnet.inference.acceptance.check_backends``; ``device`` is passed on where that
    function takes one (else a check asked for off the CPU is :class:`Pending`)."""
    try:
        from strasnet.inference.acceptance import check_backends as check
    except ImportError as e:
        raise Pending(f"strasnet.inference.acceptance is not here ({e})") from e
    kwargs: dict[str, Any] = {"split": split, "backends": backends, "int8": int8, "frames": frames, "log": log}
    if "device" in inspect.signature(check).parameters:
        kwargs["device"] = device
    elif device != "cpu":
        raise Pending(f"strasnet.inference.acceptance.check_backends takes no device: no check on {device}")
    return check(model, data, **kwargs)


def bench_model_file(out_path: str | Path, size: tuple[int, int] = (128, 160)) -> Path:
    """``strasnet.bench.speed_model.bench_model_file``."""
    try:
        from strasnet.bench.speed_model import bench_model_file as make
    except ImportError as e:
        raise Pending(f"strasnet.bench.speed_model is not here ({e})") from e
    return make(out_path, size=size)
