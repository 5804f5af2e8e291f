"""3D IoU between predictions and ground truths under the NOCS symmetry rule.

For a symmetric pair (bottle, bowl, can; a mug whose handle is hidden) the predicted pose is
turned about its own y axis by ``2*pi*i/20``, ``i = 0..19`` (right-multiplied by a y
rotation, as the NOCS reference does) and the best IoU is kept; any other pair is scored as
is. Box IoU itself (modes ``"legacy"`` and ``"exact"``) lives in :mod:`cass.geometry.boxes`.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from cass.geometry.boxes import iou_from_corner_columns, posed_box_corners_columns

__all__ = ["N_SYMMETRY_TURNS", "y_turns", "symmetric_box_iou"]

#: Number of turns about y tried for symmetric objects.
N_SYMMETRY_TURNS = 20


@lru_cache(maxsize=4)
def _y_turns(n: int) -> np.ndarray:
    turns = np.zeros((n, 4, 4), dtype=np.float64)
    for i in range(n):
        # Same scalar expression and scalar np.cos/np.sin calls as the reference, so the
        # matrices are bit-identical to its per-turn matrices.
        theta = 2 * math.pi * i / float(n)
        c, s = np.cos(theta), np.sin(theta)
        turns[i] = [[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]]
    turns.setflags(write=False)
    return turns


def y_turns(n: int = N_SYMMETRY_TURNS) -> np.ndarray:
    """Homogeneous rotations about y by ``2*pi*i/n``, ``i = 0..n-1``.

    Args:
        n: number of turns.

    Returns:
        ``(n, 4, 4)`` read-only array; entry ``i`` is ``[[c,0,s,0],[0,1,0,0],[-s,0,c,0],
        [0,0,0,1]]`` with ``c, s = cos, sin(2*pi*i/n)``.
    """
    return _y_turns(int(n))


def symmetric_box_iou(
    pred_RTs: np.ndarray,
    pred_scales: np.ndarray,
    gt_RTs: np.ndarray,
    gt_scales: np.ndarray,
    symmetric: np.ndarray,
    mode: str = "legacy",
    n_turns: int = N_SYMMETRY_TURNS,
) -> np.ndarray:
    """IoU of ``K`` (prediction, ground truth) box pairs with the NOCS symmetry rule.

    Args:
        pred_RTs: ``(K, 4, 4)`` predicted sRT matrices.
        pred_scales: ``(K, 3)`` predicted box extents.
        gt_RTs: ``(K, 4, 4)`` ground-truth sRT matrices.
        gt_scales: ``(K, 3)`` ground-truth box extents.
        symmetric: ``(K,)`` bool, whether the pair is compared up to a turn about y.
        mode: ``"legacy"`` or ``"exact"`` box IoU (:mod:`cass.geometry.boxes`).
        n_turns: number of turns about y tried for symmetric pairs.

    Returns:
        ``(K,)`` float64 IoUs. For a symmetric pair: the largest non-NaN IoU over the
        turns, and 0 when there is none (the reference starts its running maximum at 0).
        For any other pair: the IoU itself (NaN for a degenerate pair).
    """
    pred_RTs = np.asarray(pred_RTs, dtype=np.float64)
    gt_RTs = np.asarray(gt_RTs, dtype=np.float64)
    pred_scales = np.asarray(pred_scales, dtype=np.float64)
    gt_scales = np.asarray(gt_scales, dtype=np.float64)
    symmetric = np.asarray(symmetric, dtype=bool)
    out = np.empty(len(pred_RTs), dtype=np.float64)
    if len(out) == 0:
        return out
    gt_corners = posed_box_corners_columns(gt_RTs, gt_scales)
    plain = ~symmetric
    if plain.any():
        pred_corners = posed_box_corners_columns(pred_RTs[plain], pred_scales[plain])
        out[plain] = iou_from_corner_columns(pred_corners, gt_corners[plain], mode)
    if symmetric.any():
        turned = pred_RTs[symmetric][:, None] @ y_turns(n_turns)[None]
        pred_corners = posed_box_corners_columns(turned, pred_scales[symmetric][:, None])
        ious = iou_from_corner_columns(pred_corners, gt_corners[symmetric][:, None], mode)
        ious = np.where(np.isnan(ious), 0.0, ious)
        out[symmetric] = np.maximum(ious.max(axis=1), 0.0)
    return out
