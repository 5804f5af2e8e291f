"""Similarity transforms ``sRT`` as 4x4 matrices ``[s*R | t; 0 0 0 1]`` (numpy).

Names are frame-indexed where it matters: ``T_cam_obj`` maps object-frame points into the
camera frame, ``x_cam = s * R @ x_obj + t``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["compose_srt", "decompose_srt", "invert_srt", "transform_points"]


def compose_srt(scale: np.ndarray | float, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Build ``(..., 4, 4)`` similarity matrices.

    Args:
        scale: ``(...)`` isotropic scale factors.
        R: ``(..., 3, 3)`` rotations.
        t: ``(..., 3)`` translations, metres.
    """
    R = np.asarray(R, dtype=np.float64)
    s = np.asarray(scale, dtype=np.float64)[..., None, None]
    T = np.zeros((*R.shape[:-2], 4, 4))
    T[..., :3, :3] = s * R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def decompose_srt(T: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split ``(..., 4, 4)`` similarities into scale ``(...)``, R ``(..., 3, 3)``, t ``(..., 3)``.

    The scale is the cube root of the determinant of the 3x3 block (as the NOCS metrics do),
    so a proper ``R`` results when the block is a scaled rotation.
    """
    T = np.asarray(T, dtype=np.float64)
    A = T[..., :3, :3]
    s = np.cbrt(np.linalg.det(A))
    return s, A / s[..., None, None], T[..., :3, 3].copy()


def invert_srt(T: np.ndarray) -> np.ndarray:
    """Inverse of ``(..., 4, 4)`` similarity matrices, computed in closed form."""
    s, R, t = decompose_srt(T)
    Rt = np.swapaxes(R, -1, -2)
    return compose_srt(1.0 / s, Rt, -np.einsum("...ij,...j->...i", Rt, t) / s[..., None])


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply ``(..., 4, 4)`` transforms to ``(..., N, 3)`` points -> ``(..., N, 3)``."""
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    return np.einsum("...ij,...nj->...ni", T[..., :3, :3], p) + T[..., None, :3, 3]
