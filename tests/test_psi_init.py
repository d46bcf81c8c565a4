"""``stage.task.psi_init``: a regressor's fit starts from another regressor's psi (its averaged
weights, as validated), bit for bit; a file that holds no psi, or another psi, is refused with the
option and the file named; the protocol's ``ours_init`` starts ours from a baseline's chosen psi."""

from __future__ import annotations

import pytest
import torch

from strasnet.errors import UsageError
from strasnet.pipeline.protocol import ours_start
from strasnet.tasks.baseline import BaselineTask
from strasnet.tasks.bottleneck import BottleneckTask
from strasnet.tasks.checkpoint import CheckpointError, load_regressor, read_checkpoint

pytestmark = pytest.mark.filterwarnings("ignore")


def _task(cls, ckpt: str, **changes):
    """A task built as a fit would build it, from the hyper-parameters a checkpoint records."""
    hp = dict(read_checkpoint(ckpt)["hyper_parameters"])
    hp.update(changes)
    return cls(**hp)


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("cls, target", [(BottleneckTask, "ours"), (BaselineTask, "bsup_ks")])
def test_a_fit_starts_from_the_named_psi(tiny_runs, cls, target):
    source = tiny_runs["bsup_soft_ks"]["best_ckpt"]
    expected = load_regressor(source)[0].state_dict()  # the psi BSupSoftK_s validated (its EMA)
    cold = _task(cls, tiny_runs[target]["best_ckpt"], psi_init=None)
    cold.setup_fit()
    assert not _same(cold.psi.state_dict(), expected)  # its own initialisation otherwise
    warm = _task(cls, tiny_runs[target]["best_ckpt"], psi_init=source)
    warm.setup_fit()
    assert _same(warm.psi.state_dict(), expected)
    assert warm.hparams.psi_init == source  # recorded in what the fit writes


def test_a_file_without_a_psi_or_with_another_is_refused(tiny_runs):
    ckpt = tiny_runs["bsup_ks"]["best_ckpt"]
    inpaint = tiny_runs["inpaint"]["best_ckpt"]
    task = _task(BaselineTask, ckpt, psi_init=inpaint)
    with pytest.raises(CheckpointError, match=r"stage.task.psi_init=.*inpaint.* is an InpaintTask checkpoint; a regressor"):
        task.setup_fit()
    hp = read_checkpoint(ckpt)["hyper_parameters"]
    other = {**hp["regressor"], "head_hidden": [4, 4]}
    task = _task(BaselineTask, ckpt, regressor=other, psi_init=ckpt)
    with pytest.raises(CheckpointError, match=r"stage.task.psi_init=.*bsup_ks.*: its psi is not this fit's regressor"):
        task.setup_fit()


def test_the_protocol_names_a_baseline_or_nothing():
    assert ours_start({}) is None and ours_start({"ours_init": None}) is None
    assert ours_start({"ours_init": "bsup_soft_ks"}) == "bsup_soft_ks"
    with pytest.raises(UsageError, match="protocol.ours_init: expected null or one of bsup_ks, bsup_soft_ks, got 'oracle_k'"):
        ours_start({"ours_init": "oracle_k"})  # a ceiling that looked at k must not seed a method
