"""Rotation conversions (numpy), thin wrappers over :class:`scipy.spatial.transform.Rotation`.

Conventions: rotation matrices act on column vectors (``x_cam = R @ x_obj``); quaternions
are **scalar first** ``(w, x, y, z)``, as in the CASS pose head; axis-angle vectors are
``axis * angle`` in radians. All functions accept leading batch dimensions ``...``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "quaternion_to_matrix",
    "matrix_to_quaternion",
    "axis_angle_to_matrix",
    "matrix_to_axis_angle",
    "rotation_about_y",
    "rotation_angle",
    "random_rotations",
    "HALF_TURN_X",
]

# the half turn about x (read-only): an object turned end over end about its own x axis is
# ``R @ HALF_TURN_X``, which swaps +y and -y (and +z and -z)
HALF_TURN_X = np.diag([1.0, -1.0, -1.0])
HALF_TURN_X.setflags(write=False)


def _flat(a: np.ndarray, tail: tuple[int, ...]) -> tuple[np.ndarray, tuple[int, ...]]:
    a = np.asarray(a, dtype=np.float64)
    if a.shape[a.ndim - len(tail) :] != tail:
        raise ValueError(
            f"expected an array of shape (..., {', '.join(map(str, tail))}), got {a.shape}"
        )
    batch = a.shape[: a.ndim - len(tail)]
    return a.reshape((-1, *tail)), batch


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Quaternions ``(..., 4)`` ``(w,x,y,z)``, unit or not (non-zero) -> ``(..., 3, 3)``."""
    flat, batch = _flat(q, (4,))
    return Rotation.from_quat(flat, scalar_first=True).as_matrix().reshape(*batch, 3, 3)


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` -> unit quaternions ``(..., 4)`` ``(w,x,y,z)``, w >= 0."""
    flat, batch = _flat(R, (3, 3))
    q = Rotation.from_matrix(flat).as_quat(canonical=True, scalar_first=True)
    return q.reshape(*batch, 4)


def axis_angle_to_matrix(v: np.ndarray) -> np.ndarray:
    """Axis-angle vectors ``(..., 3)`` (axis * radians) -> rotation matrices ``(..., 3, 3)``."""
    flat, batch = _flat(v, (3,))
    return Rotation.from_rotvec(flat).as_matrix().reshape(*batch, 3, 3)


def matrix_to_axis_angle(R: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` -> axis-angle vectors ``(..., 3)``, angle in [0, pi]."""
    flat, batch = _flat(R, (3, 3))
    return Rotation.from_matrix(flat).as_rotvec().reshape(*batch, 3)


def rotation_about_y(theta: np.ndarray | float) -> np.ndarray:
    """Rotations by ``theta`` radians ``(...)`` about +y -> ``(..., 3, 3)``."""
    t = np.asarray(theta, dtype=np.float64)
    c, s = np.cos(t), np.sin(t)
    z, o = np.zeros_like(t), np.ones_like(t)
    return np.stack(
        [np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2
    )


def rotation_angle(R1: np.ndarray, R2: np.ndarray) -> np.ndarray:
    """Geodesic angle (radians) between rotations ``(..., 3, 3)``; cosine clipped to [-1, 1]."""
    R1 = np.asarray(R1, dtype=np.float64)
    R2 = np.asarray(R2, dtype=np.float64)
    tr = np.einsum("...ij,...ij->...", R1, R2)  # trace(R1 @ R2.T)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def random_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` rotations uniform on SO(3) -> ``(n, 3, 3)``."""
    return Rotation.random(n, rng=rng).as_matrix()
