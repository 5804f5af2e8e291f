"""Surface sampling: uniform-by-area points, farthest-point subsampling, canonical cloud sets.

The canonical clouds (``M = 500`` points on each instance's surface, in its canonical frame
and metric size) are the shape set the CASS VAE is trained on. Everything is driven by
seeded ``numpy.random.Generator`` objects, so a cloud is a pure function of its arguments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cass.errors import InputError
from cass.shapes.mesh import Shape

__all__ = [
    "SurfaceSample",
    "face_areas",
    "sample_surface",
    "farthest_point_sampling",
    "sample_points",
    "canonical_clouds",
]


@dataclass
class SurfaceSample:
    """Points drawn on a mesh surface.

    Attributes:
        points: ``(N, 3)`` float64 positions.
        face_index: ``(N,)`` int64 index of the face each point lies on.
        barycentric: ``(N, 3)`` float64 barycentric weights of the point in its face.
    """

    points: np.ndarray
    face_index: np.ndarray
    barycentric: np.ndarray

    def interpolate(self, values: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """Interpolate per-vertex ``values (V, C)`` at the points: ``(N, C)``."""
        corner = np.asarray(values, dtype=np.float64)[np.asarray(faces)[self.face_index]]
        return np.einsum("nk,nkc->nc", self.barycentric, corner)


def _check_count(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{name} must be a positive integer, got {value!r}")
    if value <= 0:
        raise InputError(f"{name} must be a positive integer, got {value}")
    return int(value)


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Areas ``(F,)`` of the triangles ``faces (F, 3)`` of ``vertices (V, 3)``."""
    v = np.asarray(vertices, dtype=np.float64)
    tri = v[np.asarray(faces)]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def _rng(seed) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a non-negative integer or a numpy Generator, got {seed!r}")
    return np.random.default_rng(int(seed))


def sample_surface(
    vertices: np.ndarray,
    faces: np.ndarray,
    n: int,
    seed=0,
    name: str = "mesh",
    skip: np.ndarray | None = None,
) -> SurfaceSample:
    """Draw ``n`` points uniformly by area on a triangle mesh.

    A face is chosen with probability proportional to its area, then a point uniformly
    inside it (square-root barycentric trick).

    Args:
        vertices: ``(V, 3)`` positions.
        faces: ``(F, 3)`` vertex indices.
        n: number of points, > 0.
        seed: a non-negative int or a ``numpy.random.Generator``.
        name: what to call the mesh in error messages.
        skip: optional ``(F,)`` bool, faces to leave out (``Shape.interior``: surface
            covered by another part). Ignored if it would leave nothing.

    Returns:
        A :class:`SurfaceSample` with ``(n, 3)`` points.

    Raises:
        InputError: ``n <= 0``, or the mesh has no faces or zero area.
    """
    n = _check_count("n (number of points)", n)
    rng = _rng(seed)
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1:] != (3,) or len(faces) == 0:
        raise InputError(f"{name}: cannot sample an empty mesh (expected faces (F>0, 3))")
    areas = face_areas(vertices, faces)
    if skip is not None:
        skip = np.asarray(skip, dtype=bool)
        if skip.shape != (len(faces),):
            raise InputError(f"{name}: skip must have one flag per face ({len(faces)},)")
        kept = np.where(skip, 0.0, areas)
        if kept.sum() > 0:
            areas = kept
    cdf = np.cumsum(areas)
    total = cdf[-1]
    if not np.isfinite(total) or total <= 0:
        raise InputError(f"{name}: cannot sample a mesh with zero or non-finite surface area")
    fi = np.searchsorted(cdf, rng.random(n) * total, side="right")
    fi = np.minimum(fi, len(faces) - 1)
    r1, r2 = rng.random((2, n))
    s = np.sqrt(r1)
    bary = np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1)
    tri = np.asarray(vertices, dtype=np.float64)[faces[fi]]
    pts = np.einsum("nk,nkc->nc", bary, tri)
    return SurfaceSample(points=pts, face_index=fi.astype(np.int64), barycentric=bary)


