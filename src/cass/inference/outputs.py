"""What inference writes: an overlay picture, a scene PLY, detections JSON, a NOCS result
record and an instance-mask PNG, all from a list of :class:`ObjectEstimate`.

Every file is written atomically (temporary file, then rename). Colours are per category
(:data:`cass.viz.CLASS_COLORS`), as in the paper's figures.

Write NOCS result records with :func:`cass.evaluation.io.save_result`; scoring one needs the
frame's ground truth (:func:`nocs_result` with ``gt=``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np

from cass.atomic import atomic_write_bytes, atomic_write_text
from cass.errors import InputError
from cass.geometry.boxes import center_on_box
from cass.geometry.projection import Intrinsics, backproject
from cass.inference.records import ObjectEstimate
from cass.shapes.export import write_cloud
from cass.viz import CLASS_COLORS, draw_pose

__all__ = [
    "category_color",
    "draw_overlay",
    "scene_cloud",
    "write_scene_ply",
    "detections_json",
    "write_json",
    "nocs_result",
    "instance_mask",
    "write_mask_png",
]

MASK_ALPHA = 0.45  # opacity of the mask tint in the overlay


def category_color(class_id: int) -> tuple[int, int, int]:
    """RGB colour of a class id (:data:`cass.viz.CLASS_COLORS`; a stable hue for others)."""
    if int(class_id) in CLASS_COLORS:
        return CLASS_COLORS[int(class_id)]
    hsv = np.array([[[(int(class_id) * 37) % 180, 200, 230]]], np.uint8)
    return tuple(int(v) for v in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0])


def _camera_matrix(K) -> np.ndarray:
    """``(3, 3)`` float64 from an :class:`Intrinsics` or a 3x3 array."""
    if isinstance(K, Intrinsics):
        return K.K
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"K: expected a (3, 3) camera matrix with fx, fy > 0, got {K.shape}")
    return K


def _check_rgb(rgb) -> np.ndarray:
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise InputError(f"rgb: expected an (H, W, 3) uint8 image, got {rgb.shape} {rgb.dtype}")
    return rgb


def _masks(objects: Sequence[ObjectEstimate], shape: tuple[int, int]) -> list[np.ndarray]:
    """The objects' masks as bool arrays, checked against the image ``shape (H, W)``."""
    out = []
    for i, obj in enumerate(objects):
        m = np.asarray(obj.mask)
        if m.shape != tuple(shape):
            raise InputError(f"objects[{i}].mask: expected shape {tuple(shape)}, got {m.shape}")
        out.append(m.astype(bool, copy=False))
    return out


def draw_overlay(rgb, K, objects: Sequence[ObjectEstimate], *, show_masks: bool = True):
    """The image with each object's mask tinted, its posed 3D box and axes, and a label.

    Args:
        rgb: ``(H, W, 3)`` uint8 image (not modified).
        K: ``(3, 3)`` camera matrix or :class:`Intrinsics`.
        objects: the estimates; mask, pose and size of each are drawn.
        show_masks: tint and outline each mask in its category colour.

    Returns:
        ``(H, W, 3)`` uint8: a new picture; the label is ``"<category> <score>"``.
    """
    out = np.ascontiguousarray(_check_rgb(rgb).copy())
    K = _camera_matrix(K)
    if show_masks:
        for obj, mask in zip(objects, _masks(objects, out.shape[:2]), strict=True):
            color = np.array(category_color(obj.class_id), np.float64)
            out[mask] = np.rint((1 - MASK_ALPHA) * out[mask] + MASK_ALPHA * color)
            contours, _ = cv2.findContours(
                mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
            )
            cv2.drawContours(out, contours, -1, tuple(int(c) for c in color), 1, cv2.LINE_AA)
    for obj in objects:  # boxes over all tints
        label = f"{obj.category} {obj.score:.2f}"
        draw_pose(out, K, obj.pose, obj.size, category_color(obj.class_id), label)
    return out


