"""The NOCS evaluator: ``reset / process(frame) / evaluate()``.

It implements the protocol of ``NOCS.md`` ("The evaluation protocol") and, in ``legacy``
IoU mode with the default settings, gives exactly the numbers of the NOCS/SPD reference
evaluation code (``compute_mAP`` / ``compute_degree_cm_mAP``), to the last bit, in a small
fraction of its time:

1. per image and class, predictions in descending score order (``np.argsort`` reversed);
2. 3D IoU of every same-class (prediction, ground truth) pair, with the y-symmetry rule
   (:mod:`cass.evaluation.iou`), stored in float32 like the reference;
3. greedy IoU matching at every IoU threshold (:func:`~cass.evaluation.matching.match_by_iou`);
4. ``use_matches_for_pose``: pose matching only among the predictions and ground truths
   matched at IoU ``iou_pose_threshold`` (0.1); the pose recall denominator is then the
   number of ground truths matched at that IoU, as in the reference;
5. rotation/translation errors (:mod:`cass.evaluation.pose_error`) and greedy pose matching on
   the degree x cm grid, whose last entries are the sentinels 360 degrees and 100 cm;
6. all-point AP per class over all images (:mod:`cass.evaluation.ap`); the mean over the
   classes that have ground truth.

Departures from the reference, all for inputs where it has no sensible answer: a class with
no ground truth gets no AP (the reference's NaN) and is left out of the mean (where the
reference's mean becomes NaN); a class whose ground truths are all missed at IoU 0.1 gets
pose AP 0 (reference: NaN); a NaN rotation error never matches (the oldest reference lets
it pass every threshold).

Reconstruction metrics (when records carry ``pred_clouds`` and ``gt_clouds``): every
prediction matched at IoU ``iou_pose_threshold`` is compared with the canonical cloud of the
ground truth it matched (the CASS release instead compared with the first ground truth of
the same class in the image).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from cass.categories import CATEGORIES, IDS, is_symmetric
from cass.errors import InputError
from cass.evaluation.ap import average_precision
from cass.evaluation.io import FrameResult, keep_classes, validate_record
from cass.evaluation.iou import symmetric_box_iou
from cass.evaluation.matching import match_rows_by_iou, match_rows_by_pose, score_order
from cass.evaluation.pose_error import pose_errors
from cass.evaluation.recon import chamfer_distance, earth_movers_distance
from cass.evaluation.report import EvaluationReport
from cass.geometry.boxes import IOU_MODES

__all__ = ["EvaluationConfig", "Thresholds", "threshold_grids", "NocsEvaluator", "evaluate"]

_N_IDS = max(IDS) + 1
DEGREE_SENTINEL = 360.0
SHIFT_SENTINEL = 100.0


@dataclass(frozen=True)
class EvaluationConfig:
    """Settings of a NOCS evaluation.

    Attributes:
        iou_mode: ``"legacy"`` (the published reference IoU, default) or ``"exact"``.
        shift_max: largest translation threshold in cm (grid step 0.5): 10 as SPD and most
            papers, 15 as the CASS release.
        degree_max: largest rotation threshold in degrees (grid step 1).
        use_matches_for_pose: restrict pose matching to the IoU-``iou_pose_threshold``
            matches (NOCS, CASS, SPD, HS-Pose all do).
        iou_pose_threshold: that IoU threshold; must lie on the 0.01 grid.
        emd_points: sample size for the exact EMD (``None``: the full smaller cloud).
        seed: seed of the EMD subsampling.
        class_ids: score only these classes (e.g. those of a model trained on some
            categories); ``None``: all. Ground truths and predictions of other classes
            are dropped, so those classes have no AP and stay out of the mean.
    """

    iou_mode: str = "legacy"
    shift_max: float = 10.0
    degree_max: int = 60
    use_matches_for_pose: bool = True
    iou_pose_threshold: float = 0.1
    emd_points: int | None = 500
    seed: int = 0
    class_ids: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if self.class_ids is not None:
            ids = tuple(sorted({int(c) for c in self.class_ids}))
            unknown = [c for c in ids if c not in IDS]
            if unknown or not ids:
                raise InputError(
                    f"class_ids {self.class_ids!r}: expected a non-empty selection of {sorted(IDS)}"
                )
            object.__setattr__(self, "class_ids", ids)
        if self.iou_mode not in IOU_MODES:
            raise InputError(f"iou_mode {self.iou_mode!r}: expected one of {list(IOU_MODES)}")
        steps = float(self.shift_max) * 2
        if not (0 < self.shift_max < SHIFT_SENTINEL) or steps != math.floor(steps):
            raise InputError(
                f"shift_max {self.shift_max!r}: expected a multiple of 0.5 cm in (0, 100)"
            )
        if int(self.degree_max) != self.degree_max or not 0 < self.degree_max < DEGREE_SENTINEL:
            raise InputError(f"degree_max {self.degree_max!r}: expected an integer in (0, 360)")
        if self.emd_points is not None and int(self.emd_points) < 1:
            raise InputError(f"emd_points {self.emd_points!r}: expected a positive integer")


@dataclass(frozen=True)
class Thresholds:
    """Threshold grids (as float64 arrays).

    Attributes:
        iou: ``(T,)`` IoU thresholds ``i / 100``, ``i = 0..100``.
        degrees: ``(D,)`` rotation thresholds ``0..degree_max`` then the 360 sentinel.
        shifts: ``(S,)`` translation thresholds ``i / 2`` cm then the 100 cm sentinel.
    """

    iou: np.ndarray
    degrees: np.ndarray
    shifts: np.ndarray

    def iou_index(self, value: float) -> int:
        """Index of an IoU threshold in the grid (exact float equality, as the reference)."""
        return _index(self.iou, value, "IoU threshold")

    def degree_index(self, value: float) -> int:
        """Index of a rotation threshold (degrees) in the grid."""
        return _index(self.degrees, value, "rotation threshold")

    def shift_index(self, value: float) -> int:
        """Index of a translation threshold (cm) in the grid."""
        return _index(self.shifts, value, "translation threshold")


def _index(grid: np.ndarray, value: float, what: str) -> int:
    hits = np.flatnonzero(grid == value)
    if len(hits) == 0:
        raise InputError(f"{what} {value!r} is not on the evaluation grid")
    return int(hits[0])


def threshold_grids(shift_max: float = 10.0, degree_max: int = 60) -> Thresholds:
    """The threshold grids of the NOCS protocol (the values the reference builds).

    Args:
        shift_max: largest translation threshold in cm (multiple of 0.5).
        degree_max: largest rotation threshold in degrees.

    Returns:
        :class:`Thresholds` with IoU ``[i/100 for i in 0..100]``, degrees
        ``[0..degree_max, 360]``, shifts ``[i/2 for i in 0..2*shift_max, 100]``.
    """
    iou = np.array([i / 100 for i in range(101)], dtype=np.float64)
    degrees = np.array(list(range(int(degree_max) + 1)) + [DEGREE_SENTINEL], dtype=np.float64)
    n_shift = int(round(2 * float(shift_max))) + 1
    shifts = np.array([i / 2 for i in range(n_shift)] + [SHIFT_SENTINEL], dtype=np.float64)
    return Thresholds(iou=iou, degrees=degrees, shifts=shifts)


@dataclass
class _ClassState:
    """Everything gathered for one class over the processed frames."""

    iou_scores: list = field(default_factory=list)
    iou_tp: list = field(default_factory=list)
    iou_gt: int = 0
    pose_scores: list = field(default_factory=list)
    pose_tp: list = field(default_factory=list)
    pose_gt: int = 0
    n_pred: int = 0
    recon: list = field(default_factory=list)


@dataclass
class _Groups:
    """A batch of frames cut into groups (one per frame and class), flattened.

    Predictions and ground truths are stored group after group; inside a group the
    predictions are in the reference's score order and the ground truths in file order.
    """

    cls: np.ndarray  # (K,) class id of each group
    n_pred: np.ndarray  # (K,)
    n_gt: np.ndarray  # (K,)
    pred_group: np.ndarray  # (P,) group of each prediction
    pred_rank: np.ndarray  # (P,) rank within its group
    gt_group: np.ndarray  # (G,)

    @classmethod
    def from_counts(cls_, cls, n_pred, n_gt) -> _Groups:
        n_pred = np.asarray(n_pred, dtype=np.int64)
        n_gt = np.asarray(n_gt, dtype=np.int64)
        pred_group = np.repeat(np.arange(len(n_pred)), n_pred)
        gt_group = np.repeat(np.arange(len(n_gt)), n_gt)
        pred_rank = np.arange(len(pred_group)) - np.repeat(_starts(n_pred), n_pred)
        return cls_(np.asarray(cls), n_pred, n_gt, pred_group, pred_rank, gt_group)

    def subset(self, keep_pred: np.ndarray, keep_gt: np.ndarray) -> _Groups:
        """The same groups restricted to some predictions and ground truths (order kept)."""
        k = len(self.cls)
        n_pred = np.bincount(self.pred_group[keep_pred], minlength=k)
        n_gt = np.bincount(self.gt_group[keep_gt], minlength=k)
        return _Groups.from_counts(self.cls, n_pred, n_gt)

    def pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All (prediction, ground truth) pairs of each group, prediction-major.

        Returns:
            ``(pair_pred, pair_gt, pair_start)``: flat indices of the pairs and, per group,
            where its pairs start.
        """
        n_pairs = self.n_pred * self.n_gt
        pair_start = _starts(n_pairs)
        group = np.repeat(np.arange(len(n_pairs)), n_pairs)
        local = np.arange(int(n_pairs.sum())) - pair_start[group]
        width = self.n_gt[group]
        pair_pred = _starts(self.n_pred)[group] + local // np.maximum(width, 1)
        pair_gt = _starts(self.n_gt)[group] + local % np.maximum(width, 1)
        return pair_pred, pair_gt, pair_start

    def rows(self, width: int, pair_start: np.ndarray):
        """Predictions whose group has ``width`` ground truths, as matching rows.

        Returns:
            ``(preds, pair_index, row_gts)``: ``(n,)`` prediction indices, ``(n, width)``
            indices of their pairs, ``(n, width)`` their group's ground-truth indices.
        """
        preds = np.flatnonzero(self.n_gt[self.pred_group] == width)
        group = self.pred_group[preds]
        cols = np.arange(width)
        pair_index = (pair_start[group] + self.pred_rank[preds] * width)[:, None] + cols
        row_gts = _starts(self.n_gt)[group][:, None] + cols
        return preds, pair_index, row_gts


