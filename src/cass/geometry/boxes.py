"""3D boxes: corners of a posed box and the 3D IoU of two posed boxes (exact and legacy).

A box is given by its extents ``size = (sx, sy, sz)`` in its own (object) frame, centred on
the origin, and a pose ``sRT`` (4x4, ``[s*R | t; 0 0 0 1]``, metres) that maps object
coordinates into the camera frame.

Corner order (the one the NOCS release uses; ``+x`` means ``+sx/2`` and so on)::

          y
          |    2 -------- 0          index  corner
          |   /|         /|          0      (+x, +y, +z)
          |  3 -------- 1 |          1      (+x, +y, -z)
          |  | |        | |          2      (-x, +y, +z)
          |  | 6 -------|-4          3      (-x, +y, -z)
          |  |/         |/           4      (+x, -y, +z)
          |  7 -------- 5            5      (+x, -y, -z)
          +------------ x            6      (-x, -y, +z)
         /                           7      (-x, -y, -z)
        z

Corners ``0..3`` form the top face (``+y``), ``4..7`` the bottom face; corner ``i + 4`` lies
below corner ``i``.

Two IoU modes:

- ``"exact"``: the true IoU of the two boxes' axis-aligned bounds in the camera frame (each
  posed box is replaced by the axis-aligned box around its 8 corners).
- ``"legacy"``: bit for bit what the evaluation code of the NOCS release (copied by CASS,
  SPD and most later work) computes. It stores the posed corners as a ``(3, 8)`` array and
  takes ``max``/``min`` over axis 0, i.e. over the *three coordinates of each corner*,
  giving 8 numbers per box instead of 3 per-axis bounds; "intersection" and "union" are
  then products of 8 such differences. The result is not a box IoU (for two 10 cm cubes
  2 cm apart it is not 2/3), but every number published with that code uses it. The
  operations are done in the same order and on the same array layouts as the reference,
  so float64 results are bit-identical to it.
"""

from __future__ import annotations

import numpy as np

from cass.errors import InputError

__all__ = [
    "CORNER_SIGNS",
    "IOU_MODES",
    "box_corners",
    "center_on_box",
    "grow_box_to_points",
    "posed_box_corners",
    "posed_box_corners_columns",
    "iou_from_corner_columns",
    "box_iou",
]

IOU_MODES = ("legacy", "exact")

#: ``(8, 3)`` signs of the corners, in the documented corner order.
CORNER_SIGNS = np.array(
    [
        [+1, +1, +1],
        [+1, +1, -1],
        [-1, +1, +1],
        [-1, +1, -1],
        [+1, -1, +1],
        [+1, -1, -1],
        [-1, -1, +1],
        [-1, -1, -1],
    ],
    dtype=np.float64,
)

# Which axis of a (..., 3, 8) corner array the bounds are taken over, per mode: the exact
# bounds reduce over the 8 corners (giving 3 per-axis bounds); the legacy code reduces over
# the 3 coordinates (giving 8 values).
_REDUCE_AXIS = {"exact": -1, "legacy": -2}


def _check_mode(mode: str) -> str:
    if mode not in IOU_MODES:
        raise InputError(f"iou mode {mode!r}: expected one of {list(IOU_MODES)}")
    return mode


def box_corners(size: np.ndarray) -> np.ndarray:
    """Corners of boxes centred on the origin of their own frame.

    Args:
        size: ``(..., 3)`` extents ``(sx, sy, sz)``.

    Returns:
        ``(..., 8, 3)`` corners in the documented corner order (float64).
    """
    size = np.asarray(size, dtype=np.float64)
    half = size[..., None, :] / 2
    return CORNER_SIGNS * half


def _homogeneous_corners(size: np.ndarray) -> np.ndarray:
    """``(..., 4, 8)`` homogeneous corner columns, built as the reference builds them."""
    size = np.asarray(size, dtype=np.float64)
    # The reference writes "+s/2" and "-s/2" (i.e. (-s)/2); both are exact negations.
    half = size / 2
    coords = np.ones(size.shape[:-1] + (4, 8), dtype=np.float64)
    coords[..., :3, :] = np.swapaxes(CORNER_SIGNS * half[..., None, :], -1, -2)
    return coords


