"""InpaintTask: train the backgroundizer's partial-convolution inpainting network.

Paper section II-B / IV-A: trained on background-only images, the holes being the expanded
masks (``expansion``: the paper's grid, or a union over k_s's uncertainty, see
:mod:`strasnet.models.backgroundizer`) of random kinematics (``BackgroundsDataModule`` draws them
with the k_s noise model so they look like the masks seen later). Validation and test compare the inpainted holes with the
true background (hole L1, PSNR and SSIM of the composed image) and, as a reference that needs
no training, with OpenCV's Telea inpainting of the same holes.
"""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np
import torch
from torchmetrics import MeanMetric, MetricCollection
from torchmetrics.image import PeakSignalNoiseRatio, StructuralSimilarityIndexMeasure

from strasnet.errors import UsageError
from strasnet.evaluation.tables import fmt, md_table
from strasnet.losses.inpaint import InpaintingLoss
from strasnet.losses.perceptual import PerceptualLoss
from strasnet.losses.soft_mse import tolerance_per_joint
from strasnet.models.backgroundizer import Backgroundizer, expansion_options
from strasnet.models.inpaint import PartialConvUNet
from strasnet.tasks.base import BaseTask
from strasnet.tasks.defaults import stage_defaults

D = stage_defaults("inpaint")  # conf/stage/inpaint.yaml: the hyper-parameters' one source


