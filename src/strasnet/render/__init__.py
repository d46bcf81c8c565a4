"""Renderers of the robot's instruments: the VTK reference and the differentiable soft rasteriser.

``ReferenceRenderer`` (``reference.py``): shaded RGB, per-instrument masks and coverage, off-screen
VTK; the dataset generator's renderer. ``SoftRenderer`` (``soft.py``): masks only, analytic, in
torch, differentiable in the joints; a drop-in physical module. Both draw the same capsules and
agree to a mean IoU of about 0.998 (tests/test_render_soft.py).

Names are loaded on first use, so that training code using only the soft renderer never imports
VTK (and never needs an OpenGL library).
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "ReferenceRenderer": "strasnet.render.reference",
    "RenderOutput": "strasnet.render.reference",
    "SoftRenderer": "strasnet.render.soft",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'strasnet.render' has no attribute {name!r}")
