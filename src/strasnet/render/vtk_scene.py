"""The pieces of the reference renderer's VTK scene: camera, capsule meshes, lights.

The VTK camera takes an explicit projection matrix built from the intrinsics
(:func:`opengl_projection`), so that a 3-D point lands on the pixel ``strasnet.robot.camera.project``
gives. A :class:`CapsuleMesh` keeps its topology and updates its points and normals in place
every frame. :func:`add_lights` puts the endoscope's light (and the fill lights) of a
:class:`~strasnet.render.appearance.Lighting` into a pane.
"""

from __future__ import annotations

import numpy as np

import strasnet.render.offscreen  # noqa: F401  (sets VTK's OpenGL back end before VTK is imported)
from strasnet.render.appearance import Lighting, Material
from strasnet.render.tube_mesh import CapsuleTopology
from strasnet.robot.config import Camera

from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
from vtkmodules.vtkCommonCore import vtkPoints
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
from vtkmodules.vtkCommonMath import vtkMatrix4x4
from vtkmodules.vtkRenderingCore import vtkActor, vtkCamera, vtkLight, vtkPolyDataMapper, vtkRenderer

import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (registers the OpenGL implementations)

FAR_MM = 2000.0


def opengl_projection(camera: Camera, near: float, far: float = FAR_MM) -> np.ndarray:
    """4 x 4 OpenGL projection from intrinsics, for VTK's eye frame (x right, y up, -z forward).

    Normalised device x spans the pixel edges u = -0.5 .. W - 0.5 (and y the rows, top = +1),
    so pixel (row i, col j) has its centre at u = j, v = i like ``project``.
    """
    w, h = camera.width, camera.height
    m = np.zeros((4, 4))
    m[0, 0] = 2 * camera.fx / w
    m[0, 2] = 1 - 2 * (camera.cx + 0.5) / w
    m[1, 1] = 2 * camera.fy / h
    m[1, 2] = 2 * (camera.cy + 0.5) / h - 1
    m[2, 2] = -(far + near) / (far - near)
    m[2, 3] = -2 * far * near / (far - near)
    m[3, 2] = -1
    return m


def vtk_camera(camera: Camera) -> vtkCamera:
    """A VTK camera at the origin looking down +z with image-up = -y (OpenCV camera frame)."""
    cam = vtkCamera()
    cam.SetPosition(0.0, 0.0, 0.0)
    cam.SetFocalPoint(0.0, 0.0, 1.0)
    cam.SetViewUp(0.0, -1.0, 0.0)
    mat = vtkMatrix4x4()
    for i, row in enumerate(opengl_projection(camera, camera.near)):
        for j, value in enumerate(row):
            mat.SetElement(i, j, float(value))
    cam.SetExplicitProjectionTransformMatrix(mat)
    cam.SetUseExplicitProjectionTransformMatrix(True)
    cam.SetClippingRange(camera.near, FAR_MM)
    return cam


class CapsuleMesh:
    """A VTK polydata of fixed topology whose points and normals are numpy arrays updated in place."""

    def __init__(self, topo: CapsuleTopology):
        self.topo = topo
        self.points = np.zeros((topo.n_vertices, 3), dtype=np.float32)
        self.normals = np.zeros((topo.n_vertices, 3), dtype=np.float32)
        self._vtk_points_array = numpy_to_vtk(self.points, deep=False)
        self._vtk_normals = numpy_to_vtk(self.normals, deep=False)
        self._vtk_normals.SetName("Normals")
        pts = vtkPoints()
        pts.SetData(self._vtk_points_array)
        cells = vtkCellArray()
        faces = topo.faces
        offsets = np.arange(0, 3 * len(faces) + 1, 3, dtype=np.int64)
        cells.SetData(numpy_to_vtkIdTypeArray(offsets, deep=True), numpy_to_vtkIdTypeArray(faces.ravel(), deep=True))
        self.poly = vtkPolyData()
        self.poly.SetPoints(pts)
        self.poly.SetPolys(cells)
        self.poly.GetPointData().SetNormals(self._vtk_normals)

    def update(self, points: np.ndarray, normals: np.ndarray) -> None:
        self.points[:] = points
        self.normals[:] = normals
        self._vtk_points_array.Modified()
        self._vtk_normals.Modified()
        self.poly.GetPoints().Modified()
        self.poly.Modified()

    def actor(self, material: Material | None) -> vtkActor:
        """A new actor drawing this mesh, Phong-shaded with ``material`` or flat white if None."""
        mapper = vtkPolyDataMapper()
        mapper.SetInputData(self.poly)
        mapper.ScalarVisibilityOff()
        actor = vtkActor()
        actor.SetMapper(mapper)
        prop = actor.GetProperty()
        if material is None:
            prop.LightingOff()
            prop.SetColor(1.0, 1.0, 1.0)
            prop.SetAmbient(1.0)
            prop.SetDiffuse(0.0)
            prop.SetSpecular(0.0)
        else:
            prop.SetInterpolationToPhong()
            prop.SetColor(*material.color)
            prop.SetAmbient(material.ambient)
            prop.SetDiffuse(material.diffuse)
            prop.SetSpecular(material.specular)
            prop.SetSpecularPower(material.specular_power)
            prop.SetSpecularColor(*material.specular_color)
        return actor


def add_lights(pane: vtkRenderer, lighting: Lighting) -> None:
    """The endoscope's positional light at the camera centre, then the fill lights."""
    light = vtkLight()
    light.SetPositional(True)
    light.SetPosition(0.0, 0.0, 0.0)
    light.SetFocalPoint(0.0, 0.0, 1.0)
    light.SetConeAngle(90.0)
    light.SetIntensity(lighting.intensity)
    light.SetAttenuationValues(*lighting.attenuation)
    light.SetAmbientColor(*lighting.ambient)
    pane.AddLight(light)
    for fill in lighting.fills:
        extra = vtkLight()
        extra.SetPositional(False)
        extra.SetPosition(*(float(c) for c in fill.direction))
        extra.SetFocalPoint(0.0, 0.0, 0.0)
        extra.SetColor(*fill.color)
        extra.SetIntensity(fill.intensity)
        pane.AddLight(extra)
    pane.SetAmbient(*lighting.ambient)
