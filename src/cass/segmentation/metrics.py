"""Detection and mask quality of instance segmentations (numpy only).

COCO-style mask AP: per frame and class, predictions are matched greedily by descending
score, each to the unmatched ground truth of its class with the highest mask IoU if that is
at least the threshold; over all frames, the class's predictions are ranked by score and
the all-point interpolated AP is computed (:func:`cass.evaluation.ap.average_precision`).
The mean is over the classes that have ground truth. The *class-agnostic* AP ignores
classes: the same greedy matching with every class taken as one, and one ranking of all
predictions. Precision and recall are those of the predictions scoring at least a given
threshold, at IoU 0.5.

At that score threshold the evaluator also gives:

- a confusion matrix: each ground truth counts under the class of the detection that
  overlaps it best with mask IoU >= 0.5, whatever its class, or under "missed"; a detection
  that is no ground truth's best overlap is a false positive of its class;
- recall by visible pixels: ground truths binned by mask area, with the class-aware and
  class-agnostic recall at IoU 0.5 of each bin;
- two aims: the class-aware recall of objects with at least :data:`AIM_MIN_PIXELS` visible
  pixels, and the share of the bottles, cans and mugs found (a detection with IoU >= 0.5)
  that are labelled as one of the other two of these classes.
"""

from __future__ import annotations

import numpy as np

from cass.categories import by_id
from cass.errors import InputError
from cass.evaluation.ap import average_precision

__all__ = [
    "IOU_THRESHOLDS",
    "AREA_BINS",
    "AIM_MIN_PIXELS",
    "LOOKALIKES",
    "mask_ious",
    "greedy_match",
    "match_frame",
    "best_overlaps",
    "MaskAPEvaluator",
]

IOU_THRESHOLDS = tuple(np.round(np.arange(0.5, 0.96, 0.05), 2).tolist())  # COCO's 0.5:0.95
AREA_BINS = (400, 1000, 3000, 10000)  # edges, in pixels, of the recall-by-area bins
AIM_MIN_PIXELS = 400  # the recall aim counts objects with at least this many visible pixels
LOOKALIKES = ("bottle", "can", "mug")  # classes whose confusion with each other is an aim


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


def greedy_match(
    pred_classes: np.ndarray,
    pred_scores: np.ndarray,
    ious: np.ndarray,
    gt_classes: np.ndarray,
    thresholds=IOU_THRESHOLDS,
) -> np.ndarray:
    """Greedy matching of one frame's predictions, per class by descending score.

    Args:
        pred_classes: ``(D,)`` class ids (all equal, e.g. 0, for class-agnostic matching,
            with ``gt_classes`` equal to the same value).
        pred_scores: ``(D,)`` scores.
        ious: ``(D, G)`` mask IoUs.
        gt_classes: ``(G,)`` class ids.
        thresholds: ``T`` IoU thresholds.

    Returns:
        ``(T, D)`` int64: the ground truth each prediction matched at each threshold, -1
        for none.
    """
    pred_classes, gt_classes = np.asarray(pred_classes), np.asarray(gt_classes)
    matched = np.full((len(thresholds), len(pred_classes)), -1, np.int64)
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
                matched[t, d] = g
    return matched


def match_frame(
    pred_classes: np.ndarray,
    pred_scores: np.ndarray,
    ious: np.ndarray,
    gt_classes: np.ndarray,
    thresholds=IOU_THRESHOLDS,
) -> np.ndarray:
    """:func:`greedy_match` as ``(T, D)`` bool: whether each prediction is a true positive
    at each threshold."""
    return greedy_match(pred_classes, pred_scores, ious, gt_classes, thresholds) >= 0


def best_overlaps(ious: np.ndarray, min_iou: float = 0.5) -> np.ndarray:
    """For each ground truth, the prediction that overlaps it best, whatever its class.

    Args:
        ious: ``(D, G)`` mask IoUs (of the predictions that count, e.g. above a score).
        min_iou: a best overlap below this is no overlap.

    Returns:
        ``(G,)`` int64 prediction indices, -1 where no IoU reaches ``min_iou``.
    """
    ious = np.asarray(ious, np.float64)
    if ious.shape[0] == 0:
        return np.full(ious.shape[1], -1, np.int64)
    best = np.argmax(ious, axis=0)
    return np.where(ious[best, np.arange(ious.shape[1])] >= min_iou, best, -1)


def _hits(match: np.ndarray, above: np.ndarray, n_gt: int) -> np.ndarray:
    """``(G,)`` bool: ground truths matched by a prediction in ``above`` (``match (D,)``)."""
    hit = np.zeros(n_gt, bool)
    hit[match[above & (match >= 0)]] = True
    return hit


def _ratio(num: int, den: int) -> float:
    return num / den if den else float("nan")


