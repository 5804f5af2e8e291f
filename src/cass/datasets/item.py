"""The network input of one instance: crop, observed points, ``choose``, ground truth.

:func:`make_item` turns an :class:`~cass.datasets.window.InstanceWindow` into the dict of
torch tensors that :class:`~cass.datasets.instances.InstanceDataset` yields. It is a pure
function of the window, the :class:`InputSpec`, the augmentation config and the item's seed,
so the direct (PNG) and cached data paths give identical items.

Steps:

0. when truncating (:func:`~cass.datasets.augment.truncate_image`), the image shrinks to
   one whose edge cuts the instance: its mask and tight box lose what lies beyond, and
   every step below works in the smaller image. A cut is not made when the square crop
   box would not fit in the smaller image or in the window, or would hold fewer than
   ``spec.min_points`` observed pixels. (The square of an object cut across its shorter
   axis reaches far along that axis, out of the window at the cache's context of 1.25:
   tall objects are not cut from the side, wide ones not from above or below;
   ``benchmarks/truncation_rate.py`` counts the cuts made.)
1. the crop box: the square around the instance's tight mask box enlarged by
   ``spec.margin`` (:func:`~cass.datasets.crops.square_box`), moved inside the image,
   jittered when augmenting;
2. the observed pixels: mask (eroded / dilated when augmenting) and depth > 0, inside the
   crop box. If augmentation leaves fewer than ``spec.min_points`` of them, the original
   mask is used, then the un-jittered box;
3. ``P`` of them: without replacement when there are at least ``P``, else all of them
   followed by ``P - n`` drawn with replacement (padding by repetition);
4. their points, back-projected exactly as :func:`cass.geometry.projection.backproject`
   does (then moved along their rays by depth noise when augmenting);
5. the crop resized to ``S x S`` (colour-jittered when augmenting), normalised with the
   CASS release's mean and std; or, with ``spec.resize`` false (the paper's unresized
   crops), its pixels kept at the frame's scale in the top-left corner of an ``S x S``
   canvas of the mean colour (a box larger than ``S`` is still resized down to ``S``:
   items of one batch need one size); ``choose`` maps each point to its crop pixel, ``border``
   says how near its pixel is to each image edge (of the smaller image when truncating)
   (:func:`~cass.datasets.crops.border_proximity`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from cass.categories import is_symmetric
from cass.datasets.augment import (
    AugmentConfig,
    depth_noise,
    jitter_color,
    jitter_crop,
    morph_mask,
    truncate_image,
)
from cass.datasets.crops import (
    border_proximity,
    choose_indices,
    crop_resize,
    intersect_boxes,
    square_box,
    tight_box,
)
from cass.datasets.window import InstanceWindow
from cass.errors import InputError

__all__ = [
    "InputSpec",
    "paste_crop",
    "make_item",
    "truncate_window",
    "resample_points",
    "RGB_MEAN",
    "RGB_STD",
    "normalize_rgb",
]

RGB_MEAN = np.array([0.51, 0.47, 0.44], np.float32)
RGB_STD = np.array([0.29, 0.27, 0.28], np.float32)
# one generator per random step, so that switching one step off changes no other draw
_POINTS, _COLOR, _DEPTH, _MASK, _CROP, _MODEL, _TRUNCATE = range(7)


@dataclass(frozen=True)
class InputSpec:
    """What an instance item looks like.

    Attributes:
        crop_size: side ``S`` of the square colour crop.
        n_points: observed points ``P``.
        n_model_points: ground-truth model points ``M``.
        margin: crop enlargement on each side, fraction of the mask box's longer side.
        min_points: fewest observed pixels an augmented sample may keep (see module doc).
        resize: resize every crop to ``S x S`` (true), or keep the frame's pixels where the
            box fits in ``S`` (false; see module doc, step 5).
    """

    crop_size: int = 128
    n_points: int = 500
    n_model_points: int = 500
    margin: float = 0.1
    min_points: int = 50
    resize: bool = True

    def __post_init__(self) -> None:
        for name in ("crop_size", "n_points", "n_model_points", "min_points"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"{name}={v!r}: expected a positive integer")
        if not 0.0 <= self.margin <= 1.0:
            raise InputError(f"margin={self.margin!r}: expected a fraction in [0, 1]")


def paste_crop(image: np.ndarray, box: np.ndarray, size: int) -> np.ndarray:
    """``(S, S, 3)`` float32 in [0, 1]: ``image[y1:y2, x1:x2]`` (uint8, unresized) in the
    top-left corner, the rest :data:`RGB_MEAN` (0 once normalised).

    Raises:
        InputError: when the box is larger than ``size``.
    """
    y1, x1, y2, x2 = (int(v) for v in box)
    if y2 - y1 > size or x2 - x1 > size:
        raise InputError(f"paste_crop: box {list(box)} does not fit in {size}x{size}")
    canvas = np.empty((size, size, 3), np.float32)
    canvas[:] = RGB_MEAN
    canvas[: y2 - y1, : x2 - x1] = image[y1:y2, x1:x2].astype(np.float32) / np.float32(255.0)
    return canvas


def normalize_rgb(rgb: np.ndarray) -> np.ndarray:
    """``(S, S, 3)`` float RGB in [0, 1] -> ``(3, S, S)`` float32, release mean/std removed."""
    return np.ascontiguousarray(((rgb - RGB_MEAN) / RGB_STD).transpose(2, 0, 1), np.float32)


def resample_points(points: np.ndarray, m: int, rng: np.random.Generator) -> np.ndarray:
    """Exactly ``m`` of ``points (N, 3)``: as is when ``N == m``, a random subset when more,
    all of them plus repeats drawn with replacement when fewer. Returns ``(m, 3)``."""
    n = len(points)
    if n == m:
        return points
    if n > m:
        return points[np.sort(rng.choice(n, m, replace=False))]
    return points[np.concatenate([np.arange(n), rng.choice(n, m - n, replace=True)])]


def _observed(mask: np.ndarray, depth_mm: np.ndarray, box_w: np.ndarray):
    """Rows and columns (window pixels) of ``mask & depth > 0`` inside ``box_w``."""
    y1, x1, y2, x2 = (int(v) for v in box_w)
    sub = mask[y1:y2, x1:x2] & (depth_mm[y1:y2, x1:x2] > 0)
    rows, cols = np.nonzero(sub)
    return rows + y1, cols + x1


def _square_in(
    tight: np.ndarray,
    image_box: np.ndarray,
    margin: float,
    scale: float = 1.0,
    shift: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """:func:`~cass.datasets.crops.square_box` inside the image box ``image_box (4,)``
    (frame pixels) instead of the whole frame. Returns ``(4,)`` int64 in frame pixels."""
    corner = np.concatenate([image_box[:2], image_box[:2]])
    size = (int(image_box[2] - image_box[0]), int(image_box[3] - image_box[1]))
    return square_box(tight - corner, size, margin, scale, shift) + corner


def truncate_window(
    window: InstanceWindow, spec: InputSpec, aug: AugmentConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Draw a truncation of one instance (the module doc's step 0).

    Returns:
        ``(image_box (4,), mask, tight (4,))``: the smaller image's box and the instance's
        tight box in frame pixels, its mask cut to the smaller image in window pixels; or
        ``None`` when no cut is drawn or the cut is not made.
    """
    image_box = truncate_image(window.tight, window.image_size, aug, rng)
    if image_box is None:
        return None
    origin = window.origin
    y1, x1 = (max(int(v), 0) for v in image_box[:2] - origin)
    y2, x2 = (int(v) for v in image_box[2:] - origin)
    mask = np.zeros_like(window.mask)
    mask[y1:y2, x1:x2] = window.mask[y1:y2, x1:x2]
    if not mask.any():
        return None
    offset = np.concatenate([origin, origin])
    tight = tight_box(mask) + offset
    base = _square_in(tight, image_box, spec.margin)
    inside = np.all(base[:2] >= window.box[:2]) and np.all(base[2:] <= window.box[2:])
    square = base[2] - base[0] == base[3] - base[1]  # the smaller image holds the square
    if not (inside and square):
        return None
    if len(_observed(mask, window.depth_mm, base - offset)[0]) < spec.min_points:
        return None
    return image_box, mask, tight


