"""The :class:`Tracker`: objects followed over an RGB-D video, each with a stable track id.

Per frame:

1. **Camera motion**: the whole depth map is aligned to the previous frame's
   (:mod:`.egomotion`), from the motion the constant-velocity model predicts
   (:mod:`.motion`); every track is moved by it (objects at rest move in the camera frame
   only by the camera's motion).
2. **Align**: the depth points near each moved, posed reconstruction
   (:func:`.observe.observe`) either fit it (the track keeps the moved orientation and ICP,
   :func:`cass.inference.icp.refine_pose`, corrects its position), or not, and ICP corrects
   it from there (its position; with ``turn`` also its orientation); too few inliers and the
   track is *lost* for the frame (it coasts on its prediction).
3. **Table**: tracks that the estimator set upright or on their side are kept exactly so on
   the table plane fitted in this frame (:meth:`Tracker._snap_to_table`).
4. **Detect** every ``detect_every`` frames, or a few frames after a track was lost: the
   segmenter's masks are assigned to the tracks' masks (the depth-confirmed pixels of each
   projected reconstruction, :func:`.observe.model_mask`) by IoU. Matched tracks are
   re-estimated by the network and the estimate fused into them (:meth:`Tracker._fuse`); a
   detection that matches no track is estimated and either re-identifies a lost track of
   its category whose box it overlaps in 3D, or starts a new track (a birth).
5. **Merge and end**: two tracks of one category whose boxes overlap are merged into the
   older; a track lost for ``max_lost`` frames, or missed by ``max_unmatched`` detection
   rounds in a row, ends.

A track's reconstruction and category come from the estimate that started it (or the last
one that replaced it); its size is the running mean of the estimates fused into it.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from cass.categories import by_name, is_symmetric
from cass.geometry.rotations import rotation_about_y, rotation_angle
from cass.inference.icp import IcpModel, refine_pose
from cass.inference.inputs import check_frame, resolve_intrinsics
from cass.inference.pipeline import Pipeline
from cass.inference.records import Detection, ObjectEstimate
from cass.inference.table import fit_table_plane, rest_on_table
from cass.segmentation.metrics import mask_ious
from cass.tracking.associate import assign, box_overlap
from cass.tracking.egomotion import camera_motion, scene_points
from cass.tracking.motion import apply_own, blend, own_motion, pose
from cass.tracking.observe import model_mask, observe

__all__ = ["Tracker", "TrackerConfig", "TrackedObject"]

_LAPTOP = by_name("laptop").id
_ICP_LOCK_WEAK = 0.35  # as the estimator's refinement: a laptop slides along its hinge


@dataclass
class TrackedObject(ObjectEstimate):
    """An :class:`~cass.inference.records.ObjectEstimate` of one frame with its track.

    Attributes:
        track_id: the track's id, stable over the frames (from 1).
        status: ``"new"`` (started or re-estimated by the network this frame),
            ``"tracked"`` (aligned to this frame's depth) or ``"coasting"`` (not aligned
            this frame; its predicted pose).
        age: frames since the track started.
    """

    track_id: int = -1
    status: str = "tracked"
    age: int = 0

    def to_json(self) -> dict:
        d = super().to_json()
        d.update(track_id=int(self.track_id), status=self.status, age=int(self.age))
        return d


@dataclass(frozen=True)
class TrackerConfig:
    """The tracker's settings (metres, frames).

    Attributes:
        detect_every: run the segmenter every this many frames (and on the first).
        redetect_lost: after a track is lost, run the segmenter again after this many frames.
        gate: depth points farther than this from the predicted reconstruction are ignored.
        margin: pixels the projected silhouette is widened by to search for depth points.
        points: at most this many depth points per track for ICP.
        icp_iterations: ICP iterations per frame.
        min_points: fewer depth points near a track and it is lost for the frame.
        min_inliers: smallest share of inliers (of the depth points found near a track) of
            a good fit.
        near: a depth point within this distance (metres) of the posed reconstruction is
            an inlier of the fit.
        fit_inliers: a track moved by the camera's motion (and its own) with at least this
            share of inliers keeps that pose (an object at rest, without jitter); otherwise
            it is aligned on its own by ICP.
        scene_points: depth points per frame for the camera's motion.
        velocity_weight: how much of a frame's measured motion enters the velocity.
        max_lost: a track lost this many frames in a row ends.
        coast: a lost track is still reported this many frames.
        max_unmatched: a track in view that this many detection rounds in a row do not
            match ends.
        match_iou: smallest mask IoU of a detection and a track that match.
        reid_iou: smallest 3D box IoU of a new estimate and a lost track it re-identifies.
        merge_iou: two tracks of one category whose boxes overlap more are merged.
        births: start tracks from detections that match no track (off: only the tracks
            given with :meth:`Tracker.add` are followed, re-estimated when lost).
        birth_score: smallest detection score of a birth.
        refresh: at each detection round, re-estimate every matched track with the network
            too and fuse the estimate into it (:meth:`Tracker._fuse`); off: the network runs
            only for births and lost tracks.
        agree_deg, agree_m: a refreshed estimate this close to the track's pose (rotation
            of a symmetric object: its axis) is averaged into it; a farther one replaces it.
        max_fused: the running mean weighs a new estimate at least ``1 / (max_fused + 1)``.
        replace_after: a track is replaced by a refreshed estimate only after this many
            estimates in a row disagreed with it (1: the first).
        refresh_shape: refreshes run the estimator's shape fit too (cameras and laptops;
            off: refreshes keep the track's reconstruction and skip the dearest step).
            It pays for its time (measured: docs/tracking.md).
        table: keep the rest pose of objects the estimator set on the table exact on the
            table plane fitted in each frame (:meth:`Tracker._snap_to_table`).
        table_points: depth points around the tracks that each frame's table fit uses.
        shift: correct the position of a track moved by the camera's motion by ICP.
        turn: let ICP also turn a track that the camera's motion does not fit (an object
            moved by hand); off (default), ICP corrects only its position and its
            orientation comes from the camera's motion, the table and the network's
            estimates (on our sequences, where nothing moves, ICP's turns of bowls and
            laptops did more harm than good).
    """

    detect_every: int = 5
    redetect_lost: int = 3
    gate: float = 0.03
    margin: int = 8
    points: int = 150
    icp_iterations: int = 5
    min_points: int = 30
    min_inliers: float = 0.5
    near: float = 0.012
    fit_inliers: float = 0.7
    scene_points: int = 1500
    velocity_weight: float = 0.7
    max_lost: int = 30
    coast: int = 2
    max_unmatched: int = 3
    match_iou: float = 0.3
    reid_iou: float = 0.1
    merge_iou: float = 0.5
    births: bool = True
    birth_score: float = 0.3
    refresh: bool = True
    agree_deg: float = 15.0
    agree_m: float = 0.03
    max_fused: int = 5
    replace_after: int = 1
    refresh_shape: bool = True
    table: bool = True
    table_points: int = 1000
    shift: bool = True
    turn: bool = False


@dataclass
class _Track:
    id: int
    estimate: ObjectEstimate  # class, score, size, reconstruction (object frame)
    T: np.ndarray  # (4, 4) camera <- object, the current pose
    born: int = 0
    lost: int = 0  # frames in a row without a good fit
    unmatched: int = 0  # detection rounds in a row without a matching detection
    status: str = "new"
    V: np.ndarray = field(default_factory=lambda: np.eye(4))  # own motion per frame
    fused: int = 1  # estimates averaged into the pose
    disagree: int = 0  # refreshed estimates in a row that disagreed with the track
    in_view: bool = True
    mask: np.ndarray | None = None
    _model: tuple | None = None  # (the recon it was built of, its IcpModel)

    def cloud(self, T: np.ndarray | None = None) -> np.ndarray:
        T = self.T if T is None else T
        return self.estimate.recon.astype(np.float64) @ T[:3, :3].T + T[:3, 3]

    def model(self) -> IcpModel:
        """The reconstruction's :class:`~cass.inference.icp.IcpModel`, built once per
        reconstruction (a refresh that replaces it builds a new one)."""
        recon = self.estimate.recon
        if self._model is None or self._model[0] is not recon:
            self._model = (recon, IcpModel(recon))
        return self._model[1]

    def distances(self, T: np.ndarray, points: np.ndarray, bound: float) -> np.ndarray:
        """``(P,)`` distances of camera-frame ``points (P, 3)`` to the reconstruction posed
        at ``T`` (inf beyond ``bound``), taken in the object frame on the model's tree."""
        local = (points - T[:3, 3]) @ T[:3, :3]
        return self.model().tree.query(local, distance_upper_bound=bound)[0]

    def inliers(self, T: np.ndarray, points: np.ndarray, near: float) -> float:
        """Share of ``points (P, 3)`` within ``near`` of the reconstruction posed at ``T``
        (0 for no points)."""
        if len(points) == 0:
            return 0.0
        return float(np.mean(self.distances(T, points, near) <= near))


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    cos = float(np.dot(a, b) / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-12))
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def _spin(R_ref: np.ndarray, R: np.ndarray) -> float:
    """The turn ``a`` about its own y axis that brings ``R @ rot_y(a)`` closest to
    ``R_ref`` (least squares over the x and z axes)."""
    M = R.T @ R_ref  # rot_y(a) ~ M
    return float(np.arctan2(M[0, 2] - M[2, 0], M[0, 0] + M[2, 2]))


