"""The paper's Table II (semi-synthetic results) and the accuracy benchmark's bar, read from
``conf/paper_table_ii.yaml`` (laid out like results.json's ``methods``)."""

from __future__ import annotations

from pathlib import Path

import yaml

from strasnet.paths import CONF_DIR

# Beside the primary configs, not in a folder: every folder of conf/ is a Hydra config group.
TABLE_II = CONF_DIR / "paper_table_ii.yaml"


def table_ii(path: str | Path = TABLE_II) -> dict:
    """``setting`` (what the paper trained on), ``methods`` (method -> instrument -> results key ->
    value) and ``bar`` (``ratio``: results key -> ratio to raw k_s; ``baselines``: methods to beat)."""
    path = Path(path)
    table = yaml.safe_load(path.read_text()) or {}
    missing = [k for k in ("setting", "methods", "bar") if k not in table]
    if missing:
        raise ValueError(f"{path}: missing {', '.join(missing)}")
    return table
