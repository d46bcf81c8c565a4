"""How a fit computes: Lightning's ``precision`` and the memory format of the convolutions.

``trainer.precision: auto`` (conf/trainer/default.yaml) is resolved by :func:`resolve_precision`
before the Trainer is built: ``bf16-mixed`` (bf16 autocast, float32 master weights) on a CPU with
native bf16 arithmetic (the ``avx512_bf16`` or ``amx_bf16`` flags), ``32-true`` everywhere else:
on a CPU without them torch emulates bf16 (a bf16 GEMM measured 5x slower than float32 on an
AVX-512 VNNI Xeon), and a GPU keeps what its trainer config says (``trainer=gpu``: 16-mixed; an
``auto`` that lands on a GPU stays 32-true, as before). A test run resolves ``auto`` to 32-true:
the evaluation measures the float32 model that is exported. Any other value (``32``, ``32-true``,
``bf16-mixed``, ``16-mixed``) is passed to Lightning as it is.

``trainer.channels_last: auto|true|false`` (:func:`resolve_channels_last`) converts the task's
convolution weights to channels_last when fitting starts (:class:`ChannelsLast`): psi, phi, beta's
inpainter, the perceptual network, a learned rho, whatever the task holds. ``auto`` turns it on
for a fit on the CPU, in float32 as in bf16 (oneDNN's convolutions run faster on channels_last:
the bottleneck's float32 step took about three quarters of its contiguous time, measured in
docs/networks.md, "Training speed"), and leaves GPUs as they were.
"""

from __future__ import annotations

from collections.abc import Sequence

import lightning as L
import torch

from strasnet.errors import UsageError

AUTO = "auto"
NATIVE_BF16 = "bf16-mixed"
FLOAT32 = "32-true"


def _on_cpu(accelerator: str, cuda_available: bool) -> bool:
    return accelerator == "cpu" or (accelerator == AUTO and not cuda_available)


def resolve_precision(
    requested: str | int, accelerator: str, cuda_available: bool, bf16_flags: Sequence[str], testing: bool = False
) -> tuple[str | int, str]:
    """``(precision for the Trainer, why)``: ``auto`` as the module docstring says, else ``requested``.

    ``bf16_flags``: the CPU's native bf16 features (``inference.runtime.cpu_bf16_flags()``)."""
    if str(requested) != AUTO:
        return requested, f"trainer.precision={requested} as given"
    if testing:
        return FLOAT32, "trainer.precision=auto: a test measures the float32 model"
    if not _on_cpu(str(accelerator), cuda_available):
        return FLOAT32, f"trainer.precision=auto on accelerator {accelerator}: 32-true (trainer=gpu sets 16-mixed)"
    if bf16_flags:
        return NATIVE_BF16, f"trainer.precision=auto: this CPU has native bf16 ({', '.join(bf16_flags)})"
    return FLOAT32, ("trainer.precision=auto: this CPU has no native bf16 (no avx512_bf16 / amx_bf16 flag), "
                     "torch would emulate it, several times slower than float32")


def resolve_channels_last(requested: str | bool, accelerator: str, cuda_available: bool) -> tuple[bool, str]:
    """``(convert to channels_last, why)``: ``auto`` is on for a fit on the CPU, off on a GPU."""
    value = str(requested).lower()
    if value in ("true", "false"):
        return value == "true", f"trainer.channels_last={value} as given"
    if value != AUTO:
        raise UsageError(f"trainer.channels_last={requested}: expected auto, true or false")
    if _on_cpu(str(accelerator), cuda_available):
        return True, "trainer.channels_last=auto on the CPU: oneDNN's convolutions are faster on it"
    return False, f"trainer.channels_last=auto on accelerator {accelerator}: off, as before"


class ChannelsLast(L.Callback):
    """Converts every 4-D parameter and buffer of the task to channels_last when fitting starts.

    After the task's ``setup`` (which builds the frozen stages a bottleneck reads) and the
    optimisers (which hold the same Parameter objects: ``Module.to`` replaces their data in
    place). A checkpoint then stores channels_last tensors; loading one into a contiguous module
    copies the values (``load_state_dict``), so the files stay interchangeable."""

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        pl_module.to(memory_format=torch.channels_last)
