"""Rest poses: does an object stand upright on the table or lie on its side?

Every NOCS category rests on its canonical ``-y`` face or on its side, so each object's
``y`` axis is, up to noise, parallel or perpendicular to the table normal, and the normal
can be read from the ground-truth rotations of one frame (no table plane is needed):

- with the objects' categories, from those that never lie (bowl, camera, laptop;
  :attr:`cass.categories.Category.lies`): the mean of their ``y`` axes;
- otherwise, or without such objects, the ``y`` axis to which the most others are
  parallel or perpendicular (within :data:`REST_TOLERANCE_DEG`). Where no two axes agree
  and the cross product of two axes explains more objects (a frame where all lie), that
  cross product. Ties go to the axis more others are parallel to, then to the object
  listed first: one standing and one lying mug cannot be told from the other way round,
  and two lying objects whose axes happen to be parallel read as standing.

An object whose own ``y`` axis is far from the normal lies on its side.
"""

from __future__ import annotations

import numpy as np

from cass.categories import by_id

__all__ = ["LYING_TILT_DEG", "REST_TOLERANCE_DEG", "table_normal", "tilt_from_table"]

LYING_TILT_DEG = 45.0  # an object tilted further than this from the table normal is lying
REST_TOLERANCE_DEG = 10.0  # an axis this close to parallel or perpendicular agrees with a normal


def _agreement(normals: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For ``(K, 3)`` candidate normals and ``(N, 3)`` unit axes: ``(K,)`` how many axes are
    parallel to each, and how many parallel or perpendicular."""
    cos = np.abs(normals @ y.T)
    tol = np.radians(REST_TOLERANCE_DEG)
    parallel = (cos > np.cos(tol)).sum(1)
    return parallel, parallel + (cos < np.sin(tol)).sum(1)


def table_normal(y: np.ndarray, class_ids=None) -> np.ndarray:
    """The table normal (up to sign) of one frame's ``(N, 3)`` unit ``y`` axes, N >= 1
    (the module docstring says how); ``class_ids`` ``(N,)``, optional, are NOCS ids."""
    if class_ids is not None:
        standing = np.array([not by_id(int(c)).lies for c in class_ids], bool)
        if standing.any():
            anchors = y[standing]
            anchors = np.where((anchors @ anchors[0])[:, None] < 0, -anchors, anchors)
            mean = anchors.sum(0)
            return mean / np.linalg.norm(mean)
    parallel, agree = _agreement(y, y)
    best = int(np.argmax(agree * (len(y) + 1) + parallel))  # then more parallel, then first
    if parallel.max() == 1 and len(y) > 1:
        i, j = np.triu_indices(len(y), k=1)
        cross = np.cross(y[i], y[j])
        length = np.linalg.norm(cross, axis=1)
        cross = cross[length > 1e-6] / length[length > 1e-6, None]
        if len(cross):
            cross_agree = _agreement(cross, y)[1]
            if cross_agree.max() > agree[best]:
                return cross[int(np.argmax(cross_agree))]
    return y[best]


def tilt_from_table(rotations: np.ndarray, class_ids=None) -> np.ndarray:
    """Angle of each object's ``y`` axis from the frame's table normal, in degrees.

    Args:
        rotations: ``(N, 3, 3)`` camera <- object rotations of one frame's objects (a
            uniform scale, as in NOCS ``sRT[:3, :3]``, is fine: columns are normalised).
        class_ids: ``(N,)`` their NOCS class ids, optional (:func:`table_normal`).

    Returns:
        ``(N,)`` angles in ``[0, 90]`` between each ``y`` axis and the normal (an
        upside-down object is upright).
    """
    R = np.asarray(rotations, np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise ValueError(f"rotations: expected shape (N, 3, 3), got {R.shape}")
    if len(R) == 0:
        return np.zeros(0)
    y = R[:, :, 1] / np.linalg.norm(R[:, :, 1], axis=1, keepdims=True)
    normal = table_normal(y, class_ids)
    return np.degrees(np.arccos(np.clip(np.abs(y @ normal), 0.0, 1.0)))
