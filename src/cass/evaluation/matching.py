"""Greedy matching of predictions to ground truths, at every threshold of a grid at once.

Matching is per image and per class ("a group"): the group's predictions, in descending
score order (:func:`score_order`), take ground truths one after the other. This module
reproduces the NOCS reference loops exactly, ties included, but vectorises them: all
thresholds of the grid are swept at once, and the k-th predictions of *all* groups of a
batch are matched together (groups share no ground truth, so they cannot interfere).

IoU matching (per threshold ``t``): a prediction takes the unmatched ground truth with the
highest IoU if that IoU is strictly above ``t``. Candidates are visited in the reference's
order, ``np.argsort(iou_row)[::-1]``, which decides ties. IoUs are stored as float32, as in
the reference, and compared with the float64 thresholds in float64 (what numpy 1.x, with
which all published numbers were made, does for ``float32 < float``).

Pose matching (per rotation threshold ``d`` and translation threshold ``s``): a prediction
takes the first unmatched ground truth, in ascending order of ``degrees + cm``
(``np.argsort``, as the reference), whose errors satisfy ``deg <= d`` and ``cm <= s``. A NaN
error never satisfies a threshold (the reference writes the test as ``not (deg > d or
cm > s)``, which a NaN passes; with its clipped cosine that only happens for a singular
matrix).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = [
    "score_order",
    "visiting_order",
    "greedy_match",
    "match_rows_by_iou",
    "match_rows_by_pose",
    "match_by_iou",
    "match_by_pose",
]

_ROW_CHUNK = 1024


def score_order(scores: np.ndarray) -> np.ndarray:
    """Indices that sort predictions by descending score, as the reference sorts them.

    Args:
        scores: ``(P,)`` scores, in the dtype they were stored with (ties are broken by
            ``np.argsort`` on that array, reversed).

    Returns:
        ``(P,)`` int indices.
    """
    return np.argsort(scores)[::-1]


def visiting_order(keys: np.ndarray, descending: bool) -> np.ndarray:
    """Per row, the order in which the reference visits candidates.

    That is ``np.argsort(row)[::-1]`` (``descending``) or ``np.argsort(row)``. Rows without
    tied values have a unique order, computed for all rows at once; rows with ties get the
    reference's own call. (Where NaNs land is irrelevant: a NaN never matches.)

    Args:
        keys: ``(n, g)`` values per row.
        descending: visit the largest first.

    Returns:
        ``(n, g)`` int64 column indices.
    """
    keys = np.asarray(keys)
    order = np.argsort(-keys if descending else keys, axis=1, kind="stable")
    ranked = np.take_along_axis(keys, order, axis=1)
    tied = (ranked[:, 1:] == ranked[:, :-1]).any(axis=1)
    for r in np.flatnonzero(tied):
        own = np.argsort(keys[r])
        order[r] = own[::-1] if descending else own
    return order


def greedy_match(
    rank: np.ndarray,
    row_pred: np.ndarray,
    row_gts: np.ndarray,
    eligible: Callable[[np.ndarray], np.ndarray],
    n_thresholds: int,
    n_pred: int,
    n_gt: int,
    out: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy first-eligible matching of many groups at many thresholds.

    Each row is one prediction: its rank in its group (score order), its index, and its
    group's ground truths in the order it visits them. Rows of equal rank belong to
    different groups and are matched together; ranks go in increasing order.

    Args:
        rank: ``(n,)`` rank of each row's prediction within its group.
        row_pred: ``(n,)`` prediction index of each row (``0..n_pred-1``).
        row_gts: ``(n, g)`` ground-truth indices (``0..n_gt-1``) in visiting order.
        eligible: ``f(rows) -> (len(rows), n_thresholds, g)`` bool, whether the candidate
            at each visiting position passes each threshold (ignoring earlier matches).
        n_thresholds: number of thresholds ``R``.
        n_pred: number of predictions.
        n_gt: number of ground truths.
        out: optional ``(pred_match, gt_match)`` arrays to fill; entries of other groups
            are left as they are, and this call's ground truths must still be unmatched.

    Returns:
        ``(pred_match, gt_match)``: ``(R, n_pred)`` and ``(R, n_gt)`` int64, the matched
        ground truth (resp. prediction) index or -1.
    """
    if out is None:
        pred_match = np.full((n_thresholds, n_pred), -1, dtype=np.int64)
        gt_match = np.full((n_thresholds, n_gt), -1, dtype=np.int64)
    else:
        pred_match, gt_match = out
    if len(rank) == 0 or row_gts.shape[1] == 0:
        return pred_match, gt_match
    taken = np.zeros((n_thresholds, n_gt), dtype=bool)
    by_rank = np.argsort(rank, kind="stable")
    bounds = np.searchsorted(rank[by_rank], np.arange(int(rank.max()) + 2))
    for r in range(len(bounds) - 1):
        rows_r = by_rank[bounds[r] : bounds[r + 1]]
        for start in range(0, len(rows_r), _ROW_CHUNK):
            rows = rows_r[start : start + _ROW_CHUNK]
            gts = row_gts[rows]
            candidate = eligible(rows)
            if r > 0:  # the first prediction of a group finds all its ground truths free
                candidate &= ~taken[:, gts].transpose(1, 0, 2)
            if candidate.shape[2] == 1:
                row_k, thr_k = np.nonzero(candidate[:, :, 0])
                first = np.zeros(len(row_k), dtype=np.int64)
            else:
                row_k, thr_k = np.nonzero(candidate.any(axis=2))
                first = candidate.argmax(axis=2)[row_k, thr_k]
            if len(row_k) == 0:
                continue
            g = gts[row_k, first]
            p = row_pred[rows][row_k]
            taken[thr_k, g] = True
            gt_match[thr_k, g] = p
            pred_match[thr_k, p] = g
    return pred_match, gt_match


