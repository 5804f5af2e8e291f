"""What inference returns: detections (2D) and estimated objects (6D pose, size, shape).

A :class:`Detection` is a segmenter's output for one object; an :class:`ObjectEstimate` is
the :class:`~cass.inference.estimator.Estimator`'s for one detection. Poses map canonical
(object) coordinates to the camera frame, ``x_cam = R @ x_obj + t``, in metres, with the
NOCS object frame (y up, box centred on the origin, see :mod:`cass.categories`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cass.categories import by_id
from cass.datasets.crops import tight_box
from cass.geometry.boxes import box_corners
from cass.geometry.transforms import compose_srt

__all__ = ["Detection", "ObjectEstimate", "mask_bbox"]


def mask_bbox(mask: np.ndarray) -> np.ndarray:
    """``(4,)`` int64 ``(y1, x1, y2, x2)`` of a non-empty mask, exclusive ends (NOCS ``rois``
    keep inclusive ends; :class:`Detection` stores exclusive ones)."""
    if not mask.any():
        return np.zeros(4, np.int64)
    return tight_box(mask)


@dataclass
class Detection:
    """One segmented object.

    Attributes:
        class_id: NOCS class id (1..6).
        score: confidence in [0, 1].
        mask: ``(H, W)`` bool, the object's pixels.
        instance_id: the object's id where the source has one (ground truth), else -1.
        class_scores: ``(C,)`` the segmenter's score of every category (class id ``k`` at
            index ``k - 1``), where it gives them; ``class_id`` is their argmax.
    """

    class_id: int
    score: float
    mask: np.ndarray
    instance_id: int = -1
    class_scores: np.ndarray | None = None

    @property
    def category(self) -> str:
        return by_id(self.class_id).name

    @property
    def bbox(self) -> np.ndarray:
        """``(4,)`` ``(y1, x1, y2, x2)``, exclusive ends."""
        return mask_bbox(self.mask)


@dataclass
class ObjectEstimate:
    """One object's estimated pose, size and shape.

    Attributes:
        class_id: NOCS class id.
        score: what ranks the estimate in NOCS result files: by default
            ``detection_score * pose_confidence`` (see ``Estimator.predict``'s ``score``).
        R: ``(3, 3)`` rotation, camera <- object.
        t: ``(3,)`` translation, metres: the centre of the object's box.
        size: ``(3,)`` metric box extents: the reconstruction's axis-aligned box, grown to
            hold the observed points when ``grown``.
        recon: ``(M, 3)`` reconstructed cloud in the object frame, metres, centred on its own
            box (off centre by what the box grew).
        mask: ``(H, W)`` bool, the mask the estimate came from.
        n_points: observed depth points inside the mask.
        refined: whether ICP refinement changed the pose.
        shape_fitted: whether the reconstruction was fit to the observed points in the
            shape space (``Estimator.predict``'s ``shape="fit"``;
            :mod:`cass.inference.shape_fit`).
        scale: the scale ICP applied to ``size`` and ``recon`` (1 without refinement).
        detection_score: the segmenter's score.
        class_scores: ``(C,)`` the segmenter's score of every category (index ``k - 1`` for
            class id ``k``), where it gives them, else None.
        pose_confidence: the pose head's confidence in (0, 1] (1 for a model without one).
        rest: ``"standing"`` or ``"lying"`` when the rotation was set to rest exactly on the
            table plane found in the frame (:mod:`cass.inference.table`), else ``None``.
        grown: whether the box was grown to hold the observed depth points
            (``Estimator.predict``'s ``box="grow"``).
        flipped: whether a lying object was turned end over end, as the end network or
            its observed points asked (``Estimator.predict``'s ``table="snap"``, ``ends``).
        handle_turned: whether a mug was turned about its axis to face the handle
            seen in its observed points (``table="snap"``; :mod:`cass.inference.handle`).
    """

    class_id: int
    score: float
    R: np.ndarray
    t: np.ndarray
    size: np.ndarray
    recon: np.ndarray
    mask: np.ndarray
    n_points: int
    refined: bool = False
    shape_fitted: bool = False
    scale: float = 1.0
    detection_score: float = 1.0
    class_scores: np.ndarray | None = None
    pose_confidence: float = 1.0
    rest: str | None = None
    grown: bool = False
    flipped: bool = False
    handle_turned: bool = False

    @property
    def category(self) -> str:
        return by_id(self.class_id).name

    @property
    def pose(self) -> np.ndarray:
        """``(4, 4)`` ``[R | t]`` (metric extents, so no scale), as in NOCS result files."""
        return compose_srt(1.0, self.R, self.t)

    @property
    def corners(self) -> np.ndarray:
        """``(8, 3)`` the box corners in the camera frame, metres (corner order of
        :func:`cass.geometry.boxes.box_corners`)."""
        return box_corners(self.size) @ self.R.T + self.t

    @property
    def recon_camera(self) -> np.ndarray:
        """``(M, 3)`` the reconstruction placed in the camera frame, metres."""
        return self.recon @ self.R.T + self.t

    @property
    def bbox(self) -> np.ndarray:
        return mask_bbox(self.mask)

    def to_json(self) -> dict:
        """A JSON-ready dict (no mask or cloud; those go to image and PLY files)."""
        from cass.geometry.rotations import matrix_to_quaternion

        return {
            "category": self.category,
            "class_id": int(self.class_id),
            "score": round(float(self.score), 6),
            "detection_score": round(float(self.detection_score), 6),
            "class_scores": None
            if self.class_scores is None
            else {by_id(k + 1).name: round(float(v), 6) for k, v in enumerate(self.class_scores)},
            "pose_confidence": round(float(self.pose_confidence), 6),
            "rest": self.rest,
            "R": np.round(self.R, 7).tolist(),
            "t": np.round(self.t, 6).tolist(),
            "quaternion_wxyz": np.round(matrix_to_quaternion(self.R), 7).tolist(),
            "size": np.round(self.size, 6).tolist(),
            "corners": np.round(self.corners, 6).tolist(),
            "bbox_yxyx": self.bbox.tolist(),
            "n_points": int(self.n_points),
            "refined": bool(self.refined),
            "shape_fitted": bool(self.shape_fitted),
            "scale": round(float(self.scale), 6),
            "grown": bool(self.grown),
            "flipped": bool(self.flipped),
            "handle_turned": bool(self.handle_turned),
        }
