"""Pinhole projection c with optional OpenCV lens distortion, in torch.

Camera frame: x right, y down, z forward (OpenCV). Pixel centres sit at integer coordinates:
pixel (row i, column j) covers u in [j - 0.5, j + 0.5), v in [i - 0.5, i + 0.5). This is the
convention of ``cv2.projectPoints``, against which the tests check this module.
"""

from __future__ import annotations

import torch

from strasnet.robot.config import Camera


def distort_normalised(xn: torch.Tensor, yn: torch.Tensor, dist) -> tuple[torch.Tensor, torch.Tensor]:
    """OpenCV's radial-tangential model on normalised coordinates, (k1, k2, p1, p2[, k3]) or
    (k1, k2, p1, p2, k3, k4, k5, k6).

    With 8 coefficients the radial factor is OpenCV's rational one,
    (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6).
    """
    k1, k2, p1, p2 = (float(d) for d in dist[:4])
    k3 = float(dist[4]) if len(dist) > 4 else 0.0
    k4, k5, k6 = (float(d) for d in dist[5:8]) if len(dist) >= 8 else (0.0, 0.0, 0.0)
    r2 = xn * xn + yn * yn
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
    yd = yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
    return xd, yd


def project(points: torch.Tensor, camera: Camera, distortion: bool = False) -> torch.Tensor:
    """Camera-frame points (..., 3) [mm] -> pixel coordinates (..., 2) as (u, v).

    Points must lie in front of the camera; callers clip at ``camera.near`` first. With
    ``distortion``, the lens polynomial is only a model of the visible disc: beyond its fold
    radius (:func:`strasnet.render.distortion.fold_radius`, about 55 deg off axis for the STRAS
    coefficients) the mapping turns back inwards, as ``cv2.projectPoints`` does too; whoever needs
    to know whether a point is seen compares its undistorted radius with the fold radius, as both
    renderers do.
    """
    z = points[..., 2]
    xn, yn = points[..., 0] / z, points[..., 1] / z
    if distortion:
        xn, yn = distort_normalised(xn, yn, camera.dist)
    return torch.stack([camera.fx * xn + camera.cx, camera.fy * yn + camera.cy], dim=-1)
