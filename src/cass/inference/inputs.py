"""Checks on user inputs (images, depth, intrinsics) and the network input of one object.

:func:`object_input` builds an object's input through the very function that built the
training items (:func:`cass.datasets.item.make_item`, augmentation off), from a window
covering the whole frame, so inference sees exactly what training saw.
"""

from __future__ import annotations

import warnings

import numpy as np

from cass.datasets.item import InputSpec, make_item
from cass.datasets.window import InstanceWindow
from cass.errors import InputError
from cass.geometry.projection import Intrinsics
from cass.inference.records import mask_bbox

__all__ = [
    "check_frame",
    "check_depth_units",
    "resolve_intrinsics",
    "object_input",
    "DepthUnitWarning",
]

# plausible medians of valid depth for a tabletop RGB-D camera, metres
DEPTH_MEDIAN_RANGE = (0.1, 10.0)


class DepthUnitWarning(UserWarning):
    """Depth values whose statistics suggest the wrong unit or depth scale."""


def resolve_intrinsics(intrinsics, width: int, height: int) -> Intrinsics:
    """An :class:`Intrinsics` from one, a ``(3, 3)`` matrix, or ``"camera|real|fx,fy,cx,cy"``."""
    if intrinsics is None:
        raise InputError(
            "intrinsics: missing; give 'camera', 'real', 'fx,fy,cx,cy' or a 3x3 matrix"
        )
    if isinstance(intrinsics, Intrinsics):
        return Intrinsics(intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy, width, height)
    if isinstance(intrinsics, str):
        return Intrinsics.parse(intrinsics, width, height)
    K = np.asarray(intrinsics, dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(
            f"intrinsics: expected a 3x3 camera matrix with positive fx, fy, got "
            f"{K.tolist() if K.size <= 9 else K.shape}"
        )
    return Intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], width, height)


def check_frame(rgb, depth, names: tuple[str, str] = ("rgb", "depth")):
    """Validate an RGB-D pair and return ``(rgb (H,W,3) uint8, depth (H,W) float32 m)``.

    Raises:
        InputError: wrong dtypes or ranks, different sizes, or no valid depth at all.
    """
    rgb = np.asarray(rgb)
    depth = np.asarray(depth)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise InputError(
            f"{names[0]}: expected an (H, W, 3) uint8 RGB image, got {rgb.dtype} {rgb.shape}"
        )
    if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.number):
        raise InputError(
            f"{names[1]}: expected an (H, W) depth map, got {depth.dtype} {depth.shape}"
        )
    if rgb.shape[:2] != depth.shape:
        raise InputError(
            f"{names[0]} is {rgb.shape[1]}x{rgb.shape[0]} but {names[1]} is "
            f"{depth.shape[1]}x{depth.shape[0]} (width x height): they must be registered "
            "images of the same size"
        )
    depth = np.nan_to_num(depth.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    depth[depth < 0] = 0.0
    if not (depth > 0).any():
        raise InputError(f"{names[1]}: no valid (positive) depth value")
    return np.ascontiguousarray(rgb), depth


def check_depth_units(depth_m: np.ndarray, name: str = "depth") -> float:
    """Warn (:class:`DepthUnitWarning`) when valid depth looks like the wrong unit.

    Returns:
        The median of the valid depth, metres.
    """
    median = float(np.median(depth_m[depth_m > 0]))
    lo, hi = DEPTH_MEDIAN_RANGE
    if not lo <= median <= hi:
        hint = (
            "millimetres read as metres? use --depth-scale 0.001"
            if median > hi
            else "metres scaled as millimetres? use --depth-scale 1"
        )
        warnings.warn(
            f"{name}: median valid depth is {median:.4g} m, outside the {lo}-{hi} m of a "
            f"tabletop RGB-D camera ({hint})",
            DepthUnitWarning,
            stacklevel=3,
        )
    return median


def object_input(
    rgb: np.ndarray,
    depth_mm: np.ndarray,
    mask: np.ndarray,
    K: np.ndarray,
    class_id: int,
    spec: InputSpec,
    seed: int = 0,
) -> dict | None:
    """One object's network input, or ``None`` when its mask has fewer than
    ``spec.min_points`` pixels with depth.

    Args:
        rgb: ``(H, W, 3)`` uint8.
        depth_mm: ``(H, W)`` uint16 millimetres (:func:`cass.datasets.window.depth_to_mm`).
        mask: ``(H, W)`` bool.
        K: ``(3, 3)`` intrinsics.
        class_id: NOCS class id.
        spec: crop size and point counts of the model.
        seed: seeds the choice of observed points.

    Returns:
        The tensors of :func:`cass.datasets.item.make_item` (``rgb``, ``choose``, ``points``,
        ``class_id``, ...; the ground-truth entries are placeholders).
    """
    valid = int(np.count_nonzero(mask & (depth_mm > 0)))
    if valid < spec.min_points:
        return None
    H, W = mask.shape
    window = InstanceWindow(
        color=rgb,
        depth_mm=depth_mm,
        mask=mask,
        origin=np.zeros(2, np.int64),
        image_size=(H, W),
        K=np.asarray(K, np.float64),
        tight=mask_bbox(mask),
        class_id=int(class_id),
        instance_id=-1,
        handle_visible=True,
        R=np.eye(3),
        t=np.zeros(3),
        size=np.zeros(3),
        model_points=np.zeros((1, 3), np.float32),
        frame="<input>",
        model_id="",
    )
    item = make_item(window, spec, None, (int(seed),))
    item["n_valid"] = valid
    return item
