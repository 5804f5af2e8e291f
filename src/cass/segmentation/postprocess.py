"""From the three heads to instances: centre peaks, pixel grouping, votes, full-size masks.

1. Centres: local maxima of the heatmap (max-pool NMS) above ``center_threshold``, at most
   ``top_k``.
2. Grouping: every pixel, moved by its offset, goes to the nearest centre. A pixel is
   foreground where the background probability is below 0.5.
3. Each instance's class is the majority of its foreground pixels' most likely category;
   its score is ``clip(peak, 0, 1) x`` the mean probability of that class over them.
   Instances with fewer than ``min_pixels`` foreground pixels are dropped.
4. Full-size masks: per instance the soft mask ``p_fg * [pixel grouped to it]`` is
   bilinearly resized to the frame (the same pixel-centre convention as the input resize)
   and each frame pixel goes to the instance with the largest value, if at least 0.5; so
   object outlines follow the interpolated probability, not the coarse pixel grid.
   (``p_fg`` below :data:`SOFT_FLOOR` counts as 0, which keeps each resize to a box.)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F

from cass.errors import InputError, check_known_keys

__all__ = [
    "PostConfig",
    "Instances",
    "find_centers",
    "group_instances",
    "full_size_masks",
    "bilinear_matrix",
    "SOFT_FLOOR",
]

SOFT_FLOOR = 0.05  # foreground probabilities below this do not spread into a mask


@dataclass(frozen=True)
class PostConfig:
    """Post-processing thresholds (pixels are head pixels).

    Attributes:
        center_threshold: lowest heatmap peak that makes a centre.
        nms_kernel: side of the max-pool window of the peak search (odd).
        top_k: most centres kept per frame.
        min_pixels: fewest foreground pixels of an instance.
    """

    center_threshold: float = 0.1
    nms_kernel: int = 5
    top_k: int = 32
    min_pixels: int = 3

    def __post_init__(self) -> None:
        if self.nms_kernel < 1 or self.nms_kernel % 2 == 0:
            raise InputError(f"post.nms_kernel={self.nms_kernel}: expected an odd number >= 1")
        if self.top_k < 1:
            raise InputError(f"post.top_k={self.top_k}: expected >= 1")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> PostConfig:
        check_known_keys("post", d, cls)
        return cls(**d)


@dataclass
class Instances:
    """Instances at head resolution.

    Attributes:
        assignment: ``(h, w)`` int64 centre index of every pixel (-1 when there is no centre).
        foreground: ``(h, w)`` float32 foreground probability.
        centers: ``(K, 2)`` int64 ``(y, x)`` of all centres found.
        keep: ``(M,)`` int64 indices into ``centers`` of the instances kept, by descending score.
        class_ids: ``(M,)`` int64 class ids (1..C).
        scores: ``(M,)`` float64 in [0, 1].
        class_probs: ``(M, C)`` float64: each category's probability given foreground,
            averaged over the instance's foreground pixels (rows sum to 1).
        peaks: ``(M,)`` float64 heatmap peak of each instance's centre, clipped to [0, 1].
    """

    assignment: np.ndarray
    foreground: np.ndarray
    centers: np.ndarray
    keep: np.ndarray
    class_ids: np.ndarray
    scores: np.ndarray
    class_probs: np.ndarray
    peaks: np.ndarray

    def select(self, rows: np.ndarray) -> None:
        """Keep only the kept instances ``rows`` (indices or a bool mask over ``keep``)."""
        self.keep, self.class_ids, self.scores = (
            self.keep[rows],
            self.class_ids[rows],
            self.scores[rows],
        )
        self.class_probs, self.peaks = self.class_probs[rows], self.peaks[rows]


def find_centers(center: torch.Tensor, cfg: PostConfig) -> tuple[np.ndarray, np.ndarray]:
    """Peaks of a heatmap.

    Args:
        center: ``(h, w)`` heatmap.
        cfg: thresholds.

    Returns:
        ``(K, 2)`` int64 ``(y, x)`` and ``(K,)`` float32 peak values, by descending peak.
    """
    heat = center[None, None]
    pooled = F.max_pool2d(heat, cfg.nms_kernel, stride=1, padding=cfg.nms_kernel // 2)
    peak = (heat == pooled) & (heat > cfg.center_threshold)
    values = heat[peak]
    idx = torch.nonzero(peak[0, 0])
    order = torch.argsort(values, descending=True)[: cfg.top_k]
    return idx[order].numpy().astype(np.int64), values[order].numpy()


def group_instances(
    semantic: torch.Tensor, center: torch.Tensor, offset: torch.Tensor, cfg: PostConfig
) -> Instances:
    """Group pixels into instances.

    Args:
        semantic: ``(1 + C, h, w)`` logits (background first).
        center: ``(h, w)`` heatmap.
        offset: ``(2, h, w)`` ``(dy, dx)`` to the instance centre, pixels.
        cfg: thresholds.

    Returns:
        :class:`Instances`.
    """
    prob = torch.softmax(semantic.float(), dim=0).numpy()
    h, w = prob.shape[1:]
    fg_prob = 1.0 - prob[0]
    centers, peaks = find_centers(center.float(), cfg)
    none = np.zeros(0, np.int64)
    n_cat = prob.shape[0] - 1
    if len(centers) == 0:
        assignment = np.full((h, w), -1, np.int64)
        empty = np.zeros(0)
        return Instances(
            assignment, fg_prob, centers, none, none, empty, np.zeros((0, n_cat)), empty
        )
    off = offset.float().numpy()
    ty = np.arange(h, dtype=np.float32)[:, None] + off[0]
    tx = np.arange(w, dtype=np.float32)[None, :] + off[1]
    d2 = (ty[None] - centers[:, 0, None, None]) ** 2 + (tx[None] - centers[:, 1, None, None]) ** 2
    assignment = np.argmin(d2, axis=0)
    fg = fg_prob >= 0.5
    label = np.argmax(prob[1:], axis=0) + 1
    ks, cls = assignment[fg], label[fg]
    n_cls = prob.shape[0]
    votes = np.bincount(ks * n_cls + cls, minlength=len(centers) * n_cls).reshape(-1, n_cls)
    count = votes.sum(axis=1)
    class_ids = np.argmax(votes, axis=1)
    p_cls = prob[class_ids[ks], fg]  # probability of the instance's class at its pixels
    mean_p = np.bincount(ks, p_cls, minlength=len(centers)) / np.maximum(count, 1)
    peaks = np.clip(peaks, 0.0, 1.0).astype(np.float64)
    scores = peaks * mean_p
    given_fg = prob[1:, fg] / np.maximum(fg_prob[fg], 1e-6)  # (C, n) sums to 1 per pixel
    sums = np.stack([np.bincount(ks, g, minlength=len(centers)) for g in given_fg], 1)
    class_probs = sums / np.maximum(count, 1)[:, None]
    keep = np.flatnonzero(count >= max(cfg.min_pixels, 1))
    keep = keep[np.argsort(-scores[keep], kind="stable")]
    return Instances(
        assignment,
        fg_prob,
        centers,
        keep,
        class_ids[keep],
        scores[keep],
        class_probs[keep],
        peaks[keep],
    )


def bilinear_matrix(n_out: int, n_in: int) -> np.ndarray:
    """``(n_out, n_in)`` float32 weights of 1-D bilinear resizing with half-pixel centres
    (``F.interpolate(..., mode="bilinear", align_corners=False)`` along one axis)."""
    src = np.maximum((np.arange(n_out) + 0.5) * (n_in / n_out) - 0.5, 0.0)
    i0 = np.minimum(np.floor(src).astype(np.int64), n_in - 1)
    i1 = np.minimum(i0 + 1, n_in - 1)
    frac = (src - i0).astype(np.float32)
    A = np.zeros((n_out, n_in), np.float32)
    rows = np.arange(n_out)
    np.add.at(A, (rows, i0), 1.0 - frac)
    np.add.at(A, (rows, i1), frac)
    return A


def full_size_masks(inst: Instances, size: tuple[int, int]) -> np.ndarray:
    """Masks of the kept instances at frame size.

    Each instance's soft mask (foreground probability on its pixels, 0 where that is below
    :data:`SOFT_FLOOR`) is resized inside its own box only, as ``Ay @ soft @ Ax.T`` with
    the bilinear matrices of :func:`bilinear_matrix` cut to the box: the same values as
    resizing the whole map, for a fraction of the work.

    Args:
        inst: instances at head resolution.
        size: ``(H, W)`` of the frame.

    Returns:
        ``(M, H, W)`` bool, disjoint; row ``j`` is instance ``inst.keep[j]``.
    """
    H, W = size
    h, w = inst.assignment.shape
    masks = np.zeros((len(inst.keep), H, W), bool)
    if len(inst.keep) == 0:
        return masks
    Ay, Ax = bilinear_matrix(H, h), bilinear_matrix(W, w)
    fg = np.where(inst.foreground >= SOFT_FLOOR, inst.foreground, 0.0).astype(np.float32)
    best = np.zeros((H, W), np.float32)
    owner = np.full((H, W), -1, np.int64)
    boxes = []
    for j, k in enumerate(inst.keep):
        soft = np.where(inst.assignment == k, fg, 0.0)
        ys, xs = np.nonzero(soft)
        if ys.size == 0:
            boxes.append(None)
            continue
        y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
        rows = np.flatnonzero(Ay[:, y0:y1].any(axis=1))
        cols = np.flatnonzero(Ax[:, x0:x1].any(axis=1))
        Y0, Y1, X0, X1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        up = Ay[Y0:Y1, y0:y1] @ soft[y0:y1, x0:x1] @ Ax[X0:X1, x0:x1].T
        region, who = best[Y0:Y1, X0:X1], owner[Y0:Y1, X0:X1]
        better = up > region
        region[better] = up[better]
        who[better] = j
        boxes.append((Y0, Y1, X0, X1))
    for j, box in enumerate(boxes):
        if box is not None:
            Y0, Y1, X0, X1 = box
            masks[j, Y0:Y1, X0:X1] = (best[Y0:Y1, X0:X1] >= 0.5) & (owner[Y0:Y1, X0:X1] == j)
    return masks
