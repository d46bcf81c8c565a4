"""An analytic, differentiable soft rasteriser of the instruments' masks, in torch.

It draws the same solids as the reference renderer: capsules (every centre-line segment swept
by a ball of radius d / 2 of its section) straight from the 3-D centre lines of
``forward_kinematics``, with no training. Rather than projecting the capsules and approximating
their images (a sphere off the optical axis images to an ellipse stretched and shifted
radially; at the STRAS field of view that moves a tube's edge by pixels), it tests every
pixel's viewing ray against them in 3-D: a pixel is inside an instrument iff its ray passes
within r of one of the instrument's segments. For pixel p with ray direction w (through the
pixel centre) and segment A + s D, s in [0, 1] (clipped at z >= camera.near first),

    sd_p = min over segments of (dist(ray_p, segment) - r) * f / z*       [pixels; < 0 inside]

where dist is the closed-form line-segment distance and z* the depth of the segment's nearest
point, which turns millimetres at that depth into pixels (the local scale of the distortion
included when it is on). The soft mask is ``sigmoid(-sharpness * sd)``. Its 0.5 level set is
the exact silhouette, so ``hard`` (threshold 0.5) does not depend on the sharpness; combining
segments by their min distance (a max over occupancies) keeps it exact at joints, where
1 - prod(1 - o) would swell the mask.

Lens distortion costs nothing extra: with ``distortion=True`` the ray of each output pixel is
the undistorted ray of that distorted pixel, found once by inverting OpenCV's model
(``distortion.undistortion_grid``), so the masks match ``project(..., distortion=True)``
exactly wherever the model can be inverted. Pixels with no preimage inside the lens model's fold
radius are outside every mask (as in the reference renderer). The only approximation is the
pixel scale f / z* of the soft transition (exact at the silhouette, where it does not matter).

Gradients: the nearest segment of every pixel is found without autograd (a loop over segments
on chunks of pixels, so memory stays at (B, I, chunk)), then the distance to that segment alone
is recomputed with autograd. That is the gradient of the min, and it needs only
(B, I, H, W)-sized buffers.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from strasnet.render.distortion import undistortion_grid
from strasnet.robot.camera import distort_normalised
from strasnet.robot.config import Camera, Robot
from strasnet.robot.kinematics import forward_kinematics

OUTSIDE = 1e4  # signed distance [px] of pixels outside everything (no segment, no ray)
_EPS = 1e-12


def pixel_rays(camera: Camera, distortion: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel (row-major): undistorted normalised ray (x, y), pixels per normalised unit, has_ray.


    Without distortion the ray of pixel (i, j) is ((j - cx) / fx, (i - cy) / fy, 1) and the scale
    sqrt(fx fy). With distortion it is the preimage of the pixel under OpenCV's model, and the
    scale is multiplied by the model's local areal magnification sqrt(|det J|).
    """
    v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
    f = math.sqrt(camera.fx * camera.fy)
    if not distortion:
        x, y = (u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy
        return x.ravel(), y.ravel(), np.full(x.size, f), np.ones(x.size, dtype=bool)
    x, y, ok = undistortion_grid(camera)
    h = 1e-6
    fx0, fy0 = distort_normalised(x, y, camera.dist)
    ax, ay = distort_normalised(x + h, y, camera.dist)
    bx, by = distort_normalised(x, y + h, camera.dist)
    det = ((ax - fx0) * (by - fy0) - (bx - fx0) * (ay - fy0)) / h**2
    scale = f * np.sqrt(np.abs(det))
    x, y = np.where(ok, x, 0.0), np.where(ok, y, 0.0)
    return x.ravel(), y.ravel(), np.where(ok, scale, f).ravel(), ok.ravel()


class SoftRenderer(nn.Module):
    """k (B, n) physical joints -> soft masks (B, I, H, W) in [0, 1], differentiable in k.

    sharpness:  slope of the sigmoid per pixel (larger is closer to a binary mask)
    distortion: draw with the camera's lens distortion (matches ``project(..., True)``)
    chunk:      pixels handled at once in the nearest-segment search (speed / memory)
    """

    def __init__(
        self,
        robot: Robot,
        height: int,
        width: int,
        sharpness: float = 2.0,
        distortion: bool = False,
        chunk: int = 2048,
    ):
        super().__init__()
        if height < 1 or width < 1:
            raise ValueError(f"SoftRenderer: image size must be positive, got {height} x {width}")
        if sharpness <= 0:
            raise ValueError(f"SoftRenderer: sharpness must be > 0, got {sharpness}")
        if chunk < 1:
            raise ValueError(f"SoftRenderer: chunk must be >= 1, got {chunk}")
        self.robot = robot
        self.height, self.width = int(height), int(width)
        self.camera = robot.camera.resized(self.height, self.width)
        self.sharpness = float(sharpness)
        self.distortion = bool(distortion)
        self.chunk = int(chunk)
        x, y, scale, ok = pixel_rays(self.camera, self.distortion)
        norm = np.sqrt(1 + x * x + y * y)
        rays = torch.from_numpy(np.stack([x / norm, y / norm, 1 / norm]))  # (3, P) unit rays
        self.register_buffer("rays", rays, persistent=False)
        self.register_buffer("px_scale", torch.from_numpy(scale), persistent=False)  # (P,)
        self.register_buffer("has_ray", torch.from_numpy(ok), persistent=False)  # (P,)

    def extra_repr(self) -> str:
        return f"size=({self.height}, {self.width}), sharpness={self.sharpness}, distortion={self.distortion}"

    # ----------------------------------------------------------------------- geometry
    def segments(self, k: torch.Tensor):
        """Centre-line segments clipped at the near plane, for joints k (B, n).

        Returns start points ``a`` (B, I, M, 3), directions ``d`` (B, I, M, 3) (segment = a + s d,
        s in [0, 1]), radii ``r`` (B, I, M) [mm] and ``valid`` (B, I, M).
        """
        cl = forward_kinematics(k, self.robot)
        seg, radius, valid = cl.segments()  # (B, I, M, 2, 3), (I, M), (B, I, M)
        near = self.camera.near
        pa, pb = seg[..., 0, :], seg[..., 1, :]
        za, zb = pa[..., 2], pb[..., 2]
        in_a, in_b = za >= near, zb >= near
        valid = valid & (in_a | in_b)
        dz = zb - za
        lam = ((near - za) / torch.where(dz.abs() > _EPS, dz, torch.ones_like(dz))).clamp(0, 1)
        p_near = pa + lam[..., None] * (pb - pa)
        pa = torch.where(in_a[..., None], pa, p_near)
        pb = torch.where(in_b[..., None], pb, p_near)
        # Segments wholly behind the near plane: park them in front, so nothing divides by ~0.
        parked = torch.tensor([0.0, 0.0, 1.0], dtype=seg.dtype, device=seg.device) * (near + 1)
        pa = torch.where(valid[..., None], pa, parked)
        pb = torch.where(valid[..., None], pb, parked)
        return pa, pb - pa, radius.to(seg.dtype).expand_as(valid), valid

    # ----------------------------------------------------------------------- distances
    @staticmethod
    def _ray_sd(w, scale, a, d, aa, ad, dd, r):
        """Signed distance [px] of pixel rays (unit directions w) to capsules a + s d of radius r.

        w, a, d: tuples (x, y, z) of tensors; aa = a.a, ad = a.d, dd = d.d; everything
        broadcasts. With P(s) = a + s d, the squared ray distance is |P|^2 - (P . w)^2, a
        quadratic in s minimised in closed form and clamped to the segment.
        """
        aw = a[0] * w[0] + a[1] * w[1] + a[2] * w[2]
        dw = d[0] * w[0] + d[1] * w[1] + d[2] * w[2]
        c1 = ad - aw * dw
        c2 = (dd - dw * dw).clamp_min(_EPS)
        s = (-c1 / c2).clamp(0, 1)  # nearest point of the segment to the ray
        d2 = (aa - aw * aw) + s * (2 * c1 + s * c2)
        dist = torch.sqrt(d2.clamp_min(0) + _EPS)
        depth = a[2] + s * d[2]
        return (dist - r) * scale / depth

    @staticmethod
    def _nearest(w, scale, p, chunk: int) -> torch.Tensor:
        """Index (B, I, P) of the segment with the least signed distance, for every pixel.

        The same arithmetic as ``_ray_sd``, in place and without autograd, looping over segments
        on chunks of pixels: the working set stays at (B, I, chunk), in cache, instead of
        streaming (B, I, M, P) tensors. p: the 10 per-segment (B, I, M) tensors, r = -inf
        where a segment is not drawn.
        """
        bsz, n_inst, n_seg = p[0].shape
        n_pix = w[0].numel()
        idx = torch.zeros(bsz, n_inst, n_pix, dtype=torch.long, device=w[0].device)
        for start in range(0, n_pix, chunk):
            wx, wy, wz, sc = (t[start : start + chunk] for t in (*w, scale))
            best = torch.full((bsz, n_inst, wx.numel()), math.inf, dtype=wx.dtype, device=wx.device)
            arg = idx[..., start : start + chunk]
            for m in range(n_seg):
                ax, ay, az, dx, dy, dz, aa, ad, dd, r = (t[..., m, None] for t in p)  # (B, I, 1)
                aw = torch.addcmul(torch.addcmul(az * wz, ax, wx), ay, wy)
                dw = torch.addcmul(torch.addcmul(dz * wz, dx, wx), dy, wy)
                c1 = torch.addcmul(ad, aw, dw, value=-1)
                c2 = torch.addcmul(dd, dw, dw, value=-1).clamp_min_(_EPS)
                s = c1.div(c2).neg_().clamp_(0, 1)
                d2 = torch.addcmul(aa, aw, aw, value=-1).add_(s * c1.mul_(2).addcmul_(s, c2))
                depth = torch.addcmul(az, s, dz)
                sd = d2.clamp_min_(0).add_(_EPS).sqrt_().sub_(r).mul_(sc).div_(depth)
                arg.masked_fill_(sd < best, m)
                torch.minimum(sd, best, out=best)
        return idx

    def signed_distance(self, k: torch.Tensor) -> torch.Tensor:
        """Signed distance (B, I, H, W) in pixels to each instrument's silhouette (< 0 inside)."""
        if k.ndim != 2 or k.shape[-1] != self.robot.n_joints:
            raise ValueError(
                f"SoftRenderer: expected k of shape (B, {self.robot.n_joints}) "
                f"({', '.join(self.robot.joints.names)}), got {tuple(k.shape)}"
            )
        if not k.is_floating_point():
            k = k.float()
        a, d, r, valid = self.segments(k)
        bsz, n_inst, _ = valid.shape
        w = tuple(self.rays.to(k.dtype))  # 3 x (P,)
        scale = self.px_scale.to(k.dtype)  # (P,)
        params = [a[..., 0], a[..., 1], a[..., 2], d[..., 0], d[..., 1], d[..., 2]]  # (B, I, M) each
        params += [(a * a).sum(-1), (a * d).sum(-1), (d * d).sum(-1), r]

        # 1) the nearest segment of every pixel, without autograd
        with torch.no_grad():
            fixed = [t.detach() for t in params]
            fixed[9] = torch.where(valid, fixed[9], torch.full_like(fixed[9], -math.inf))
            idx = self._nearest(w, scale, fixed, self.chunk)  # (B, I, P)

        # 2) the distance to that segment alone, with autograd
        p = [torch.gather(t, 2, idx) for t in params]  # (B, I, P) each
        sd = self._ray_sd(w, scale, p[0:3], p[3:6], p[6], p[7], p[8], p[9])  # (B, I, P)
        inside_view = valid.any(dim=2, keepdim=True) & self.has_ray  # (B, I, P)
        sd = torch.where(inside_view, sd, torch.full_like(sd, OUTSIDE))
        return sd.reshape(bsz, n_inst, self.height, self.width)  # (B, I, H, W)

    def forward(self, k: torch.Tensor) -> torch.Tensor:
        """Soft masks (B, I, H, W) in [0, 1] for physical joints k (B, n)."""
        return torch.sigmoid(-self.sharpness * self.signed_distance(k))

    @torch.no_grad()
    def hard(self, k: torch.Tensor) -> torch.Tensor:
        """Binary masks (B, I, H, W): the soft mask above 0.5, i.e. the exact silhouette."""
        return self.signed_distance(k) < 0
