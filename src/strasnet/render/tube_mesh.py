"""Triangle meshes of capsule tubes around sampled centre lines, with a fixed topology.

Each section of an instrument becomes a tube of constant radius along its centre-line points,
closed by a hemisphere at both ends (a capsule, the same shape the soft rasteriser draws). The
topology depends only on how many points each section has, which ``forward_kinematics`` keeps
fixed for a robot, so the faces are built once and only vertex positions and normals change
from frame to frame: the renderer updates arrays in place instead of rebuilding VTK pipelines.

Normals are analytic (radial on the tube, central on the caps), so shading is smooth and the
silhouette does not depend on VTK's normal estimation. The polygon of ``sides`` vertices is
inscribed in a circle of radius ``r * 2 / (1 + cos(pi / sides))``: its edges and vertices then lie
within +-(1 - cos(pi / sides)) / 2 of the true radius (0.24 % for 32 sides), instead of always
inside it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CapsuleTopology:
    """Faces of the capsules of a group of sections of one instrument.

    sections:    section ids drawn, in order
    point_index: for each drawn section, the indices of its centre-line points
    faces:       (F, 3) vertex indices of the triangles
    n_vertices:  number of vertices the positions returned by ``capsule_vertices`` have
    """

    sections: tuple[int, ...]
    point_index: tuple[np.ndarray, ...]
    faces: np.ndarray
    n_vertices: int
    sides: int
    cap_rings: int


def _ring_faces(a0: int, b0: int, sides: int) -> np.ndarray:
    """Two triangles per quad between ring a (starting at a0) and ring b (starting at b0)."""
    i = np.arange(sides)
    j = (i + 1) % sides
    t1 = np.stack([a0 + i, a0 + j, b0 + j], axis=1)
    t2 = np.stack([a0 + i, b0 + j, b0 + i], axis=1)
    return np.concatenate([t1, t2])


def _fan_faces(pole: int, r0: int, sides: int, flip: bool) -> np.ndarray:
    i = np.arange(sides)
    j = (i + 1) % sides
    tri = np.stack([np.full(sides, pole), r0 + j, r0 + i], axis=1)
    return tri[:, [0, 2, 1]] if flip else tri


def capsule_topology(
    section_of_point: np.ndarray, sections: tuple[int, ...], sides: int = 32, cap_rings: int = 8
) -> CapsuleTopology:
    """Faces for the capsules of ``sections``; ``section_of_point`` is (P,) section id per point.

    Vertex layout per section: start pole, start-cap rings (pole -> equator), tube rings (one per
    centre-line point), end-cap rings (equator -> pole), end pole.
    """
    faces, index, offset = [], [], 0
    for s in sections:
        idx = np.flatnonzero(section_of_point == s)
        if len(idx) < 2:
            raise ValueError(f"section {s} has {len(idx)} centre-line points; a tube needs 2")
        index.append(idx)
        n_rings = 2 * (cap_rings - 1) + len(idx)
        first_ring = offset + 1
        faces.append(_fan_faces(offset, first_ring, sides, flip=False))
        for q in range(n_rings - 1):
            faces.append(_ring_faces(first_ring + q * sides, first_ring + (q + 1) * sides, sides))
        last_ring = first_ring + (n_rings - 1) * sides
        end_pole = last_ring + sides
        faces.append(_fan_faces(end_pole, last_ring, sides, flip=True))
        offset = end_pole + 1
    return CapsuleTopology(
        tuple(sections), tuple(index), np.concatenate(faces).astype(np.int64), offset, sides, cap_rings
    )


def _normalise(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 1e-9, v / np.maximum(n, 1e-12), fallback)


def centreline_tangents(points: np.ndarray, section: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Unit tangents (P, 3) of a centre line sampled section by section.

    Interior points of a section take the central difference (exact on a circular arc); the end
    points of a section reflect their neighbour's tangent about the end chord, which is also
    exact on an arc and gives the chord itself on a straight section. ``fallback`` (3,) serves
    sections of zero length.
    """
    tangents = np.tile(fallback, (len(points), 1)).astype(np.float64)
    for s in np.unique(section):
        idx = np.flatnonzero(section == s)
        if s < 0 or len(idx) < 2:
            continue
        p = points[idx]
        chord = _normalise(np.diff(p, axis=0), fallback)  # (m, 3)
        t = np.empty_like(p)
        if len(idx) == 2:
            t[:] = chord[0]
        else:
            t[1:-1] = _normalise(p[2:] - p[:-2], fallback)
            t[0] = 2 * (chord[0] @ t[1]) * chord[0] - t[1]
            t[-1] = 2 * (chord[-1] @ t[-2]) * chord[-1] - t[-2]
        tangents[idx] = _normalise(t, fallback)
    return tangents


def transported_frames(tangents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Twist-free normal / binormal (P, 3) each along the centre line (parallel transport)."""
    e1 = np.empty_like(tangents)
    t0 = tangents[0]
    seed = np.array([1.0, 0.0, 0.0]) if abs(t0[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    prev = seed - (seed @ t0) * t0
    for i, t in enumerate(tangents):
        v = prev - (prev @ t) * t
        n = np.linalg.norm(v)
        if n < 1e-9:  # tangent turned onto the previous normal: pick any perpendicular
            alt = np.array([0.0, 0.0, 1.0]) if abs(t[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
            v = alt - (alt @ t) * t
            n = np.linalg.norm(v)
        e1[i] = prev = v / n
    e2 = np.cross(tangents, e1)
    return e1, e2


def capsule_vertices(
    topo: CapsuleTopology,
    points: np.ndarray,
    tangents: np.ndarray,
    e1: np.ndarray,
    e2: np.ndarray,
    radius: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Vertex positions and unit normals (V, 3) for one instrument's centre line.

    points/tangents/e1/e2: (P, 3); radius: (S,) radius of each drawn section (0 collapses it to
    degenerate triangles, which rasterise to nothing).
    """
    sides, k = topo.sides, topo.cap_rings
    theta = 2 * np.pi * np.arange(sides) / sides
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    inflate = 2.0 / (1.0 + np.cos(np.pi / sides))
    phi = np.pi / 2 * np.arange(1, k) / k  # cap latitudes, equator excluded (the tube's end ring)
    pos, nrm = [], []
    for idx, r in zip(topo.point_index, radius):
        c, t = points[idx], tangents[idx]
        radial = cos_t[None, :, None] * e1[idx][:, None] + sin_t[None, :, None] * e2[idx][:, None]
        # (m+1, sides, 3) unit radial directions of the tube rings
        rr = r * inflate

        def cap(end: int, sign: float):
            lat_r = np.cos(phi)[:, None, None] * radial[end][None]  # (k-1, sides, 3)
            lat_n = lat_r + sign * np.sin(phi)[:, None, None] * t[end][None, None]
            return lat_n

        start = cap(0, -1.0)[::-1]  # pole -> equator
        end = cap(-1, 1.0)
        n_all = np.concatenate(
            [(-t[0])[None], start.reshape(-1, 3), radial.reshape(-1, 3), end.reshape(-1, 3), t[-1][None]]
        )
        centre = np.concatenate(
            [
                c[0][None],
                np.repeat(c[0][None], (k - 1) * sides, axis=0),
                np.repeat(c, sides, axis=0),
                np.repeat(c[-1][None], (k - 1) * sides, axis=0),
                c[-1][None],
            ]
        )
        pos.append(centre + rr * n_all)
        nrm.append(n_all)
    return np.concatenate(pos), np.concatenate(nrm)
