"""A mug's turn about its own axis from its handle in the depth points.

The network's yaw of a mug is its weakest rotation (measured: docs/results.md, Design
choices). But the depth shows the handle directly: seen along the mug's axis, the
body's points lie on a circle and the handle's stick out of it. :func:`face_handle` fits
that circle to the observed points, takes the points a little beyond it, at the handle's
height and near the reconstruction, as the handle, and turns the mug about its own axis
until its +x axis (the handle's side in the NOCS frame) points at them.

The same holds for a mug lying on its side (its axis then lies in the table plane), once
:func:`cass.inference.table.choose_mug_end` has chosen which end is which.

A turn is made only when it is believable: enough handle points, pointing one way, and
within :data:`HANDLE_MAX_TURN_DEG` of the network's yaw, so a mug whose handle is hidden
keeps the network's guess.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from cass.geometry.rotations import axis_angle_to_matrix

__all__ = [
    "HANDLE_MARGIN_M",
    "HANDLE_REACH_M",
    "HANDLE_NEAR_M",
    "HANDLE_HEIGHTS",
    "HANDLE_MIN_POINTS",
    "HANDLE_MIN_CONCENTRATION",
    "HANDLE_MAX_TURN_DEG",
    "fit_circle",
    "face_handle",
]

# the handle tests below (measured: docs/results.md, Design choices)
HANDLE_MARGIN_M = 0.012  # a handle point lies this far outside the body's circle, at least,
HANDLE_REACH_M = 0.05  # and this far at most,
HANDLE_NEAR_M = 0.03  # within this distance of the posed reconstruction,
HANDLE_HEIGHTS = (0.15, 0.95)  # and between these fractions of its height: a mask that
# leaks onto the table (or a neighbour) must not make a handle
HANDLE_MIN_POINTS = 8  # fewer points beyond the circle: no handle seen
HANDLE_MIN_CONCENTRATION = 0.8  # length of the mean unit direction of the handle points
HANDLE_MAX_TURN_DEG = 45.0  # a larger turn is more likely a false handle than a wrong yaw


def _circle_lsq(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """The algebraic (Kasa) least-squares circle through ``(P, 2)`` points."""
    A = np.c_[2 * xy, np.ones(len(xy))]
    sol = np.linalg.lstsq(A, (xy**2).sum(1), rcond=None)[0]
    centre = sol[:2]
    return centre, float(np.sqrt(max(sol[2] + centre @ centre, 0.0)))


def _circumcircles(triples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres ``(K, 2)`` and radii ``(K,)`` of the circles through ``(K, 3, 2)`` point
    triples; NaN or infinite where a triple is collinear."""
    a, b, c = triples[:, 0], triples[:, 1], triples[:, 2]
    d = 2 * (
        a[:, 0] * (b[:, 1] - c[:, 1])
        + b[:, 0] * (c[:, 1] - a[:, 1])
        + c[:, 0] * (a[:, 1] - b[:, 1])
    )
    sa, sb, sc = (a**2).sum(1), (b**2).sum(1), (c**2).sum(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (sa * (b[:, 1] - c[:, 1]) + sb * (c[:, 1] - a[:, 1]) + sc * (a[:, 1] - b[:, 1])) / d
        uy = (sa * (c[:, 0] - b[:, 0]) + sb * (a[:, 0] - c[:, 0]) + sc * (b[:, 0] - a[:, 0])) / d
    centres = np.c_[ux, uy]
    return centres, np.linalg.norm(a - centres, axis=1)


def fit_circle(
    xy: np.ndarray, tries: int = 64, inlier: float = 0.002, seed: int = 0
) -> tuple[np.ndarray, float]:
    """A circle through 2D points, robust to the points that are not on it.

    RANSAC: of the circles through ``tries`` random triples of points (seeded, so the
    result is deterministic), the one with the most points within ``inlier`` metres; then
    the algebraic (Kasa) least-squares fit, twice, to the points within 2.5 median
    distances (of those points) of the last circle, and within ``inlier`` at least. A
    handle or stray pixels do not pull it as long as the circle holds the most points.

    Args:
        xy: ``(P, 2)`` points, P >= 3.

    Returns:
        ``(centre (2,), radius)``.
    """
    xy = np.asarray(xy, np.float64)
    centres, radii = _circumcircles(
        xy[np.random.default_rng(seed).integers(0, len(xy), (tries, 3))]
    )
    ok = np.isfinite(radii) & (radii > 0)
    if not ok.any():  # every triple collinear (or repeated)
        return _circle_lsq(xy)
    off = np.abs(np.linalg.norm(xy[None] - centres[:, None], axis=2) - radii[:, None])
    counts = np.where(ok, (off <= inlier).sum(1), -1)
    k = int(np.argmax(counts))
    centre, radius = centres[k], float(radii[k])
    for _ in range(2):
        off = np.abs(np.linalg.norm(xy - centre, axis=1) - radius)
        on = off[off <= inlier]
        if len(on) < 3:
            break
        centre, radius = _circle_lsq(xy[off <= max(2.5 * float(np.median(on)), inlier)])
    return centre, radius


def _plane_basis(up: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the plane normal to ``up``, the first along ``x``'s part."""
    e1 = x - up * (x @ up)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(up, e1)


def _body_axis(recon: np.ndarray) -> np.ndarray:
    """The object-frame point ``(x, 0, z)`` on a reconstructed mug's body axis, ``(3,)``."""
    centre, _ = fit_circle(np.asarray(recon, np.float64)[:, [0, 2]])
    return np.array([centre[0], 0.0, centre[1]])


def face_handle(
    recon: np.ndarray, R: np.ndarray, t: np.ndarray, observed: np.ndarray
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Turn a mug, standing or lying, about its axis to face the handle seen in ``observed``.

    Args:
        recon: ``(M, 3)`` the reconstruction, object frame (+x: the handle's side).
        R: ``(3, 3)`` rotation whose y axis is the mug's axis.
        t: ``(3,)`` box centre, camera frame.
        observed: ``(P, 3)`` the mug's observed points, camera frame.

    Returns:
        ``(R', t', turned)``: the pose turned about the line of the reconstruction's
        body axis, or ``(R, t, False)`` when no believable handle shows.
    """
    R, t = np.asarray(R, np.float64), np.asarray(t, np.float64)
    recon, observed = np.asarray(recon, np.float64), np.asarray(observed, np.float64)
    if len(observed) < 3 * HANDLE_MIN_POINTS:
        return R, t, False
    up = R[:, 1]
    e1, e2 = _plane_basis(up, R[:, 0])
    xy = np.c_[observed @ e1, observed @ e2]
    centre, radius = fit_circle(xy)
    out = xy - centre
    dist = np.linalg.norm(out, axis=1)
    height = (observed - t) @ up  # along the object's y axis
    bottom, top = float(recon[:, 1].min()), float(recon[:, 1].max())
    low, high = (bottom + f * (top - bottom) for f in HANDLE_HEIGHTS)
    near = cKDTree(recon @ R.T + t).query(observed)[0] <= HANDLE_NEAR_M
    handle = (
        (dist > radius + HANDLE_MARGIN_M)
        & (dist < radius + HANDLE_REACH_M)
        & (height > low)
        & (height < high)
        & near
    )
    if handle.sum() < HANDLE_MIN_POINTS:
        return R, t, False
    mean = (out[handle] / dist[handle, None]).mean(0)
    if np.linalg.norm(mean) < HANDLE_MIN_CONCENTRATION:
        return R, t, False
    # e1 is the network's +x in the plane, so the turn is the handle direction's angle
    angle = float(np.arctan2(mean[1], mean[0]))
    if abs(np.degrees(angle)) > HANDLE_MAX_TURN_DEG:
        return R, t, False
    turn = axis_angle_to_matrix(up * angle)
    pivot = R @ _body_axis(recon) + t  # the mug turns about its own axis
    return turn @ R, pivot + turn @ (t - pivot), True
