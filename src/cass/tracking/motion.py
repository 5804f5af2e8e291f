"""The constant-velocity motion model: the camera's motion between frames.

Objects at rest move in the camera frame only by the camera's own motion, so one rigid motion
``M`` (``(4, 4)``, previous camera frame -> current camera frame) moves every track at once:
``T_k = M T_{k-1}`` (``T`` camera <- object). The tracker predicts the next ``M`` as the last
one measured, blended with the one before to damp noise, and lets it fade towards rest while
nothing is seen. At 30 Hz a hand-held camera's motion changes little from frame to frame.
An object that moves itself keeps its own motion about its centre (:func:`own_motion`),
applied after the camera's.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from cass.geometry.transforms import compose_srt

__all__ = ["pose", "blend", "own_motion", "apply_own"]


def pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``(4, 4)`` ``[R | t]`` (:func:`cass.geometry.transforms.compose_srt` at scale 1)."""
    return compose_srt(1.0, R, t)


def blend(M_old: np.ndarray, M_new: np.ndarray, weight: float) -> np.ndarray:
    """``(4, 4)`` the rigid motion ``weight`` of the way from ``M_old`` to ``M_new``
    (rotation by slerp, translation linearly); ``weight`` 1 gives ``M_new``, 0 ``M_old``."""
    R_old = M_old[:3, :3]
    turn = Rotation.from_matrix(R_old.T @ M_new[:3, :3]).as_rotvec()  # slerp, as a rotvec
    out = np.eye(4)
    out[:3, :3] = R_old @ Rotation.from_rotvec(weight * turn).as_matrix()
    out[:3, 3] = (1 - weight) * M_old[:3, 3] + weight * M_new[:3, 3]
    return out


def own_motion(T_new: np.ndarray, T_old: np.ndarray) -> np.ndarray:
    """``(4, 4)`` an object's own motion from ``T_old`` to ``T_new`` about its centre:
    ``[R_new R_old^T | t_new - t_old]`` (a turn that does not move the centre)."""
    V = np.eye(4)
    V[:3, :3] = T_new[:3, :3] @ T_old[:3, :3].T
    V[:3, 3] = T_new[:3, 3] - T_old[:3, 3]
    return V


def apply_own(V: np.ndarray, T: np.ndarray) -> np.ndarray:
    """``(4, 4)`` ``T`` moved by an own motion ``V`` (:func:`own_motion`)."""
    out = np.eye(4)
    out[:3, :3] = V[:3, :3] @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + V[:3, 3]
    return out