def farthest_point_sampling(points: np.ndarray, m: int, start: int | None = None) -> np.ndarray:
    """Indices of ``m`` points chosen by iterative farthest-point sampling.

    Each step adds the point farthest (Euclidean) from those chosen so far; the loop is
    over the ``m`` picks, each step vectorised over all points (``O(m N)``).

    Args:
        points: ``(N, 3)`` candidate points (or ``(N, D)``).
        m: number of points to keep, ``1 <= m <= N``.
        start: index of the first pick; by default the point farthest from the centroid
            (deterministic).

    Returns:
        ``(m,)`` int64 indices into ``points``, no repeats.
    """
    p = np.asarray(points, dtype=np.float64)
    m = _check_count("m (number of points)", m)
    if p.ndim != 2 or len(p) == 0:
        raise InputError(f"points must be a non-empty (N, D) array, got shape {p.shape}")
    if m > len(p):
        raise InputError(f"cannot pick m={m} points from N={len(p)} by farthest-point sampling")
    if start is None:
        start = int(np.argmax(((p - p.mean(0)) ** 2).sum(1)))
    idx = np.empty(m, dtype=np.int64)
    idx[0] = start
    dist = ((p - p[start]) ** 2).sum(1)
    for i in range(1, m):
        idx[i] = int(np.argmax(dist))
        np.minimum(dist, ((p - p[idx[i]]) ** 2).sum(1), out=dist)
    return idx


def sample_points(
    shape: Shape,
    m: int = 500,
    seed=0,
    fps: bool = False,
    oversample: int = 4,
    return_colors: bool = False,
):
    """Sample ``m`` points on a shape's surface, in its canonical frame (metres).

    Faces flagged in ``shape.interior`` (covered by another part) are skipped.

    Args:
        shape: the :class:`Shape`.
        m: number of points.
        seed: a non-negative int or a ``numpy.random.Generator``.
        fps: draw ``oversample * m`` uniform points, then keep ``m`` by farthest-point
            sampling (more even coverage, no clumps).
        oversample: candidates per kept point when ``fps`` is set.
        return_colors: also return the interpolated vertex colours.

    Returns:
        ``(m, 3)`` float32 points, and ``(m, 3)`` float32 colours in [0, 1] when
        ``return_colors`` is set.
    """
    m = _check_count("m (number of points)", m)
    k = m * _check_count("oversample", oversample) if fps else m
    s = sample_surface(shape.vertices, shape.faces, k, seed, name=shape.key, skip=shape.interior)
    keep = farthest_point_sampling(s.points, m) if fps else np.arange(m)
    pts = s.points[keep].astype(np.float32)
    if not return_colors:
        return pts
    cols = s.interpolate(shape.colors, shape.faces)[keep]
    return pts, np.clip(cols, 0, 1).astype(np.float32)


def canonical_clouds(
    category: str,
    split: str = "train",
    n: int = 1,
    m: int = 500,
    fps: bool = False,
    start: int = 0,
) -> np.ndarray:
    """The canonical point clouds of ``n`` procedural instances of a category and split.

    Instance ``i`` is ``make_shape(category, instance_seeds(split, n, start)[i])``; its
    points are drawn with that seed, so the set is reproducible and the splits disjoint.

    Args:
        category: category name (``"mug"``, ...).
        split: ``"train"``, ``"val"`` or ``"test"``.
        n: number of instances.
        m: points per instance.
        fps: use farthest-point sampling (see :func:`sample_points`).
        start: index of the first instance within the split.

    Returns:
        ``(n, m, 3)`` float32 points, metres, each cloud in its instance's canonical frame.
    """
    from cass.shapes.registry import instance_seeds, make_shape

    seeds = instance_seeds(split, n, start)
    m = _check_count("m (points per cloud)", m)
    out = np.empty((len(seeds), m, 3), dtype=np.float32)
    for i, s in enumerate(seeds):
        out[i] = sample_points(make_shape(category, int(s)), m, seed=int(s), fps=fps)
    return out