# Symmetry lookup by class id: [handle visible, handle hidden] (from cass.categories).
_SYMMETRIC = np.array(
    [[c in IDS and is_symmetric(c, visible) for c in range(_N_IDS)] for visible in (True, False)],
    dtype=bool,
)


def _group_frames(frames: list[FrameResult]):
    """Cut frames into groups (frame x class present), predictions in score order.

    Returns:
        ``(groups, pred_perm, gt_perm)``: the :class:`_Groups`, and per frame the order in
        which its predictions and ground truths enter the flattened batch.
    """
    cls, n_pred, n_gt, pred_perm, gt_perm = [], [], [], [], []
    for fr in frames:
        p_perm, g_perm = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
        for c in np.union1d(fr.gt_class_ids, fr.pred_class_ids):
            g = np.flatnonzero(fr.gt_class_ids == c)
            p = np.flatnonzero(fr.pred_class_ids == c)
            p = p[score_order(fr.pred_scores[p])]
            cls.append(int(c))
            n_pred.append(len(p))
            n_gt.append(len(g))
            p_perm.append(p)
            g_perm.append(g)
        pred_perm.append(np.concatenate(p_perm))
        gt_perm.append(np.concatenate(g_perm))
    return _Groups.from_counts(cls, n_pred, n_gt), pred_perm, gt_perm


