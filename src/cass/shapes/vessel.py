"""Open thin-walled vessels (mugs, bowls): outer wall, rounded lip, inner wall and floor.

The whole vessel is one profile, revolved into one closed surface: up the outside, over a
semicircular lip, down the inside (the outer wall offset inwards by the wall thickness,
along its normals) and across the inner floor to the axis.
"""

from __future__ import annotations

import numpy as np

from cass.shapes.profiles import Profile

__all__ = ["polyline_normals", "add_vessel_wall"]


def polyline_normals(pts: np.ndarray) -> np.ndarray:
    """Unit normals ``(K, 2)`` of a profile polyline ``(K, 2)`` going up its wall.

    The normal is the tangent turned by -90 degrees: it points away from the axis side
    (outwards, and downwards under an overhang).
    """
    pts = np.asarray(pts, dtype=np.float64)
    t = np.gradient(pts, axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    return np.stack([t[:, 1], -t[:, 0]], axis=1)


def add_vessel_wall(
    profile: Profile,
    wall: np.ndarray,
    thickness: float,
    floor_y: float,
    inner_material: int,
    lip_material: int | None = None,
    outer_material: int | None = None,
    lip_steps: int = 6,
    breaks=(),
    inner_breaks=(),
    fillet: float = 0.004,
    floor_steps: int = 3,
) -> Profile:
    """Continue ``profile`` up an outer wall, over the lip, down the inside and to the axis.

    Args:
        profile: a profile whose current point is ``wall[0]`` (the base is drawn already).
        wall: ``(K, 2)`` outer wall points ``(r, y)`` from its bottom to the rim; the last
            point is the outermost point of the lip's semicircle.
        thickness: wall thickness (metres).
        floor_y: height of the inner floor.
        inner_material: material of the inner wall and floor.
        lip_material: material of the lip (default: keep the wall's).
        outer_material: material of the outer wall (default: keep the current one).
        lip_steps: segments of the lip semicircle.
        breaks: heights of sharp colour boundaries on the outer wall.
        inner_breaks: heights of sharp colour boundaries on the inner wall.
        fillet: radius-like size of the rounded inner corner at the floor.
        floor_steps: segments of the floor from the corner to the axis.

    Returns:
        ``profile``, now ending on the axis at ``floor_y`` (a closed profile).
    """
    wall = np.asarray(wall, dtype=np.float64)
    if outer_material is not None:
        profile.set_material(outer_material)
    for p in wall[1:]:
        profile.line_to(p[0], p[1], 1, breaks=breaks)
    normals = polyline_normals(wall)
    n_rim = normals[-1]
    centre = wall[-1] - n_rim * thickness / 2
    a0 = np.arctan2(n_rim[1], n_rim[0])
    if lip_material is not None:
        profile.set_material(lip_material)
    # sweep over the top: from the outward normal through the up tangent to the inside
    profile.arc(centre, thickness / 2, a0, a0 + np.pi, lip_steps)
    profile.set_material(inner_material)
    inner = (wall - normals * thickness)[::-1]
    # cut the inner wall where it reaches the floor
    below = np.nonzero(inner[:, 1] <= floor_y)[0]
    if len(below) and below[0] > 0:
        k = below[0]
        p0, p1 = inner[k - 1], inner[k]
        t = (p0[1] - floor_y) / max(p0[1] - p1[1], 1e-12)
        corner = p0 + t * (p1 - p0)
        inner = np.vstack([inner[:k], corner])
    else:
        corner = np.array([inner[-1, 0], floor_y])
        inner = np.vstack([inner, corner]) if inner[-1, 1] > floor_y + 1e-6 else inner
    # rounded corner: stop the wall `fillet` before the corner, curve onto the floor
    seg = np.linalg.norm(np.diff(inner, axis=0), axis=1)
    from_end = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])
    f = min(fillet, 0.45 * corner[0], 0.45 * from_end[0])
    keep = from_end > f
    wall_in = inner[keep]
    # the point `f` before the corner along the wall
    j = int(np.nonzero(keep)[0][-1])
    dist = from_end[j] - f
    direction = inner[j + 1] - inner[j]
    start_fillet = inner[j] + direction / max(np.linalg.norm(direction), 1e-12) * dist
    for p in wall_in[1:]:
        profile.line_to(p[0], p[1], 1, breaks=inner_breaks)
    profile.line_to(start_fillet[0], start_fillet[1], 1, breaks=inner_breaks)
    profile.quad_to(corner, (corner[0] - f, floor_y), 3)
    profile.line_to(0.0, floor_y, floor_steps)
    return profile
