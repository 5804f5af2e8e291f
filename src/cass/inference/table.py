"""The supporting table: find its plane in the depth image, stand estimates exactly on it.

Every NOCS category rests on its canonical ``-y`` face (standing) or on its side (``y``
parallel to the table). The network predicts the tilt of the ``y`` axis with errors of a few
degrees (about 10 for cameras and mugs), while the table's normal can be measured from the
depth image to a fraction of a degree. So for an object that touches the table, the rotation
is turned by the smallest rotation that makes its rest pose exact: ``y`` onto the normal
when it is within :data:`~cass.geometry.rest_pose.LYING_TILT_DEG` of it, else ``y`` into the
table plane. The turn about the normal (yaw) stays the network's; the box centre stays put.

The plane is fitted by RANSAC to the depth points in a ring around the detections' masks,
which on a table top is mostly table. Frames where no plane holds most of those points, and
objects whose lowest observed points are not on the plane (held in a hand, stacked, or
their bottom hidden), are left alone. Objects leaning less than 45 degrees are set upright,
which is wrong for a pile in a bin: pass ``table="none"`` there.

A lying object of a category symmetric about ``y`` (a bottle, a can) has two ways to lie
that the network tells apart badly, end over end (it is trained to put the end that faces
the camera first, right for a can's look-alike ends, a coin toss for a bottle's neck):
:func:`choose_end` tries both (the second is a half turn about the normal through the box
centre), refines each with ICP against the observed points and keeps the one whose
reconstruction fits them better. A lying mug's look-alike is the half turn about its own
``x`` axis (:func:`choose_mug_end`, which keeps the handle on its side, and also asks
whether the depth leaves room for each, :func:`free_space`). ``table="snap"``
does these, and also turns a mug about its axis to face the handle its depth shows
(:func:`cass.inference.handle.face_handle`); ``table="level"`` only sets the rest pose
exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from cass.geometry.projection import backproject_pixels
from cass.geometry.rest_pose import LYING_TILT_DEG
from cass.geometry.rotations import HALF_TURN_X, axis_angle_to_matrix
from cass.inference.icp import refine_pose

__all__ = [
    "TablePlane",
    "fit_table_plane",
    "ransac_plane",
    "rest_on_table",
    "touches",
    "choose_end",
    "choose_mug_end",
    "lay_on_end",
    "free_space",
    "end_fit",
    "TABLE_MODES",
]

TABLE_MODES = ("snap", "level", "none")
RING_FRACTION = 0.15  # ring width around the masks, times the square root of a mask's mean area
MIN_INLIER_FRACTION = 0.5  # of the ring's points, for the plane to count as the table
CONTACT_M = 0.03  # an object whose lowest observed points are this close to the plane touches it
# observed points farther than this from the reconstruction count as this far in end_fit:
# leaks past the mask edge must not decide (measured: docs/results.md, Design choices)
END_FIT_CAP_M = 0.02
# a posed reconstruction's point in front of the observed depth counts up to this far in
# free_space (a point projected past the object onto the far table or wall is capped too)
FREE_SPACE_CAP_M = 0.05


@dataclass(frozen=True)
class TablePlane:
    """The plane ``normal . x + offset = 0`` (camera frame, metres); ``normal`` is a unit
    vector facing the camera. ``inliers``: the fraction of ring points within the RANSAC
    threshold."""

    normal: np.ndarray
    offset: float
    inliers: float

    def height(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` signed distances of ``(N, 3)`` points above the plane, metres."""
        return np.asarray(points, np.float64) @ self.normal + self.offset


def _count_within(P: np.ndarray, normals: np.ndarray, offsets: np.ndarray, threshold: float):
    """``(K,)`` how many of the points ``P (N, 3)`` lie within ``threshold`` of each plane
    ``normals (K, 3) . p + offsets (K,) = 0``."""
    d = P @ normals.T.astype(P.dtype) + offsets.astype(P.dtype)
    return (np.abs(d) < threshold).sum(0)


