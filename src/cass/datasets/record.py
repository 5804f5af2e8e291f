"""The in-memory NOCS frame: what the writer stores and the reader yields."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cass.geometry.projection import Intrinsics

__all__ = ["FrameRecord"]


@dataclass
class FrameRecord:
    """One RGB-D frame with its NOCS annotations (N annotated instances).

    Poses follow the NOCS convention: ``RTs[i] = [s R | t; 0 0 0 1]`` maps NOCS coordinates
    (canonical frame scaled so the box diagonal is 1) into the camera frame in metres, so
    ``s`` is the metric box diagonal and ``scales[i]`` the normalised box extents. The metric
    size is ``s * scales`` (:attr:`sizes`).

    Attributes:
        name: ``"<split>/<scene>/<frame>"``.
        color: ``(H, W, 3)`` uint8 RGB.
        depth: ``(H, W)`` float32 metres, 0 = no measurement.
        mask: ``(H, W)`` int32 instance id per pixel, 0 = background (distractors keep their
            ids; they are simply not among ``instance_ids``).
        coord: ``(H, W, 3)`` float32 NOCS coordinates in [-0.5, 0.5], 0 off the objects.
        intrinsics: the camera.
        instance_ids: ``(N,)`` mask ids of the annotated instances.
        class_ids: ``(N,)`` NOCS class ids (1..6).
        model_ids: N model identifiers (``_meta.txt``'s model column).
        RTs: ``(N, 4, 4)`` sRT, camera <- NOCS.
        scales: ``(N, 3)`` normalised box extents.
        handle_visibility: ``(N,)`` int, 0 only for mugs whose handle is hidden.
        bboxes: ``(N, 4)`` int ``(y1, x1, y2, x2)`` of each mask, y2/x2 exclusive.
        moved: ``(N,)`` int, 1 for an object that is moved somewhere in its video sequence
            (``cass generate --video --moved``), or ``None`` where the data does not say
            (real data, stills).
    """

    name: str
    color: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    coord: np.ndarray
    intrinsics: Intrinsics
    instance_ids: np.ndarray
    class_ids: np.ndarray
    model_ids: list[str]
    RTs: np.ndarray
    scales: np.ndarray
    handle_visibility: np.ndarray
    bboxes: np.ndarray
    extras: dict = field(default_factory=dict)
    moved: np.ndarray | None = None

    @property
    def sizes(self) -> np.ndarray:
        """``(N, 3)`` metric box extents, metres."""
        return self.scales * np.cbrt(np.linalg.det(self.RTs[:, :3, :3]))[:, None]

    @property
    def T_cam_obj(self) -> np.ndarray:
        """``(N, 4, 4)`` rigid transforms, metric canonical frame -> camera."""
        s = np.cbrt(np.linalg.det(self.RTs[:, :3, :3]))
        T = self.RTs.copy()
        T[:, :3, :3] /= s[:, None, None]
        return T

    def instance_mask(self, i: int) -> np.ndarray:
        """``(H, W)`` bool mask of annotated instance ``i`` (0-based row)."""
        return self.mask == self.instance_ids[i]

    def gt_dict(self) -> dict:
        """The NOCS ground-truth pickle dict of this frame (the keys of NOCS ``gts/``)."""
        return {
            "image_path": self.name,
            "gt_class_ids": self.class_ids.astype(np.int32),
            "gt_bboxes": self.bboxes.astype(np.int32),
            "gt_RTs": self.RTs.astype(np.float64),
            "gt_scales": self.scales.astype(np.float64),
            "gt_handle_visibility": self.handle_visibility.astype(np.int32),
            "gt_instance_ids": self.instance_ids.astype(np.int32),
            "gt_model_ids": list(self.model_ids),
            **({} if self.moved is None else {"gt_moved": self.moved.astype(np.int32)}),
        }
