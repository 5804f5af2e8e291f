"""Robust ICP: refine an estimated pose (and optionally a uniform scale) on observed depth.

The observed cloud is a partial, noisy view of the object, possibly with a few background
points bleeding through the mask; the reconstruction is the complete shape. So
correspondences go **observed -> model**: every observed point is matched with its nearest
point of the posed reconstruction (the other direction would drag the hidden back side of
the model onto the visible front). Each match is weighted with Tukey's biweight of its
residual under a cut-off that starts at a quarter of the object's box diagonal and shrinks
towards three median residuals, so background points drop out.

Two solvers (``method``):

- ``"plane"`` (default): robust point-to-plane Gauss-Newton. The residual is the distance
  of the observed point to the tangent plane of its model point (normals by local PCA of
  the reconstruction), or its distance beyond one point spacing where that is larger. A
  decoder's cloud is sparse (~500 points, 1-2 cm apart) and point-to-plane does not pay for
  that spacing; it converges in ~5-10 iterations, with a uniform scale if asked.
- ``"point"``: point-to-point, each iteration the weighted Umeyama closed form
  ``observed ~ s * R @ model + t``. Simple, but on a sparse cloud it is biased by the point
  spacing and slides slowly along smooth surfaces: on the tests' shapes it ends several
  degrees off where ``"plane"`` ends within one.

Guard rails: too few observed points or final inliers, or a final robust residual no better
than the initial one, and the input pose comes back unchanged (``changed=False``).

Symmetric objects need nothing special: their spin about the symmetry axis is unobserved,
and the small damping of the Gauss-Newton step keeps that angle where the estimate put it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from cass.errors import InputError

__all__ = [
    "IcpResult",
    "IcpModel",
    "refine_pose",
    "weighted_umeyama",
    "estimate_normals",
    "METHODS",
]

METHODS = ("plane", "point")

# Tukey's cut-off in median residuals (4.685 sigma for 95% Gaussian efficiency; the median
# of a 3D Gaussian distance is ~1.54 sigma)
_TUKEY_MEDIANS = 3.0
# Levenberg-Marquardt damping of the point-to-plane step, relative to the mean diagonal of
# its normal matrix
_DAMPING = 1e-3
# largest rotation (radians) and translation (box diagonals) of one point-to-plane step
_MAX_TURN, _MAX_SHIFT = 0.2, 0.1


@dataclass
class IcpResult:
    """The outcome of :func:`refine_pose`: ``x_cam ~ scale * R @ x_obj + t``.

    Attributes:
        R: ``(3, 3)`` rotation, camera <- object (the input's when ``changed`` is False).
        t: ``(3,)`` translation, metres.
        scale: uniform scale to apply to the reconstruction and its size about the object
            origin (exactly 1.0 unless ``scale=True`` and the refinement was kept).
        changed: whether the refined pose was kept.
        iterations: ICP iterations run.
        rmse_before: robust RMSE (metres) of the input pose: the root mean square of the
            observed points' residuals (for ``"plane"`` the distance to the nearest model
            point's tangent plane, see the module docstring; for ``"point"`` to the point
            itself), each capped at the final cut-off (NaN when there were too few
            observed points to try).
        rmse_after: the same for the refined pose (also when it was rejected).
        inlier_fraction: share of observed points whose residual under the refined pose
            is within the final cut-off.
    """

    R: np.ndarray
    t: np.ndarray
    scale: float
    changed: bool
    iterations: int
    rmse_before: float
    rmse_after: float
    inlier_fraction: float

    @property
    def pose(self) -> np.ndarray:
        """``(4, 4)`` ``[scale * R | t]``, camera <- object."""
        T = np.eye(4)
        T[:3, :3] = self.scale * self.R
        T[:3, 3] = self.t
        return T


def weighted_umeyama(
    source: np.ndarray,
    target: np.ndarray,
    weights: np.ndarray,
    *,
    scale: bool = False,
    scale_range: tuple[float, float] = (0.0, np.inf),
) -> tuple[float, np.ndarray, np.ndarray]:
    """Weighted least squares ``target ~ s * R @ source + t`` (Umeyama 1991), one problem.

    A lean single-problem form of :func:`cass.geometry.alignment.umeyama` that can fix
    ``s = 1`` or clamp it (the translation is then solved for the clamped scale).

    Args:
        source: ``(N, 3)`` points.
        target: ``(N, 3)`` corresponding points.
        weights: ``(N,)`` non-negative weights with a positive sum.
        scale: estimate ``s``; otherwise ``s = 1`` (rigid).
        scale_range: ``(lo, hi)`` the estimated scale is clamped to.

    Returns:
        ``s`` float, ``R (3, 3)`` (det +1), ``t (3,)``.
    """
    w = weights / weights.sum()
    mu_s, mu_d = w @ source, w @ target
    xs, xd = source - mu_s, target - mu_d
    U, D, Vt = np.linalg.svd((xd * w[:, None]).T @ xs)  # of sum_i w_i xd_i xs_i^T
    S = np.array([1.0, 1.0, 1.0 if np.linalg.det(U) * np.linalg.det(Vt) >= 0 else -1.0])
    R = (U * S) @ Vt
    s = 1.0
    if scale:
        var_s = float(w @ np.einsum("ij,ij->i", xs, xs))
        s = float(np.clip((D * S).sum() / max(var_s, 1e-300), *scale_range))
    return s, R, mu_d - s * (R @ mu_s)


def estimate_normals(points: np.ndarray, k: int = 8, tree: cKDTree | None = None) -> np.ndarray:
    """Unit normals of a cloud by local PCA (unoriented: the sign is arbitrary).

    Args:
        points: ``(M, 3)`` cloud, M >= 3.
        k: neighbours per point (itself included), clipped to M.
        tree: a :class:`scipy.spatial.cKDTree` of ``points``, if one exists.

    Returns:
        ``(M, 3)`` unit vectors: the least-variance direction of each neighbourhood.
    """
    return _normals_and_spacing(points, k, tree)[0]


def _normals_and_spacing(points, k=8, tree=None) -> tuple[np.ndarray, float]:
    """:func:`estimate_normals` and the median nearest-neighbour distance of ``points``."""
    tree = cKDTree(points) if tree is None else tree
    dist, nb = tree.query(points, k=min(k, len(points)))
    x = points[nb]
    x = x - x.mean(1, keepdims=True)  # (M, k, 3)
    cx, cy, cz = x[..., 0], x[..., 1], x[..., 2]
    cov = [(cx * cx).sum(1), (cy * cy).sum(1), (cz * cz).sum(1)]
    cov += [(cx * cy).sum(1), (cx * cz).sum(1), (cy * cz).sum(1)]
    return _smallest_eigenvector(*cov), float(np.median(dist[:, 1]))


def _smallest_eigenvector(a00, a11, a22, a01, a02, a12) -> np.ndarray:
    """``(M, 3)`` unit eigenvectors of the smallest eigenvalue of symmetric 3x3 matrices.

    Args:
        a00, a11, a22, a01, a02, a12: ``(M,)`` the matrices' distinct entries.

    Closed form: the trigonometric smallest eigenvalue, then the longest cross product of
    two rows of ``A - lambda I``; ~10x faster than ``np.linalg.eigh`` on many 3x3 matrices.
    """
    q = (a00 + a11 + a22) / 3
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = np.sqrt(np.maximum((b00**2 + b11**2 + b22**2 + 2 * (a01**2 + a02**2 + a12**2)) / 6, 1e-300))
    det = b00 * (b11 * b22 - a12**2) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02)
    r = np.divide(det, 2 * p**3, out=np.zeros_like(det), where=p > 1e-100)
    phi = np.arccos(np.clip(r, -1.0, 1.0)) / 3
    lam = q + 2 * p * np.cos(phi + 2 * np.pi / 3)
    d0, d1, d2 = a00 - lam, a11 - lam, a22 - lam
    cands = np.stack(
        [
            np.stack([a01 * a12 - a02 * d1, a02 * a01 - d0 * a12, d0 * d1 - a01**2], -1),  # r0 x r1
            np.stack(
                [a01 * d2 - a02 * a12, a02 * a02 - d0 * d2, d0 * a12 - a01 * a02], -1
            ),  # r0 x r2
            np.stack([d1 * d2 - a12**2, a12 * a02 - a01 * d2, a01 * a12 - d1 * a02], -1),  # r1 x r2
        ],
        1,
    )  # (M, 3 candidates, 3)
    norms = np.sqrt((cands**2).sum(2))
    best = np.argmax(norms, axis=1)
    m = np.arange(len(q))
    out = cands[m, best] / np.maximum(norms[m, best], 1e-300)[:, None]
    out[norms[m, best] <= 1e-12 * p**2] = (0.0, 0.0, 1.0)  # isotropic neighbourhood: any
    return out


def _tukey(d: np.ndarray, c: float) -> np.ndarray:
    """``(N,)`` Tukey biweights of distances ``d`` under cut-off ``c``."""
    u = np.minimum(d / c, 1.0)
    return (1.0 - u * u) ** 2


def _cutoff(d: np.ndarray, c: float) -> float:
    """Tukey cut-off from the residuals ``d (P,)``: three medians of those within ``c``
    (the outliers' distances would inflate a plain median)."""
    inside = d[d < c]
    return _TUKEY_MEDIANS * float(np.median(inside if inside.size else d))


def _robust_rmse(d: np.ndarray, c: float) -> float:
    """Root mean square of ``d`` with each distance capped at ``c``."""
    return float(np.sqrt(np.mean(np.minimum(d, c) ** 2)))


def _as_array(name: str, value, shape: tuple) -> np.ndarray:
    """``value`` as float64 of ``shape`` (None = any length), or an InputError naming it."""
    a = np.asarray(value, dtype=np.float64)
    if a.ndim != len(shape) or any(
        s is not None and s != n for s, n in zip(shape, a.shape, strict=False)
    ):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"refine_pose: {name}: expected shape {want}, got {a.shape}")
    if not np.isfinite(a).all():
        raise InputError(f"refine_pose: {name}: contains non-finite values")
    return a