def _match_groups(groups: _Groups, values: np.ndarray, pair_start: np.ndarray, th, pose: bool):
    """Match every group of a batch, by IoU (``values``: per-pair float32 IoUs) or by pose
    (``values``: per-pair ``(deg, cm)`` errors). Groups with the same number of ground
    truths are matched together.

    Returns:
        ``(pred_match, gt_match)``: ``(T, P)``/``(T, G)`` for IoU, ``(D, S, P)``/``(D, S, G)``
        for pose (int64, -1 = unmatched).
    """
    n_p, n_g = len(groups.pred_group), len(groups.gt_group)
    n_rows = len(th.degrees) * len(th.shifts) if pose else len(th.iou)
    pred_match = np.full((n_rows, n_p), -1, dtype=np.int64)
    gt_match = np.full((n_rows, n_g), -1, dtype=np.int64)
    for width in np.unique(groups.n_gt[groups.n_gt > 0]):
        preds, index, row_gts = groups.rows(int(width), pair_start)
        rank = groups.pred_rank[preds]
        out = (pred_match, gt_match)
        if pose:
            grids = (th.degrees, th.shifts)
            match_rows_by_pose(values[index], rank, preds, row_gts, *grids, n_p, n_g, out=out)
        else:
            match_rows_by_iou(values[index], rank, preds, row_gts, th.iou, n_p, n_g, out=out)
    if pose:
        grid = (len(th.degrees), len(th.shifts))
        return pred_match.reshape(grid + (n_p,)), gt_match.reshape(grid + (n_g,))
    return pred_match, gt_match


