"""Closed mesh primitives: lattice boxes with rounded edges, swept tubes, plain boxes, spheres.

All functions return ``(vertices (V, 3) float64, faces (F, 3) int64)`` with every face
wound counter-clockwise seen from outside, and every mesh closed (watertight).
"""

from __future__ import annotations

import numpy as np

from cass.shapes.builder import orient_outward

__all__ = [
    "axis_coords",
    "lattice_box",
    "round_lattice",
    "rounded_box",
    "plain_box",
    "tube",
    "icosphere",
    "taper",
]


def axis_coords(
    half: float,
    radius: float = 0.0,
    band: int = 3,
    divisions: int = 1,
    breaks=(),
    seam: float = 2e-4,
    lines=(),
) -> np.ndarray:
    """Grid coordinates along one box axis, from ``-half`` to ``half``.

    The two end bands of width ``radius`` get ``band`` steps placed so that, once the box
    is rounded by :func:`round_lattice`, they are evenly spaced in angle. The flat middle
    is split into ``divisions`` equal steps, and each value in ``breaks`` adds two lines
    ``seam`` apart (a sharp boundary for colours painted by position); each value in
    ``lines`` adds one line (finer cells where another part covers the side).

    Returns:
        ``(K,)`` strictly increasing coordinates.
    """
    radius = float(min(max(radius, 0.0), half))
    inner = half - radius
    mid = np.linspace(-inner, inner, max(int(divisions), 1) + 1)
    parts = [mid]
    if radius > 1e-9 and band > 0:
        phi = np.linspace(0.0, np.pi / 4, band + 1)[1:]
        off = radius * np.tan(phi)
        parts += [-inner - off, inner + off]
    for b in breaks:
        if -inner + seam < b < inner - seam:
            parts.append(np.array([b - seam / 2, b + seam / 2]))
    parts.append(np.array([x for x in lines if -inner < x < inner], dtype=np.float64))
    c = np.unique(np.round(np.concatenate(parts), 9))
    keep = np.concatenate([[True], np.diff(c) > 1e-7])
    return c[keep]


