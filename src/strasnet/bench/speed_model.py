"""A model file to time the predict loop with: the CPU benchmark's bottleneck, random weights.

:func:`bench_model_file` writes what `strasnet export CKPT OUT.pt --with-decoder` writes for a
BottleneckTask composed as ``experiment=bench_cpu stage=bottleneck`` (conf/experiment/bench_cpu.yaml:
EfficientNet-Lite0 psi cut after block4, the analytic rho, phi of ``decoder_base`` /
``decoder_depth``, beta of the inpainting stage's ``base`` / ``depth`` / grid expansion, Gamma the
EfficientNet-Lite0 features) at ``size``. Its weights are random except Gamma's (the packaged
ImageNet file, as a fit loads it); psi is :func:`~strasnet.bench.speed_psi.settle`\\ d so that
its joints spread like a trained one's (instruments in view, at plausible places). Its numbers
are meaningless; its cost per frame is a trained model's.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import torch
from omegaconf import OmegaConf

from strasnet.bench.speed_psi import pattern_images, settle
from strasnet.hydra_app import compose_config
from strasnet.inference.model_file import export_model
from strasnet.robot.config import default_robot
from strasnet.tasks.bottleneck import BottleneckTask

SIZE = (128, 160)


def bench_task(size: tuple[int, int] = SIZE, seed: int = 0) -> BottleneckTask:
    """The BottleneckTask of ``experiment=bench_cpu stage=bottleneck`` at ``size`` (H, W), eval mode."""
    h, w = (int(v) for v in size)
    overrides = ["experiment=bench_cpu", "stage=bottleneck", "stage.task.inpaint_ckpt=none", f"data.image_size=[{h},{w}]"]
    cfg = compose_config("config", overrides)
    task_cfg = OmegaConf.to_container(cfg.stage.task, resolve=True)
    inpaint = OmegaConf.to_container(compose_config("config", ["experiment=bench_cpu", "stage=inpaint"]).stage.task,
                                     resolve=True)
    regressor = {**task_cfg["regressor"], "weights": None}  # random: settled below
    beta = {"base": inpaint["base"], "depth": inpaint["depth"], "grid": inpaint["grid"],
            "expansion": task_cfg["expansion"] or inpaint["expansion"],
            "uncertainty_samples": inpaint["uncertainty_samples"], "box_tolerance": float(cfg.tolerance),
            "box_levels": inpaint["box_levels"]}
    torch.manual_seed(seed)
    task = BottleneckTask(default_robot().to_dict(), [h, w], regressor=regressor, tolerance=float(cfg.tolerance),
                          physical=task_cfg["physical"], decoder_base=task_cfg["decoder_base"],
                          decoder_depth=task_cfg["decoder_depth"], perceptual_backbone=task_cfg["perceptual_backbone"],
                          perceptual_weights=task_cfg["perceptual_weights"], pixel_weight=task_cfg["pixel_weight"],
                          backgroundizer=beta)
    task.loss_r.load_pretrained()
    settle(task.model.psi, pattern_images(8, (h, w)))
    return task.eval()


def bench_model_file(out_path: str | Path, size: tuple[int, int] = SIZE, seed: int = 0) -> Path:
    """Write the model file (with the decoder part) of :func:`bench_task` to ``out_path``; returns it."""
    task = bench_task(size, seed)
    with tempfile.TemporaryDirectory(prefix="strasnet-bench-model-") as tmp:
        ckpt = Path(tmp) / "bench.ckpt"
        torch.save({"hyper_parameters": dict(task.hparams), "state_dict": task.state_dict(),
                    "strasnet": task.describe()}, ckpt)
        return export_model(ckpt, out_path, with_decoder=True)
