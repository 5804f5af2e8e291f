"""Shape reconstruction metrics: Chamfer distance and exact Earth Mover's Distance.

Both compare two point clouds in the same (canonical, metric) frame.

- Chamfer distance (the CASS/NOCS convention): the sum of the two directional means of
  *squared* nearest-neighbour distances, ``mean_a min_b |a-b|^2 + mean_b min_a |a-b|^2``
  (m^2; papers print it x1e-3). The unsquared variant sums the means of the distances (m).
- EMD: the mean Euclidean distance under the optimal one-to-one assignment between two
  equal-size samples (``scipy.optimize.linear_sum_assignment``; exact, no approximation), m.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from cass.errors import InputError

__all__ = ["nearest_sq_distances", "chamfer_distance", "earth_movers_distance"]

_BLOCK = 2048


def _as_cloud(points: np.ndarray, name: str) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] == 0:
        raise InputError(f"{name}: expected a non-empty (N, 3) point cloud, got {points.shape}")
    return points


def nearest_sq_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared distance from each point of ``a`` to its nearest point of ``b``.

    Args:
        a: ``(N, 3)`` points.
        b: ``(M, 3)`` points.

    Returns:
        ``(N,)`` float64 squared distances (computed in blocks; memory O(block * M)).
    """
    a = _as_cloud(a, "a")
    b = _as_cloud(b, "b")
    out = np.empty(len(a), dtype=np.float64)
    b_sq = np.einsum("ij,ij->i", b, b)
    for start in range(0, len(a), _BLOCK):
        block = a[start : start + _BLOCK]
        d = np.einsum("ij,ij->i", block, block)[:, None] + b_sq[None, :] - 2.0 * block @ b.T
        out[start : start + _BLOCK] = np.maximum(d.min(axis=1), 0.0)
    return out


def chamfer_distance(a: np.ndarray, b: np.ndarray, squared: bool = True) -> float:
    """Symmetric Chamfer distance between two clouds.

    Args:
        a: ``(N, 3)`` points (e.g. a reconstruction, metres).
        b: ``(M, 3)`` points (e.g. the ground-truth model).
        squared: True for the sum of mean squared nearest-neighbour distances (m^2), False
            for the sum of mean distances (m).

    Returns:
        The distance, a float.
    """
    d_ab = nearest_sq_distances(a, b)
    d_ba = nearest_sq_distances(b, a)
    if not squared:
        d_ab, d_ba = np.sqrt(d_ab), np.sqrt(d_ba)
    return float(d_ab.mean() + d_ba.mean())


def earth_movers_distance(
    a: np.ndarray,
    b: np.ndarray,
    n_points: int | None = 500,
    rng: np.random.Generator | None = None,
) -> float:
    """Exact EMD: mean distance of the optimal one-to-one matching of equal-size samples.

    Both clouds are subsampled without replacement to ``n = min(len(a), len(b), n_points)``
    points (all of them when ``n`` equals their size), then matched with the Hungarian
    algorithm on Euclidean distances.

    Args:
        a: ``(N, 3)`` points.
        b: ``(M, 3)`` points.
        n_points: sample size cap (``None``: no cap). Cost grows as ``n^3``; 500 points take
            about 10 ms.
        rng: generator for the subsampling (default: ``np.random.default_rng(0)``).

    Returns:
        The mean matched distance (metres for metric clouds), a float.
    """
    a = _as_cloud(a, "a")
    b = _as_cloud(b, "b")
    rng = np.random.default_rng(0) if rng is None else rng
    n = min(len(a), len(b)) if n_points is None else min(len(a), len(b), int(n_points))
    if n < 1:
        raise InputError(f"n_points must be >= 1, got {n_points}")
    if len(a) > n:
        a = a[rng.choice(len(a), n, replace=False)]
    if len(b) > n:
        b = b[rng.choice(len(b), n, replace=False)]
    diff = a[:, None, :] - b[None, :, :]
    cost = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].mean())