def ransac_plane(
    points: np.ndarray,
    threshold: float = 0.01,
    iterations: int = 200,
    seed: int = 0,
    score_points: int = 500,
    finalists: int = 8,
) -> tuple[np.ndarray, float, np.ndarray]:
    """The plane through most of ``points``: RANSAC on point triples, then a least-squares
    refit to the inliers.

    Each triple's plane is scored on a random ``score_points`` of the points; the
    ``finalists`` best are scored again on all of them, and the best of those is refitted.
    Scoring every triple on every point costs ``iterations x N`` distances for the same
    plane in all but the rarest frames (docs/results.md, Design choices).

    Args:
        points: ``(N, 3)``, N >= 3.
        threshold: inlier distance, metres.
        iterations: random triples tried.
        seed: seeds the triples and the scoring subset.
        score_points: points each triple is first scored on (all when N is smaller).
        finalists: triples scored again on all points.

    Returns:
        ``(normal (3,), offset, inliers (N,) bool)`` with ``normal . p + offset = 0`` on the
        plane and ``normal`` facing the origin (the camera): ``offset > 0``.
    """
    P = np.asarray(points, np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 3:
        raise ValueError(f"points: expected shape (N >= 3, 3), got {P.shape}")
    rng = np.random.default_rng(seed)
    a, b, c = (P[rng.integers(0, len(P), iterations)] for _ in range(3))
    normals = np.cross(b - a, c - a)
    length = np.linalg.norm(normals, axis=1)
    ok = length > 1e-12
    if not ok.any():
        raise ValueError("points: all triples are collinear; no plane")
    normals, offsets = normals[ok] / length[ok, None], -(a[ok] * normals[ok]).sum(1) / length[ok]
    S = P if len(P) <= score_points else P[rng.choice(len(P), score_points, replace=False)]
    # counting inliers needs no float64: float32 distances halve the time
    counts = _count_within(S.astype(np.float32), normals, offsets, threshold)
    top = np.argsort(-counts, kind="stable")[:finalists]
    counts = _count_within(P.astype(np.float32), normals[top], offsets[top], threshold)
    k = int(top[np.argmax(counts)])
    inliers = np.abs(P @ normals[k] + offsets[k]) < threshold
    centre = P[inliers].mean(0)
    normal = np.linalg.svd(P[inliers] - centre, full_matrices=False)[2][-1]
    offset = -float(normal @ centre)
    if offset < 0:
        normal, offset = -normal, -offset
    inliers = np.abs(P @ normal + offset) < threshold
    return normal, offset, inliers


def fit_table_plane(
    depth: np.ndarray,
    K: np.ndarray,
    masks: list[np.ndarray],
    seed: int = 0,
    max_points: int = 4000,
    score_points: int = 500,
) -> TablePlane | None:
    """The table under the detections, or ``None`` when no plane holds at least
    :data:`MIN_INLIER_FRACTION` of the depth points in a ring around their masks.

    Args:
        depth: ``(H, W)`` metres, 0 = missing.
        K: ``(3, 3)`` intrinsics.
        masks: the detections' ``(H, W)`` bool masks.
        seed: seeds the point subset and RANSAC.
        max_points: RANSAC runs on at most this many of the ring's points.
        score_points: of which each triple is first scored on this many
            (:func:`ransac_plane`).
    """
    if not masks:
        return None
    union = np.logical_or.reduce([np.asarray(m, bool) for m in masks])
    rows, cols = np.flatnonzero(union.any(1)), np.flatnonzero(union.any(0))
    if rows.size == 0:
        return None
    r = max(3, int(RING_FRACTION * np.sqrt(union.sum() / len(masks))))
    # the ring lies within r pixels of the masks' box: work in that crop of the frame
    y0, x0 = max(rows[0] - r, 0), max(cols[0] - r, 0)
    union = union[y0 : rows[-1] + r + 1, x0 : cols[-1] + r + 1]
    crop = np.asarray(depth)[y0 : y0 + union.shape[0], x0 : x0 + union.shape[1]]
    grown = cv2.dilate(union.astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8))
    ring = grown.astype(bool) & ~union & np.isfinite(crop) & (crop > 0)
    pixels = np.flatnonzero(ring)
    if len(pixels) < 100:
        return None
    rng = np.random.default_rng(seed)
    if len(pixels) > max_points:  # back-project only the pixels RANSAC will see
        pixels = pixels[rng.choice(len(pixels), max_points, replace=False)]
    pr, pc = np.unravel_index(pixels, ring.shape)
    points = backproject_pixels(depth, K, pr + y0, pc + x0)
    normal, offset, inliers = ransac_plane(points, seed=seed, score_points=score_points)
    if inliers.mean() < MIN_INLIER_FRACTION:
        return None
    return TablePlane(normal, offset, float(inliers.mean()))


