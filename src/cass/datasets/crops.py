"""Crop geometry for the network input: the square box around a mask, resizing, ``choose``.

Boxes are integer ``(y1, x1, y2, x2)`` arrays in pixels with ``y2``/``x2`` exclusive (as
``FrameRecord.bboxes``). The CASS release crops the mask's bounding box snapped up to a
multiple of 40 px and feeds the crop unresized; here the box is a square enlarged by a
margin and resized to a fixed ``S x S`` so that items batch. The square is moved (not
cut) to stay inside the image, as DenseFusion's ``get_bbox`` does, so the crop keeps its
aspect ratio; only a square larger than the image's short side is cut at the borders (the
resize then stretches it slightly).

A frame pixel ``(r, c)`` inside box ``b`` lands in crop pixel
``(floor((r - y1 + 0.5) S / h), floor((c - x1 + 0.5) S / w))``: the crop pixel whose area
holds the source pixel's centre, under the pixel-centre convention of ``cv2.resize``.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = [
    "tight_box",
    "square_box",
    "window_box",
    "intersect_boxes",
    "crop_resize",
    "crop_coords",
    "choose_indices",
    "border_proximity",
    "BORDER_REACH",
]

#: how far from an image edge :func:`border_proximity` still sees it, in units of the
#: object's longer box side
BORDER_REACH = 0.25


def tight_box(mask: np.ndarray) -> np.ndarray:
    """The tight box of a mask.

    Args:
        mask: ``(H, W)`` bool, at least one pixel set.

    Returns:
        ``(4,)`` int64 ``(y1, x1, y2, x2)``, exclusive ends.
    """
    x, y, w, h = cv2.boundingRect(np.ascontiguousarray(mask, dtype=np.uint8))
    if w == 0 or h == 0:
        raise ValueError("tight_box: the mask is empty")
    return np.array([y, x, y + h, x + w], np.int64)


def _place(centre: float, length: int, n: int) -> tuple[int, int]:
    """A span of ``length`` pixels centred at ``centre``, moved inside ``[0, n)``."""
    length = min(max(length, 1), n)
    start = int(np.floor(centre - length / 2 + 0.5))
    start = min(max(start, 0), n - length)
    return start, start + length


def square_box(
    tight: np.ndarray,
    image_size: tuple[int, int],
    margin: float = 0.1,
    scale: float = 1.0,
    shift: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """The square crop box around a tight box.

    The side is ``max(h, w) * (1 + 2 * margin) * scale``, the centre that of ``tight``
    moved by ``shift * side``; the square is then moved inside the image (cut only where
    it is larger than the image).

    Args:
        tight: ``(4,)`` tight box ``(y1, x1, y2, x2)``.
        image_size: ``(H, W)``.
        margin: enlargement on each side, as a fraction of the longer side.
        scale: extra factor on the side (crop jitter).
        shift: ``(dy, dx)`` centre offset in units of the side (crop jitter).

    Returns:
        ``(4,)`` int64 box inside the image.
    """
    y1, x1, y2, x2 = (float(v) for v in tight)
    H, W = image_size
    side = max(y2 - y1, x2 - x1) * (1.0 + 2.0 * margin) * scale
    cy = (y1 + y2) / 2 + shift[0] * side
    cx = (x1 + x2) / 2 + shift[1] * side
    s = int(round(side))
    top, bottom = _place(cy, s, H)
    left, right = _place(cx, s, W)
    return np.array([top, left, bottom, right], np.int64)


def window_box(
    tight: np.ndarray, image_size: tuple[int, int], margin: float, context: float
) -> np.ndarray:
    """The region kept around an instance: its square box enlarged by ``context``.

    Always contains ``square_box(tight, image_size, margin)`` and ``tight``, so crop jitter
    of up to about ``(context - 1) / 2`` of the side stays inside it.

    Returns:
        ``(4,)`` int64 box inside the image.
    """
    base = square_box(tight, image_size, margin)
    wide = square_box(tight, image_size, margin, scale=context)
    t = np.asarray(tight, np.int64)
    lo = np.minimum(np.minimum(base[:2], wide[:2]), t[:2])
    hi = np.maximum(np.maximum(base[2:], wide[2:]), t[2:])
    return np.concatenate([lo, hi])


def intersect_boxes(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection ``(4,)`` of two boxes; both must share at least one pixel."""
    lo = np.maximum(a[:2], b[:2])
    hi = np.minimum(a[2:], b[2:])
    if np.any(hi <= lo):
        raise ValueError(f"boxes {a.tolist()} and {b.tolist()} do not overlap")
    return np.concatenate([lo, hi]).astype(np.int64)


