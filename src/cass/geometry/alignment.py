"""Similarity alignment: Umeyama's closed form and a RANSAC wrapper (numpy).

This is how NOCS recovers an object's pose from its NOCS map: canonical coordinates
(source) and back-projected depth (target) are corresponding point sets, and the
similarity ``target ~ s * R @ source + t`` is their pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["umeyama", "ransac_umeyama", "AlignmentResult"]


def umeyama(source: np.ndarray, target: np.ndarray, weights: np.ndarray | None = None):
    """Least-squares similarity with ``target ~ s * R @ source + t`` (Umeyama 1991).

    Args:
        source: ``(..., N, 3)`` points.
        target: ``(..., N, 3)`` corresponding points.
        weights: optional ``(..., N)`` non-negative weights (e.g. an inlier mask).

    Returns:
        ``s (...)``, ``R (..., 3, 3)`` (a proper rotation, det +1), ``t (..., 3)``.
    """
    src = np.asarray(source, dtype=np.float64)
    dst = np.asarray(target, dtype=np.float64)
    if src.shape != dst.shape or src.shape[-1] != 3:
        raise ValueError(f"umeyama: expected two (..., N, 3) arrays, got {src.shape}, {dst.shape}")
    w = np.ones(src.shape[:-1]) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / np.maximum(w.sum(-1, keepdims=True), 1e-300)
    mu_s = np.einsum("...n,...nd->...d", w, src)
    mu_d = np.einsum("...n,...nd->...d", w, dst)
    xs, xd = src - mu_s[..., None, :], dst - mu_d[..., None, :]
    var_s = np.einsum("...n,...nd,...nd->...", w, xs, xs)
    cov = np.einsum("...n,...ni,...nj->...ij", w, xd, xs)
    U, D, Vt = np.linalg.svd(cov)
    S = np.ones(D.shape)
    S[..., 2] = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    S[..., 2][S[..., 2] == 0] = 1.0
    R = U @ (S[..., :, None] * Vt)
    s = (D * S).sum(-1) / np.maximum(var_s, 1e-300)
    t = mu_d - s[..., None] * np.einsum("...ij,...j->...i", R, mu_s)
    return s, R, t


@dataclass
class AlignmentResult:
    """Outcome of :func:`ransac_umeyama`: ``target ~ scale * R @ source + t``."""

    scale: float
    R: np.ndarray  # (3, 3)
    t: np.ndarray  # (3,)
    inliers: np.ndarray  # (N,) bool

    @property
    def matrix(self) -> np.ndarray:
        """``(4, 4)`` sRT."""
        T = np.eye(4)
        T[:3, :3] = self.scale * self.R
        T[:3, 3] = self.t
        return T


def ransac_umeyama(
    source: np.ndarray,
    target: np.ndarray,
    rng: np.random.Generator,
    iterations: int = 128,
    sample_size: int = 5,
    threshold: float | None = None,
    score_points: int = 2000,
) -> AlignmentResult:
    """Robust similarity fit: best of ``iterations`` minimal fits, refit on its inliers.

    Args:
        source: ``(N, 3)`` canonical points (e.g. NOCS coordinates), N >= 3.
        target: ``(N, 3)`` observed points (e.g. back-projected depth), metres.
        rng: random generator (the fit is deterministic given it).
        iterations: number of hypotheses (NOCS uses 128).
        sample_size: correspondences per hypothesis.
        threshold: inlier distance in target units; by default the NOCS rule,
            0.1 x the source diameter mapped into the target by each hypothesis' scale.
        score_points: hypotheses are scored on at most this many random correspondences
            (the final refit uses every inlier).

    Returns:
        The :class:`AlignmentResult` with the most inliers (ties: smallest residual).
    """
    src = np.asarray(source, dtype=np.float64)
    dst = np.asarray(target, dtype=np.float64)
    n = len(src)
    if n < 3 or src.shape != (n, 3) or dst.shape != (n, 3):
        raise ValueError(f"ransac_umeyama: need two (N>=3, 3) arrays, got {src.shape}, {dst.shape}")
    k = min(sample_size, n)
    idx = np.stack([rng.choice(n, k, replace=False) for _ in range(iterations)])
    s, R, t = umeyama(src[idx], dst[idx])  # (I,), (I, 3, 3), (I, 3)
    diameter = np.linalg.norm(src.max(0) - src.min(0))

    def inlier_threshold(scale):
        return threshold if threshold is not None else 0.1 * diameter * np.abs(scale)

    probe = rng.choice(n, score_points, replace=False) if n > score_points else np.arange(n)
    pred = s[:, None, None] * np.einsum("kij,nj->kni", R, src[probe]) + t[:, None, :]
    resid = np.linalg.norm(pred - dst[probe][None], axis=-1)  # (I, P)
    thr = np.broadcast_to(inlier_threshold(s), (iterations,))[:, None]
    inl = resid < thr
    # most inliers first; among equals, the smallest mean inlier residual
    score = inl.sum(1) - np.where(inl, resid / thr, 0).sum(1) / len(probe)
    best = int(np.argmax(score))
    resid_all = np.linalg.norm(s[best] * src @ R[best].T + t[best] - dst, axis=1)
    mask = resid_all < thr[best, 0]
    if mask.sum() < 3:
        mask = np.ones(n, dtype=bool)
    s1, R1, t1 = umeyama(src[mask], dst[mask])
    final_resid = np.linalg.norm(s1 * src @ R1.T + t1 - dst, axis=1)
    return AlignmentResult(float(s1), R1, t1, final_resid < inlier_threshold(s1))
