"""Greedy matching of one image's predictions to its ground truths, at every threshold at once.

Both functions take the predictions of one class in one image, already in descending score
order (:func:`score_order`), and return, per threshold, which ground truth each prediction
took (or -1). They reproduce the NOCS reference loops exactly, ties included, but sweep all
thresholds of the grid in one vectorised step per prediction instead of one Python loop per
threshold.

IoU matching (per threshold ``t``): the prediction takes the unmatched ground truth with the
highest IoU if that IoU is strictly above ``t``. Candidates are visited in the reference's
order, ``np.argsort(iou_row)[::-1]``, which fixes how ties are broken. IoUs are stored as
float32, as in the reference, and compared with the float64 thresholds in float64 (what
numpy 1.x, with which all published numbers were made, does for ``float32 < float``).

Pose matching (per rotation threshold ``d`` and translation threshold ``s``): the prediction
takes the first unmatched ground truth, in ascending order of ``degrees + cm``
(``np.argsort``, as the reference), whose errors satisfy ``deg <= d`` and ``cm <= s``. A NaN
error never satisfies a threshold (the reference writes the test as ``not (deg > d or
cm > s)``, which a NaN passes; with its clipped cosine that only happens for a singular
matrix).
"""

from __future__ import annotations

import numpy as np

__all__ = ["score_order", "match_by_iou", "match_by_pose"]


def score_order(scores: np.ndarray) -> np.ndarray:
    """Indices that sort predictions by descending score, as the reference sorts them.

    Args:
        scores: ``(P,)`` scores, in the dtype they were stored with (ties are broken by
            ``np.argsort`` on that array, reversed).

    Returns:
        ``(P,)`` int indices.
    """
    return np.argsort(scores)[::-1]


def match_by_iou(ious: np.ndarray, thresholds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Match predictions (in score order) to ground truths by 3D IoU at many thresholds.

    Args:
        ious: ``(P, G)`` IoUs (stored as float32 as in the reference), predictions in
            descending score order.
        thresholds: ``(T,)`` IoU thresholds.

    Returns:
        ``(pred_match, gt_match)``: ``(T, P)`` and ``(T, G)`` int64 arrays holding the index
        of the matched ground truth (resp. prediction) or -1.
    """
    ious = np.asarray(ious, dtype=np.float32)
    thr = np.asarray(thresholds, dtype=np.float64)[:, None]
    n_pred, n_gt = ious.shape
    pred_match = np.full((len(thr), n_pred), -1, dtype=np.int64)
    gt_match = np.full((len(thr), n_gt), -1, dtype=np.int64)
    if n_pred == 0 or n_gt == 0:
        return pred_match, gt_match
    rows = np.arange(len(thr))
    for i in range(n_pred):
        order = np.argsort(ious[i])[::-1]
        above = ious[i, order].astype(np.float64)[None, :] > thr
        candidate = above & (gt_match[:, order] < 0)
        hit = candidate.any(axis=1)
        if not hit.any():
            continue
        first = order[candidate.argmax(axis=1)][hit]
        gt_match[rows[hit], first] = i
        pred_match[hit, i] = first
    return pred_match, gt_match


def match_by_pose(
    errors: np.ndarray, degree_thresholds: np.ndarray, shift_thresholds: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Match predictions (in score order) to ground truths by pose error on a threshold grid.

    Args:
        errors: ``(P, G, 2)`` rotation errors (degrees) and translation errors (cm),
            predictions in descending score order.
        degree_thresholds: ``(D,)`` rotation thresholds in degrees.
        shift_thresholds: ``(S,)`` translation thresholds in cm.

    Returns:
        ``(pred_match, gt_match)``: ``(D, S, P)`` and ``(D, S, G)`` int64 arrays holding the
        index of the matched ground truth (resp. prediction) or -1.
    """
    errors = np.asarray(errors, dtype=np.float64)
    deg = np.asarray(degree_thresholds, dtype=np.float64)[:, None, None]
    cm = np.asarray(shift_thresholds, dtype=np.float64)[None, :, None]
    n_pred, n_gt = errors.shape[:2]
    shape = (deg.shape[0], cm.shape[1])
    pred_match = np.full(shape + (n_pred,), -1, dtype=np.int64)
    gt_match = np.full(shape + (n_gt,), -1, dtype=np.int64)
    if n_pred == 0 or n_gt == 0:
        return pred_match, gt_match
    flat_gt = gt_match.reshape(-1, n_gt)
    flat_pred = pred_match.reshape(-1, n_pred)
    rows = np.arange(flat_gt.shape[0])
    for i in range(n_pred):
        order = np.argsort(np.sum(errors[i], axis=-1))
        err = errors[i, order]
        within = (err[:, 0] <= deg) & (err[:, 1] <= cm)
        candidate = within.reshape(-1, n_gt) & (flat_gt[:, order] < 0)
        hit = candidate.any(axis=1)
        if not hit.any():
            continue
        first = order[candidate.argmax(axis=1)][hit]
        flat_gt[rows[hit], first] = i
        flat_pred[hit, i] = first
    return pred_match, gt_match
