"""Rotation and translation errors between sRT poses, as the NOCS protocol defines them.

- Scale is removed from each 3x3 block by dividing it by the cube root of its determinant.
- Rotation error (degrees): for a symmetric pair (bottle, bowl, can; a mug whose handle is
  hidden), the angle between the two rotated y axes; otherwise the angle of ``R1 @ R2.T``.
  The cosine is clipped to ``[-1, 1]``. (The oldest NOCS code does not clip, so a cosine a
  hair above 1 gives NaN there; its threshold test ``error > threshold`` is False for NaN,
  which lets such a pair pass every rotation threshold. Here a NaN error, e.g. from a
  singular 3x3 block, never counts as a match: see :mod:`cass.evaluation.matching`.)
- Translation error (centimetres): Euclidean distance of the translations.

The operations follow the reference's order and BLAS calls (batched matrix products and
dot products go through the same kernels as its per-pair calls), so float64 results are
bit-identical to it; this matters for exact reproduction of AP at the threshold edges.
"""

from __future__ import annotations

import numpy as np

__all__ = ["remove_scale", "rotation_error_deg", "translation_error_cm", "pose_errors"]


def remove_scale(sRT: np.ndarray) -> np.ndarray:
    """Rotation part of sRT matrices: the 3x3 block over the cube root of its determinant.

    Args:
        sRT: ``(..., 4, 4)`` (or ``(..., 3, 3)``) matrices.

    Returns:
        ``(..., 3, 3)`` float64.
    """
    block = np.asarray(sRT, dtype=np.float64)[..., :3, :3]
    with np.errstate(invalid="ignore", divide="ignore"):
        return block / np.cbrt(np.linalg.det(block))[..., None, None]


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products of ``(K, 3)`` arrays through the BLAS dot kernel."""
    a = np.ascontiguousarray(a)
    b = np.ascontiguousarray(b)
    return (a[:, None, :] @ b[:, :, None])[:, 0, 0]


def rotation_error_deg(
    pred_RTs: np.ndarray, gt_RTs: np.ndarray, symmetric: np.ndarray
) -> np.ndarray:
    """Rotation error in degrees of ``K`` pose pairs.

    Args:
        pred_RTs: ``(K, 4, 4)`` predicted sRT matrices (may carry scale).
        gt_RTs: ``(K, 4, 4)`` ground-truth sRT matrices.
        symmetric: ``(K,)`` bool; symmetric pairs compare only the y axes.

    Returns:
        ``(K,)`` float64 errors in ``[0, 180]`` (NaN for a singular 3x3 block).
    """
    R1 = remove_scale(pred_RTs).reshape(-1, 3, 3)
    R2 = remove_scale(gt_RTs).reshape(-1, 3, 3)
    symmetric = np.asarray(symmetric, dtype=bool).reshape(-1)
    cos = np.empty(len(R1), dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        plain = ~symmetric
        if plain.any():
            R = R1[plain] @ R2[plain].transpose(0, 2, 1)
            cos[plain] = (np.trace(R, axis1=-2, axis2=-1) - 1) / 2
        if symmetric.any():
            # R @ (0, 1, 0) is the second column of R.
            y1 = R1[symmetric][:, :, 1]
            y2 = R2[symmetric][:, :, 1]
            norms = np.sqrt(_dot3(y1, y1)) * np.sqrt(_dot3(y2, y2))
            cos[symmetric] = _dot3(y1, y2) / norms
        return np.arccos(np.clip(cos, -1.0, 1.0)) * 180 / np.pi


def translation_error_cm(pred_RTs: np.ndarray, gt_RTs: np.ndarray) -> np.ndarray:
    """Translation error in centimetres of ``K`` pose pairs.

    Args:
        pred_RTs: ``(K, 4, 4)`` predicted sRT matrices (translation in metres).
        gt_RTs: ``(K, 4, 4)`` ground-truth sRT matrices.

    Returns:
        ``(K,)`` float64 distances in cm.
    """
    d = (
        np.asarray(pred_RTs, dtype=np.float64)[..., :3, 3]
        - np.asarray(gt_RTs, dtype=np.float64)[..., :3, 3]
    ).reshape(-1, 3)
    return np.sqrt(_dot3(d, d)) * 100


def pose_errors(pred_RTs: np.ndarray, gt_RTs: np.ndarray, symmetric: np.ndarray) -> np.ndarray:
    """Rotation (degrees) and translation (cm) errors of ``K`` pose pairs.

    Args:
        pred_RTs: ``(K, 4, 4)`` predicted sRT matrices.
        gt_RTs: ``(K, 4, 4)`` ground-truth sRT matrices.
        symmetric: ``(K,)`` bool symmetry flags (see :func:`rotation_error_deg`).

    Returns:
        ``(K, 2)`` float64: ``[:, 0]`` degrees, ``[:, 1]`` centimetres.
    """
    out = np.empty((len(pred_RTs), 2), dtype=np.float64)
    if len(out):
        out[:, 0] = rotation_error_deg(pred_RTs, gt_RTs, symmetric)
        out[:, 1] = translation_error_cm(pred_RTs, gt_RTs)
    return out
