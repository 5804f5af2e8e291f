"""Detection and mask quality of instance segmentations (numpy only).

COCO-style mask AP: per frame and class, predictions are matched greedily by descending
score, each to the unmatched ground truth of its class with the highest mask IoU if that is
at least the threshold; over all frames, the class's predictions are ranked by score and
the all-point interpolated AP is computed (:func:`cass.evaluation.ap.average_precision`).
The mean is over the classes that have ground truth. Precision and recall are those of the
predictions scoring at least a given threshold, at IoU 0.5.
"""

from __future__ import annotations

import numpy as np

from cass.categories import by_id
from cass.evaluation.ap import average_precision

__all__ = ["IOU_THRESHOLDS", "mask_ious", "match_frame", "MaskAPEvaluator"]

IOU_THRESHOLDS = tuple(np.round(np.arange(0.5, 0.96, 0.05), 2).tolist())  # COCO's 0.5:0.95


def mask_ious(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """IoU of every pair of masks.

    Args:
        pred: ``(D, H, W)`` bool.
        gt: ``(G, H, W)`` bool.

    Returns:
        ``(D, G)`` float64.
    """
    if len(pred) == 0 or len(gt) == 0:
        return np.zeros((len(pred), len(gt)))
    p = pred.reshape(len(pred), -1).astype(np.float32)
    g = gt.reshape(len(gt), -1).astype(np.float32)
    inter = (p @ g.T).astype(np.float64)
    union = p.sum(1)[:, None] + g.sum(1)[None, :] - inter
    return inter / np.maximum(union, 1.0)


def match_frame(
    pred_classes: np.ndarray,
    pred_scores: np.ndarray,
    ious: np.ndarray,
    gt_classes: np.ndarray,
    thresholds=IOU_THRESHOLDS,
) -> np.ndarray:
    """Greedy matching of one frame's predictions, per class by descending score.

    Args:
        pred_classes: ``(D,)`` class ids.
        pred_scores: ``(D,)`` scores.
        ious: ``(D, G)`` mask IoUs.
        gt_classes: ``(G,)`` class ids.
        thresholds: ``T`` IoU thresholds.

    Returns:
        ``(T, D)`` bool: whether each prediction is a true positive at each threshold.
    """
    pred_classes, gt_classes = np.asarray(pred_classes), np.asarray(gt_classes)
    matched = np.zeros((len(thresholds), len(pred_classes)), bool)
    order = np.argsort(-np.asarray(pred_scores, np.float64), kind="stable")
    for t, thr in enumerate(thresholds):
        taken = np.zeros(len(gt_classes), bool)
        for d in order:
            cand = (gt_classes == pred_classes[d]) & ~taken
            if not cand.any():
                continue
            iou = np.where(cand, ious[d], -1.0)
            g = int(np.argmax(iou))
            if iou[g] >= thr:
                taken[g] = True
                matched[t, d] = True
    return matched


class MaskAPEvaluator:
    """Accumulates frames, then scores them (``reset / process / evaluate``).

    Args:
        thresholds: IoU thresholds (include 0.5 and 0.75 for the AP50 / AP75 keys).
    """

    def __init__(self, thresholds=IOU_THRESHOLDS):
        self.thresholds = tuple(float(t) for t in thresholds)
        self.reset()

    def reset(self) -> None:
        self._classes, self._scores, self._matched = [], [], []
        self._gt: list[np.ndarray] = []
        self.frames = 0

    def process(
        self,
        pred_classes: np.ndarray,
        pred_scores: np.ndarray,
        pred_masks: np.ndarray,
        gt_classes: np.ndarray,
        gt_masks: np.ndarray,
    ) -> None:
        """Add one frame: ``D`` predictions (``(D,)``, ``(D,)``, ``(D, H, W)`` bool) and
        ``G`` ground truths (``(G,)``, ``(G, H, W)`` bool)."""
        pred_classes = np.asarray(pred_classes, np.int64).reshape(-1)
        pred_scores = np.asarray(pred_scores, np.float64).reshape(-1)
        gt_classes = np.asarray(gt_classes, np.int64).reshape(-1)
        ious = mask_ious(np.asarray(pred_masks, bool), np.asarray(gt_masks, bool))
        self._classes.append(pred_classes)
        self._scores.append(pred_scores)
        matched = match_frame(pred_classes, pred_scores, ious, gt_classes, self.thresholds)
        self._matched.append(matched)
        self._gt.append(gt_classes)
        self.frames += 1

    def evaluate(self, score_threshold: float = 0.3) -> dict:
        """Scores of the frames processed so far.

        Returns:
            ``{"frames", "score_threshold", "thresholds", "mean": {"AP50", "AP75", "AP",
            "precision", "recall"}, "per_class": {name: {... , "n_gt", "n_pred"}}}`` (APs
            in [0, 1]; NaN for a class without ground truth; "AP" averages all thresholds).
        """
        T = len(self.thresholds)
        cls = np.concatenate(self._classes) if self._classes else np.zeros(0, np.int64)
        scores = np.concatenate(self._scores) if self._scores else np.zeros(0)
        matched = np.concatenate(self._matched, axis=1) if self._matched else np.zeros((T, 0), bool)
        gt = np.concatenate(self._gt) if self._gt else np.zeros(0, np.int64)
        t50 = self.thresholds.index(0.5) if 0.5 in self.thresholds else 0
        per_class = {}
        for c in sorted(set(gt.tolist()) | set(cls.tolist())):
            sel, n_gt = cls == c, int((gt == c).sum())
            aps = average_precision(matched[:, sel], scores[sel], n_gt)
            above = sel & (scores >= score_threshold)
            tp = int(matched[t50, above].sum())
            per_class[by_id(c).name] = {
                **self._ap_keys(aps),
                "precision": tp / int(above.sum()) if above.any() else float("nan"),
                "recall": tp / n_gt if n_gt else float("nan"),
                "n_gt": n_gt,
                "n_pred": int(above.sum()),
            }
        with_gt = [v for v in per_class.values() if v["n_gt"] > 0]
        mean = {
            k: float(np.mean([v[k] for v in with_gt])) if with_gt else float("nan")
            for k in ("AP50", "AP75", "AP")
        }
        above = scores >= score_threshold
        tp = int(matched[t50, above].sum())
        mean["precision"] = tp / int(above.sum()) if above.any() else float("nan")
        mean["recall"] = tp / len(gt) if len(gt) else float("nan")
        return {
            "frames": self.frames,
            "score_threshold": float(score_threshold),
            "thresholds": list(self.thresholds),
            "mean": mean,
            "per_class": per_class,
        }

    def _ap_keys(self, aps: np.ndarray) -> dict:
        out = {"AP": float(np.mean(aps))}
        for name, t in (("AP50", 0.5), ("AP75", 0.75)):
            if t in self.thresholds:
                out[name] = float(aps[self.thresholds.index(t)])
        return out