def posed_box_corners_columns(sRT: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Corners of posed boxes in the camera frame, as columns (the reference layout).

    Computed exactly as the reference does it: homogeneous corners ``(4, 8)``, one matrix
    product with ``sRT``, then division by the homogeneous coordinate.

    Args:
        sRT: ``(..., 4, 4)`` poses (object to camera).
        size: ``(..., 3)`` extents; broadcast against ``sRT``'s batch shape.

    Returns:
        ``(..., 3, 8)``: column ``k`` is corner ``k`` in the camera frame.
    """
    sRT = np.asarray(sRT, dtype=np.float64)
    coords = _homogeneous_corners(size)
    moved = sRT @ coords
    return moved[..., :3, :] / moved[..., 3:4, :]


def posed_box_corners(sRT: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Corners of posed boxes in the camera frame.

    Args:
        sRT: ``(..., 4, 4)`` poses (object to camera), may carry scale.
        size: ``(..., 3)`` extents in the object frame.

    Returns:
        ``(..., 8, 3)`` corners in the documented order.
    """
    return np.swapaxes(posed_box_corners_columns(sRT, size), -1, -2)


def iou_from_corner_columns(
    corners_1: np.ndarray, corners_2: np.ndarray, mode: str = "exact"
) -> np.ndarray:
    """IoU of two sets of posed boxes given by their corner columns.

    Args:
        corners_1: ``(..., 3, 8)`` corner columns (from :func:`posed_box_corners_columns`).
        corners_2: ``(..., 3, 8)``; broadcast against ``corners_1``.
        mode: ``"exact"`` or ``"legacy"`` (see the module docstring).

    Returns:
        ``(...)`` IoU values (float64). A degenerate pair (zero union) gives NaN.
    """
    axis = _REDUCE_AXIS[_check_mode(mode)]
    max_1 = np.amax(corners_1, axis=axis)
    min_1 = np.amin(corners_1, axis=axis)
    max_2 = np.amax(corners_2, axis=axis)
    min_2 = np.amin(corners_2, axis=axis)
    overlap = np.minimum(max_1, max_2) - np.maximum(min_1, min_2)
    # Same test and product order as the reference: a negative overlap on any entry -> 0.
    inter = np.where(np.amin(overlap, axis=-1) < 0, 0.0, np.prod(overlap, axis=-1))
    union = np.prod(max_1 - min_1, axis=-1) + np.prod(max_2 - min_2, axis=-1) - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return inter / union


def box_iou(
    sRT_1: np.ndarray,
    size_1: np.ndarray,
    sRT_2: np.ndarray,
    size_2: np.ndarray,
    mode: str = "exact",
) -> np.ndarray:
    """3D IoU of posed boxes (no symmetry handling; see :mod:`cass.evaluation.iou`).

    Args:
        sRT_1: ``(..., 4, 4)`` poses of the first boxes.
        size_1: ``(..., 3)`` extents of the first boxes.
        sRT_2: ``(..., 4, 4)`` poses of the second boxes.
        size_2: ``(..., 3)`` extents of the second boxes.
        mode: ``"exact"`` (true IoU of the camera-frame axis-aligned bounds) or
            ``"legacy"`` (the published NOCS reference computation, bit for bit).

    Returns:
        ``(...)`` IoU values in ``[0, 1]`` (float64), the broadcast batch shape.
    """
    return iou_from_corner_columns(
        posed_box_corners_columns(sRT_1, size_1),
        posed_box_corners_columns(sRT_2, size_2),
        mode,
    )


def center_on_box(R: np.ndarray, t: np.ndarray, recon: np.ndarray):
    """Move a pose's origin to the centre of its reconstruction's axis-aligned box.

    Args:
        R: ``(3, 3)``; t: ``(3,)``; recon: ``(M, 3)`` object-frame cloud.

    Returns:
        ``(t_box (3,), size (3,), recon_centred (M, 3))`` with ``R @ recon_centred + t_box
        == R @ recon + t`` for every point.
    """
    lo, hi = recon.min(axis=0), recon.max(axis=0)
    c = (lo + hi) / 2
    return t + R @ c, hi - lo, recon - c


def grow_box_to_points(
    R: np.ndarray, t: np.ndarray, size: np.ndarray, points: np.ndarray, percentile: float = 2.0
):
    """Grow a posed box until it holds the robust extent of observed points.

    A reconstruction sees the whole object but guesses its size; the depth points see only
    the visible part, but where they reach the object reaches too. So along each object
    axis the box is extended to the ``percentile``-th and ``100 - percentile``-th
    percentiles of the points (robust to stray pixels at the mask's edge); it never shrinks.

    Args:
        R: ``(3, 3)`` object-to-camera rotation; t: ``(3,)`` the box centre (camera frame).
        size: ``(3,)`` the box's extents in the object frame.
        points: ``(N, 3)`` the object's observed points, camera frame, N >= 1.
        percentile: in ``[0, 50)``; 0 holds every point.

    Returns:
        ``(t_new (3,), size_new (3,), shift (3,))``: the grown box's centre and extents, and
        its centre in the old box's object frame (object-frame clouds centred on the old box
        become ``cloud - shift``).
    """
    if not 0 <= percentile < 50:
        raise ValueError(f"percentile: expected a value in [0, 50), got {percentile}")
    P = np.asarray(points, np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
        raise ValueError(f"points: expected shape (N >= 1, 3), got {P.shape}")
    R, t, half = np.asarray(R, np.float64), np.asarray(t, np.float64), np.asarray(size) / 2
    local = (P - t) @ R  # R^T (p - t) for each row
    lo = np.minimum(-half, np.percentile(local, percentile, axis=0))
    hi = np.maximum(half, np.percentile(local, 100 - percentile, axis=0))
    shift = (lo + hi) / 2
    return t + R @ shift, hi - lo, shift
