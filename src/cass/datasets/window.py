"""One annotated instance cut out of its frame: the pixels around it and its ground truth.

An :class:`InstanceWindow` is what both data paths of
:class:`~cass.datasets.instances.InstanceDataset` hand to the item builder: the direct path
cuts it from a decoded :class:`~cass.datasets.record.FrameRecord`, the cache path reads it
from a shard (:mod:`cass.datasets.instance_cache`). The window is the instance's square crop
box enlarged by a context factor (:func:`~cass.datasets.crops.window_box`), at the frame's
full resolution, so crop jitter and mask erosion / dilation work from it as from the frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cass.datasets.crops import tight_box, window_box
from cass.datasets.record import FrameRecord

__all__ = ["InstanceWindow", "window_from_record", "depth_to_mm"]


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """``(h, w)`` float32 metres -> uint16 millimetres (exact for depth read from a uint16 PNG:
    ``mm.astype(float32) / 1000`` gives back the same float32)."""
    return np.clip(np.rint(np.nan_to_num(depth_m) * 1000.0), 0, 65535).astype(np.uint16)


@dataclass
class InstanceWindow:
    """An instance's pixels (at full resolution) and ground truth.

    Attributes:
        color: ``(h, w, 3)`` uint8 RGB.
        depth_mm: ``(h, w)`` uint16 depth in millimetres, 0 = none.
        mask: ``(h, w)`` bool, this instance's pixels.
        origin: ``(2,)`` int64 ``(y0, x0)``: frame pixel of the window's top-left corner.
        image_size: ``(H, W)`` of the frame.
        K: ``(3, 3)`` float64 intrinsics of the frame.
        tight: ``(4,)`` int64 tight box of the instance's mask in frame pixels.
        class_id: NOCS class id (1..6).
        instance_id: the instance's id in the frame's mask.
        handle_visible: False only for a mug whose handle is hidden.
        R: ``(3, 3)`` float64 rotation, camera <- canonical.
        t: ``(3,)`` float64 translation, metres.
        size: ``(3,)`` float64 metric box extents.
        model_points: ``(N0, 3)`` float32 canonical metric cloud of the instance.
        frame: the frame's name (``"<split>/<scene>/<frame>"``).
        model_id: the instance's model id.
    """

    color: np.ndarray
    depth_mm: np.ndarray
    mask: np.ndarray
    origin: np.ndarray
    image_size: tuple[int, int]
    K: np.ndarray
    tight: np.ndarray
    class_id: int
    instance_id: int
    handle_visible: bool
    R: np.ndarray
    t: np.ndarray
    size: np.ndarray
    model_points: np.ndarray
    frame: str
    model_id: str

    @property
    def box(self) -> np.ndarray:
        """``(4,)`` int64 the window's own box in frame pixels."""
        h, w = self.mask.shape
        y0, x0 = (int(v) for v in self.origin)
        return np.array([y0, x0, y0 + h, x0 + w], np.int64)


def window_from_record(
    record: FrameRecord,
    row: int,
    model_points: np.ndarray,
    margin: float,
    context: float,
) -> InstanceWindow:
    """Cut annotated instance ``row`` of a frame into an :class:`InstanceWindow`.

    Args:
        record: the decoded frame.
        row: 0-based annotated-instance row.
        model_points: ``(N0, 3)`` canonical metric cloud of the instance.
        margin: crop margin (see :func:`~cass.datasets.crops.square_box`).
        context: window enlargement over the square crop box.

    Returns:
        The window; its mask holds at least one pixel.
    """
    mask = record.instance_mask(row)
    H, W = mask.shape
    tight = tight_box(mask)
    y1, x1, y2, x2 = (int(v) for v in window_box(tight, (H, W), margin, context))
    T = record.T_cam_obj[row]
    return InstanceWindow(
        color=np.ascontiguousarray(record.color[y1:y2, x1:x2]),
        depth_mm=depth_to_mm(record.depth[y1:y2, x1:x2]),
        mask=np.ascontiguousarray(mask[y1:y2, x1:x2]),
        origin=np.array([y1, x1], np.int64),
        image_size=(H, W),
        K=np.asarray(record.intrinsics.K, np.float64),
        tight=tight,
        class_id=int(record.class_ids[row]),
        instance_id=int(record.instance_ids[row]),
        handle_visible=bool(record.handle_visibility[row]),
        R=np.asarray(T[:3, :3], np.float64),
        t=np.asarray(T[:3, 3], np.float64),
        size=np.asarray(record.sizes[row], np.float64),
        model_points=np.asarray(model_points, np.float32),
        frame=record.name,
        model_id=str(record.model_ids[row]),
    )