def scene_cloud(rgb, depth, K, *, stride: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The coloured point cloud of the valid depth pixels on a ``stride`` grid.

    Args:
        rgb: ``(H, W, 3)`` uint8.
        depth: ``(H, W)`` metres, 0 or non-finite = no measurement.
        K: ``(3, 3)`` camera matrix or :class:`Intrinsics`.
        stride: keep every ``stride``-th row and column.

    Returns:
        points ``(N, 3)`` float64 camera frame, metres; colours ``(N, 3)`` uint8.
    """
    rgb = _check_rgb(rgb)
    depth = np.asarray(depth)
    if depth.shape != rgb.shape[:2]:
        raise InputError(f"depth: expected shape {rgb.shape[:2]} (as rgb), got {depth.shape}")
    if int(stride) != stride or stride < 1:
        raise InputError(f"stride: expected a positive integer, got {stride}")
    grid = np.zeros(depth.shape, bool)
    grid[:: int(stride), :: int(stride)] = True
    points, pix = backproject(depth, _camera_matrix(K), grid)
    return points, rgb[pix[:, 0], pix[:, 1]]


def write_scene_ply(path, rgb, depth, K, objects: Sequence[ObjectEstimate], *, stride: int = 2):
    """Write the scene cloud and every object's placed reconstruction as one binary PLY.

    Vertices: first the scene points of :func:`scene_cloud` in their image colours, then
    each object's :attr:`~ObjectEstimate.recon_camera` in its category colour; properties
    ``x y z`` (float32, camera frame, metres) and ``red green blue`` (uchar).

    Args:
        path: destination ``.ply``.
        rgb, depth, K, stride: as for :func:`scene_cloud`.
        objects: the estimates.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    if Path(path).suffix.lower() != ".ply":
        raise InputError(f"path {str(path)!r}: expected a .ply file name")
    points, colors = scene_cloud(rgb, depth, K, stride=stride)
    parts, tints = [points], [colors]
    for obj in objects:
        cloud = obj.recon_camera
        parts.append(cloud)
        tints.append(np.tile(np.array(category_color(obj.class_id), np.uint8), (len(cloud), 1)))
    return write_cloud(np.vstack(parts), path, np.vstack(tints) / 255.0)


def _json_ready(value):
    """``value`` with numpy scalars and arrays turned into Python numbers and lists."""
    if isinstance(value, Mapping):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def detections_json(
    objects: Sequence[ObjectEstimate],
    *,
    intrinsics,
    image_size: tuple[int, int],
    extra: Mapping | None = None,
) -> dict:
    """The JSON-ready description of one frame's estimates.

    Args:
        objects: the estimates (each becomes its :meth:`ObjectEstimate.to_json`).
        intrinsics: :class:`Intrinsics` or a ``(3, 3)`` camera matrix.
        image_size: ``(height, width)`` pixels, as ``rgb.shape[:2]``.
        extra: more top-level keys (e.g. input file names, timings); numpy values are
            converted; the keys of the base dict are reserved.

    Returns:
        ``{"image_size": {"width", "height"}, "intrinsics": {"fx", "fy", "cx", "cy"},
        "convention": ..., "objects": [...], **extra}``.
    """
    K = _camera_matrix(intrinsics)
    if len(image_size) != 2 or min(int(v) for v in image_size) < 1:
        raise InputError(f"image_size: expected (height, width) > 0, got {image_size}")
    height, width = (int(v) for v in image_size)
    data = {
        "image_size": {"width": width, "height": height},
        "intrinsics": {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]},
        "convention": "x_cam = R @ x_obj + t; metres; OpenCV camera (x right, y down, z "
        "forward); NOCS object frame (y up, origin at the box centre); bbox_yxyx exclusive",
        "objects": [obj.to_json() for obj in objects],
    }
    for key, value in (extra or {}).items():
        if key in data:
            raise InputError(f"extra: key {key!r} is reserved (one of {sorted(data)})")
        data[str(key)] = value
    return _json_ready(data)


