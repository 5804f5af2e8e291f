"""All-point interpolated average precision, exactly as the NOCS reference computes it.

Per class, over all images: sort the predictions by descending score; precision
``tp / (i + 1)`` (float64) and recall ``tp / n_gt`` (computed in float32, as the reference
does); pad with ``(recall 0, precision 0)`` at the start and ``(recall 1, precision 0)`` at
the end; make precision monotone from the right; sum ``delta recall * precision`` over the
points where recall changes.

Only the true positives matter: recall changes exactly at them (and, when some ground truth
is never found, at the end pad, where the envelope is 0), and the monotone envelope at a
true positive is the maximum precision of the true positives from it on (a false positive
never has a higher precision than the true positive before it). So each threshold costs
O(true positives), and the final ``np.sum`` runs over exactly the reference's terms, in the
reference's order, so the floating-point result is the same to the last bit.
"""

from __future__ import annotations

import numpy as np

__all__ = ["average_precision", "ap_from_ranks"]


def ap_from_ranks(tp_positions: np.ndarray, n_gt: int) -> float:
    """AP of one ranking given the 0-based ranks of its true positives.

    Args:
        tp_positions: ``(m,)`` increasing 0-based ranks (in descending score order) of the
            true positives.
        n_gt: number of ground truths (> 0).

    Returns:
        The AP, a float in ``[0, 1]``.
    """
    m = len(tp_positions)
    if m == 0:
        return 0.0
    found = np.arange(1, m + 1)
    precision = found / (np.asarray(tp_positions) + 1)
    envelope = np.maximum.accumulate(precision[::-1])[::-1]
    recall = (found.astype(np.float32) / np.float32(n_gt)).astype(np.float64)
    terms = np.diff(recall, prepend=0.0) * envelope
    if recall[-1] != 1.0:
        terms = np.append(terms, (1.0 - recall[-1]) * 0.0)
    return float(np.sum(terms))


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
    flat = matched.reshape(int(np.prod(batch)), matched.shape[-1])[:, order]
    rows, cols = np.nonzero(flat)
    bounds = np.searchsorted(rows, np.arange(flat.shape[0] + 1))
    out = np.array(
        [ap_from_ranks(cols[bounds[r] : bounds[r + 1]], n_gt) for r in range(flat.shape[0])],
        dtype=np.float64,
    )
    return out.reshape(batch)
