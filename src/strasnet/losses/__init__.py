"""Losses: perceptual reconstruction L_r, the inpainting loss, and (``soft_mse``) the soft MSE L_a.

Import the submodules directly; the names below are re-exported for convenience.
"""

from strasnet.losses.inpaint import InpaintingLoss
from strasnet.losses.perceptual import PerceptualLoss

__all__ = ["InpaintingLoss", "PerceptualLoss"]
