"""Signed distance functions of the closed pieces generators build (negative inside).

Pieces overlap where they join (a lens sunk into a camera body, a grip against it, key
caps on a laptop base). :class:`~cass.shapes.builder.MeshBuilder` uses these functions to
flag the faces that lie inside another piece, so surface sampling skips covered surface.
Each factory returns a callable ``sdf(points (N, 3)) -> (N,)`` in the builder's frame.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["box_sdf", "revolved_sdf", "SDF"]

SDF = Callable[[np.ndarray], np.ndarray]


def box_sdf(center, half, radius: float = 0.0, rotation=None, warp: SDF | None = None) -> SDF:
    """Signed distance to a box with rounded edges.

    Args:
        center: ``(3,)`` box centre.
        half: ``(3,)`` half extents (of the box including its rounding).
        radius: edge radius.
        rotation: optional ``(3, 3)`` rotation from box axes to the frame (world = R @ local).
        warp: optional map applied to box-local points first (e.g. undoing a taper);
            distances are then approximate.
    """
    c = np.asarray(center, dtype=np.float64)
    h = np.asarray(half, dtype=np.float64)
    r = float(min(radius, h.min()))
    rot = None if rotation is None else np.asarray(rotation, dtype=np.float64)

    def sdf(points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64) - c
        if rot is not None:
            p = p @ rot
        if warp is not None:
            p = warp(p)
        q = np.abs(p) - (h - r)
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return outside + np.minimum(q.max(1), 0.0) - r

    return sdf


def revolved_sdf(profile: np.ndarray, origin=(0.0, 0.0, 0.0), rotation=None) -> SDF:
    """Signed distance to the solid obtained by revolving a closed profile about its y axis.

    Args:
        profile: ``(P, 2)`` points ``(r, y)`` as given to :func:`~cass.shapes.profiles.revolve`
            (the polygon is closed along the axis, or back to its start for a loop).
        origin: ``(3,)`` where the profile's axis origin sits in the frame.
        rotation: optional ``(3, 3)`` rotation from the profile frame to the frame.
    """
    pts = np.asarray(profile, dtype=np.float64)
    a, b = pts[:-1], pts[1:]  # surface segments (distance)
    poly = np.vstack([pts, pts[:1]])  # closed polygon (parity), axis segment included
    pa, pb = poly[:-1], poly[1:]
    o = np.asarray(origin, dtype=np.float64)
    rot = None if rotation is None else np.asarray(rotation, dtype=np.float64)

    def sdf(points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64) - o
        if rot is not None:
            p = p @ rot
        q = np.stack([np.hypot(p[:, 0], p[:, 2]), p[:, 1]], axis=1)[:, None, :]  # (N, 1, 2)
        d = b - a
        t = np.clip(np.einsum("nek,ek->ne", q - a, d) / np.maximum((d * d).sum(1), 1e-18), 0, 1)
        dist = np.linalg.norm(q - (a + t[..., None] * d), axis=2).min(1)
        qx, qy = q[:, :, 0], q[:, :, 1]
        straddle = (pa[:, 1] > qy) != (pb[:, 1] > qy)
        dy = np.where(np.abs(pb[:, 1] - pa[:, 1]) < 1e-18, 1e-18, pb[:, 1] - pa[:, 1])
        x_cross = pa[:, 0] + (qy - pa[:, 1]) * (pb[:, 0] - pa[:, 0]) / dy
        inside = (np.count_nonzero(straddle & (qx < x_cross), axis=1) % 2) == 1
        return np.where(inside, -dist, dist)

    return sdf
