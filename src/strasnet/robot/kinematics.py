"""Forward kinematics r: joints -> centre line and radius of every instrument, in torch.

The model (written out in ``docs/robot.md``): each instrument is a chain of sections along an
arc length sigma measured from the proximal end of its bending section. The channel exit sits
at sigma_e = -t, so the translation joint t slides the whole chain along the channel axis
(exit z). What lies inside the channel (sigma < sigma_e) is straight and hidden. Beyond the
exit the chain is: the visible part of the sheath (length relu(t)), the visible part of the
bending section, bent with the constant curvature kappa = b / (d L) that the cable difference b
gives the whole section (so a partly retracted section keeps its curvature and shows a smaller
angle), then the rigid distal sections along the tip tangent. The bending plane contains the
exit z axis and the direction -(cos r, sin r, 0): r = 0 and b > 0 bend the tip towards -x.

Everything is batched over leading dimensions, differentiable in the joints, and stable at
b = 0 (sinc forms of the arc).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from strasnet.robot.config import Robot

DEFAULT_BEND_SAMPLES = 12


@dataclass
class Centerline:
    """Sampled centre lines of all instruments, in camera coordinates [mm].

    points:  (..., I, P, 3) sample points, section by section, proximal to distal
    radius:  (I, P) tube radius at each point (d / 2 of its section)
    section: (I, P) section index of each point; consecutive points of one section form a segment
    valid:   (..., I, P) False where the point belongs to a section with no visible length
    """

    points: torch.Tensor
    radius: torch.Tensor
    section: torch.Tensor
    valid: torch.Tensor

    def segments(self):
        """Segment end points (..., I, M, 2, 3), radius (I, M) and validity (..., I, M)."""
        sec = self.section
        same = (sec[:, 1:] == sec[:, :-1]) & (sec[:, 1:] >= 0)  # (I, P-1)
        # Instruments may lay their sections out differently (another bending_section, fewer
        # sections): keep every pair that is a segment of some instrument, invalid for the others.
        idx = torch.nonzero(same.any(0)).squeeze(-1)
        a = self.points[..., idx, :]
        b = self.points[..., idx + 1, :]
        seg = torch.stack([a, b], dim=-2)
        radius = self.radius[:, idx]
        valid = self.valid[..., idx] & self.valid[..., idx + 1] & same[:, idx]
        return seg, radius, valid


def _section_layout(robot: Robot, bend_samples: int):
    """Per instrument: knot fractions and section ids; the same count of points for every one."""
    layouts = []
    for inst in robot.instruments:
        frac, sec = [], []
        for j, _ in enumerate(inst.sections):
            n = bend_samples if j == inst.bending_section else 1
            frac += [q / n for q in range(n + 1)]
            sec += [j] * (n + 1)
        layouts.append((frac, sec))
    sizes = {len(f) for f, _ in layouts}
    if len(sizes) != 1:
        # Pad shorter instruments by repeating their last knot inside a section of its own.
        p = max(sizes)
        layouts = [(f + [1.0] * (p - len(f)), s + [-1] * (p - len(s))) for f, s in layouts]
    return layouts


def forward_kinematics(
    k: torch.Tensor, robot: Robot, bend_samples: int = DEFAULT_BEND_SAMPLES
) -> Centerline:
    """Centre lines for joints ``k`` (..., n) in physical units [mm, deg, mm]."""
    if k.shape[-1] != robot.n_joints:
        raise ValueError(f"expected {robot.n_joints} joints in the last dimension, got {k.shape}")
    dtype, device = (k.dtype if k.is_floating_point() else torch.float32), k.device
    k = k.to(dtype)
    batch = k.shape[:-1]
    layouts = _section_layout(robot, bend_samples)
    pts, radii, secs, valids = [], [], [], []
    for i, (inst, (frac, sec)) in enumerate(zip(robot.instruments, layouts)):
        t, r, b = k[..., 3 * i], k[..., 3 * i + 1], k[..., 3 * i + 2]
        frac_t = torch.tensor(frac, dtype=dtype, device=device)  # (P,)
        sec_t = torch.tensor(sec, dtype=torch.long, device=device)

        # Arc-length bounds of each section, sigma = 0 at the bending section's proximal end.
        lengths = [s.length for s in inst.sections]
        start = [sum(lengths[:j]) - sum(lengths[: inst.bending_section]) for j in range(len(lengths))]
        start_t = torch.tensor(start + [start[-1] + lengths[-1]], dtype=dtype, device=device)
        lo = start_t[sec_t.clamp(min=0)]  # (P,)
        hi = start_t[sec_t.clamp(min=0) + 1]
        hi = torch.where(sec_t < 0, start_t[-1], hi)
        lo = torch.where(sec_t < 0, start_t[-1], lo)

        sigma_e = -t[..., None]  # (..., 1) exit position on the chain
        vlo = torch.maximum(lo, sigma_e)
        vhi = torch.maximum(hi, sigma_e)
        sigma = vlo + frac_t * (vhi - vlo)  # (..., P)
        valid = (vhi - vlo) > 1e-9

        bend = inst.bending
        kappa = (b / (bend.diameter * bend.length))[..., None]  # (..., 1) 1/mm
        u = sigma - sigma_e  # arc length from the exit
        a = torch.relu(t)[..., None]  # straight sheath beyond the exit
        l_bend = torch.relu(bend.length - torch.relu(-t))[..., None]  # free bending length
        s_before = torch.minimum(u, a)
        s_bend = torch.minimum(torch.relu(u - a), l_bend)
        s_after = torch.relu(u - a - l_bend)
        x = kappa * s_bend
        w_arc = s_bend * torch.sin(x / 2) * torch.sinc(x / (2 * math.pi))  # (1 - cos x) / kappa
        z_arc = s_bend * torch.sinc(x / math.pi)  # sin x / kappa
        theta = kappa * l_bend
        w = w_arc + s_after * torch.sin(theta)
        z = s_before + z_arc + s_after * torch.cos(theta)

        rad = torch.deg2rad(r)[..., None]
        p_exit = torch.stack([-w * torch.cos(rad), -w * torch.sin(rad), z], dim=-1)  # (..., P, 3)
        rot = torch.as_tensor(inst.exit_rotation, dtype=dtype, device=device)
        trans = torch.as_tensor(inst.exit_translation, dtype=dtype, device=device)
        pts.append(p_exit @ rot.T + trans)
        diam = torch.tensor([s.diameter for s in inst.sections], dtype=dtype, device=device)
        radii.append(torch.where(sec_t < 0, 0.0, diam[sec_t.clamp(min=0)] / 2))
        secs.append(sec_t)
        valids.append(valid & (sec_t >= 0))
    return Centerline(
        points=torch.stack(pts, dim=-3),
        radius=torch.stack(radii),
        section=torch.stack(secs),
        valid=torch.stack(valids, dim=-2).expand(*batch, len(robot.instruments), -1),
    )


def tip_positions(k: torch.Tensor, robot: Robot) -> torch.Tensor:
    """Distal tip of every instrument (..., I, 3) in camera coordinates [mm]."""
    return forward_kinematics(k, robot).points[..., -1, :]