def crop_resize(image: np.ndarray, box: np.ndarray, size: int) -> np.ndarray:
    """Crop ``image[y1:y2, x1:x2]`` and resize it to ``(size, size)``.

    Area interpolation when the crop shrinks (no aliasing), bilinear when it grows.

    Args:
        image: ``(H, W, C)`` or ``(H, W)`` array (box in its own pixel coordinates).
        box: ``(4,)`` box inside ``image``.
        size: output side ``S``.

    Returns:
        ``(S, S, C)`` or ``(S, S)`` array of the input dtype.
    """
    y1, x1, y2, x2 = (int(v) for v in box)
    crop = image[y1:y2, x1:x2]
    if crop.shape[0] == size and crop.shape[1] == size:
        return np.ascontiguousarray(crop)
    shrink = (y2 - y1) * (x2 - x1) > size * size
    interp = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    return cv2.resize(np.ascontiguousarray(crop), (size, size), interpolation=interp)


def crop_coords(
    rows: np.ndarray, cols: np.ndarray, box: np.ndarray, size: int
) -> tuple[np.ndarray, np.ndarray]:
    """Crop pixel ``(v, u)`` of frame pixels ``(rows, cols)`` inside ``box`` (see module doc).

    Args:
        rows, cols: ``(N,)`` frame pixel coordinates.
        box: ``(4,)`` crop box in the same frame.
        size: crop side ``S``.

    Returns:
        ``(N,)`` int64 ``v`` and ``u`` in ``[0, S)``.
    """
    y1, x1, y2, x2 = (int(b) for b in box)
    v = np.floor((np.asarray(rows, np.float64) - y1 + 0.5) * (size / (y2 - y1))).astype(np.int64)
    u = np.floor((np.asarray(cols, np.float64) - x1 + 0.5) * (size / (x2 - x1))).astype(np.int64)
    return np.clip(v, 0, size - 1), np.clip(u, 0, size - 1)


def choose_indices(rows: np.ndarray, cols: np.ndarray, box: np.ndarray, size: int) -> np.ndarray:
    """Flat indices ``v * S + u`` into the ``S x S`` crop of frame pixels ``(rows, cols)``.

    Returns:
        ``(N,)`` int64 in ``[0, S*S)``.
    """
    v, u = crop_coords(rows, cols, box, size)
    return v * size + u


def border_proximity(
    rows: np.ndarray,
    cols: np.ndarray,
    image_size: tuple[int, int],
    tight: np.ndarray,
    reach: float = BORDER_REACH,
) -> np.ndarray:
    """How close each pixel is to each image edge, relative to its object's size.

    The crop is moved inside the image (:func:`square_box`), so nothing in it says where
    the image ends; an object cut by the border looks like a smaller, whole one. This is
    that missing input: for the top, left, bottom and right edges,
    ``max(0, 1 - d / (reach * side))`` with ``d`` the pixels between the pixel and that edge
    (0 on the edge row or column) and ``side`` the longer side of the object's tight box.
    It is 1 on the edge and 0 from ``reach * side`` inwards, so an object well inside the
    image gets all zeros.

    Args:
        rows, cols: ``(N,)`` frame pixel coordinates.
        image_size: ``(H, W)``.
        tight: ``(4,)`` the object's tight mask box ``(y1, x1, y2, x2)``.
        reach: the distance of the ramp, in units of ``side``.

    Returns:
        ``(N, 4)`` float32 in ``[0, 1]``, columns top, left, bottom, right.
    """
    H, W = image_size
    r = np.asarray(rows, np.float64)
    c = np.asarray(cols, np.float64)
    side = float(max(tight[2] - tight[0], tight[3] - tight[1], 1))
    d = np.stack([r, c, H - 1 - r, W - 1 - c], axis=-1)
    return np.clip(1.0 - d / (reach * side), 0.0, 1.0).astype(np.float32)
