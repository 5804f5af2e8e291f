"""Training samples of the category network: the 2D segmenter's detections on a split.

Every candidate the 2D network finds on a frame (:meth:`BuiltinSegmenter.candidates`, no
score threshold) becomes a sample: its mask's depth points and colours, the 2D network's
category probabilities, the points' heights above the table fitted around all the frame's
candidates (as inference fits it: :func:`~cass.segmentation.category_net.table_heights`),
and a label, the class of the ground truth it overlaps with mask
IoU >= :data:`MATCH_IOU`, or 0 (a distractor, a piece of the table, a fragment or a
duplicate of an object). So the network learns on the masks it will be given, mistakes
included.

The samples of a split are cached in ``<cache_root>/category/<split>_<key>.npz``, keyed by
the split's frames and the 2D network's weights.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from cass.atomic import atomic_write
from cass.datasets.instance_index import default_cache_root, require_frames, split_fingerprint
from cass.datasets.reader import NocsDataset
from cass.errors import InputError
from cass.segmentation.category_net import MIN_POINTS, mask_points, table_heights
from cass.segmentation.metrics import mask_ious

__all__ = ["CategorySamples", "collect_category_samples", "load_category_samples", "MATCH_IOU"]

MATCH_IOU = 0.5
_READS = ("mask", "depth", "meta", "color")
_VERSION = 2


@dataclass
class CategorySamples:
    """S detections, P points each.

    Attributes:
        points: ``(S, P, 3)`` float32 camera frame, metres.
        colors: ``(S, P, 3)`` uint8 RGB.
        height: ``(S, P)`` float32 heights above the table, metres (NaN: no table found).
        label: ``(S,)`` int64: 0 (no object of a known category) or the class id 1..C.
        class_probs: ``(S, C)`` float32 the 2D network's category probabilities.
        peak: ``(S,)`` float32 the 2D network's centre peak.
        frame: ``(S,)`` int64 the frame's index in the split.
    """

    points: np.ndarray
    colors: np.ndarray
    height: np.ndarray
    label: np.ndarray
    class_probs: np.ndarray
    peak: np.ndarray
    frame: np.ndarray

    def __len__(self) -> int:
        return len(self.label)


def _frame_samples(segmenter, record, index: int, n_points: int, rng) -> list[tuple]:
    inst, masks = segmenter.candidates(record.color, record.depth)
    if len(masks) == 0:
        return []
    gt = np.array([record.mask == i for i in record.instance_ids], bool)
    ious = mask_ious(masks, gt.reshape(len(gt), *masks.shape[1:]))
    seen = [mask_points(record.depth, record.color, record.intrinsics.K, m) for m in masks]
    heights = table_heights(record.depth, record.intrinsics.K, masks, [p for p, _ in seen])
    rows = []
    for j, ((points, colors), height) in enumerate(zip(seen, heights, strict=True)):
        if len(points) < MIN_POINTS:
            continue
        if height is None:
            height = np.full(len(points), np.nan)
        label = 0
        if ious.shape[1] and ious[j].max() >= MATCH_IOU:
            label = int(record.class_ids[int(ious[j].argmax())])
        pick = rng.choice(len(points), n_points, replace=len(points) < n_points)
        rows.append(
            (
                points[pick].astype(np.float32),
                colors[pick],
                height[pick].astype(np.float32),
                label,
                inst.class_probs[j].astype(np.float32),
                float(inst.peaks[j]),
                index,
            )
        )
    return rows


def collect_category_samples(
    segmenter, ds: NocsDataset, n_points: int = 512, progress: bool = False
) -> CategorySamples:
    """The samples of every frame of ``ds`` (module doc) under a 2D ``segmenter``."""
    from tqdm import tqdm

    require_frames(ds)
    rows: list[tuple] = []
    bar = tqdm(range(len(ds)), unit="frame", desc=f"samples {ds.split}", disable=not progress)
    for i in bar:
        rows += _frame_samples(segmenter, ds[i], i, n_points, np.random.default_rng(i))
    if not rows:
        raise InputError(f"split {ds.split!r} of {ds.root}: the 2D network found no objects")
    columns = list(zip(*rows, strict=True))
    types = (np.float32, np.uint8, np.float32, np.int64, np.float32, np.float32, np.int64)
    names = [f.name for f in fields(CategorySamples)]
    return CategorySamples(
        **{n: np.asarray(np.stack(c), t) for n, c, t in zip(names, columns, types, strict=True)}
    )


def _weights_digest(segmenter) -> str:
    h = hashlib.sha1()
    for k, v in sorted(segmenter.net.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().cpu().float().numpy().tobytes())
    return h.hexdigest()[:16]


def load_category_samples(
    segmenter,
    root: str | Path,
    split: str,
    n_points: int = 512,
    cache_root: str | Path | None = None,
    progress: bool = False,
) -> CategorySamples:
    """:func:`collect_category_samples` through the cache of the module doc (a stale or
    unreadable cache file is made again)."""
    ds = NocsDataset(root, split)
    require_frames(ds)
    digest = _weights_digest(segmenter)
    folder = Path(cache_root or default_cache_root(root)) / "category"
    path = folder / f"{split}_{n_points}_{digest}.npz"
    key = f"{_VERSION}|{split_fingerprint(ds, _READS)}|{n_points}|{digest}"
    if path.is_file():
        try:
            with np.load(path) as data:
                if str(data["key"]) == key:
                    names = [f.name for f in fields(CategorySamples)]
                    return CategorySamples(**{n: data[n] for n in names})
        except (OSError, ValueError, KeyError):
            pass  # damaged or from another version: make it again
    samples = collect_category_samples(segmenter, ds, n_points, progress)
    arrays = {f.name: getattr(samples, f.name) for f in fields(CategorySamples)}
    atomic_write(path, lambda f: np.savez(f, key=np.array(key), **arrays))
    return samples
