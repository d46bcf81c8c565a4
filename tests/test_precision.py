"""trainer.precision=auto and trainer.channels_last (tasks/precision.py, train.trainer_numerics): the
choice follows the CPU's bf16 flags (mocked here), explicit values pass, and what changes the
numbers (autocast around the renderer, channels_last weights) leaves the results as they were."""

from __future__ import annotations

import logging

import pytest
import torch
from torch import nn

import strasnet.train as train
from strasnet.errors import UsageError
from strasnet.hydra_app import compose_config
from strasnet.inference.runtime import cpu_bf16_flags
from strasnet.render.soft import SoftRenderer
from strasnet.robot.config import default_robot
from strasnet.tasks.precision import ChannelsLast, resolve_channels_last, resolve_precision

NO_BF16 = "processor\t: 0\nflags\t\t: fpu sse2 avx2 avx512f avx512_vnni\n"
AMX = "processor\t: 0\nflags\t\t: fpu avx512f avx512_bf16 amx_tile amx_bf16 amx_int8\n"


@pytest.mark.parametrize("cpuinfo, flags", [(NO_BF16, []), (AMX, ["avx512_bf16", "amx_bf16"])])
def test_bf16_flags_are_read_from_cpuinfo(tmp_path, cpuinfo, flags):
    (tmp_path / "cpuinfo").write_text(cpuinfo)
    assert cpu_bf16_flags(tmp_path / "cpuinfo") == flags
    assert cpu_bf16_flags(tmp_path / "missing") == []


@pytest.mark.parametrize(
    "requested, accelerator, cuda, flags, testing, expected",
    [
        ("auto", "cpu", False, [], False, "32-true"),  # emulated bf16: slower than float32
        ("auto", "cpu", False, ["amx_bf16"], False, "bf16-mixed"),
        ("auto", "auto", False, ["avx512_bf16"], False, "bf16-mixed"),  # auto accelerator, no GPU: the CPU
        ("auto", "auto", True, ["amx_bf16"], False, "32-true"),  # lands on a GPU: as before
        ("auto", "gpu", True, ["amx_bf16"], False, "32-true"),
        ("auto", "cpu", False, ["amx_bf16"], True, "32-true"),  # a test measures the float32 model
        ("32", "cpu", False, ["amx_bf16"], False, "32"),  # explicit values pass as given
        ("bf16-mixed", "cpu", False, [], False, "bf16-mixed"),
        ("16-mixed", "gpu", True, [], False, "16-mixed"),
    ],
)
def test_precision_auto_follows_the_cpu(requested, accelerator, cuda, flags, testing, expected):
    chosen, why = resolve_precision(requested, accelerator, cuda, flags, testing)
    assert chosen == expected and why and "\n" not in why


def test_channels_last_auto_is_on_for_the_cpu_only():
    assert resolve_channels_last("auto", "cpu", False)[0] is True
    assert resolve_channels_last("auto", "auto", False)[0] is True
    assert resolve_channels_last("auto", "auto", True)[0] is False
    assert resolve_channels_last("auto", "gpu", True)[0] is False
    assert resolve_channels_last(True, "gpu", True)[0] is True  # Hydra gives a bool
    assert resolve_channels_last("false", "cpu", False)[0] is False
    with pytest.raises(UsageError, match="trainer.channels_last"):
        resolve_channels_last("sometimes", "cpu", False)


@pytest.mark.parametrize("flags", [[], ["amx_bf16"]])
def test_the_runner_resolves_the_config_and_says_why(monkeypatch, caplog, flags):
    monkeypatch.setattr(train, "cpu_bf16_flags", lambda: flags)
    cfg = compose_config("config", ["stage=baseline", "trainer=cpu"])
    with caplog.at_level(logging.INFO, logger="strasnet"):
        tcfg, channels_last = train.trainer_numerics(cfg)
    assert tcfg.precision == ("bf16-mixed" if flags else "32-true") and channels_last is True
    assert "channels_last" not in tcfg  # not a Trainer argument
    (line,) = [r.getMessage() for r in caplog.records if r.getMessage().startswith("precision")]
    assert ("native bf16 (amx_bf16)" if flags else "no native bf16") in line
    assert train.trainer_numerics(cfg, testing=True)[0].precision == "32-true"
    gpu = compose_config("config", ["stage=baseline", "trainer=gpu"])
    gpu_cfg, gpu_cl = train.trainer_numerics(gpu)
    assert gpu_cfg.precision == "16-mixed" and gpu_cl is False  # the GPU configs as they were
    explicit = compose_config("config", ["stage=baseline", "trainer=cpu", "trainer.precision=32"])
    assert train.trainer_numerics(explicit)[0].precision == 32


def test_the_renderer_ignores_autocast():
    robot = default_robot()
    renderer = SoftRenderer(robot, 24, 32)
    k = robot.joints.denormalise(torch.rand(3, robot.n_joints, generator=torch.Generator().manual_seed(0)))
    ref = renderer(k)
    with torch.autocast("cpu", dtype=torch.bfloat16):  # the forward kinematics has matmuls
        soft, hard = renderer(k), renderer.hard(k)
        from_bf16 = renderer(k.bfloat16())  # psi's output under autocast: computed in float32
    assert soft.dtype == torch.float32 and torch.equal(soft, ref) and torch.equal(hard, renderer.hard(k))
    assert from_bf16.dtype == torch.float32 and torch.equal(from_bf16, renderer(k.bfloat16().float()))


def test_channels_last_weights_give_the_same_outputs_and_interchangeable_checkpoints():
    torch.manual_seed(0)
    net = nn.Sequential(nn.Conv2d(3, 8, 3, padding=1), nn.BatchNorm2d(8), nn.ReLU(), nn.Conv2d(8, 4, 3, padding=1))
    x = torch.rand(2, 3, 16, 20)
    ref = net(x)
    ChannelsLast().on_fit_start(None, net)
    assert net[0].weight.is_contiguous(memory_format=torch.channels_last)
    assert torch.allclose(net(x), ref, atol=1e-5)
    fresh = nn.Sequential(nn.Conv2d(3, 8, 3, padding=1), nn.BatchNorm2d(8), nn.ReLU(), nn.Conv2d(8, 4, 3, padding=1))
    fresh.load_state_dict(net.state_dict())
    assert fresh[0].weight.is_contiguous() and torch.allclose(fresh(x), ref, atol=1e-5)
