"""Each task's hyper-parameter defaults, read from its stage config: ``stage.task`` of
``conf/stage/<stage>.yaml`` is the one place that states them.

A stage run gets every value from its composed config (where `key=value` overrides and
experiments change them); a task built from Python alone (a test, a benchmark, a checkpoint
whose hyper-parameters predate a key) gets the same values through its signature, whose
defaults are ``stage_defaults(<stage>)[key]``. A key the stage config wires to a root setting
(``tolerance: ${tolerance}``) defaults to that setting's value in ``conf/config.yaml``; one it
wires to a config group (``regressor: ${regressor}``) or leaves ``???`` has no value here.
"""

from __future__ import annotations

from functools import cache
from typing import Any

from omegaconf import OmegaConf
from omegaconf.errors import InterpolationResolutionError

from strasnet.paths import CONF_DIR


@cache
def _stage_task(stage: str):
    root = OmegaConf.load(CONF_DIR / "config.yaml")  # the root settings the stages interpolate
    return OmegaConf.merge(root, OmegaConf.load(CONF_DIR / "stage" / f"{stage}.yaml")).stage.task


def stage_defaults(stage: str) -> dict[str, Any]:
    """``{key: value}`` of ``stage.task`` in ``conf/stage/<stage>.yaml`` (lists as tuples), without
    ``_target_``, ``???`` and interpolations of config groups."""
    node, out = _stage_task(stage), {}
    for key in node:
        if key == "_target_" or OmegaConf.is_missing(node, key):
            continue
        try:
            value = node[key]
            out[key] = OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value
        except InterpolationResolutionError:  # a config group's node, e.g. ${regressor}
            continue
        if isinstance(out[key], list):
            out[key] = tuple(out[key])
    return out
