"""An analytic, differentiable soft rasteriser of the instruments' masks, in torch.

It draws the same solids as the reference renderer: capsules (every centre-line segment swept
by a ball of radius d / 2 of its section) straight from the 3-D centre lines of
``forward_kinematics``, cut by the near plane z = camera.near, with no training. Rather than
projecting the capsules and approximating their images (a sphere off the optical axis images to
an ellipse stretched and shifted radially; at the STRAS field of view that moves a tube's edge
by pixels), it tests every pixel's viewing ray against them in 3-D: a pixel is inside an
instrument iff the visible part of its ray (depth >= near) passes within r of one of the
instrument's segments. For pixel p with unit ray direction w (through the pixel centre) and
segment A + s D, s in [0, 1],

    sd_p = min over segments of (dist(visible ray_p, segment) - r) * f / z*     [px; < 0 inside]

where dist has a closed form (line-segment distance; when the closest approach falls before the
near plane, the distance from the ray's near-plane point to the segment) and z* is the depth of
the closest approach, which turns millimetres at that depth into pixels (times the local scale
of the distortion when it is on). The soft mask is ``sigmoid(-sharpness * sd)``. Its 0.5 level
set is the exact silhouette, so ``hard`` (threshold 0.5) does not depend on the sharpness;
combining segments by their min distance (a max over occupancies) keeps it exact at joints,
where 1 - prod(1 - o) would swell the mask.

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
NEAR_MARGIN_MM = 3.0  # segments shallower than near + r + this get the near-plane branch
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
    chunk:      elements (B x I x pixels) per step of the nearest-segment search on the CPU;
                about 2^17 keeps a step's buffers in cache (on a GPU at least 2^24 are taken)
    """

    def __init__(
        self,
        robot: Robot,
        height: int,
        width: int,
        sharpness: float = 2.0,
        distortion: bool = False,
        chunk: int = 1 << 17,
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
        """Centre-line segments for joints k (B, n).

        Returns start points ``a`` (B, I, M, 3), directions ``d`` (B, I, M, 3) (segment = a + s d,
        s in [0, 1]), radii ``r`` (B, I, M) [mm] and ``valid`` (B, I, M).
        """
        cl = forward_kinematics(k, self.robot)
        seg, radius, valid = cl.segments()  # (B, I, M, 2, 3), (I, M), (B, I, M)
        a, b = seg[..., 0, :], seg[..., 1, :]
        return a, b - a, radius.to(seg.dtype).expand_as(valid), valid

    # ----------------------------------------------------------------------- distances
    @staticmethod
    def _ray_sd(w, lam0, scale, near, a, d, aa, ad, dd, r):
        """Signed distance [px] of the visible pixel rays to capsules a + s d of radius r.

        w: unit ray directions (x, y, z); the visible part of a ray is lam >= lam0 (depth >=
        near). a, d: tuples (x, y, z); aa = a.a, ad = a.d, dd = d.d; everything broadcasts.
        With P(s) = a + s d, the squared distance of P(s) to the ray's line is |P|^2 - (P.w)^2, a
        quadratic in s minimised in closed form and clamped to the segment. When the closest
        approach falls before the near plane, the constrained minimum (the problem is convex)
        lies on the near plane: the distance from the ray's point R0 = lam0 w to the segment.
        """
        aw = a[0] * w[0] + a[1] * w[1] + a[2] * w[2]
        dw = d[0] * w[0] + d[1] * w[1] + d[2] * w[2]
        c1 = ad - aw * dw
        c2 = (dd - dw * dw).clamp_min(_EPS)
        s = (-c1 / c2).clamp(0, 1)  # nearest point of the segment to the ray's line
        lam = aw + s * dw  # where on the ray the closest approach is
        d2_line = (aa - aw * aw) + s * (2 * c1 + s * c2)
        t = ((lam0 * dw - ad) / dd.clamp_min(_EPS)).clamp(0, 1)  # nearest point to R0
        d2_near = aa + t * (2 * ad + t * dd) - 2 * lam0 * (aw + t * dw) + lam0 * lam0
        behind = lam < lam0
        d2 = torch.where(behind, d2_near, d2_line)
        depth = torch.where(behind, torch.full_like(lam, near), lam * w[2])
        dist = torch.sqrt(d2.clamp_min(0) + _EPS)
        return (dist - r) * scale / depth

    @staticmethod
    def _nearest(w, lam0, scale, near, p, near_segments, chunk: int) -> torch.Tensor:
        """Index (B, I, P) of the segment with the least signed distance, for every pixel.

        The arithmetic of ``_ray_sd``, in place and without autograd, looping over segments on
        chunks of pixels: the working set stays at (B, I, chunk), in cache, instead of streaming
        (B, I, M, P) tensors. p: the 10 per-segment (B, I, M) tensors, r = -inf where a segment is
        not drawn. The near-plane branch is evaluated only for segments listed in
        ``near_segments``: for the others (every point >= near + r + NEAR_MARGIN_MM deep) a ray
        that comes within r + NEAR_MARGIN_MM of the segment does so in front of the near plane,
        so only the distances of far-away pixels are affected (underestimated, still above
        NEAR_MARGIN_MM).
        """
        bsz, n_inst, n_seg = p[0].shape
        n_pix = w[0].numel()
        idx = torch.zeros(bsz, n_inst, n_pix, dtype=torch.long, device=w[0].device)
        for start in range(0, n_pix, chunk):
            wx, wy, wz, l0, sc = (t[start : start + chunk] for t in (*w, lam0, scale))
            best = torch.full((bsz, n_inst, wx.numel()), math.inf, dtype=wx.dtype, device=wx.device)
            arg = idx[..., start : start + chunk]
            for m in range(n_seg):
                ax, ay, az, dx, dy, dz, aa, ad, dd, r = (t[..., m, None] for t in p)  # (B, I, 1)
                aw = torch.addcmul(torch.addcmul(az * wz, ax, wx), ay, wy)
                dw = torch.addcmul(torch.addcmul(dz * wz, dx, wx), dy, wy)
                c1 = torch.addcmul(ad, aw, dw, value=-1)
                c2 = torch.addcmul(dd, dw, dw, value=-1).clamp_min_(_EPS)
                s = c1.div(c2).neg_().clamp_(0, 1)
                lam = torch.addcmul(aw, s, dw)
                d2 = torch.addcmul(aa, aw, aw, value=-1).add_(s * c1.mul_(2).addcmul_(s, c2))
                depth = lam.mul(wz)
                if m in near_segments:
                    t = torch.addcmul(-ad, l0, dw).div_(dd.clamp_min(_EPS)).clamp_(0, 1)
                    d2n = aa + t * (2 * ad + t * dd) - 2 * l0 * torch.addcmul(aw, t, dw) + l0 * l0
                    behind = lam < l0
                    d2 = torch.where(behind, d2n, d2)
                    depth = depth.masked_fill_(behind, near)
                sd = d2.clamp_min_(0).add_(_EPS).sqrt_().sub_(r).mul_(sc).div_(depth.clamp_min_(near))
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
        if k.dtype not in (torch.float32, torch.float64):  # integers, or bf16 / fp16 under autocast
            k = k.float()
        with torch.autocast(k.device.type, enabled=False):  # geometry in k's precision (autocast: bf16 matmuls)
            return self._signed_distance(k)

    def _signed_distance(self, k: torch.Tensor) -> torch.Tensor:
        a, d, r, valid = self.segments(k)
        bsz, n_inst, _ = valid.shape
        w = tuple(self.rays.to(k.dtype))  # 3 x (P,) unit rays
        near = self.camera.near
        lam0 = near / w[2]  # (P,) ray length to the near plane
        scale = self.px_scale.to(k.dtype)  # (P,)
        params = [a[..., 0], a[..., 1], a[..., 2], d[..., 0], d[..., 1], d[..., 2]]  # (B, I, M) each
        params += [(a * a).sum(-1), (a * d).sum(-1), (d * d).sum(-1), r]

        # 1) the nearest segment of every pixel, without autograd
        with torch.no_grad():
            fixed = [t.detach() for t in params]
            fixed[9] = torch.where(valid, fixed[9], torch.full_like(fixed[9], -math.inf))
            depth = torch.minimum(a[..., 2], a[..., 2] + d[..., 2]).detach() - r  # (B, I, M)
            shallow = (depth < near + NEAR_MARGIN_MM) & valid
            near_segments = set(torch.nonzero(shallow.any(dim=(0, 1))).flatten().tolist())
            # On a GPU, launches cost more than memory traffic: take much larger steps.
            budget = self.chunk if k.device.type == "cpu" else max(self.chunk, 1 << 24)
            pixels_per_step = max(1, budget // (bsz * n_inst))
            idx = self._nearest(w, lam0, scale, near, fixed, near_segments, pixels_per_step)  # (B, I, P)

        # 2) the distance to that segment alone, with autograd
        p = [torch.gather(t, 2, idx) for t in params]  # (B, I, P) each
        sd = self._ray_sd(w, lam0, scale, near, p[0:3], p[3:6], p[6], p[7], p[8], p[9])  # (B, I, P)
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
