"""Networks of the pipeline: partial-conv inpainting (beta), learned physical module (rho),
regressor (psi) and decoder (phi), and the pretrained-weights lookup they share.

Import the submodules directly (``from strasnet.models.inpaint import PartialConvUNet``); the
names below are the frozen-stage networks, re-exported for convenience.
"""

from strasnet.models.inpaint import PartialConvUNet
from strasnet.models.partial_conv import PartialConv2d
from strasnet.models.physical import PhysicalModule
from strasnet.models.pretrained import PretrainedWeightsNotFound, resolve_weights

__all__ = ["PartialConv2d", "PartialConvUNet", "PhysicalModule", "PretrainedWeightsNotFound", "resolve_weights"]