def _gather(frames, pred_perm, gt_perm):
    """Concatenate the frames' arrays, each frame's entries permuted into group order."""
    parts: dict[str, list] = {k: [] for k in ("pRT", "psc", "score", "gRT", "gsc", "vis")}
    for f, p, g in zip(frames, pred_perm, gt_perm, strict=True):
        parts["pRT"].append(f.pred_RTs[p])
        parts["psc"].append(f.pred_scales[p])
        parts["score"].append(f.pred_scores[p].astype(np.float64))
        parts["gRT"].append(f.gt_RTs[g])
        parts["gsc"].append(f.gt_scales[g])
        parts["vis"].append(f.gt_handle_visible[g])
    return tuple(np.concatenate(parts[k]) for k in ("pRT", "psc", "score", "gRT", "gsc", "vis"))


def _starts(counts: np.ndarray) -> np.ndarray:
    counts = np.asarray(counts, dtype=np.int64)
    return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)


class NocsEvaluator:
    """Accumulates frames and computes the NOCS metrics.

    Example::

        ev = NocsEvaluator(iou_mode="legacy")
        for record in records:          # dicts in the NOCS result-pickle format
            ev.process(record)
        report = ev.evaluate()          # EvaluationReport
        report.metrics["mean"]["IoU50"]

    Frames are validated as they arrive and scored in batches of ``batch_frames`` (the
    matching is per image, so batching changes nothing in the result).

    Args:
        config: an :class:`EvaluationConfig`; keyword overrides are applied on top.
        batch_frames: frames scored together (memory grows with it).
        **overrides: fields of :class:`EvaluationConfig`.
    """

    def __init__(
        self, config: EvaluationConfig | None = None, batch_frames: int = 256, **overrides
    ) -> None:
        config = config or EvaluationConfig()
        self.config = replace(config, **overrides) if overrides else config
        self.batch_frames = max(1, int(batch_frames))
        self.thresholds = threshold_grids(self.config.shift_max, self.config.degree_max)
        self._pose_iou_index = self.thresholds.iou_index(self.config.iou_pose_threshold)
        self.reset()

    def reset(self) -> None:
        """Forget all processed frames."""
        self._classes = {c.id: _ClassState() for c in CATEGORIES}
        self._frames = 0
        self._pending: list[FrameResult] = []
        self._rng = np.random.default_rng(self.config.seed)

    @property
    def frames(self) -> int:
        """Number of frames processed since the last reset."""
        return self._frames

    def process(self, record: Mapping | FrameResult, source: str | None = None) -> None:
        """Add one frame.

        Args:
            record: a result dict (keys in :mod:`cass.evaluation.io`) or a validated
                :class:`~cass.evaluation.io.FrameResult`.
            source: a label for error messages (default: ``"frame <n>"``).

        Raises:
            InputError: if the record is malformed (see
                :func:`~cass.evaluation.io.validate_record`).
        """
        frame = validate_record(record, source or f"frame {self._frames}")
        if self.config.class_ids is not None:
            frame = keep_classes(frame, self.config.class_ids)
        self._pending.append(frame)
        self._frames += 1
        if len(self._pending) >= self.batch_frames:
            self._flush()

    def process_many(self, records: Iterable[Mapping | FrameResult]) -> None:
        """Add several frames (see :meth:`process`)."""
        for record in records:
            self.process(record)

    # -- a batch of frames ----------------------------------------------------------------

    def _flush(self) -> None:
        frames, self._pending = self._pending, []
        if not frames:
            return
        groups, pred_perm, gt_perm = _group_frames(frames)
        pred_RTs, pred_scales, scores, gt_RTs, gt_scales, visible = _gather(
            frames, pred_perm, gt_perm
        )
        gt_cls = groups.cls[groups.gt_group]
        gt_sym = np.where(visible, _SYMMETRIC[0][gt_cls], _SYMMETRIC[1][gt_cls])
        th = self.thresholds

        # 3D IoU of every same-class pair, then IoU matching at every IoU threshold.
        pair_pred, pair_gt, pair_start = groups.pairs()
        ious = symmetric_box_iou(
            pred_RTs[pair_pred],
            pred_scales[pair_pred],
            gt_RTs[pair_gt],
            gt_scales[pair_gt],
            gt_sym[pair_gt],
            self.config.iou_mode,
        ).astype(np.float32)
        iou_pm, iou_gm = _match_groups(groups, ious, pair_start, th, pose=False)

        # Pose errors and matching, among the IoU matches when use_matches_for_pose.
        k01 = self._pose_iou_index
        if self.config.use_matches_for_pose:
            keep_p, keep_g = np.flatnonzero(iou_pm[k01] >= 0), np.flatnonzero(iou_gm[k01] >= 0)
        else:
            keep_p, keep_g = np.arange(len(scores)), np.arange(len(gt_sym))
        pose = groups.subset(keep_p, keep_g)
        pair_pred, pair_gt, pair_start = pose.pairs()
        errors = pose_errors(
            pred_RTs[keep_p][pair_pred], gt_RTs[keep_g][pair_gt], gt_sym[keep_g][pair_gt]
        )
        pose_pm, _ = _match_groups(pose, errors, pair_start, th, pose=True)

        pred_cls = groups.cls[groups.pred_group]
        pose_cls = pred_cls[keep_p]
        for cat in CATEGORIES:
            st = self._classes[cat.id]
            in_cls = pred_cls == cat.id
            st.iou_scores.append(scores[in_cls])
            st.iou_tp.append(iou_pm[:, in_cls] >= 0)
            st.iou_gt += int(groups.n_gt[groups.cls == cat.id].sum())
            st.n_pred += int(in_cls.sum())
            in_pose = pose_cls == cat.id
            st.pose_scores.append(scores[keep_p][in_pose])
            st.pose_tp.append(pose_pm[..., in_pose] >= 0)
            st.pose_gt += int(pose.n_gt[pose.cls == cat.id].sum())

        if any(f.pred_clouds is not None and f.gt_clouds is not None for f in frames):
            self._add_recon(frames, groups, pred_perm, gt_perm, iou_pm[k01])

    def _add_recon(self, frames, groups, pred_perm, gt_perm, match) -> None:
        frame_of_pred = np.repeat(np.arange(len(frames)), [len(p) for p in pred_perm])
        frame_of_gt = np.repeat(np.arange(len(frames)), [len(g) for g in gt_perm])
        local_pred = np.concatenate(pred_perm)
        local_gt = np.concatenate(gt_perm)
        for p in np.flatnonzero(match >= 0):
            g = match[p]
            fr = frames[frame_of_pred[p]]
            assert frame_of_gt[g] == frame_of_pred[p]
            if fr.pred_clouds is None or fr.gt_clouds is None:
                continue
            pred = fr.pred_clouds[local_pred[p]]
            gt = fr.gt_clouds[local_gt[g]]
            if pred is None or gt is None:
                continue
            state = self._classes[int(groups.cls[groups.pred_group[p]])]
            state.recon.append(
                (
                    chamfer_distance(pred, gt, squared=True),
                    chamfer_distance(pred, gt, squared=False),
                    earth_movers_distance(pred, gt, self.config.emd_points, self._rng),
                )
            )

    # -- over all frames ------------------------------------------------------------------

    def evaluate(self) -> EvaluationReport:
        """Compute APs (and reconstruction metrics) over all processed frames.

        Returns:
            An :class:`~cass.evaluation.report.EvaluationReport`.

        Raises:
            InputError: if no frame was processed.
        """
        self._flush()
        if self._frames == 0:
            raise InputError("no frames to evaluate (process() was never called)")
        th = self.thresholds
        n_cls = len(CATEGORIES)
        iou_ap = np.full((n_cls, len(th.iou)), np.nan)
        pose_ap = np.full((n_cls, len(th.degrees), len(th.shifts)), np.nan)
        gt_counts, pred_counts, recon = {}, {}, {}
        for row, cat in enumerate(CATEGORIES):
            st = self._classes[cat.id]
            gt_counts[cat.name] = st.iou_gt
            pred_counts[cat.name] = st.n_pred
            if st.recon:
                values = np.array(st.recon)
                recon[cat.name] = {
                    "CD": float(values[:, 0].mean()),
                    "CD_unsquared": float(values[:, 1].mean()),
                    "EMD": float(values[:, 2].mean()),
                    "pairs": len(values),
                }
            if st.iou_gt == 0:
                continue
            iou_ap[row] = average_precision(
                _concat(st.iou_tp, len(th.iou)), _concat_scores(st.iou_scores), st.iou_gt
            )
            if st.pose_gt == 0:
                pose_ap[row] = 0.0
                continue
            pose_ap[row] = average_precision(
                _concat(st.pose_tp, (len(th.degrees), len(th.shifts))),
                _concat_scores(st.pose_scores),
                st.pose_gt,
            )
        return EvaluationReport(
            config=asdict(self.config),
            frames=self._frames,
            class_names=tuple(c.name for c in CATEGORIES),
            iou_thresholds=th.iou,
            degree_thresholds=th.degrees,
            shift_thresholds=th.shifts,
            iou_ap=iou_ap,
            pose_ap=pose_ap,
            gt_counts=gt_counts,
            pred_counts=pred_counts,
            reconstruction=recon or None,
        )


def _concat(parts: list, lead: int | tuple) -> np.ndarray:
    lead = (lead,) if isinstance(lead, int) else tuple(lead)
    if not parts:
        return np.zeros(lead + (0,), dtype=bool)
    return np.concatenate(parts, axis=-1)


def _concat_scores(parts: list) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.float64)


def evaluate(
    records: Iterable[Mapping | FrameResult], config: EvaluationConfig | None = None, **overrides
) -> EvaluationReport:
    """Evaluate an iterable of frames in one call (see :class:`NocsEvaluator`)."""
    evaluator = NocsEvaluator(config, **overrides)
    evaluator.process_many(records)
    return evaluator.evaluate()
