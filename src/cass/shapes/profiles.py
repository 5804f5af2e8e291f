"""Surfaces of revolution: 2D profiles in the (r, y) half plane and revolving them about y.

A :class:`Profile` is drawn like a pen path (lines, Bezier curves, arcs). Each point carries
a material index; when the material changes, a second point 0.1 mm along the next segment
is inserted, so vertex colours change sharply at the boundary while the surface stays one
closed mesh. :func:`revolve` turns a profile that starts and ends on the axis (r = 0) into a
closed, watertight mesh (a profile that does not touch the axis can be revolved as a loop).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Profile", "Revolved", "revolve", "SEAM"]

SEAM = 1e-4  # metres between the two rings of a sharp material boundary


class Profile:
    """A polyline in the half plane ``r >= 0`` (``r`` radius, ``y`` height), with materials.

    Args:
        r: radius of the start point (0 puts it on the axis, closing the surface there).
        y: height of the start point.
        material: material index of the start point.
    """

    def __init__(self, r: float, y: float, material: int = 0) -> None:
        self._pts: list[tuple[float, float]] = [(float(r), float(y))]
        self._mat: list[int] = [int(material)]
        self._material = int(material)
        self._seam = False

    @property
    def current(self) -> np.ndarray:
        """``(2,)`` the last point ``(r, y)``."""
        return np.array(self._pts[-1])

    def set_material(self, material: int) -> Profile:
        """Use ``material`` from the next segment on, with a sharp boundary at the current point."""
        if int(material) != self._material:
            self._material = int(material)
            self._seam = True
        return self

    def _extend(self, pts: np.ndarray) -> Profile:
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        cur = self.current
        if self._seam and len(pts):
            d = pts[0] - cur
            length = float(np.hypot(*d))
            if length > 1e-9:
                seam = cur + d * min(SEAM / length, 0.5)
                pts = np.vstack([seam, pts])
            self._seam = False
        for p in pts:
            if np.hypot(*(p - self.current)) < 1e-7:
                continue
            self._pts.append((max(float(p[0]), 0.0), float(p[1])))
            self._mat.append(self._material)
        return self

    def line_to(self, r: float, y: float, n: int = 1, breaks=()) -> Profile:
        """Straight segment to ``(r, y)`` in ``n`` equal steps.

        Args:
            r, y: end point.
            n: number of sub-segments.
            breaks: heights strictly between the segment's ends where two rings
                :data:`SEAM` apart are inserted (sharp colour boundaries, e.g. label edges).
        """
        start = self.current
        end = np.array([r, y], dtype=np.float64)
        ts = list(np.linspace(0.0, 1.0, max(int(n), 1) + 1)[1:])
        dy = end[1] - start[1]
        if abs(dy) > 1e-9:
            for b in breaks:
                t = (b - start[1]) / dy
                dt = SEAM / 2 / abs(dy)
                if dt < t < 1 - dt:
                    ts += [t - dt, t + dt]
        ts = np.unique(np.round(np.asarray(ts), 9))
        return self._extend(start + ts[:, None] * (end - start))

    def quad_to(self, c, end, n: int = 4) -> Profile:
        """Quadratic Bezier from the current point through control ``c`` to ``end``, ``n`` steps."""
        p0, p1, p2 = self.current, np.asarray(c, float), np.asarray(end, float)
        t = np.linspace(0.0, 1.0, max(int(n), 1) + 1)[1:, None]
        return self._extend((1 - t) ** 2 * p0 + 2 * (1 - t) * t * p1 + t**2 * p2)

    def curve_to(self, c1, c2, end, n: int = 6) -> Profile:
        """Cubic Bezier from the current point with controls ``c1``, ``c2`` to ``end``."""
        p0 = self.current
        p1, p2, p3 = (np.asarray(p, float) for p in (c1, c2, end))
        t = np.linspace(0.0, 1.0, max(int(n), 1) + 1)[1:, None]
        pts = (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t**2 * p2 + t**3 * p3
        return self._extend(pts)

    def arc(self, center, radius: float, a0: float, a1: float, n: int = 4) -> Profile:
        """Circular arc about ``center`` from angle ``a0`` to ``a1`` (radians, 0 = +r, pi/2 = +y).

        The arc starts at the current point when that lies on the circle at ``a0``; the
        first arc point is skipped if it coincides with the current point.
        """
        a = np.linspace(a0, a1, max(int(n), 1) + 1)
        c = np.asarray(center, dtype=np.float64)
        pts = c + radius * np.stack([np.cos(a), np.sin(a)], axis=1)
        return self._extend(pts)

    def points(self) -> np.ndarray:
        """``(P, 2)`` profile points ``(r, y)``."""
        return np.asarray(self._pts, dtype=np.float64)

    def materials(self) -> np.ndarray:
        """``(P,)`` material index per profile point."""
        return np.asarray(self._mat, dtype=np.int64)


@dataclass
class Revolved:
    """A revolved mesh and, per vertex, where it came from.

    Attributes:
        vertices: ``(V, 3)`` positions; the profile's ``r`` is the distance from the y axis.
        faces: ``(F, 3)`` indices, consistently wound (orient with ``orient_outward``).
        point: ``(V,)`` index of the profile point each vertex was revolved from.
        theta: ``(V,)`` angle about y, radians in [0, 2 pi), 0 on +x, pi/2 on +z.
    """

    vertices: np.ndarray
    faces: np.ndarray
    point: np.ndarray
    theta: np.ndarray


def revolve(profile: np.ndarray | Profile, segments: int = 48, loop: bool = False) -> Revolved:
    """Revolve a profile about the y axis.

    Args:
        profile: a :class:`Profile` or ``(P, 2)`` points ``(r, y)``. An end with ``r == 0``
            becomes a single pole vertex, closing the surface there.
        segments: number of angular steps (use a multiple of 4 so the x and z extents
            of the box are exact).
        loop: connect the last profile point back to the first (for profiles that do not
            touch the axis, e.g. a torus or a tube wall); then no point may have ``r == 0``.

    Returns:
        The :class:`Revolved` mesh; closed if both ends are on the axis or ``loop`` is set.
    """
    pts = profile.points() if isinstance(profile, Profile) else np.asarray(profile, float)
    if len(pts) < 2:
        raise ValueError("a profile needs at least two points")
    pole0 = not loop and pts[0, 0] < 1e-9
    pole1 = not loop and pts[-1, 0] < 1e-9
    ring_ids = np.arange(len(pts))[int(pole0) : len(pts) - int(pole1)]
    ring = pts[ring_ids]
    theta = np.arange(segments) * (2 * np.pi / segments)
    cos, sin = np.cos(theta), np.sin(theta)
    rv = np.stack(
        [
            ring[:, :1] * cos[None, :],
            np.broadcast_to(ring[:, 1:2], (len(ring), segments)),
            ring[:, :1] * sin[None, :],
        ],
        axis=-1,
    ).reshape(-1, 3)
    verts = [rv]
    point = [np.repeat(ring_ids, segments)]
    thetas = [np.tile(theta, len(ring))]
    n_ring = len(ring)
    base = 0
    idx = np.arange(n_ring * segments).reshape(n_ring, segments)
    faces = []
    if n_ring > 1:
        a = idx[:-1]
        b = idx[1:]
        a1 = np.roll(a, -1, axis=1)
        b1 = np.roll(b, -1, axis=1)
        faces += [np.stack([a, b, b1], -1).reshape(-1, 3), np.stack([a, b1, a1], -1).reshape(-1, 3)]
    if loop:
        a, b = idx[-1], idx[0]
        a1, b1 = np.roll(a, -1), np.roll(b, -1)
        faces += [np.stack([a, b, b1], -1), np.stack([a, b1, a1], -1)]
    base = n_ring * segments
    if pole0:
        verts.append([[0.0, pts[0, 1], 0.0]])
        point.append([0])
        thetas.append([0.0])
        r0 = idx[0]
        faces.append(np.stack([np.full(segments, base), r0, np.roll(r0, -1)], -1))
        base += 1
    if pole1:
        verts.append([[0.0, pts[-1, 1], 0.0]])
        point.append([len(pts) - 1])
        thetas.append([0.0])
        rl = idx[-1]
        faces.append(np.stack([rl, np.full(segments, base), np.roll(rl, -1)], -1))
    return Revolved(
        vertices=np.concatenate([np.asarray(v, float) for v in verts]),
        faces=np.concatenate(faces).astype(np.int64),
        point=np.concatenate([np.asarray(p, np.int64) for p in point]),
        theta=np.concatenate([np.asarray(t, float) for t in thetas]),
    )
