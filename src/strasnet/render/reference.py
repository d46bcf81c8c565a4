"""The reference renderer: shaded RGB and per-instrument masks of the robot, off-screen with VTK.

This is the renderer of the dataset generator (the target the physical module imitates). Each
instrument is drawn as capsules (a tube of radius d / 2 per section, closed by hemispheres) along
the centre line of ``forward_kinematics``, seen by a VTK camera whose projection matrix is built
from the intrinsics, so that a 3-D point lands on the pixel ``strasnet.robot.camera.project``
gives (pixel centres at integer coordinates, as ``cv2.projectPoints``). The VTK pieces (camera,
meshes, lights) are in ``vtk_scene.py``.

One off-screen window is created once and reused for every frame (about 1 ms of Python per
frame besides OpenGL). It holds viewports that are rendered and read back together:

* a shaded pane (every instrument, Phong materials from ``appearance.py``, a light at the
  camera), ``supersample`` times larger than the output and box-filtered down, so edges are
  anti-aliased and ``alpha`` is the coverage;
* one flat, unlit pane per instrument, in a column on the right, without anti-aliasing: a pixel
  is in an instrument's mask iff its centre falls inside that instrument's silhouette (what
  OpenGL's rasterisation rule gives), so masks are exact at pixel centres.

Masks are silhouettes of each instrument on its own: where two instruments cross, both masks
are True (they may overlap). This matches the soft rasteriser and the paper's per-instrument
physical module; the occlusion-aware label of a pixel is the nearer instrument, which the shaded
image shows.

``rgb`` is premultiplied by coverage on a black background: composite with
``rgb + (1 - alpha) * background``.

With ``distortion=True`` the scene is rendered undistorted on a canvas large enough to hold the
preimage of every output pixel and remapped with OpenCV so that pixels match
``project(..., distortion=True)`` (the canvas and the maps: ``distortion.distortion_canvas``);
output pixels with no preimage inside the lens model's fold radius are black and outside every
mask. The mask panes are then rendered up to 4 times finer than the canvas (at least 512 rows) and read bilinearly at each
pixel's preimage, thresholded at one half, which puts mask edges within a small fraction of a
pixel of the exact ones (mean IoU with the exact soft rasteriser 0.99 at 96 x 128).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from strasnet.render.appearance import STRAS_LOOK, Appearance, Material
from strasnet.render.distortion import distortion_canvas
from strasnet.render.offscreen import make_render_window  # sets VTK's OpenGL back end first
from strasnet.render.tube_mesh import capsule_topology, capsule_vertices, centreline_tangents, transported_frames
from strasnet.render.vtk_scene import CapsuleMesh, add_lights, opengl_projection, vtk_camera
from strasnet.robot.config import Camera, Robot
from strasnet.robot.kinematics import forward_kinematics

from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkCommonCore import vtkUnsignedCharArray
from vtkmodules.vtkRenderingCore import vtkRenderer

__all__ = ["ReferenceRenderer", "RenderOutput", "opengl_projection"]


@dataclass
class RenderOutput:
    """One frame (or a batch, with a leading B dimension on every array).

    rgb:   (H, W, 3) uint8, shaded instruments premultiplied on black
    masks: (I, H, W) bool, one silhouette per instrument (may overlap)
    alpha: (H, W) float32 in [0, 1], coverage of all instruments together
    """

    rgb: np.ndarray
    masks: np.ndarray
    alpha: np.ndarray


class ReferenceRenderer:
    """Off-screen VTK renderer of a robot's instruments for images of ``height x width``.

    ``supersample`` sets the anti-aliasing of the shaded image (and the coverage ``alpha``); masks
    are always sampled at pixel centres. ``sides`` is the number of polygon sides of a tube.
    """

    def __init__(
        self,
        robot: Robot,
        height: int,
        width: int,
        distortion: bool = False,
        supersample: int = 2,
        sides: int = 32,
        appearance: Appearance = STRAS_LOOK,
    ):
        if height < 1 or width < 1:
            raise ValueError(f"ReferenceRenderer: image size must be positive, got {height} x {width}")
        if supersample < 1:
            raise ValueError(f"ReferenceRenderer: supersample must be >= 1, got {supersample}")
        self.robot = robot
        self.height, self.width = int(height), int(width)
        self.camera = robot.camera.resized(self.height, self.width)
        self.distortion = bool(distortion)
        self.supersample = int(supersample)
        self.appearance = appearance
        # With distortion the scene is drawn undistorted on a padded canvas, then remapped.
        canvas = distortion_canvas(self.camera) if self.distortion else None
        self._canvas = canvas.camera if canvas else self.camera
        self._mask_scale = canvas.mask_scale if canvas else 1
        self._maps = canvas.maps if canvas else {}
        self._build_meshes(sides)
        self._build_window()

    # ----------------------------------------------------------------------------- set-up
    def _build_meshes(self, sides: int) -> None:
        """Per instrument: one mesh per material group of sections (same topology every frame)."""
        probe = forward_kinematics(torch.zeros(self.robot.n_joints, dtype=torch.float64), self.robot)
        section = probe.section.numpy()
        self._section = section
        self._meshes: list[list[tuple[CapsuleMesh, Material, np.ndarray]]] = []
        for i, inst in enumerate(self.robot.instruments):
            groups: dict[Material, list[int]] = {}
            for j, sec in enumerate(inst.sections):
                groups.setdefault(self.appearance.material(sec.name), []).append(j)
            meshes = []
            for material, secs in groups.items():
                topo = capsule_topology(section[i], tuple(secs), sides=sides)
                radius = np.array([inst.sections[j].diameter / 2 for j in secs])
                meshes.append((CapsuleMesh(topo), material, radius))
            self._meshes.append(meshes)

    def _build_window(self) -> None:
        """One window: the shaded pane on the left, the instruments' flat panes in a column."""
        canvas, n_inst = self._canvas, len(self.robot.instruments)
        ss, ms = self.supersample, self._mask_scale
        shaded_cam, mask_cam = _scaled(canvas, ss), _scaled(canvas, ms)
        self._win_w = shaded_cam.width + mask_cam.width
        self._win_h = max(shaded_cam.height, n_inst * mask_cam.height)
        win = make_render_window()
        win.SetMultiSamples(0)
        win.SetAlphaBitPlanes(1)
        win.SetSize(self._win_w, self._win_h)
        self._window = win

        shaded = self._add_pane(0, 0, shaded_cam)
        shaded.SetBackgroundAlpha(0.0)
        add_lights(shaded, self.appearance.lighting)
        for meshes in self._meshes:
            for mesh, material, _ in meshes:
                shaded.AddActor(mesh.actor(material))
        self._panes = [(0, 0, shaded_cam.height, shaded_cam.width)]  # (row0, col0, h, w), top-down
        for i, meshes in enumerate(self._meshes):
            y0 = i * mask_cam.height
            pane = self._add_pane(y0, shaded_cam.width, mask_cam)
            for mesh, _, _ in meshes:
                pane.AddActor(mesh.actor(None))
            self._panes.append((y0, shaded_cam.width, mask_cam.height, mask_cam.width))
        self._pixels = vtkUnsignedCharArray()

    def _add_pane(self, row0: int, col0: int, camera: Camera) -> vtkRenderer:
        """A renderer on the window's pixels [row0, row0 + h) x [col0, col0 + w) (top-down)."""
        pane = vtkRenderer()
        w, h = self._win_w, self._win_h
        pane.SetViewport(col0 / w, 1 - (row0 + camera.height) / h, (col0 + camera.width) / w, 1 - row0 / h)
        pane.SetBackground(0.0, 0.0, 0.0)
        pane.AutomaticLightCreationOff()
        pane.SetActiveCamera(vtk_camera(camera))
        self._window.AddRenderer(pane)
        return pane

    # ----------------------------------------------------------------------------- frames
    def _update_geometry(self, points: np.ndarray, valid: np.ndarray) -> None:
        """points (I, P, 3) camera-frame mm, valid (I, P)."""
        for i, (inst, meshes) in enumerate(zip(self.robot.instruments, self._meshes)):
            axis = inst.exit_rotation[:, 2]
            tangents = centreline_tangents(points[i], self._section[i], axis)
            e1, e2 = transported_frames(tangents)
            for mesh, _, radius in meshes:
                shown = np.array([valid[i][idx].all() for idx in mesh.topo.point_index])
                verts, normals = capsule_vertices(mesh.topo, points[i], tangents, e1, e2, radius * shown)
                mesh.update(verts, normals)

    def _read_window(self) -> np.ndarray:
        """The window's RGBA pixels, top row first: (win_h, win_w, 4) uint8."""
        self._window.Render()
        self._window.GetRGBACharPixelData(0, 0, self._win_w - 1, self._win_h - 1, 0, self._pixels)
        img = vtk_to_numpy(self._pixels).reshape(self._win_h, self._win_w, 4)
        return img[::-1]

    def _frame(self, points: np.ndarray, valid: np.ndarray) -> RenderOutput:
        if self._window is None:
            raise RuntimeError("ReferenceRenderer: render after close()")
        self._update_geometry(points, valid)
        img = self._read_window()
        (r0, c0, h, w), masks_at = self._panes[0], self._panes[1:]
        shaded = img[r0 : r0 + h, c0 : c0 + w]
        masks = [img[r : r + ph, c : c + pw, 0] for r, c, ph, pw in masks_at]
        if self.distortion:
            return self._distort(shaded, masks)
        ss = self.supersample
        if ss > 1:  # box filter: the average of the ss x ss sub-pixels of every pixel
            shaded = cv2.resize(shaded, (w // ss, h // ss), interpolation=cv2.INTER_AREA)
        return RenderOutput(
            rgb=np.ascontiguousarray(shaded[..., :3]),
            masks=np.stack(masks) > 127,
            alpha=shaded[..., 3].astype(np.float32) * np.float32(1 / 255),
        )

    def _distort(self, shaded: np.ndarray, masks: list[np.ndarray]) -> RenderOutput:
        """Canvas (undistorted) panes -> output (distorted) images, by the precomputed maps.

        The shaded pane is box-filtered down to canvas pixels and resampled bilinearly (so it
        stays anti-aliased); the mask panes, rendered ``_mask_scale`` times finer than the
        canvas, are resampled bilinearly and thresholded at one half.
        """
        border = dict(borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        if self.supersample > 1:  # box filter to canvas pixels first, as without distortion
            shaded = cv2.resize(shaded, (self._canvas.width, self._canvas.height), interpolation=cv2.INTER_AREA)
        su, sv = self._maps[1]
        rgba = cv2.remap(shaded, su, sv, cv2.INTER_LINEAR, **border)
        mu, mv = self._maps[self._mask_scale]
        warped = np.stack([cv2.remap(m, mu, mv, cv2.INTER_LINEAR, **border) for m in masks])
        return RenderOutput(
            rgb=np.ascontiguousarray(rgba[..., :3]),
            masks=warped > 127,
            alpha=rgba[..., 3].astype(np.float32) * np.float32(1 / 255),
        )

    def _kinematics(self, ks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ks = np.asarray(ks, dtype=np.float64)
        if ks.shape[-1] != self.robot.n_joints:
            raise ValueError(
                f"ReferenceRenderer: expected joints with last dimension {self.robot.n_joints} "
                f"({', '.join(self.robot.joints.names)}), got shape {ks.shape}"
            )
        if not np.isfinite(ks).all():
            raise ValueError("ReferenceRenderer: joint values must be finite")
        cl = forward_kinematics(torch.from_numpy(ks), self.robot)
        return cl.points.numpy(), cl.valid.numpy()

    def render(self, k) -> RenderOutput:
        """Render joints ``k`` (n,) in physical units [mm, deg, mm]."""
        k = np.asarray(k, dtype=np.float64)
        if k.ndim != 1:
            raise ValueError(f"ReferenceRenderer.render: expected k of shape (n,), got {k.shape}; use render_batch")
        points, valid = self._kinematics(k)
        return self._frame(points, valid)

    def render_batch(self, ks) -> RenderOutput:
        """Render joints ``ks`` (B, n): arrays gain a leading B dimension."""
        ks = np.asarray(ks, dtype=np.float64)
        if ks.ndim != 2:
            raise ValueError(f"ReferenceRenderer.render_batch: expected ks of shape (B, n), got {ks.shape}")
        points, valid = self._kinematics(ks)
        frames = [self._frame(p, v) for p, v in zip(points, valid)]
        return RenderOutput(
            rgb=np.stack([f.rgb for f in frames]),
            masks=np.stack([f.masks for f in frames]),
            alpha=np.stack([f.alpha for f in frames]),
        )

    def close(self) -> None:
        """Release the OpenGL context (the renderer cannot be used afterwards)."""
        if getattr(self, "_window", None) is not None:
            self._window.Finalize()
            self._window = None

    def __enter__(self) -> "ReferenceRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _scaled(camera: Camera, s: int) -> Camera:
    """The camera of an image ``s`` times larger (``Camera.resized``: u' = s (u + .5) - .5)."""
    return camera if s == 1 else camera.resized(camera.height * s, camera.width * s)
