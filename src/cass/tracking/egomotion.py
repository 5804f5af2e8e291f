"""The camera's motion between two frames, from their whole depth maps.

Objects at rest move in the camera frame only by the camera's motion, and the whole depth map
(table, floor, walls and the objects together) pins that motion down far better than any one
object does: a laptop alone slides along its hinge, a can along its axis. So each frame a
sparse grid of its depth points is aligned to the previous frame's by robust point-to-plane
ICP (:func:`cass.inference.icp.refine_pose`), from the motion the constant-velocity model
predicts.
"""

from __future__ import annotations

import numpy as np

from cass.inference.icp import refine_pose

__all__ = ["scene_points", "camera_motion"]


def scene_points(depth: np.ndarray, K: np.ndarray, n: int = 1500, seed: int = 0) -> np.ndarray:
    """``(<=n, 3)`` camera-frame points of a regular pixel grid of ``depth (H, W)`` (metres;
    0 or NaN = none), thinned at random to ``n``."""
    H, W = depth.shape
    stride = max(1, int(np.sqrt(H * W / (3 * n))))
    rows, cols = np.mgrid[stride // 2 : H : stride, stride // 2 : W : stride]
    z = depth[rows, cols].astype(np.float64)
    ok = np.isfinite(z) & (z > 0)
    rows, cols, z = rows[ok], cols[ok], z[ok]
    pts = np.stack([(cols - K[0, 2]) * z / K[0, 0], (rows - K[1, 2]) * z / K[1, 1], z], -1)
    if len(pts) > n:
        pts = pts[np.sort(np.random.default_rng(seed).choice(len(pts), n, replace=False))]
    return pts


def camera_motion(
    previous: np.ndarray,
    current: np.ndarray,
    guess: np.ndarray,
    *,
    iterations: int = 15,
    max_distance: float = 0.05,
    min_inliers: float = 0.5,
) -> tuple[np.ndarray, bool]:
    """The rigid motion ``M (4, 4)`` with ``x_current ~ M x_previous``.

    Args:
        previous: ``(P, 3)`` the previous frame's points (:func:`scene_points`).
        current: ``(Q, 3)`` this frame's.
        guess: ``(4, 4)`` the predicted motion ICP starts from.
        iterations, max_distance: ICP's (metres).
        min_inliers: a result with fewer inliers is refused.

    Returns:
        ``(M, ok)``: the motion, and whether ICP found it (otherwise ``guess``).
    """
    if len(previous) < 50 or len(current) < 50:
        return guess, False
    res = refine_pose(
        previous,
        guess[:3, :3],
        guess[:3, 3],
        current,
        iterations=iterations,
        max_distance=max_distance,
        min_points=50,
    )
    if res.inlier_fraction < min_inliers:
        return guess, False
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = res.R, res.t
    return M, True