def match_rows_by_iou(
    ious: np.ndarray,
    rank: np.ndarray,
    row_pred: np.ndarray,
    row_gts: np.ndarray,
    thresholds: np.ndarray,
    n_pred: int,
    n_gt: int,
    out: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """IoU matching of many groups whose rows have the same number of ground truths.

    Args:
        ious: ``(n, g)`` IoU of each row's prediction with its group's ground truths
            (float32, as stored by the reference).
        rank: ``(n,)`` score rank of each prediction within its group.
        row_pred: ``(n,)`` prediction indices.
        row_gts: ``(n, g)`` ground-truth indices, column-aligned with ``ious``.
        thresholds: ``(T,)`` IoU thresholds.
        n_pred: number of predictions.
        n_gt: number of ground truths.
        out: optional arrays to fill (see :func:`greedy_match`).

    Returns:
        ``(pred_match, gt_match)``: ``(T, n_pred)`` and ``(T, n_gt)`` int64.
    """
    ious = np.asarray(ious, dtype=np.float32)
    order = visiting_order(ious, descending=True)
    values = np.take_along_axis(ious, order, axis=1).astype(np.float64)
    gts = np.take_along_axis(np.asarray(row_gts), order, axis=1)
    thr = np.asarray(thresholds, dtype=np.float64)[None, :, None]

    def eligible(rows: np.ndarray) -> np.ndarray:
        return values[rows][:, None, :] > thr

    return greedy_match(rank, row_pred, gts, eligible, thr.shape[1], n_pred, n_gt, out)


def match_rows_by_pose(
    errors: np.ndarray,
    rank: np.ndarray,
    row_pred: np.ndarray,
    row_gts: np.ndarray,
    degree_thresholds: np.ndarray,
    shift_thresholds: np.ndarray,
    n_pred: int,
    n_gt: int,
    out: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Pose matching of many groups whose rows have the same number of ground truths.

    Args:
        errors: ``(n, g, 2)`` rotation (degrees) and translation (cm) errors of each row's
            prediction against its group's ground truths.
        rank: ``(n,)`` score rank of each prediction within its group.
        row_pred: ``(n,)`` prediction indices.
        row_gts: ``(n, g)`` ground-truth indices, column-aligned with ``errors``.
        degree_thresholds: ``(D,)`` degrees.
        shift_thresholds: ``(S,)`` cm.
        n_pred: number of predictions.
        n_gt: number of ground truths.
        out: optional ``(D * S, n_pred)`` and ``(D * S, n_gt)`` arrays to fill (see
            :func:`greedy_match`).

    Returns:
        ``(pred_match, gt_match)``: ``(D, S, n_pred)`` and ``(D, S, n_gt)`` int64 (views of
        ``out`` when given).
    """
    errors = np.asarray(errors, dtype=np.float64)
    order = visiting_order(np.sum(errors, axis=-1), descending=False)
    deg = np.take_along_axis(errors[..., 0], order, axis=1)
    cm = np.take_along_axis(errors[..., 1], order, axis=1)
    gts = np.take_along_axis(np.asarray(row_gts), order, axis=1)
    d_thr = np.asarray(degree_thresholds, dtype=np.float64)
    s_thr = np.asarray(shift_thresholds, dtype=np.float64)
    grid_d = np.repeat(d_thr, len(s_thr))[None, :, None]
    grid_s = np.tile(s_thr, len(d_thr))[None, :, None]

    def eligible(rows: np.ndarray) -> np.ndarray:
        return (deg[rows][:, None, :] <= grid_d) & (cm[rows][:, None, :] <= grid_s)

    pm, gm = greedy_match(rank, row_pred, gts, eligible, grid_d.shape[1], n_pred, n_gt, out)
    shape = (len(d_thr), len(s_thr))
    return pm.reshape(shape + (n_pred,)), gm.reshape(shape + (n_gt,))


def _single_group_rows(n_pred: int, n_gt: int):
    rank = np.arange(n_pred)
    return rank, rank, np.tile(np.arange(n_gt), (n_pred, 1))


def match_by_iou(ious: np.ndarray, thresholds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Match one group's predictions (in score order) to its ground truths by 3D IoU.

    Args:
        ious: ``(P, G)`` IoUs (float32 as in the reference), predictions in descending
            score order.
        thresholds: ``(T,)`` IoU thresholds.

    Returns:
        ``(pred_match, gt_match)``: ``(T, P)`` and ``(T, G)`` int64 arrays holding the index
        of the matched ground truth (resp. prediction) or -1.
    """
    ious = np.asarray(ious, dtype=np.float32)
    n_pred, n_gt = ious.shape
    rank, row_pred, row_gts = _single_group_rows(n_pred, n_gt)
    return match_rows_by_iou(ious, rank, row_pred, row_gts, thresholds, n_pred, n_gt)


def match_by_pose(
    errors: np.ndarray, degree_thresholds: np.ndarray, shift_thresholds: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Match one group's predictions (in score order) to its ground truths by pose error.

    Args:
        errors: ``(P, G, 2)`` rotation errors (degrees) and translation errors (cm),
            predictions in descending score order.
        degree_thresholds: ``(D,)`` rotation thresholds in degrees.
        shift_thresholds: ``(S,)`` translation thresholds in cm.

    Returns:
        ``(pred_match, gt_match)``: ``(D, S, P)`` and ``(D, S, G)`` int64 arrays holding the
        index of the matched ground truth (resp. prediction) or -1.
    """
    errors = np.asarray(errors, dtype=np.float64).reshape(
        np.shape(errors)[0], np.shape(errors)[1], 2
    )
    n_pred, n_gt = errors.shape[:2]
    rank, row_pred, row_gts = _single_group_rows(n_pred, n_gt)
    return match_rows_by_pose(
        errors, rank, row_pred, row_gts, degree_thresholds, shift_thresholds, n_pred, n_gt
    )
