"""Rest poses: does an object stand upright on the table or lie on its side?

Every NOCS category stands on its canonical ``-y`` face, so in a frame where most objects
stand upright the table normal is, up to sign and noise, the median of their ``y`` axes in
the camera frame. An object whose own ``y`` axis is far from that normal lies on its side.
No table plane is needed, only the ground-truth rotations of one frame.
"""

from __future__ import annotations

import numpy as np

__all__ = ["LYING_TILT_DEG", "tilt_from_table"]

LYING_TILT_DEG = 45.0  # an object tilted further than this from the table normal is lying


def tilt_from_table(rotations: np.ndarray) -> np.ndarray:
    """Angle of each object's ``y`` axis from the frame's table normal, in degrees.

    Args:
        rotations: ``(N, 3, 3)`` camera <- object rotations of one frame's objects (a
            uniform scale, as in NOCS ``sRT[:3, :3]``, is fine: columns are normalised).

    Returns:
        ``(N,)`` angles in ``[0, 90]`` between each ``y`` axis and the normal, the
        normalised coordinate-wise median of the ``y`` axes, each first turned into the
        hemisphere of their principal direction (so an upside-down object counts as
        upright and does not bias the median).
    """
    R = np.asarray(rotations, np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise ValueError(f"rotations: expected shape (N, 3, 3), got {R.shape}")
    if len(R) == 0:
        return np.zeros(0)
    y = R[:, :, 1] / np.linalg.norm(R[:, :, 1], axis=1, keepdims=True)
    # orient every axis into one hemisphere first (an upside-down object would drag a
    # signed median away): the one of the axes' principal direction
    principal = np.linalg.eigh(y.T @ y)[1][:, -1]
    y = np.where((y @ principal)[:, None] < 0, -y, y)
    normal = np.median(y, axis=0)
    normal /= max(np.linalg.norm(normal), 1e-12)
    return np.degrees(np.arccos(np.clip(np.abs(y @ normal), 0.0, 1.0)))
