"""What a frame's depth shows of a tracked object near where its pose puts it.

The posed reconstruction is projected into the image; its silhouette (the convex hull of
the projected points, widened by a margin) bounds the pixels searched, and of their
back-projected depth points only those within a gate of the posed reconstruction are kept.
Those points are what ICP aligns the reconstruction to; the pixels whose points lie close to
the aligned reconstruction are the object's mask.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from cass.geometry.projection import project

__all__ = ["Observation", "observe", "model_mask"]


@dataclass
class Observation:
    """Depth points near a posed reconstruction.

    Attributes:
        points: ``(P, 3)`` camera-frame points, metres, at most the requested number.
        pixels: ``(P, 2)`` their (row, col).
        in_view: whether at least ``view_share`` of the posed reconstruction's points
            project inside the image in front of the camera (an object at the image's edge
            is in view while enough of it shows).
        region_pixels: pixels of the silhouette searched (before the gate).
    """

    points: np.ndarray
    pixels: np.ndarray
    in_view: bool
    region_pixels: int


def _front_pixels(cloud: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``(F, 2)`` (u, v) of the points of ``cloud (M, 3)`` in front of the camera."""
    front = cloud[cloud[:, 2] > 0.05]
    return project(front, K) if len(front) else np.zeros((0, 2))


def _silhouette(uv: np.ndarray, shape, margin: int):
    """The widened convex hull of the projected points ``uv (F, 2)``: a bool crop and its
    ``(y1, x1)`` origin, or ``None`` when nothing of it falls in the image."""
    H, W = shape
    if len(uv) < 3:
        return None
    x1, y1 = np.floor(uv.min(0)).astype(int) - margin
    x2, y2 = np.ceil(uv.max(0)).astype(int) + margin + 1
    x1, y1, x2, y2 = max(x1, 0), max(y1, 0), min(x2, W), min(y2, H)
    if x2 - x1 < 2 or y2 - y1 < 2:
        return None
    crop = np.zeros((y2 - y1, x2 - x1), np.uint8)
    hull = cv2.convexHull(np.round(uv - [x1, y1]).astype(np.int32))
    cv2.fillConvexPoly(crop, hull, 1)
    if margin > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin + 1, 2 * margin + 1))
        crop = cv2.dilate(crop, kernel)
    return crop.astype(bool), (y1, x1)


def _backproject_crop(depth, K, crop, origin):
    y1, x1 = origin
    h, w = crop.shape
    z = depth[y1 : y1 + h, x1 : x1 + w]
    valid = crop & np.isfinite(z) & (z > 0)
    rows, cols = np.nonzero(valid)
    zz = z[rows, cols].astype(np.float64)
    rows, cols = rows + y1, cols + x1
    x = (cols - K[0, 2]) * zz / K[0, 0]
    y = (rows - K[1, 2]) * zz / K[1, 1]
    return np.stack([x, y, zz], -1), np.stack([rows, cols], -1), int(crop.sum())


def observe(
    cloud: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    *,
    gate: float,
    margin: int = 8,
    n: int = 300,
    seed: int = 0,
    distances=None,
    view_share: float = 0.3,
) -> Observation:
    """The depth points near a posed reconstruction.

    Args:
        cloud: ``(M, 3)`` the reconstruction posed in the camera frame, metres.
        depth: ``(H, W)`` metres, 0 or NaN = none.
        K: ``(3, 3)`` intrinsics.
        gate: keep points within this distance (metres) of ``cloud``.
        margin: pixels the silhouette is widened by.
        n: at most this many points (a deterministic subsample).
        seed: the subsample's seed.
        distances: ``distances(points (P, 3), bound) -> (P,)`` each point's distance to
            ``cloud`` (inf beyond ``bound``), when the caller has a k-d tree of it already;
            by default one is built.
        view_share: the smallest share of ``cloud`` inside the image of an object in view.
    """
    H, W = depth.shape
    uv = _front_pixels(cloud, K)
    u, v = uv.T
    inside = np.count_nonzero((u >= 0) & (u < W) & (v >= 0) & (v < H))
    in_view = bool(inside >= view_share * len(cloud))
    empty = Observation(np.zeros((0, 3)), np.zeros((0, 2), np.int64), in_view, 0)
    sil = _silhouette(uv, (H, W), margin)
    if sil is None:
        return empty
    points, pixels, area = _backproject_crop(depth, K, *sil)
    if len(points) == 0:
        return Observation(points, pixels, in_view, area)
    rng = np.random.default_rng(seed)
    if len(points) > 4 * n:  # a subsample before the gate: the gate keeps most of them
        keep = np.sort(rng.choice(len(points), 4 * n, replace=False))
        points, pixels = points[keep], pixels[keep]
    if distances is None:
        near = cKDTree(cloud).query(points, distance_upper_bound=gate)[0] <= gate
    else:
        near = distances(points, gate) <= gate
    points, pixels = points[near], pixels[near]
    if len(points) > n:
        keep = np.sort(rng.choice(len(points), n, replace=False))
        points, pixels = points[keep], pixels[keep]
    return Observation(points, pixels, in_view, area)


def model_mask(
    cloud: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    *,
    near: float = 0.015,
    confirm: bool = True,
    distances=None,
) -> np.ndarray:
    """``(H, W)`` bool: the silhouette pixels of the posed ``cloud (M, 3)`` whose depth point
    lies within ``near`` metres of it (pixels without depth inside the silhouette count in,
    pixels of something in front of it do not); with ``confirm=False`` the whole
    silhouette. ``distances`` is as :func:`observe` takes it."""
    H, W = depth.shape
    mask = np.zeros((H, W), bool)
    sil = _silhouette(_front_pixels(cloud, K), (H, W), 0)
    if sil is None:
        return mask
    crop, (y1, x1) = sil
    if not confirm:
        mask[y1 : y1 + crop.shape[0], x1 : x1 + crop.shape[1]] = crop
        return mask
    h, w = crop.shape
    z = depth[y1 : y1 + h, x1 : x1 + w]
    missing = crop & ~(np.isfinite(z) & (z > 0))
    points, pixels, _ = _backproject_crop(depth, K, crop, (y1, x1))
    if len(points):
        if distances is None:
            close = cKDTree(cloud).query(points, distance_upper_bound=near)[0] <= near
        else:
            close = distances(points, near) <= near
        mask[pixels[close, 0], pixels[close, 1]] = True
    mask[y1 : y1 + h, x1 : x1 + w] |= missing
    return mask