def telea_inpaint(image: torch.Tensor, hole: torch.Tensor, radius: int = 3) -> torch.Tensor:
    """OpenCV's Telea inpainting of a batch (B, 3, H, W) in [0, 1] with holes (B, 1, H, W)."""
    out = []
    for img, m in zip(image.detach().cpu(), hole.detach().cpu()):
        u8 = (img.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        mask = (m[0].numpy() > 0.5).astype(np.uint8)
        res = cv2.inpaint(np.ascontiguousarray(u8), mask, radius, cv2.INPAINT_TELEA)
        out.append(torch.from_numpy(res).permute(2, 0, 1).float() / 255)
    return torch.stack(out).to(image.device)


def _image_metrics(prefix: str) -> MetricCollection:
    return MetricCollection(
        {
            "hole_l1": MeanMetric(),
            "psnr": PeakSignalNoiseRatio(data_range=1.0),
            "ssim": StructuralSimilarityIndexMeasure(data_range=1.0),
        },
        prefix=prefix,
    )


class InpaintTask(BaseTask):
    stage = "inpaint"

    def __init__(
        self,
        robot: dict,
        image_size: Sequence[int],
        base: int = D["base"],
        depth: int = D["depth"],
        lr: float = D["lr"],
        grid: Sequence[int] = D["grid"],
        expansion: str = D["expansion"],
        uncertainty_samples: int = D["uncertainty_samples"],
        box_tolerance: float | Sequence[float] = D["box_tolerance"],
        box_tolerance_unit: str = D["box_tolerance_unit"],
        box_levels: int = D["box_levels"],
        perceptual_backbone: str = D["perceptual_backbone"],
        perceptual_weights: str | None = D["perceptual_weights"],
        w_valid: float = D["w_valid"],
        w_hole: float = D["w_hole"],
        w_perceptual: float = D["w_perceptual"],
        w_style: float = D["w_style"],
        w_tv: float = D["w_tv"],
    ):
        super().__init__(robot, image_size)
        self.save_hyperparameters()
        if box_tolerance_unit != "range":  # recorded in normalised units, one per joint, as beta reads it
            if not isinstance(box_tolerance, (int, float)):
                raise UsageError(f"stage.task.box_tolerance_unit={box_tolerance_unit} takes a scalar box_tolerance")
            t = tolerance_per_joint(float(box_tolerance), box_tolerance_unit, self.robot.joints)
            self.hparams.update(box_tolerance=t.tolist(), box_tolerance_unit="range")
        inpainter = PartialConvUNet(in_channels=3, base=base, depth=depth)
        self.backgroundizer = Backgroundizer(self.robot, self.image_size, inpainter,
                                             **expansion_options(self.hparams))
        needs_features = w_perceptual > 0 or w_style > 0
        perceptual = (
            PerceptualLoss(backbone=perceptual_backbone, weights=perceptual_weights, defer_weights=True)
            if needs_features
            else None
        )
        self.loss_fn = InpaintingLoss(
            perceptual, valid=w_valid, hole=w_hole, perceptual_weight=w_perceptual, style=w_style, tv=w_tv
        )
        self.val_metrics = _image_metrics("val/")
        self.test_metrics = _image_metrics("test/")
        self.test_telea = _image_metrics("test/telea_")

    def setup_fit(self) -> None:
        if self.loss_fn.perceptual is not None:
            self.loss_fn.perceptual.load_pretrained()

    @property
    def inpainter(self) -> PartialConvUNet:
        return self.backgroundizer.inpainter

    def _step(self, batch: dict) -> tuple[dict, torch.Tensor, torch.Tensor]:
        image = batch["image"]
        hole = self.backgroundizer.hole_mask(batch["ks"])
        out = self.inpainter(image, hole)
        return self.loss_fn(out, image, hole), out, hole

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        terms, _, _ = self._step(batch)
        n = batch["image"].shape[0]
        for k, v in terms.items():
            self.log(f"train/{k}", v, prog_bar=k == "loss", on_step=k == "loss", on_epoch=True, batch_size=n)
        return terms["loss"]

    def _update(self, metrics: MetricCollection, composed: torch.Tensor, image: torch.Tensor, hole: torch.Tensor):
        area = hole.sum((1, 2, 3)).clamp(min=1) * 3
        hole_l1 = ((composed - image).abs() * hole).sum((1, 2, 3)) / area  # (B,) mean over hole pixels
        metrics["hole_l1"].update(hole_l1)
        metrics["psnr"].update(composed, image)
        metrics["ssim"].update(composed, image)

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        terms, out, hole = self._step(batch)
        self.log("val/loss", terms["loss"], prog_bar=True, sync_dist=True, batch_size=out.shape[0])
        composed = self.inpainter.compose(batch["image"], out, hole).clamp(0, 1)
        self._update(self.val_metrics, composed, batch["image"], hole)
        if batch_idx == 0:
            masked = batch["image"] * (1 - hole)
            self.log_image_grid("val/image_hole_masked_xb", [batch["image"], hole, masked, composed])

    def on_validation_epoch_end(self) -> None:
        self.log_dict(self.val_metrics.compute(), prog_bar=False)
        self.val_metrics.reset()

    def test_step(self, batch: dict, batch_idx: int) -> None:
        _, out, hole = self._step(batch)
        image = batch["image"]
        self._update(self.test_metrics, self.inpainter.compose(image, out, hole).clamp(0, 1), image, hole)
        self._update(self.test_telea, telea_inpaint(image, hole), image, hole)

    def on_test_epoch_end(self) -> None:
        ours = {k.removeprefix("test/"): float(v) for k, v in self.test_metrics.compute().items()}
        telea = {k.removeprefix("test/telea_"): float(v) for k, v in self.test_telea.compute().items()}
        self.test_metrics.reset()
        self.test_telea.reset()
        self.log_dict({f"test/{k}": v for k, v in ours.items()})
        results = {
            "stage": "inpaint",
            "image_size": list(self.image_size),
            "grid": list(self.backgroundizer.grid),
            "expansion": self.backgroundizer.expansion,
            "perceptual": self.hparams.perceptual_backbone if self.loss_fn.perceptual else "none",
            "methods": {"partial_conv_unet": ours, "opencv_telea": telea},
        }
        table = md_table(
            ["method", "hole L1", "PSNR dB", "SSIM"],
            ([name, fmt(m["hole_l1"], ".4f"), fmt(m["psnr"], ".2f"), fmt(m["ssim"], ".3f")]
             for name, m in results["methods"].items()),
        )
        md = (
            "# Backgroundizer (beta) on held-out backgrounds\n\n"
            f"Image size {self.image_size[0]} x {self.image_size[1]}, holes: the {results['expansion']} "
            f"expansion (grid {self.backgroundizer.grid[0]} x {self.backgroundizer.grid[1]}) of masks "
            "of random kinematics. Hole L1 is the mean absolute error over hole pixels; PSNR and SSIM "
            "are on the composed image.\n\n" + "\n".join(table) + "\n"
        )
        self.write_results(results, md)

    def configure_optimizers(self):
        return torch.optim.Adam(self.inpainter.parameters(), lr=self.hparams.lr)