class MaskAPEvaluator:
    """Accumulates frames, then scores them (``reset / process / evaluate``).

    Args:
        thresholds: IoU thresholds (include 0.5 and 0.75 for the AP50 / AP75 keys; the
            precision, recall, confusion and area figures are at 0.5).
        area_bins: increasing edges, in pixels, of the recall-by-area bins.
    """

    def __init__(self, thresholds=IOU_THRESHOLDS, area_bins=AREA_BINS):
        self.thresholds = tuple(float(t) for t in thresholds)
        self.area_bins = tuple(int(a) for a in area_bins)
        self._t50 = self.thresholds.index(0.5) if 0.5 in self.thresholds else 0
        if np.any(np.diff((0, *self.area_bins)) <= 0):
            raise InputError(f"area_bins={list(area_bins)}: expected increasing counts > 0")
        self.reset()

    def reset(self) -> None:
        self._frames: list[dict] = []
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
        ``G`` ground truths (``(G,)``, ``(G, H, W)`` bool).

        Raises:
            InputError: arrays of inconsistent sizes (named in the message).
        """
        pred_classes = np.asarray(pred_classes, np.int64).reshape(-1)
        pred_scores = np.asarray(pred_scores, np.float64).reshape(-1)
        gt_classes = np.asarray(gt_classes, np.int64).reshape(-1)
        pred_masks, gt_masks = np.asarray(pred_masks, bool), np.asarray(gt_masks, bool)
        D, G = len(pred_classes), len(gt_classes)
        if len(pred_scores) != D or pred_masks.ndim != 3 or len(pred_masks) != D:
            raise InputError(
                f"predictions: expected pred_classes (D,), pred_scores (D,), pred_masks "
                f"(D, H, W); got {pred_classes.shape}, {pred_scores.shape}, {pred_masks.shape}"
            )
        if gt_masks.shape != (G, *pred_masks.shape[1:]):
            raise InputError(
                f"gt_masks: expected (G, H, W) = {(G, *pred_masks.shape[1:])} (as "
                f"gt_classes and pred_masks), got {gt_masks.shape}"
            )
        ious = mask_ious(pred_masks, gt_masks)
        zeros_d, zeros_g = np.zeros(D, np.int64), np.zeros(G, np.int64)
        self._frames.append(
            {
                "classes": pred_classes,
                "scores": pred_scores,
                "gt": gt_classes,
                "area": gt_masks.sum(axis=(1, 2)),
                "ious": ious,
                "aware": greedy_match(pred_classes, pred_scores, ious, gt_classes, self.thresholds),
                "agnostic": greedy_match(zeros_d, pred_scores, ious, zeros_g, self.thresholds),
            }
        )
        self.frames += 1

    def evaluate(self, score_threshold: float = 0.3) -> dict:
        """Scores of the frames processed so far.

        Args:
            score_threshold: the precision, recall, confusion and area figures count the
                predictions scoring at least this.

        Returns:
            A dict (APs, precisions and recalls in [0, 1], NaN where undefined):

            - ``frames``, ``score_threshold``, ``thresholds``;
            - ``mean``: ``AP50``, ``AP75``, ``AP`` (the mean over the IoU thresholds),
              ``precision``, ``recall``; APs averaged over the classes with ground truth;
            - ``per_class``: ``{name: {AP50, AP75, AP, precision, recall, n_gt, n_pred}}``
              (``n_pred``: predictions at or above the threshold);
            - ``agnostic``: the keys of one ``per_class`` entry, classes ignored;
            - ``confusion``: ``classes`` (names of the rows), ``columns`` (``classes``, then
              ``"missed"``), ``counts`` (ground truths, rows by columns), ``false_positives``
              (``{name: detections of that class that are no ground truth's best overlap}``);
            - ``recall_by_area``: a list of ``{pixels, min, max, n, recall, recall_agnostic}``
              (ground truths with ``min <= area < max`` pixels; ``max`` None for the last);
            - ``aims``: ``recall_400px`` (class-aware) and its ``n_400px``;
              ``bottle_can_mug_confused`` and its ``n_bottle_can_mug`` (found bottles, cans
              and mugs).
        """
        thr, fr, t50 = float(score_threshold), self._frames, self._t50

        def cat(key, empty):
            return np.concatenate([empty, *(f[key] for f in fr)], axis=-1)

        def hits(kind):  # (G,) ground truths matched at IoU 0.5 by a detection >= thr
            per_frame = (_hits(f[kind][t50], f["scores"] >= thr, len(f["gt"])) for f in fr)
            return np.concatenate([np.zeros(0, bool), *per_frame])

        cls, scores = cat("classes", np.zeros(0, np.int64)), cat("scores", np.zeros(0))
        gt, area = cat("gt", np.zeros(0, np.int64)), cat("area", np.zeros(0, np.int64))
        empty = np.zeros((len(self.thresholds), 0), np.int64)
        aware, agnostic = cat("aware", empty) >= 0, cat("agnostic", empty) >= 0
        above = scores >= thr
        per_class = {}
        for c in sorted(set(gt.tolist()) | set(cls.tolist())):
            sel = cls == c
            n_gt = int((gt == c).sum())
            per_class[by_id(c).name] = self._scores(aware[:, sel], scores[sel], above[sel], n_gt)
        with_gt = [v for v in per_class.values() if v["n_gt"] > 0]
        mean = {
            k: float(np.mean([v[k] for v in with_gt])) if with_gt else float("nan")
            for k in ("AP50", "AP75", "AP")
        }
        tp = int(aware[t50, above].sum())
        mean["precision"], mean["recall"] = _ratio(tp, int(above.sum())), _ratio(tp, len(gt))
        confusion = self._confusion(thr)
        hit, big = hits("aware"), area >= AIM_MIN_PIXELS
        return {
            "frames": self.frames,
            "score_threshold": thr,
            "thresholds": list(self.thresholds),
            "mean": mean,
            "per_class": per_class,
            "agnostic": self._scores(agnostic, scores, above, len(gt)),
            "confusion": confusion,
            "recall_by_area": self._by_area(area, hit, hits("agnostic")),
            "aims": {
                "recall_400px": _ratio(int(hit[big].sum()), int(big.sum())),
                "n_400px": int(big.sum()),
                **_lookalike_confusion(confusion),
            },
        }

    def _scores(self, matched, scores, above, n_gt: int) -> dict:
        """AP keys, precision, recall, ``n_gt`` and ``n_pred`` of one ranking
        (``matched (T, N)``, ``scores (N,)``, ``above (N,)``)."""
        aps = average_precision(matched, scores, n_gt)
        out = {"AP": float(np.mean(aps))}
        for name, t in (("AP50", 0.5), ("AP75", 0.75)):
            if t in self.thresholds:
                out[name] = float(aps[self.thresholds.index(t)])
        tp = int(matched[self._t50, above].sum())
        out.update(
            precision=_ratio(tp, int(above.sum())),
            recall=_ratio(tp, n_gt),
            n_gt=int(n_gt),
            n_pred=int(above.sum()),
        )
        return out

    def _confusion(self, thr: float) -> dict:
        """The ``confusion`` entry of :meth:`evaluate` (detections scoring >= ``thr``)."""
        pairs, fps = [], []  # (true id, predicted id or 0 = missed); false positives' ids
        for f in self._frames:
            idx = np.flatnonzero(f["scores"] >= thr)
            best = best_overlaps(f["ious"][idx])
            pairs += [
                (int(c), int(f["classes"][idx[b]]) if b >= 0 else 0)
                for c, b in zip(f["gt"], best, strict=True)
            ]
            fps += f["classes"][np.setdiff1d(idx, idx[best[best >= 0]])].tolist()
        ids = sorted({c for c, _ in pairs} | {p for _, p in pairs if p} | set(fps))
        col = {c: j for j, c in enumerate(ids)}
        counts = np.zeros((len(ids), len(ids) + 1), np.int64)
        for c, p in pairs:
            counts[col[c], col[p] if p else len(ids)] += 1
        names = [by_id(c).name for c in ids]
        return {
            "classes": names,
            "columns": [*names, "missed"],
            "counts": counts.tolist(),
            "false_positives": {n: fps.count(c) for n, c in zip(names, ids, strict=True)},
        }

    def _by_area(self, area, hit_aware, hit_agnostic) -> list[dict]:
        """The ``recall_by_area`` entry of :meth:`evaluate` (``(G,)`` arrays)."""
        edges = (0, *self.area_bins, None)
        rows = []
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            sel = (area >= lo) & (area < (hi or np.inf))
            n = int(sel.sum())
            label = f"<{hi}" if lo == 0 else (f">={lo}" if hi is None else f"{lo}-{hi}")
            rows.append(
                {
                    "pixels": label,
                    "min": lo,
                    "max": hi,
                    "n": n,
                    "recall": _ratio(int(hit_aware[sel].sum()), n),
                    "recall_agnostic": _ratio(int(hit_agnostic[sel].sum()), n),
                }
            )
        return rows


def _lookalike_confusion(confusion: dict) -> dict:
    """Among the found bottles, cans and mugs (a best overlap of any class), the share
    labelled as one of the other two: ``{bottle_can_mug_confused, n_bottle_can_mug}``."""
    names = confusion["classes"]
    counts = np.asarray(confusion["counts"], np.int64).reshape(len(names), len(names) + 1)
    look = [names.index(n) for n in LOOKALIKES if n in names]
    among = counts[np.ix_(look, look)]
    found = int(counts[look, :-1].sum())
    confused = int(among.sum() - np.trace(among))
    return {"bottle_can_mug_confused": _ratio(confused, found), "n_bottle_can_mug": found}
