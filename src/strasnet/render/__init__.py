"""Renderers of the robot's instruments, and the geometry of their masks.

``ReferenceRenderer`` (``reference.py``, its VTK scene in ``vtk_scene.py``): shaded RGB,
per-instrument masks and coverage, off-screen VTK; the dataset generator's renderer.
``SoftRenderer`` (``soft.py``): masks only, analytic, in torch, differentiable in the joints; a
drop-in physical module. Both draw the same capsules (``tube_mesh.py``) and agree to a mean IoU
of about 0.998 (tests/test_render_soft.py). ``grid.py`` expands a mask to the grid cells it
touches (the backgroundizer's holes).

The renderers are loaded on first use (``__getattr__``): VTK is a heavy optional dependency that
needs an OpenGL library, and training code using only the soft renderer must never import it.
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