def _box(t: _Track):
    return t.T[:3, :3], t.T[:3, 3], t.estimate.size


class Tracker:
    """Follow the objects of an RGB-D video.

    Args:
        estimator: an :class:`~cass.inference.estimator.Estimator` (starts tracks and
            re-estimates lost ones).
        segmenter: ``(rgb, depth) -> detections`` (``(rgb, depth, K=K)`` when it has
            ``takes_intrinsics``, as :class:`cass.segmentation.BuiltinSegmenter`), or
            ``None`` when every :meth:`update` is given its detections (or none are needed).
        config: the settings.
        pipeline: the estimator's steps after the network (default :class:`Pipeline()`).

    Use :meth:`update` on each frame in order; :meth:`reset` before another video.
    """

    def __init__(
        self,
        estimator,
        segmenter: Callable | None = None,
        config: TrackerConfig = TrackerConfig(),
        pipeline: Pipeline | None = None,
    ):
        self.estimator = estimator
        self.segmenter = segmenter
        self.config = config
        # the steps that will run (as Estimator.resolve says), so that the API, the
        # benchmark and `cass track` run the same ones
        name = getattr(segmenter, "name", "")
        self.pipeline = estimator.resolve((pipeline or Pipeline()).for_segmenter(name))
        self.reset()

    def reset(self) -> None:
        """Forget every track (ids start again from 1)."""
        self.tracks: list[_Track] = []
        self.frame = -1
        self._next_id = 1
        self._last_detect = -(10**9)
        self._lost_since = None  # frame at which some track was first lost
        self.motion = np.eye(4)  # the camera's motion per frame (previous -> current)
        self._previous = None  # the previous frame's scene points
        self.stats = {"estimates": 0}

    # --- public ------------------------------------------------------------------------

    def add(self, objects: Sequence[ObjectEstimate]) -> list[int]:
        """Start tracks from given estimates (e.g. the first frame's ground truth with
        noise, :func:`cass.tracking.run.gt_noise_estimates`); they are aligned to the next
        frame given to :meth:`update`.

        Returns:
            The new tracks' ids.
        """
        ids = []
        for obj in objects:
            ids.append(self._start(obj, self.frame + 1).id)
        return ids

    def update(
        self, rgb: np.ndarray, depth: np.ndarray, K, detections: Sequence[Detection] | None = None
    ) -> list[TrackedObject]:
        """Track one frame.

        Args:
            rgb: ``(H, W, 3)`` uint8 RGB.
            depth: ``(H, W)`` metres (0 or NaN = none), registered to ``rgb``.
            K: intrinsics (as :meth:`Estimator.predict` takes them).
            detections: this frame's detections, used when the tracker detects this frame
                (instead of calling the segmenter).

        Returns:
            The objects of this frame (tracked, new, or coasting a frame or two), in track
            id order.
        """
        rgb, depth = check_frame(rgb, depth)
        H, W = depth.shape
        Km = resolve_intrinsics(K, W, H).K
        self.frame += 1
        cfg = self.config
        self._align_all(depth, Km)
        lost = [t for t in self.tracks if t.lost > 0]
        if lost and self._lost_since is None:
            self._lost_since = self.frame
        if not lost:
            self._lost_since = None
        due = self.frame - self._last_detect >= cfg.detect_every
        due_lost = (
            self._lost_since is not None
            and self.frame - self._lost_since >= cfg.redetect_lost - 1
            and self.frame - self._last_detect >= cfg.redetect_lost
        )
        if due or due_lost:
            if detections is None and self.segmenter is not None:
                detections = self._segment(rgb, depth, Km)
            if detections is not None:
                self._last_detect = self.frame
                self._lost_since = None if not lost else self.frame
                self._associate(rgb, depth, Km, list(detections))
        self._merge()
        self.tracks = [t for t in self.tracks if t.lost < cfg.max_lost]
        return self._report(depth, Km)

    # --- steps ---------------------------------------------------------------------------

    def _start(self, obj: ObjectEstimate, frame: int) -> _Track:
        track = _Track(self._next_id, obj, pose(obj.R, obj.t), born=frame)
        self._next_id += 1
        self.tracks.append(track)
        return track

    def _segment(self, rgb, depth, K):
        if getattr(self.segmenter, "takes_intrinsics", False):
            return self.segmenter(rgb, depth, K=K)
        return self.segmenter(rgb, depth)

    def _align_all(self, depth: np.ndarray, K: np.ndarray) -> None:
        """Move every track by the camera's motion, measured on the whole depth map
        (:mod:`.egomotion`; the tracks' relative poses stay exactly as they were, so a
        table-snapped rest pose stays upright); a track that this motion does not fit (it
        moved, or was wrong) is aligned on its own (:meth:`_align_one`)."""
        cfg = self.config
        points = scene_points(depth, K, cfg.scene_points, seed=self.frame)
        M, found = self.motion, False
        if self._previous is not None:
            M, found = camera_motion(self._previous, points, self.motion)
        self._previous = points
        self.motion = blend(self.motion, M, cfg.velocity_weight) if found else np.eye(4)
        for t in self.tracks:
            if t.born == self.frame and t.status == "new":
                continue
            T_moved = apply_own(t.V, M @ t.T)
            o = observe(
                t.cloud(T_moved),
                depth,
                K,
                gate=cfg.gate,
                margin=cfg.margin,
                n=cfg.points,
                seed=self.frame * 1000 + t.id,
                distances=lambda p, bound, t=t, T=T_moved: t.distances(T, p, bound),
            )
            t.in_view = o.in_view
            enough = len(o.points) >= cfg.min_points
            if enough and t.inliers(T_moved, o.points, cfg.near) >= cfg.fit_inliers:
                # at rest: the camera moved it; ICP corrects what the camera's measured motion
                # got wrong in its position, and its turn is kept (a partial view pins the
                # centre down better than the orientation)
                if cfg.shift:
                    T_moved = self._shifted(t, T_moved, o.points)
                t.T, t.lost, t.status = T_moved, 0, "tracked"
                t.V = blend(t.V, np.eye(4), 1 - cfg.velocity_weight)
            else:
                self._align_one(t, T_moved, o.points)
        self._snap_to_table(depth, K)

    def _snap_to_table(self, depth: np.ndarray, K: np.ndarray) -> None:
        """Keep the rest pose of every track that the estimator set upright or on its side
        on the table (:attr:`ObjectEstimate.rest`): the table plane is fitted around the
        tracks each frame (:func:`cass.inference.table.fit_table_plane`) and each such
        track turned by the least that makes its rest pose exact on it again, so neither
        the camera's measured motion nor ICP tilts it."""
        resting = [t for t in self.tracks if t.estimate.rest is not None and t.lost == 0]
        masks = [t.mask for t in self.tracks if t.mask is not None and t.mask.any()]
        if not resting or not masks or not self.config.table:
            return
        plane = fit_table_plane(
            depth, K, masks, seed=self.frame, max_points=self.config.table_points
        )
        if plane is None:
            return
        for t in resting:
            R, rest = rest_on_table(t.T[:3, :3], plane)
            if rest == t.estimate.rest:
                t.T = pose(R, t.T[:3, 3])

    def _shifted(self, track: _Track, T: np.ndarray, points: np.ndarray) -> np.ndarray:
        """``T`` with the translation that ICP from it finds (its rotation kept)."""
        res = refine_pose(
            track.estimate.recon,
            T[:3, :3],
            T[:3, 3],
            points,
            iterations=self.config.icp_iterations,
            max_distance=self.config.gate,
            min_points=self.config.min_points,
            lock_weak=_ICP_LOCK_WEAK,
            model=track.model(),
        )
        return pose(T[:3, :3], res.t) if res.changed else T

    def _align_one(self, track: _Track, T_pred: np.ndarray, points: np.ndarray) -> None:
        cfg = self.config
        ok = False
        if len(points) >= cfg.min_points:
            res = refine_pose(
                track.estimate.recon,
                T_pred[:3, :3],
                T_pred[:3, 3],
                points,
                iterations=cfg.icp_iterations,
                max_distance=cfg.gate,
                min_points=cfg.min_points,
                lock_weak=_ICP_LOCK_WEAK if track.estimate.class_id == _LAPTOP else 0.0,
                model=track.model(),
            )
            R = res.R if cfg.turn else T_pred[:3, :3]
            if is_symmetric(track.estimate.class_id):  # the spin is unobserved: keep it
                R = R @ rotation_about_y(_spin(T_pred[:3, :3], R))
            T_new = pose(R, res.t)
            ok = track.inliers(T_new, points, cfg.near) >= cfg.min_inliers
        if ok:
            own = own_motion(T_new, T_pred)  # what the prediction missed
            track.V = blend(track.V, apply_own(own, track.V), cfg.velocity_weight)
            track.T, track.lost, track.status = T_new, 0, "tracked"
        else:
            track.T = T_pred
            track.V = blend(track.V, np.eye(4), 0.5)
            track.lost += 1
            track.status = "coasting"

    def _associate(self, rgb, depth, K, detections: list[Detection]) -> None:
        cfg = self.config
        for t in self.tracks:
            t.mask = model_mask(
                t.cloud(),
                depth,
                K,
                confirm=t.lost == 0,
                distances=lambda p, bound, t=t: t.distances(t.T, p, bound),
            )
        iou = mask_ious(
            np.array([d.mask for d in detections]), np.array([t.mask for t in self.tracks])
        )
        same = np.array(
            [[d.class_id == t.estimate.class_id for t in self.tracks] for d in detections],
            bool,
        ).reshape(iou.shape)
        pairs = assign(np.where(same, iou, 0.5 * iou), cfg.match_iou)
        matched_det = {d for d, _ in pairs}
        matched_track = {t for _, t in pairs}
        reestimate: list[tuple[int, _Track | None]] = []
        for d, ti in pairs:
            track = self.tracks[ti]
            track.unmatched = 0
            if track.lost > 0 or cfg.refresh:
                reestimate.append((d, track))
        for ti, track in enumerate(self.tracks):
            if ti not in matched_track and track.in_view:
                track.unmatched += 1
        covered = iou.max(axis=1) if iou.size else np.zeros(len(detections))
        for d, det in enumerate(detections):
            if d in matched_det or covered[d] > 0.2 or det.score < cfg.birth_score:
                continue
            reestimate.append((d, None))
        if reestimate:
            self._estimate(rgb, depth, K, detections, reestimate)
        self.tracks = [t for t in self.tracks if t.unmatched < cfg.max_unmatched]

    def _estimate(self, rgb, depth, K, detections, todo) -> None:
        cfg = self.config
        dets = [detections[d] for d, _ in todo]
        self.stats["estimates"] += len(dets)
        # a refresh of a followed track keeps its reconstruction (fused below): no shape fit
        refresh = [t is not None and t.lost == 0 for _, t in todo]
        full = self.pipeline
        objects = []
        for dets_, steps in (
            ([d for d, r in zip(dets, refresh, strict=True) if not r], full),
            (
                [d for d, r in zip(dets, refresh, strict=True) if r],
                full if cfg.refresh_shape else full.replace(shape="network"),
            ),
        ):
            if dets_:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # a detection with too few points is skipped
                    objects += self.estimator.predict(
                        rgb, depth, K, detections=dets_, pipeline=steps
                    )
        by_mask = {id(o.mask): o for o in objects}
        for (_, track), det in zip(todo, dets, strict=True):
            obj = by_mask.get(id(det.mask))
            if obj is None:
                continue
            if track is None:  # a lost track of its category where it is, or a birth
                track = self._reidentify(obj)
            if track is None:
                if cfg.births:
                    self._start(obj, self.frame).mask = det.mask
                continue
            if track.lost == 0:
                self._fuse(track, obj)
            else:
                track.estimate, track.T, track.fused = obj, pose(obj.R, obj.t), 1
            track.lost = 0
            track.status = "new"
            track.mask = det.mask

    def _fuse(self, track: _Track, obj: ObjectEstimate) -> None:
        """Average a fresh estimate of a tracked object into its track when the two agree
        (the running mean of the agreeing estimates, carried along by the alignment between
        them), or take the estimate when they do not (the track had drifted or started
        wrong)."""
        cfg = self.config
        R_old, t_old = track.T[:3, :3], track.T[:3, 3]
        R_new = obj.R
        if is_symmetric(obj.class_id):  # bottle, bowl, can: the spin is unobserved
            R_new = R_new @ rotation_about_y(_spin(R_old, R_new))
            turn = _angle(R_old[:, 1], R_new[:, 1])
        else:
            turn = float(np.degrees(rotation_angle(R_old, R_new)))
        far = np.linalg.norm(obj.t - t_old)
        if turn > cfg.agree_deg or far > cfg.agree_m:
            track.disagree += 1
            if track.disagree >= cfg.replace_after:
                track.estimate, track.T, track.fused = obj, pose(obj.R, obj.t), 1
                track.disagree = 0
            return
        track.disagree = 0
        w = 1.0 / (track.fused + 1)
        fused = blend(track.T, pose(R_new, obj.t), w)
        size = (1 - w) * track.estimate.size + w * obj.size
        track.estimate = replace(track.estimate, size=size, score=obj.score)
        track.T = fused
        track.fused = min(track.fused + 1, self.config.max_fused)

    def _reidentify(self, obj: ObjectEstimate) -> _Track | None:
        best, best_iou = None, self.config.reid_iou
        for t in self.tracks:
            if t.lost == 0 or t.estimate.class_id != obj.class_id:
                continue
            o = box_overlap(*_box(t), obj.R, obj.t, obj.size)
            if o > best_iou:
                best, best_iou = t, o
        return best

    def _merge(self) -> None:
        drop = set()
        for i, a in enumerate(self.tracks):
            for b in self.tracks[i + 1 :]:
                if a.id in drop or b.id in drop or a.estimate.class_id != b.estimate.class_id:
                    continue
                o = box_overlap(*_box(a), *_box(b))
                if o > self.config.merge_iou:
                    keep, gone = (a, b) if (a.born, a.id) <= (b.born, b.id) else (b, a)
                    if gone.lost == 0 and keep.lost > 0:  # the fresh estimate wins the pose
                        keep.estimate, keep.T, keep.lost = gone.estimate, gone.T, 0
                    drop.add(gone.id)
        self.tracks = [t for t in self.tracks if t.id not in drop]

    def _report(self, depth, K) -> list[TrackedObject]:
        out = []
        for t in sorted(self.tracks, key=lambda t: t.id):
            if t.lost > self.config.coast or not t.in_view:
                continue
            if t.status != "new" or t.mask is None:  # the silhouette (the depth-confirmed
                # mask is made for matching detections only: it costs ~10 ms a track)
                t.mask = model_mask(t.cloud(), depth, K, confirm=False)
            e = t.estimate
            fields = {k: getattr(e, k) for k in e.__dataclass_fields__}
            fields.update(R=t.T[:3, :3].copy(), t=t.T[:3, 3].copy(), mask=t.mask)
            out.append(
                TrackedObject(**fields, track_id=t.id, status=t.status, age=self.frame - t.born)
            )
        return out
