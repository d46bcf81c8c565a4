"""Each hyper-parameter of a task is stated once: in ``stage.task`` of its stage config. The
signature of the task's ``__init__`` reads it from there (``D[key]``), so a task built from
Python alone gets the values a stage run gets (conf/config.yaml's for keys wired to a root
setting)."""

from __future__ import annotations

import ast
import inspect
import textwrap

import pytest
from hydra.utils import get_class
from omegaconf import OmegaConf

from strasnet.paths import CONF_DIR

ROOT = OmegaConf.load(CONF_DIR / "config.yaml")
STAGES = [p.stem for p in sorted((CONF_DIR / "stage").glob("*.yaml"))
          if "_target_" in (OmegaConf.load(p).stage.get("task") or {})]
# Set by the runner or by setup_fit, or a config group's node: no value in the stage config.
NOT_HYPERPARAMETERS = {"regressor", "inpaint_ckpt", "backgroundizer", "physical_module", "dataset_name"}


def _task(stage: str):
    node = OmegaConf.load(CONF_DIR / "stage" / f"{stage}.yaml").stage.task
    raw = OmegaConf.to_container(node, resolve=False)
    return get_class(raw.pop("_target_")), raw


def _expected(value):
    """A stage config's value as the signature holds it: a root setting's value where it
    interpolates one, lists as tuples."""
    if isinstance(value, str) and value.startswith("${") and value[2:-1] in ROOT:
        value = ROOT[value[2:-1]]
    return tuple(value) if isinstance(value, list) else value


def test_the_stages_are_found():
    assert {"physical", "inpaint", "baseline", "bottleneck", "evaluate"} <= set(STAGES)


@pytest.mark.parametrize("stage", STAGES)
def test_signature_defaults_are_the_stage_configs_values(stage):
    cls, raw = _task(stage)
    params = inspect.signature(cls.__init__).parameters
    for key, value in raw.items():
        if key in NOT_HYPERPARAMETERS:
            continue
        assert key in params, f"{stage}.yaml: {key} is no parameter of {cls.__name__}"
        assert params[key].default == _expected(value), f"{cls.__name__}.{key}"
    defaulted = {k for k, p in params.items() if p.default is not inspect.Parameter.empty}
    assert defaulted - set(raw) - NOT_HYPERPARAMETERS == set(), f"{cls.__name__}: defaults absent from {stage}.yaml"


@pytest.mark.parametrize("stage", STAGES)
def test_no_signature_restates_a_value(stage):
    """Every default the stage config gives is written ``D["key"]`` in the signature, not as a
    second literal."""
    cls, raw = _task(stage)
    fn = ast.parse(textwrap.dedent(inspect.getsource(cls.__init__))).body[0]
    args = fn.args.args[-len(fn.args.defaults):] if fn.args.defaults else []
    defaults = dict(zip((a.arg for a in args), fn.args.defaults))
    for key in set(raw) - NOT_HYPERPARAMETERS:
        node = defaults[key]
        assert isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) and node.value.id == "D" \
            and ast.literal_eval(node.slice) == key, f"{cls.__name__}.{key}: {ast.unparse(node)}"


def test_the_regressors_base_has_no_defaults_of_its_own():
    from strasnet.tasks.regression import RegressionTask

    params = inspect.signature(RegressionTask.__init__).parameters.values()
    assert all(p.default is inspect.Parameter.empty for p in params)