def write_json(path, data) -> Path:
    """Write ``data`` as UTF-8 JSON (indent 2), atomically; numpy values are converted.

    Raises:
        InputError: naming ``path``, if ``data`` holds NaN/infinity or a non-JSON value.
    """
    try:
        text = json.dumps(_json_ready(data), indent=2, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: cannot write JSON ({exc})") from None
    atomic_write_text(path, text + "\n")
    return Path(path)


def nocs_result(
    objects: Sequence[ObjectEstimate],
    image_path: str,
    gt: Mapping | None = None,
    *,
    clouds: bool = True,
) -> dict:
    """One frame's NOCS result record (the dict the evaluator reads).

    Args:
        objects: the estimates, ``N`` of them.
        image_path: the frame's name, e.g. ``"real_test/scene_1/0000"``.
        gt: a ground-truth dict such as :meth:`FrameRecord.gt_dict`; its ``gt_*`` keys are
            merged in. Without it (a frame of one's own camera) the ``gt_*`` arrays are
            empty (G = 0): the record is valid for :func:`cass.evaluation.io.save_result`,
            but scoring it would count every prediction as a false positive.
        clouds: include ``pred_clouds``, which the reconstruction metrics need: each
            object's ``(M, 3)`` reconstruction in the canonical frame, metres (centred on its
            own box, so the shape is scored apart from a box that ``box="grow"`` moved).

    Returns:
        ``pred_class_ids (N,) int32``, ``pred_bboxes (N, 4) int32`` ``(y1, x1, y2, x2)``
        with exclusive ends (as ``gt_bboxes``), ``pred_scores (N,) float32``, ``pred_RTs
        (N, 4, 4) float64`` ``[R | t]``, ``pred_scales (N, 3) float64`` metric sizes,
        ``image_path``, optionally ``pred_clouds``, and the ``gt_*`` keys.
    """
    n = len(objects)
    record = {
        "image_path": str(image_path),
        "pred_class_ids": np.array([o.class_id for o in objects], np.int32).reshape(n),
        "pred_bboxes": np.array([o.bbox for o in objects], np.int32).reshape(n, 4),
        "pred_scores": np.array([o.score for o in objects], np.float32).reshape(n),
        "pred_RTs": np.array([o.pose for o in objects], np.float64).reshape(n, 4, 4),
        "pred_scales": np.array([o.size for o in objects], np.float64).reshape(n, 3),
    }
    if clouds:
        # the shape centred on its own box: a box that box="grow" moved is not scored as CD
        record["pred_clouds"] = [
            center_on_box(np.eye(3), np.zeros(3), np.asarray(o.recon, np.float64))[2]
            for o in objects
        ]
    if gt is None:
        gt = _no_gt()
    elif not isinstance(gt, Mapping):
        raise InputError(f"gt: expected a dict of gt_* arrays, got {type(gt).__name__}")
    record.update({k: v for k, v in gt.items() if str(k).startswith("gt_")})
    return record


def _no_gt() -> dict:
    """The ``gt_*`` arrays of a frame without ground truth (G = 0)."""
    return {
        "gt_class_ids": np.zeros(0, np.int32),
        "gt_bboxes": np.zeros((0, 4), np.int32),
        "gt_RTs": np.zeros((0, 4, 4)),
        "gt_scales": np.zeros((0, 3)),
        "gt_handle_visibility": np.zeros(0, np.int32),
    }


def instance_mask(shape: tuple[int, int], objects: Sequence[ObjectEstimate]) -> np.ndarray:
    """``(H, W)`` uint8 instance ids: 0 background, ``i + 1`` object ``i``.

    Where masks overlap the earlier object keeps the pixel (estimates come best first).
    """
    if len(objects) > 255:
        raise InputError(f"objects: at most 255 fit a uint8 mask, got {len(objects)}")
    shape = tuple(int(v) for v in shape)
    if len(shape) != 2 or min(shape) < 1:
        raise InputError(f"shape: expected (height, width) > 0, got {shape}")
    ids = np.zeros(shape, np.uint8)
    masks = _masks(objects, shape)
    for i in range(len(objects) - 1, -1, -1):
        ids[masks[i]] = i + 1
    return ids


def write_mask_png(path, shape: tuple[int, int], objects: Sequence[ObjectEstimate]) -> Path:
    """Write :func:`instance_mask` as an 8-bit greyscale PNG, atomically.

    Args:
        path: destination ``.png``.
        shape: ``(H, W)`` of the image.
        objects: the estimates.
    """
    if Path(path).suffix.lower() != ".png":
        raise InputError(f"path {str(path)!r}: expected a .png file name")
    ok, buf = cv2.imencode(".png", instance_mask(shape, objects))
    if not ok:  # pragma: no cover - OpenCV always encodes a uint8 image
        raise RuntimeError(f"{path}: PNG encoding failed")
    atomic_write_bytes(path, buf.tobytes())
    return Path(path)
