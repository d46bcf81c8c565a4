"""Choose VTK's off-screen OpenGL back end before VTK is imported, and check that it works.

VTK 9.4+ wheels carry three OpenGL window classes and pick one at run time from the environment
variable ``VTK_DEFAULT_OPENGL_WINDOW``: X (``vtkXOpenGLRenderWindow``), EGL (``vtkEGLRenderWindow``)
and OSMesa (``vtkOSOpenGLRenderWindow``). Left alone on a machine with no X server, VTK first tries
X, prints "bad X server connection" and only then falls back. We render off screen only, so we ask
for EGL directly (Mesa's surfaceless EGL on CPU machines, the vendor's EGL on GPU machines), and
for OSMesa where libEGL is missing or the EGL window cannot give an OpenGL context. A value the
user exported is respected. The Debian packages are listed in ``scripts/install-system-deps.sh``.
"""

from __future__ import annotations

import ctypes.util
import os

ENV = "VTK_DEFAULT_OPENGL_WINDOW"
EGL = "vtkEGLRenderWindow"
OSMESA = "vtkOSOpenGLRenderWindow"


def preferred_backends() -> list[str]:
    """Window classes to try, best first; the user's choice (if any) comes first."""
    order = []
    user = os.environ.get(ENV)
    if user:
        order.append(user)
    if ctypes.util.find_library("EGL"):
        order.append(EGL)
    if ctypes.util.find_library("OSMesa"):
        order.append(OSMESA)
    if not order:  # let VTK decide (it may still find a library the loader path hides)
        order.append(EGL)
    return list(dict.fromkeys(order))


def configure_environment() -> None:
    """Set ``VTK_DEFAULT_OPENGL_WINDOW`` to the first candidate unless the user already has."""
    os.environ.setdefault(ENV, preferred_backends()[0])


configure_environment()

# torchvision's C extension must be loaded before an OpenGL context exists: importing it after
# Mesa's EGL has rendered a frame crashes the process (segmentation fault, seen with VTK 9.7,
# Mesa EGL and torchvision 0.29). Loading it first costs nothing; every stage uses it anyway.
import torchvision  # noqa: E402, F401

# Only the modules needed (``import vtk`` would load all of VTK, three times slower); the OpenGL2
# module registers the OpenGL implementations of the rendering classes.
import vtkmodules.vtkRenderingOpenGL2  # noqa: E402, F401  (after the environment is set)
from vtkmodules.vtkRenderingCore import vtkRenderWindow  # noqa: E402


def make_render_window():
    """An off-screen ``vtkRenderWindow`` that really has an OpenGL context.

    The window class is read from the environment when the window is created, so a failing
    back end can be swapped for the next one without re-importing VTK.
    """
    errors = []
    for backend in preferred_backends():
        os.environ[ENV] = backend
        window = vtkRenderWindow()
        window.SetOffScreenRendering(1)
        if window.GetClassName() == backend and window.SupportsOpenGL():
            return window
        errors.append(f"{backend} -> {window.GetClassName()}")
        window.Finalize()
    raise RuntimeError(
        "strasnet.render: no off-screen OpenGL context could be created "
        f"(tried {', '.join(errors)}). Install the Mesa packages listed in "
        "scripts/install-system-deps.sh (libegl1 libgl1-mesa-dri libosmesa6) or export "
        f"{ENV}=vtkEGLRenderWindow / vtkOSOpenGLRenderWindow."
    )