def _rodrigues(omega: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation of the axis-angle vector ``omega (3,)`` (one, without overhead)."""
    theta = float(np.sqrt(omega @ omega))
    if theta < 1e-12:
        return np.eye(3)
    kx, ky, kz = omega / theta
    K = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
    return np.eye(3) + np.sin(theta) * K + (1.0 - np.cos(theta)) * (K @ K)


def _plane_step(p, n, q, w, scale: bool):
    """One damped Gauss-Newton step of weighted point-to-plane ICP in the object frame.

    Finds the small similarity ``T(x) = exp(sigma) * exp([omega]) @ x + tau`` that moves
    model points ``p (N, 3)`` (normals ``n (N, 3)``) onto the planes through ``q (N, 3)``,
    all in units of the box diagonal, with weights ``w (N,)``.

    Returns:
        ``exp(sigma)`` float, ``R (3, 3)``, ``tau (3,)``.
    """
    A = np.empty((len(p), 7 if scale else 6))
    A[:, 0] = p[:, 1] * n[:, 2] - p[:, 2] * n[:, 1]  # the columns of p x n
    A[:, 1] = p[:, 2] * n[:, 0] - p[:, 0] * n[:, 2]
    A[:, 2] = p[:, 0] * n[:, 1] - p[:, 1] * n[:, 0]
    A[:, 3:6] = n
    if scale:
        A[:, 6] = (n * p).sum(1)
    b = (n * (q - p)).sum(1)
    Aw = A.T * (w / w.sum())  # (6|7, N)
    H = Aw @ A
    H[np.diag_indices_from(H)] += _DAMPING * np.trace(H) / len(H)
    x = np.linalg.solve(H, Aw @ b)
    omega, tau = x[:3], x[3:6]
    turn, shift = np.linalg.norm(omega), np.linalg.norm(tau)
    if turn > _MAX_TURN:
        omega = omega * (_MAX_TURN / turn)
    if shift > _MAX_SHIFT:
        tau = tau * (_MAX_SHIFT / shift)
    return (float(np.exp(x[6])) if scale else 1.0), _rodrigues(omega), tau


def _corner_shift(corners: np.ndarray, a: tuple, b: tuple) -> float:
    """Largest movement of ``corners (8, 3)`` between similarity poses ``(s, R, t)``."""
    pa = a[0] * corners @ a[1].T + a[2]
    pb = b[0] * corners @ b[1].T + b[2]
    return float(np.linalg.norm(pa - pb, axis=1).max())


def refine_pose(
    recon: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    observed: np.ndarray,
    *,
    scale: bool = False,
    iterations: int = 30,
    method: str = "plane",
    max_distance: float | None = None,
    shrink: float = 0.5,
    scale_range: tuple[float, float] = (0.7, 1.4),
    min_points: int = 30,
    min_inlier_fraction: float = 0.3,
    tolerance: float = 3e-4,
    lock_weak: float = 0.0,
    model: IcpModel | None = None,
) -> IcpResult:
    """Align a posed reconstruction to observed depth points with robust ICP.

    Args:
        recon: ``(M, 3)`` the complete reconstructed cloud in the object frame, metres.
        R: ``(3, 3)`` initial rotation, camera <- object.
        t: ``(3,)`` initial translation, metres.
        observed: ``(P, 3)`` camera-frame points back-projected from the object's masked
            depth (partial, noisy, maybe with background outliers).
        scale: also estimate a uniform scale of the reconstruction (about its origin),
            clamped to ``scale_range``; otherwise the scale stays exactly 1.
        iterations: maximum number of ICP iterations.
        method: ``"plane"`` (point-to-plane) or ``"point"`` (point-to-point Umeyama).
        max_distance: initial Tukey cut-off, metres (larger initial errors are not
            recovered); by default a quarter of the reconstruction's box diagonal.
        shrink: the cut-off shrinks by at most this factor per iteration, and never below
            three median residuals of the current inliers (nor, for ``"plane"``, below
            the reconstruction's point spacing).
        scale_range: ``(lo, hi)`` allowed scale, ``lo <= 1 <= hi``.
        min_points: fewer observed points, or fewer final inliers, and the input is kept.
        min_inlier_fraction: smallest share of final inliers for the result to be kept.
        tolerance: converged when no box corner moved more than this many box diagonals
            in an iteration (and the cut-off has settled).
        lock_weak: for ``"plane"``, keep the translation where it is along the direction
            that the matches constrain least, when that is less than this fraction of the
            best-constrained one (eigenvalues of the weighted sum of ``n n^T`` over the
            matched normals, each iteration): a laptop's two planes say next to nothing
            about a slide along its hinge, and ICP drifts there. 0 (default) locks nothing.
        model: ``IcpModel(recon, method)``, built once for many alignments of the same
            reconstruction (its k-d tree and normals are most of a short ICP's time).

    Returns:
        The :class:`IcpResult`.
    """
    recon = _as_array("recon", recon, (None, 3))
    R0, t0 = _as_array("R", R, (3, 3)), _as_array("t", t, (3,))
    observed = _as_array("observed", observed, (None, 3))
    if len(recon) < 3:
        raise InputError(f"refine_pose: recon: need at least 3 points, got {len(recon)}")
    if method not in METHODS:
        raise InputError(f"refine_pose: method: expected one of {METHODS}, got {method!r}")
    if iterations < 0:
        raise InputError(f"refine_pose: iterations: expected >= 0, got {iterations}")
    if not (0 < shrink <= 1):
        raise InputError(f"refine_pose: shrink: expected a value in (0, 1], got {shrink}")
    if len(scale_range) != 2 or not (0 < scale_range[0] <= 1 <= scale_range[1]):
        raise InputError(f"refine_pose: scale_range: expected 0 < lo <= 1 <= hi, got {scale_range}")
    lo, hi = recon.min(0), recon.max(0)
    diag = float(np.linalg.norm(hi - lo))
    if diag <= 0:
        raise InputError("refine_pose: recon: all points coincide")
    c = 0.25 * diag if max_distance is None else float(max_distance)
    scale_range = (float(scale_range[0]), float(scale_range[1])) if scale else None
    if not c > 0:
        raise InputError(f"refine_pose: max_distance: expected > 0, got {max_distance}")
    if not 0 <= lock_weak < 1:
        raise InputError(f"refine_pose: lock_weak: expected a value in [0, 1), got {lock_weak}")
    if len(observed) < max(min_points, 3):
        return IcpResult(R0.copy(), t0.copy(), 1.0, False, 0, np.nan, np.nan, 0.0)

    if model is None:
        model = IcpModel(recon, method)
    elif model.method != method or model.recon.shape != recon.shape:
        raise InputError(
            f"refine_pose: model: built for {len(model.recon)} points and method "
            f"{model.method!r}, not for this recon ({len(recon)} points, {method!r})"
        )
    corners = np.stack(np.meshgrid(*zip(lo, hi, strict=True), indexing="ij"), -1).reshape(8, 3)
    c_floor = max(1e-3 * diag, model.spacing)
    pose = previous = (1.0, R0, t0)
    d0, idx, local = model.match(observed, pose)
    d, done = d0, 0
    while done < iterations:
        w = _tukey(d, c)
        keep = w > 0
        if np.count_nonzero(keep) < 3:
            break
        done += 1
        new = model.step(
            pose, idx[keep], local[keep], observed[keep], w[keep], scale_range, lock_weak
        )
        step = _corner_shift(corners, pose, new) / diag
        if done > 1 and _corner_shift(corners, previous, new) < tolerance * diag:
            step = 0.0  # a 2-cycle between two sets of matches: as good as converged
        previous, pose = pose, new
        d, idx, local = model.match(observed, pose)
        c_new = max(c_floor, min(c, max(shrink * c, _cutoff(d, c))))
        settled, c = c_new > 0.99 * c, c_new
        if step < tolerance and settled:
            break
    return _verdict(pose, (R0, t0), d0, d, c, c_floor, done, min_points, min_inlier_fraction)


class IcpModel:
    """The reconstruction as ICP sees it: a k-d tree, and for ``"plane"`` its normals.

    Args:
        recon: ``(M, 3)`` the reconstruction in the object frame, metres.
        method: ``"plane"`` or ``"point"``, as for :func:`refine_pose`.
    """

    def __init__(self, recon: np.ndarray, method: str = "plane"):
        recon = _as_array("recon", recon, (None, 3))
        if method not in METHODS:
            raise InputError(f"IcpModel: method: expected one of {METHODS}, got {method!r}")
        self.recon, self.method = recon, method
        self.tree = cKDTree(recon)
        self.diag = float(np.linalg.norm(recon.max(0) - recon.min(0)))
        self.unit = recon / self.diag  # the point-to-plane step works in box diagonals
        self.spacing = 0.0  # the smallest Tukey cut-off (besides 1e-3 box diagonals)
        if method == "plane":
            self.normals, self.spacing = _normals_and_spacing(recon, tree=self.tree)

    def match(self, observed: np.ndarray, pose: tuple):
        """Residuals under ``pose = (s, R, t)``: ``(P,)`` metres, ``(P,)`` model indices,
        ``(P, 3)`` observed points in the object frame.

        The residual is the distance to the nearest model point for ``"point"``; for
        ``"plane"`` the distance to its tangent plane, or, off the model's extent, the
        distance beyond one sample spacing (so stray points far from the surface still
        count as far even where they lie near a tangent plane's extension).
        """
        s, R, t = pose
        local = (observed - t) @ R / s
        d, idx = self.tree.query(local, k=1)
        if self.method == "plane":
            plane = np.abs(((local - self.recon[idx]) * self.normals[idx]).sum(1))
            d = np.maximum(plane, d - self.spacing)
        return d * s, idx, local

    def step(self, pose, idx, local, observed, w, scale_range, lock_weak=0.0) -> tuple:
        """One weighted solve from matches ``idx (N,)``, ``local (N, 3)``, ``observed (N, 3)``
        with weights ``w (N,)``; ``scale_range`` None for a rigid fit; ``lock_weak`` as in
        :func:`refine_pose`.

        Returns:
            The new pose ``(s, R, t)``.
        """
        scale = scale_range is not None
        if self.method == "point":
            return weighted_umeyama(
                self.recon[idx], observed, w, scale=scale, scale_range=scale_range or (1, 1)
            )
        si, Ri, tau = _plane_step(self.unit[idx], self.normals[idx], local / self.diag, w, scale)
        s, R, t = pose
        s_new = float(np.clip(s * si, *scale_range)) if scale else 1.0
        shift = s * (R @ tau) * self.diag
        if lock_weak > 0:
            weak = R @ _weak_directions(self.normals[idx], w, lock_weak)  # camera frame
            shift = shift - weak @ (weak.T @ shift)
        return s_new, R @ Ri, t + shift


def _weak_directions(normals: np.ndarray, w: np.ndarray, ratio: float) -> np.ndarray:
    """``(3, k)``, k <= 1: the unit direction (object frame) along which point-to-plane
    matches with ``normals (N, 3)`` and weights ``w (N,)`` constrain a translation least,
    if that is less than ``ratio`` times the best-constrained direction."""
    values, vectors = np.linalg.eigh((normals * w[:, None]).T @ normals)
    return vectors[:, :1] if values[0] < ratio * values[-1] else vectors[:, :0]


def _verdict(pose, start, d0, d, c, c_floor, done, min_points, min_fraction) -> IcpResult:
    """Score the refined ``pose`` against the ``start`` pose and keep the better one."""
    c_eval = max(c_floor, min(c, _cutoff(d, c)))
    before, after = _robust_rmse(d0, c_eval), _robust_rmse(d, c_eval)
    n_in = int(np.count_nonzero(d < c_eval))
    keep = done > 0 and n_in >= min_points and n_in >= min_fraction * len(d) and after < before
    s, R, t = pose if keep else (1.0, start[0].copy(), start[1].copy())
    return IcpResult(R, t, float(s), bool(keep), done, before, after, n_in / len(d))
