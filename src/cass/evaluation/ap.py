"""All-point interpolated average precision, exactly as the NOCS reference computes it.

Per class, over all images: sort the predictions by descending score; precision
``tp / (i + 1)`` (float64) and recall ``tp / n_gt`` (computed in float32, as the reference
does); pad with ``(recall 0, precision 0)`` at the start and ``(recall 1, precision 0)`` at
the end; make precision monotone from the right; sum ``delta recall * precision`` over the
points where recall changes (``np.sum`` over exactly the reference's terms, so the
floating-point result is the same to the last bit). Many thresholds are handled at once:
sorting, cumulative sums and the monotone envelope are vectorised over them.
"""

from __future__ import annotations

import numpy as np

__all__ = ["average_precision"]

_CHUNK = 256


def _ap_rows(tp: np.ndarray, n_gt: int) -> np.ndarray:
    """AP of each row of ``tp`` ``(R, N)``: bool, predictions already in score order."""
    n_rows, n = tp.shape
    cum = np.cumsum(tp, axis=1)
    precision = np.zeros((n_rows, n + 2), dtype=np.float64)
    precision[:, 1:-1] = cum / (np.arange(n) + 1)
    recall = np.zeros((n_rows, n + 2), dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        recall[:, 1:-1] = cum.astype(np.float32) / np.float32(n_gt)
    recall[:, -1] = 1.0
    precision = np.maximum.accumulate(precision[:, ::-1], axis=1)[:, ::-1]
    changed = recall[:, :-1] != recall[:, 1:]
    terms = (recall[:, 1:] - recall[:, :-1]) * precision[:, 1:]
    return np.array([np.sum(terms[r][changed[r]]) for r in range(n_rows)], dtype=np.float64)


def average_precision(matched: np.ndarray, scores: np.ndarray, n_gt: int) -> np.ndarray:
    """AP of one class at many thresholds.

    Args:
        matched: ``(..., N)`` bool, whether prediction ``k`` is a true positive at each
            threshold (predictions in any fixed order, the same for all thresholds).
        scores: ``(N,)`` float64 prediction scores in that order; predictions are ranked by
            ``np.argsort(scores)[::-1]`` (the reference's tie-breaking).
        n_gt: number of ground-truth instances of the class (the recall denominator).

    Returns:
        ``(...)`` float64 APs in ``[0, 1]``; NaN when ``n_gt == 0``.
    """
    matched = np.asarray(matched, dtype=bool)
    scores = np.asarray(scores, dtype=np.float64)
    batch = matched.shape[:-1]
    if n_gt == 0:
        return np.full(batch, np.nan)
    order = np.argsort(scores)[::-1]
    flat = matched.reshape(-1, matched.shape[-1])[:, order]
    out = np.empty(flat.shape[0], dtype=np.float64)
    for start in range(0, flat.shape[0], _CHUNK):
        out[start : start + _CHUNK] = _ap_rows(flat[start : start + _CHUNK], n_gt)
    return out.reshape(batch)
