"""Writing result files: every ``<name>.json`` + ``<name>.md`` pair of the project (a test run's
results, a benchmark's report, a sweep or cv summary) goes through :func:`write_pair`, and every
lone JSON result (``fit.json``, ``predictions.json``, ...) through :func:`write_json`.

One JSON style everywhere: two-space indent, a final newline, keys in the order given, and a
non-finite float (NaN, +-inf) written as ``null`` (JSON has no NaN; a reader sees "no value").
Both files are written atomically (:func:`strasnet.paths.write_atomically`): a killed write leaves
the old file or none, never half of one.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from strasnet.paths import write_texts


def _plain(value: Any) -> Any:
    """``value`` with non-finite floats as None and numpy / torch scalars and arrays as Python ones."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k if isinstance(k, str) else str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    tolist = getattr(value, "tolist", None)  # numpy / torch scalars and arrays
    if callable(tolist):
        return _plain(tolist())
    return value


def json_text(data: Any) -> str:
    """``data`` as the project's JSON text (see the module's docstring)."""
    return json.dumps(_plain(data), indent=2, allow_nan=False) + "\n"


def write_json(path: str | os.PathLike, data: Any) -> Path:
    """``data`` to ``path`` as :func:`json_text`, atomically (its folder made if needed)."""
    return write_texts({path: json_text(data)})[0]


def write_pair(out_dir: str | os.PathLike, name: str, data: Any, markdown: str) -> tuple[Path, Path]:
    """``OUT_DIR/<name>.json`` (``data`` as :func:`json_text`) and ``OUT_DIR/<name>.md``
    (``markdown``, ending in one newline), each written atomically; returns both paths."""
    if not name or Path(name).name != name:
        raise ValueError(f"a result name is a file name without folders, got {name!r}")
    out = Path(out_dir)
    md = markdown if markdown.endswith("\n") else markdown + "\n"
    json_path, md_path = write_texts({out / f"{name}.json": json_text(data), out / f"{name}.md": md})
    return json_path, md_path
