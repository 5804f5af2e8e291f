"""Matching a frame's detections with the tracks, and tracks with each other.

Detections meet tracks in the image: the IoU of a detection's mask with a track's mask (the
pixels of its projected reconstruction that its depth confirms, or, for a lost track, its
predicted silhouette), solved as an assignment. Estimates meet tracks in 3D: the IoU of
their boxes, for re-identifying a lost track by its category and place and for merging two
tracks that came to describe one object.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from cass.geometry.boxes import box_iou

__all__ = ["assign", "box_overlap"]


def assign(score: np.ndarray, threshold: float) -> list[tuple[int, int]]:
    """The ``(row, col)`` pairs of the assignment maximising ``score (R, C)``, keeping only
    pairs whose score exceeds ``threshold``."""
    if score.size == 0:
        return []
    rows, cols = linear_sum_assignment(-score)
    return [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if score[r, c] > threshold]


def box_overlap(R1, t1, size1, R2, t2, size2) -> float:
    """Exact 3D IoU of two posed boxes (``R (3, 3)``, ``t (3,)``, ``size (3,)``), with no
    symmetry handling (boxes of one object at nearly one pose overlap whatever its spin)."""
    T1, T2 = np.eye(4), np.eye(4)
    T1[:3, :3], T1[:3, 3] = R1, t1
    T2[:3, :3], T2[:3, 3] = R2, t2
    return float(np.nan_to_num(box_iou(T1, np.asarray(size1), T2, np.asarray(size2))))