def lattice_box(xs: np.ndarray, ys: np.ndarray, zs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The surface of the box ``[xs[0], xs[-1]] x [ys[0], ys[-1]] x [zs[0], zs[-1]]``.

    Each side is a grid on the given coordinates; sides share their edge vertices, so the
    mesh is watertight.

    Args:
        xs, ys, zs: ``(Kx,)``, ``(Ky,)``, ``(Kz,)`` increasing coordinates, at least two each.

    Returns:
        ``vertices (V, 3)``, ``faces (F, 3)``.
    """
    xs, ys, zs = (np.asarray(a, dtype=np.float64) for a in (xs, ys, zs))
    nx, ny, nz = len(xs), len(ys), len(zs)
    on = np.zeros((nx, ny, nz), dtype=bool)
    on[[0, -1], :, :] = True
    on[:, [0, -1], :] = True
    on[:, :, [0, -1]] = True
    idx = np.full((nx, ny, nz), -1, dtype=np.int64)
    ii, jj, kk = np.nonzero(on)
    idx[ii, jj, kk] = np.arange(len(ii))
    verts = np.stack([xs[ii], ys[jj], zs[kk]], axis=1)

    def grid_faces(g: np.ndarray, positive: bool) -> np.ndarray:
        # g[u, v] with (u, v, outward axis) right-handed when positive
        a, b = g[:-1, :-1], g[1:, :-1]
        c, d = g[1:, 1:], g[:-1, 1:]
        f = np.concatenate(
            [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
        )
        return f if positive else f[:, ::-1]

    faces = [
        grid_faces(idx[-1], True),  # +x: (y, z)
        grid_faces(idx[0], False),
        grid_faces(idx[:, -1, :].T, True),  # +y: (z, x)
        grid_faces(idx[:, 0, :].T, False),
        grid_faces(idx[:, :, -1], True),  # +z: (x, y)
        grid_faces(idx[:, :, 0], False),
    ]
    return verts, np.concatenate(faces)


def round_lattice(vertices: np.ndarray, half, radius: float) -> np.ndarray:
    """Move points of a centred box surface onto the box with edges rounded by ``radius``.

    Args:
        vertices: ``(V, 3)`` points on the surface of the box ``[-half, half]``.
        half: ``(3,)`` half extents.
        radius: edge radius, at most the smallest half extent.

    Returns:
        ``(V, 3)`` rounded positions (flat parts of the sides are unchanged).
    """
    half = np.asarray(half, dtype=np.float64)
    radius = float(min(radius, half.min()))
    if radius <= 0:
        return np.asarray(vertices, dtype=np.float64).copy()
    inner = half - radius
    q = np.clip(vertices, -inner, inner)
    n = vertices - q
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return q + radius * n / np.maximum(length, 1e-12)


def rounded_box(
    half,
    radius: float = 0.0,
    band: int = 3,
    divisions=(1, 1, 1),
    breaks=((), (), ()),
    lines=((), (), ()),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A centred box with rounded edges and corners.

    Args:
        half: ``(3,)`` half extents (metres).
        radius: edge radius (clamped to the smallest half extent).
        band: angular steps per quarter of the rounded edges (each side does 45 degrees).
        divisions: ``(3,)`` steps across the flat part of each axis.
        breaks: per axis, coordinates of sharp colour boundaries (see :func:`axis_coords`).
        lines: per axis, coordinates of extra single grid lines.

    Returns:
        ``vertices (V, 3)``, ``faces (F, 3)``, and ``flat (V, 3)``: each vertex's position
        on the unrounded box, handy for painting regions by position.
    """
    half = np.asarray(half, dtype=np.float64)
    radius = float(min(radius, half.min()))
    coords = [
        axis_coords(half[i], radius, band, divisions[i], breaks[i], lines=lines[i])
        for i in range(3)
    ]
    flat, faces = lattice_box(*coords)
    return round_lattice(flat, half, radius), faces, flat


def plain_box(center, half) -> tuple[np.ndarray, np.ndarray]:
    """An axis-aligned box: 8 vertices, 12 triangles.

    Args:
        center: ``(3,)`` centre.
        half: ``(3,)`` half extents.
    """
    v, f = lattice_box(*[np.array([-h, h]) for h in np.asarray(half, float)])
    return v + np.asarray(center, float), f


def taper(vertices: np.ndarray, y0: float, y1: float, sx: float, sz: float) -> np.ndarray:
    """Scale x and z linearly with height: factor 1 at ``y0`` to ``(sx, sz)`` at ``y1``.

    Args:
        vertices: ``(V, 3)`` positions.
        y0, y1: heights where the scale is 1 and ``(sx, sz)``.

    Returns:
        ``(V, 3)`` tapered positions (about the x = z = 0 axis).
    """
    t = np.clip((vertices[:, 1] - y0) / (y1 - y0), 0.0, 1.0)
    out = vertices.copy()
    out[:, 0] *= 1 + t * (sx - 1)
    out[:, 2] *= 1 + t * (sz - 1)
    return out


def tube(
    path: np.ndarray,
    normals: np.ndarray,
    binormals: np.ndarray,
    a,
    b,
    segments: int = 16,
) -> tuple[np.ndarray, np.ndarray]:
    """A closed tube of elliptic cross-section swept along a path, capped at both ends.

    Args:
        path: ``(P, 3)`` centre line.
        normals: ``(P, 3)`` unit vectors across the path (the ``a`` semi-axis).
        binormals: ``(P, 3)`` unit vectors across the path, orthogonal to ``normals``.
        a: scalar or ``(P,)`` semi-axis along ``normals``.
        b: scalar or ``(P,)`` semi-axis along ``binormals``.
        segments: vertices around each cross-section.

    Returns:
        ``vertices (P * segments + 2, 3)``, ``faces (F, 3)``.
    """
    path = np.asarray(path, dtype=np.float64)
    p = len(path)
    a = np.broadcast_to(np.asarray(a, float), (p,))
    b = np.broadcast_to(np.asarray(b, float), (p,))
    phi = np.arange(segments) * (2 * np.pi / segments)
    ring = (
        path[:, None, :]
        + (a[:, None] * np.cos(phi)[None, :])[..., None] * normals[:, None, :]
        + (b[:, None] * np.sin(phi)[None, :])[..., None] * binormals[:, None, :]
    )
    verts = np.concatenate([ring.reshape(-1, 3), path[[0, -1]]])
    idx = np.arange(p * segments).reshape(p, segments)
    i0, i1 = idx[:-1], idx[1:]
    j0, j1 = np.roll(i0, -1, axis=1), np.roll(i1, -1, axis=1)
    c0, c1 = p * segments, p * segments + 1
    faces = np.concatenate(
        [
            np.stack([i0, i1, j1], -1).reshape(-1, 3),
            np.stack([i0, j1, j0], -1).reshape(-1, 3),
            np.stack([np.full(segments, c0), idx[0], np.roll(idx[0], -1)], -1),
            np.stack([idx[-1], np.full(segments, c1), np.roll(idx[-1], -1)], -1),
        ]
    )
    return verts, orient_outward(verts, faces)


def icosphere(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """A unit sphere from a subdivided icosahedron (``20 * 4**subdivisions`` faces)."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(m.vertices, dtype=np.float64)
    return v / np.linalg.norm(v, axis=1, keepdims=True), np.asarray(m.faces, dtype=np.int64)
