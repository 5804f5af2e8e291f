"""Training targets of one frame at the heads' resolution (Panoptic-DeepLab style).

From an instance label map (0 = background, ``k >= 1`` = the k-th annotated instance) and
the instances' classes: the semantic map, a centre heatmap with a Gaussian (peak 1) at each
instance's centre of mass rounded to a pixel, and at each instance pixel the offset
``(dy, dx)`` from the pixel to that centre.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["instance_labels", "instance_centers", "frame_targets"]


def instance_labels(mask: np.ndarray, instance_ids: np.ndarray, size: tuple[int, int]):
    """Downscale an instance mask to an ``(h, w)`` label map by majority coverage.

    Args:
        mask: ``(H, W)`` int instance ids (ids not in ``instance_ids``, such as
            distractors, count as background).
        instance_ids: ``(N,)`` the annotated ids, N < 255.
        size: ``(h, w)``.

    Returns:
        ``(h, w)`` uint8: 0 for background, ``k + 1`` where annotated instance ``k`` covers
        the largest share of the output pixel.
    """
    h, w = size
    cover = [np.full((h, w), 1e-6, np.float32)]  # background wins ties with nothing
    background = np.ones(mask.shape, bool)
    for i in instance_ids:
        m = mask == i
        background &= ~m
        cover.append(cv2.resize(m.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA))
    cover[0] = cv2.resize(background.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
    return np.argmax(np.stack(cover), axis=0).astype(np.uint8)


def instance_centers(labels: np.ndarray) -> dict[int, tuple[int, int]]:
    """``{k: (y, x)}``: each present instance's centre of mass rounded to a pixel.

    Args:
        labels: ``(h, w)`` label map (0 = background).
    """
    out = {}
    ys, xs = np.nonzero(labels)
    ks = labels[ys, xs].astype(np.int64)
    if ks.size == 0:
        return out
    n = np.bincount(ks)
    sy, sx = np.bincount(ks, ys), np.bincount(ks, xs)
    for k in np.flatnonzero(n):
        out[int(k)] = (int(np.floor(sy[k] / n[k] + 0.5)), int(np.floor(sx[k] / n[k] + 0.5)))
    return out


def frame_targets(labels: np.ndarray, classes: np.ndarray, sigma: float) -> dict[str, np.ndarray]:
    """Semantic, centre and offset targets.

    Args:
        labels: ``(h, w)`` uint8 label map (0 = background, ``k`` = instance ``k``).
        classes: ``(K,)`` class id of label ``k`` at ``classes[k - 1]`` (1..C).
        sigma: standard deviation of the centre Gaussians, pixels.

    Returns:
        ``semantic (h, w)`` int64 (0 = background, else the class id), ``center (h, w)``
        float32 in [0, 1], ``offset (2, h, w)`` float32 ``(dy, dx)`` in pixels (0 off the
        instances), ``foreground (h, w)`` bool.
    """
    h, w = labels.shape
    table = np.concatenate([[0], np.asarray(classes, np.int64)])
    semantic = table[labels]
    center = np.zeros((h, w), np.float32)
    offset = np.zeros((2, h, w), np.float32)
    yy = np.arange(h, dtype=np.float32)[:, None]
    xx = np.arange(w, dtype=np.float32)[None, :]
    r = int(np.ceil(3 * sigma))
    for k, (cy, cx) in instance_centers(labels).items():
        y0, y1, x0, x1 = max(cy - r, 0), min(cy + r + 1, h), max(cx - r, 0), min(cx + r + 1, w)
        if y0 < y1 and x0 < x1:
            g = np.exp(
                -((yy[y0:y1] - cy) ** 2 + (xx[:, x0:x1] - cx) ** 2) / np.float32(2 * sigma**2)
            )
            np.maximum(center[y0:y1, x0:x1], g, out=center[y0:y1, x0:x1])
        m = labels == k
        offset[0][m] = cy - np.broadcast_to(yy, (h, w))[m]
        offset[1][m] = cx - np.broadcast_to(xx, (h, w))[m]
    return {
        "semantic": semantic,
        "center": center,
        "offset": offset,
        "foreground": labels > 0,
    }