def _turn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` to unit vector ``b`` (3, 3)."""
    axis, c = np.cross(a, b), float(a @ b)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # opposite: a half turn about any axis normal to a
        axis = np.cross(a, np.eye(3)[np.argmin(np.abs(a))])
        return axis_angle_to_matrix(axis / np.linalg.norm(axis) * np.pi)
    return axis_angle_to_matrix(axis / s * np.arctan2(s, c))


def touches(plane: TablePlane, points: np.ndarray) -> bool:
    """Whether an object whose observed points are ``points`` ``(N, 3)`` rests on
    ``plane``: its lowest points (the 2nd percentile of their heights, against depth noise)
    lie within :data:`CONTACT_M` of it."""
    if len(points) == 0:
        return False
    return abs(float(np.percentile(plane.height(points), 2))) <= CONTACT_M


def rest_on_table(R: np.ndarray, plane: TablePlane) -> tuple[np.ndarray, str]:
    """Turn a rotation by the least that makes its rest pose on ``plane`` exact.

    Args:
        R: ``(3, 3)`` rotation, camera <- object, of an object that :func:`touches` it.
        plane: the table.

    Returns:
        ``(R', how)``: ``how`` is ``"standing"`` (``y`` turned onto the normal, or onto its
        opposite for an object upside down) when ``y`` is within
        :data:`~cass.geometry.rest_pose.LYING_TILT_DEG` of the normal's line, else
        ``"lying"`` (``y`` turned into the plane).
    """
    R = np.asarray(R, np.float64)
    y, n = R[:, 1], plane.normal
    cos = float(np.clip(y @ n, -1.0, 1.0))
    if np.degrees(np.arccos(abs(cos))) <= LYING_TILT_DEG:
        return _turn(y, np.sign(cos or 1.0) * n) @ R, "standing"
    flat = y - cos * n
    return _turn(y, flat / np.linalg.norm(flat)) @ R, "lying"


def end_fit(recon: np.ndarray, R: np.ndarray, t: np.ndarray, observed: np.ndarray) -> float:
    """How well a posed reconstruction explains the observed points, metres (lower is
    better): the root mean square of each observed point's distance to the nearest point
    of ``recon @ R.T + t``, each capped at :data:`END_FIT_CAP_M`.

    Args:
        recon: ``(M, 3)`` object frame. R: ``(3, 3)``. t: ``(3,)``.
        observed: ``(P, 3)`` camera frame, P >= 1.
    """
    d = cKDTree(np.asarray(recon, np.float64) @ np.asarray(R).T + t).query(observed)[0]
    return float(np.sqrt(np.mean(np.minimum(d, END_FIT_CAP_M) ** 2)))


def free_space(
    recon: np.ndarray, R: np.ndarray, t: np.ndarray, depth: np.ndarray, K: np.ndarray
) -> float:
    """How much of a posed reconstruction stands where the camera sees through, metres
    (lower is better): the mean over the points of ``recon @ R.T + t`` that project onto a
    pixel with depth of how far each is in front of that depth, capped at
    :data:`FREE_SPACE_CAP_M` (0 for a point at or behind it). :func:`end_fit` asks whether
    the reconstruction explains each observed point; this asks the converse, whether the
    depth leaves room for the reconstruction, which tells a lying mug whose open end
    faces the camera from one whose bottom does.

    Args:
        recon: ``(M, 3)`` object frame. R: ``(3, 3)``. t: ``(3,)``.
        depth: ``(H, W)`` metres, 0 where missing. K: ``(3, 3)`` intrinsics.

    Returns:
        The mean, or 0 when no point projects onto a pixel with depth.
    """
    q = np.asarray(recon, np.float64) @ np.asarray(R, np.float64).T + np.asarray(t, np.float64)
    H, W = depth.shape
    ahead = q[:, 2] > 0
    z = np.where(ahead, q[:, 2], 1.0)
    u = np.round(K[0, 0] * q[:, 0] / z + K[0, 2]).astype(np.int64)
    v = np.round(K[1, 1] * q[:, 1] / z + K[1, 2]).astype(np.int64)
    inside = ahead & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    seen = np.asarray(depth, np.float64)[v[inside], u[inside]]
    front = q[inside, 2][seen > 0]
    seen = seen[seen > 0]
    if len(seen) == 0:
        return 0.0
    return float(np.mean(np.clip(seen - front, 0.0, FREE_SPACE_CAP_M)))


def choose_mug_end(
    recon: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    observed: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
) -> tuple[np.ndarray, bool]:
    """The end-over-end choice for a mug lying on its side.

    A mug's look-alike is the half turn about its own ``x`` axis, ``R @ HALF_TURN_X``
    (the turn ``model.flip_canonical`` trains with, :func:`cass.losses.view_canonical_flip`),
    which swaps its open and closed ends and keeps the handle on its side (the half turn
    about the table normal that :func:`choose_end` tries for bottles and cans would move
    the handle across). The pose with the lower :func:`end_fit` plus :func:`free_space`
    is kept: the first alone cannot see that a bottom is drawn where the depth looks into
    the mug's opening. The box centre stays, as the box is symmetric about it. Without
    ICP, which pulls mugs off more often than onto their pose (measured: docs/results.md,
    Design choices).

    Args:
        recon: ``(M, 3)`` the reconstruction, object frame. R: ``(3, 3)``, lying on the
            table. t: ``(3,)`` box centre. observed: ``(P, 3)`` camera frame, P >= 1.
        depth: ``(H, W)`` the frame's depth, metres. K: ``(3, 3)`` its intrinsics.

    Returns:
        ``(R', flipped)``.
    """
    R = np.asarray(R, np.float64)
    turned = R @ HALF_TURN_X

    def cost(pose: np.ndarray) -> float:
        return end_fit(recon, pose, t, observed) + free_space(recon, pose, t, depth, K)

    flipped = cost(turned) < cost(R)
    return (turned if flipped else R), bool(flipped)


def choose_end(
    recon: np.ndarray, R: np.ndarray, t: np.ndarray, observed: np.ndarray, plane: TablePlane
) -> tuple[np.ndarray, np.ndarray, bool]:
    """The end-over-end choice for an object lying on ``plane``.

    Both ways to lie, ``R`` and the half turn about the plane normal ``Rot(n, pi) @ R``,
    are refined with ICP (:func:`cass.inference.icp.refine_pose`, rigid) and set on the
    plane again (:func:`rest_on_table`); the one with the lower :func:`end_fit` is kept.

    Args:
        recon: ``(M, 3)`` the reconstruction, object frame, metres.
        R: ``(3, 3)`` rotation already lying on ``plane``. t: ``(3,)`` box centre.
        observed: ``(P, 3)`` the object's observed points, camera frame.
        plane: the table.

    Returns:
        ``(R', t', flipped)``: the chosen pose and whether it is the turned one.
    """
    R, t = np.asarray(R, np.float64), np.asarray(t, np.float64)
    best = None
    for flipped in (False, True):
        R_end, t_end = lay_on_end(recon, R, t, observed, plane, flipped)
        fit = end_fit(recon, R_end, t_end, observed)
        if best is None or fit < best[0]:
            best = (fit, R_end, t_end, flipped)
    return best[1], best[2], best[3]


def lay_on_end(
    recon: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    observed: np.ndarray,
    plane: TablePlane,
    turned: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """An object lying on ``plane`` on the end ``R`` gives (``turned=False``) or on the other
    (the half turn about the plane normal through the box centre, ``Rot(n, pi) @ R``),
    refined with ICP (:func:`cass.inference.icp.refine_pose`, rigid) and set on the plane
    again (:func:`rest_on_table`). Arguments as for :func:`choose_end`.

    Returns:
        ``(R', t')``; the start itself when ICP stood the object up.
    """
    R, t = np.asarray(R, np.float64), np.asarray(t, np.float64)
    start = axis_angle_to_matrix(plane.normal * np.pi) @ R if turned else R
    res = refine_pose(recon, start, t, observed)
    R_end, how = rest_on_table(res.R, plane)
    if how != "lying":  # ICP stood it up: keep the start, which lies
        return start, t
    return R_end, res.t