def make_item(
    window: InstanceWindow,
    spec: InputSpec,
    augment: AugmentConfig | None,
    seed: tuple[int, ...],
) -> dict:
    """Build one instance item.

    Args:
        window: the instance.
        spec: crop size and point counts.
        augment: the augmentation, or ``None`` for none.
        seed: non-negative integers seeding the item's generators (the dataset uses
            ``(dataset seed, epoch seed, index)``).

    Returns:
        A dict of torch tensors (``S = spec.crop_size``, ``P = spec.n_points``,
        ``M = spec.n_model_points``): ``rgb (3, S, S)`` float32, ``choose (P,)`` int64,
        ``points (P, 3)`` float32 camera frame (m), ``model_points (M, 3)`` float32
        canonical (m), ``border (P, 4)`` float32 (each point's nearness to the image's
        top, left, bottom and right edges; the smaller image's when truncating),
        ``R (3, 3)``, ``t (3,)``, ``size (3,)`` float32, ``class_id ()`` int64,
        ``symmetric ()`` bool, ``instance_id ()`` int64, ``bbox (4,)`` int64 crop box
        ``(y1, x1, y2, x2)`` in frame pixels; and ``frame``, a str.
    """

    def rng(step: int) -> np.random.Generator:
        return np.random.default_rng([*seed, step])

    aug = augment if augment is not None and augment.active else None
    S, P = spec.crop_size, spec.n_points
    origin = window.origin
    offset = np.concatenate([origin, origin])
    image_box = np.array([0, 0, *window.image_size], np.int64)
    base_mask, tight = window.mask, window.tight
    if aug is not None and aug.truncate:
        truncated = truncate_window(window, spec, aug, rng(_TRUNCATE))
        if truncated is not None:
            image_box, base_mask, tight = truncated
    base = _square_in(tight, image_box, spec.margin)
    box = base
    mask = base_mask
    if aug is not None and aug.crop:
        scale, shift = jitter_crop(aug, rng(_CROP))
        jittered = _square_in(tight, image_box, spec.margin, scale, shift)
        box = intersect_boxes(jittered, window.box)
    if aug is not None and aug.mask:
        mask = morph_mask(mask, aug, rng(_MASK))

    rows, cols = _observed(mask, window.depth_mm, box - offset)
    if len(rows) < spec.min_points and mask is not base_mask:
        rows, cols = _observed(base_mask, window.depth_mm, box - offset)
    if len(rows) < spec.min_points and box is not base:
        box = base
        rows, cols = _observed(base_mask, window.depth_mm, box - offset)
    n = len(rows)
    if n == 0:
        raise InputError(f"{window.frame}: instance {window.instance_id} has no depth pixels")

    prng = rng(_POINTS)
    if n >= P:
        pick = prng.choice(n, P, replace=False)
    else:
        pick = np.concatenate([np.arange(n), prng.choice(n, P - n, replace=True)])
    r, c = rows[pick], cols[pick]
    # identical arithmetic to geometry.projection.backproject on the full frame
    z = (window.depth_mm[r, c].astype(np.float32) / np.float32(1000.0)).astype(np.float64)
    fr, fc = r + int(origin[0]), c + int(origin[1])
    K = window.K
    points = np.stack([(fc - K[0, 2]) * z / K[0, 0], (fr - K[1, 2]) * z / K[1, 1], z], -1)
    if aug is not None and aug.depth_noise:
        points = depth_noise(points, aug, rng(_DEPTH))
    side = max(int(box[2] - box[0]), int(box[3] - box[1]))
    pasted = not spec.resize and side <= S
    # unresized: the crop pixel of a frame pixel is its offset from the box corner, which
    # choose_indices gives for a box of side S at that corner
    choose_box = np.array([box[0], box[1], box[0] + S, box[1] + S]) if pasted else box
    choose = choose_indices(fr, fc, choose_box, S)
    size = (int(image_box[2] - image_box[0]), int(image_box[3] - image_box[1]))
    border = border_proximity(fr - image_box[0], fc - image_box[1], size, tight)

    jitter = aug is not None and aug.color
    if pasted:
        rgb = paste_crop(window.color, box - offset, S)
        h, w = int(box[2] - box[0]), int(box[3] - box[1])
        if jitter:  # the object's pixels only: the padding stays the mean colour
            rgb[:h, :w] = jitter_color(rgb[:h, :w], aug, rng(_COLOR))
    else:
        rgb = crop_resize(window.color, box - offset, S).astype(np.float32) / np.float32(255.0)
        if jitter:
            rgb = jitter_color(rgb, aug, rng(_COLOR))
    model = resample_points(window.model_points, spec.n_model_points, rng(_MODEL))

    return {
        "rgb": torch.from_numpy(normalize_rgb(rgb)),
        "choose": torch.from_numpy(choose.astype(np.int64)),
        "points": torch.from_numpy(points.astype(np.float32)),
        "border": torch.from_numpy(border),
        "class_id": torch.tensor(window.class_id, dtype=torch.int64),
        "model_points": torch.from_numpy(np.ascontiguousarray(model, np.float32)),
        "R": torch.from_numpy(window.R.astype(np.float32)),
        "t": torch.from_numpy(window.t.astype(np.float32)),
        "size": torch.from_numpy(window.size.astype(np.float32)),
        "symmetric": torch.tensor(is_symmetric(window.class_id, window.handle_visible)),
        "instance_id": torch.tensor(window.instance_id, dtype=torch.int64),
        "bbox": torch.from_numpy(box.astype(np.int64)),
        "frame": window.frame,
    }
