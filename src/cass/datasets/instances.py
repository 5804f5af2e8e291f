"""Torch dataset of annotated object instances of a NOCS-format split (RGB-D branch input).

Typical use::

    from cass.datasets.instances import AugmentConfig, InstanceDataset, build_instance_cache

    build_instance_cache("data/cass", "train")          # optional: ~10x faster items
    ds = InstanceDataset("data/cass", "train", crop_size=128, augment=AugmentConfig())
    item = ds[0]                                        # or ds[(index, epoch_seed)]

One item per annotated instance (cass trees and the real NOCS data alike, read with
:class:`~cass.datasets.reader.NocsDataset`); how it is built is described in
:mod:`cass.datasets.item`, where the ground-truth clouds come from in
:mod:`cass.datasets.model_points`.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from torch.utils.data import Dataset

from cass.categories import by_id, by_name
from cass.datasets.augment import AugmentConfig
from cass.datasets.instance_cache import (
    DEFAULT_CONTEXT,
    InstanceCache,
    build_instance_cache,
    cache_folder,
)
from cass.datasets.instance_index import load_or_build_index, require_frames, split_fingerprint
from cass.datasets.item import InputSpec, make_item
from cass.datasets.model_points import ModelPointSource
from cass.datasets.reader import NocsDataset
from cass.datasets.window import InstanceWindow, window_from_record
from cass.errors import InputError
from cass.geometry.rest_pose import tilt_from_table

__all__ = ["InstanceDataset", "AugmentConfig", "build_instance_cache", "collate_instances"]

CACHE_MODES = ("auto", "build", "off")


def _category_ids(categories) -> list[int] | None:
    """``None``/``"all"`` -> None; names, ids or a comma list -> sorted class ids."""
    if categories is None or categories == "all":
        return None
    if isinstance(categories, str):
        categories = [c for c in categories.split(",") if c.strip()]
    if isinstance(categories, (int, np.integer)):
        categories = [categories]
    ids = []
    for c in categories:
        cat = by_id(c) if isinstance(c, (int, np.integer)) else by_name(str(c))
        ids.append(cat.id)
    if not ids:
        raise InputError("categories: empty selection; give names such as 'mug,bowl' or None")
    return sorted(set(ids))


class InstanceDataset(Dataset):
    """Annotated object instances of one split, as network-ready items.

    Args:
        root: dataset root (a ``cass generate`` tree or the NOCS data root).
        split: ``train|val|test`` (cass) or ``camera_train|camera_val|real_train|real_test``.
        crop_size: side ``S`` of the square colour crop.
        n_points: observed points ``P`` per item.
        n_model_points: ground-truth model points ``M`` per item.
        augment: ``False``/``None`` (no augmentation), ``True`` (the default
            :class:`AugmentConfig`) or a config.
        categories: ``None``/``"all"`` (every category present), or names / ids / a comma
            list; each one asked for must occur in the split.
        min_points: instances with fewer mask pixels with depth are left out (counted in
            :attr:`skipped_few_points`).
        margin: crop enlargement on each side, fraction of the mask box's longer side.
        resize: resize every crop to ``crop_size`` (true), or keep the frame's pixels of a box
            that fits in it (false, the paper's unresized crops; :class:`InputSpec`).
        context: window enlargement kept by the cache (room for crop jitter).
        seed: base seed of the per-item generators.
        cache: ``"auto"`` (use a complete, up-to-date instance cache when there is one),
            ``"build"`` (build or finish it first) or ``"off"`` (always decode frames).
        cache_root: where the index and cache live (default ``<root>/cache``).
        camera_depth: passed to :class:`~cass.datasets.reader.NocsDataset`.
        workers: processes used to build the index or the cache.
        progress: progress bars while building them.

    An item key is an index ``i`` (epoch seed :attr:`epoch`, see :meth:`set_epoch`) or a
    tuple ``(i, epoch_seed)``; the item's random draws (point sampling, augmentation) come
    from generators seeded by ``(seed, epoch_seed, i)``, so an item is a pure function of
    its key, whatever the process or worker that builds it.

    Item (``S`` crop side, ``P`` points, ``M`` model points)::

        rgb           (3, S, S) float32  crop, normalised with the release's mean / std
        choose        (P,)      int64    flat index into the S x S crop of each point's pixel
        points        (P, 3)    float32  observed points, camera frame, metres
        class_id      ()        int64    NOCS class id 1..6
        model_points  (M, 3)    float32  ground-truth canonical cloud, metres
        R             (3, 3)    float32  rotation, camera <- canonical
        t             (3,)      float32  translation, metres
        size          (3,)      float32  metric box extents
        symmetric     ()        bool     categories.is_symmetric(class, handle visible)
        instance_id   ()        int64    id in the frame's mask
        bbox          (4,)      int64    crop box (y1, x1, y2, x2) in frame pixels
        frame         str                "<split>/<scene>/<frame>"

    ``points`` holds ``P`` distinct observed pixels when the instance has at least ``P``,
    otherwise all of them followed by repeats (padding by sampling with replacement).
    """

    def __init__(
        self,
        root: str | Path,
        split: str,
        crop_size: int = 128,
        n_points: int = 500,
        n_model_points: int = 500,
        augment: bool | AugmentConfig | None = False,
        categories=None,
        min_points: int = 50,
        *,
        margin: float = 0.1,
        resize: bool = True,
        context: float = DEFAULT_CONTEXT,
        seed: int = 0,
        cache: str = "auto",
        cache_root: str | Path | None = None,
        camera_depth: str = "composed",
        workers: int = 1,
        progress: bool = False,
    ):
        self.spec = InputSpec(crop_size, n_points, n_model_points, margin, min_points, resize)
        if augment is True:
            augment = AugmentConfig()
        elif augment is False or augment is None:
            augment = None
        elif not isinstance(augment, AugmentConfig):
            raise InputError(f"augment={augment!r}: expected a bool or an AugmentConfig")
        self.augment: AugmentConfig | None = augment
        if cache not in CACHE_MODES:
            raise InputError(f"cache={cache!r}: expected one of {list(CACHE_MODES)}")
        if context < 1.0:
            raise InputError(f"context={context}: expected >= 1")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise InputError(f"seed={seed!r}: expected a non-negative integer")
        self.seed = int(seed)
        self.context = float(context)
        self.epoch = 0
        self.root = Path(root)
        self.split = split
        self._frames = NocsDataset(root, split, camera_depth=camera_depth)
        require_frames(self._frames)
        if cache == "build":
            build_instance_cache(
                root,
                split,
                margin=margin,
                context=context,
                camera_depth=camera_depth,
                cache_root=cache_root,
                workers=workers,
                progress=progress,
            )
        self.index = load_or_build_index(self._frames, cache_root, workers, progress)
        self._select(_category_ids(categories))
        self._models = ModelPointSource(root, split, self._frames.kind)
        self.cache: InstanceCache | None = None
        if cache != "off":
            folder = cache_folder(root, split, cache_root)
            self.cache, why = InstanceCache.open(
                folder, self.index.fingerprint, margin, context, len(self._frames)
            )
            if self.cache is None and (folder / "cache.json").is_file():
                warnings.warn(f"{why}; decoding frames instead", stacklevel=2)
        if self.cache is None:  # fail now, not in the middle of training
            ix, e = self.index, self._entries
            pairs = zip(ix.class_id[e].tolist(), ix.model_id[e].tolist(), strict=True)
            for cid, mid in sorted(set(pairs)):
                self._models.check(cid, mid)
        self._last: tuple[int, object] | None = None  # the last decoded frame (direct path)

    # --- selection ----------------------------------------------------------------------

    def _select(self, class_ids: list[int] | None) -> None:
        ix = self.index
        present = sorted({int(c) for c in ix.class_id})
        where = f"{self._frames.image_dir}"
        if class_ids is not None:
            missing = [c for c in class_ids if c not in present]
            if missing:
                raise InputError(
                    f"split {self.split!r} ({where}): no instances of "
                    f"{[by_id(c).name for c in missing]}; it holds "
                    f"{[by_id(c).name for c in present]}"
                )
            in_class = np.isin(ix.class_id, class_ids)
        else:
            in_class = np.ones(len(ix), bool)
        enough = ix.n_valid >= self.spec.min_points
        self.skipped_few_points = int((in_class & ~enough).sum())
        self._entries = np.nonzero(in_class & enough)[0]
        if len(self._entries) == 0:
            raise InputError(
                f"split {self.split!r} ({where}): no instance of the selected categories has "
                f"at least min_points={self.spec.min_points} depth pixels "
                f"({self.skipped_few_points} have fewer)"
            )

    # --- the torch Dataset protocol -------------------------------------------------------

    def __len__(self) -> int:
        return len(self._entries)

    @property
    def class_ids(self) -> np.ndarray:
        """``(N,)`` int64 class id of each item (e.g. for class-balanced sampling)."""
        return self.index.class_id[self._entries]

    @property
    def uses_cache(self) -> bool:
        """Whether items are read from the instance cache (else decoded from frames)."""
        return self.cache is not None

    def set_epoch(self, epoch_seed: int) -> None:
        """The epoch seed used for integer keys (set before creating DataLoader workers)."""
        self.epoch = int(epoch_seed)

    def _key(self, key) -> tuple[int, int]:
        if isinstance(key, (tuple, list)):
            index, epoch_seed = key
        else:
            index, epoch_seed = key, self.epoch
        index = int(index)
        if index < 0:
            index += len(self)
        if not 0 <= index < len(self):
            raise IndexError(f"instance index {key!r} out of range for {len(self)} items")
        return index, int(epoch_seed)

    def rotations(self) -> np.ndarray:
        """The items' ground-truth rotations ``(N, 3, 3)``, camera <- canonical (from the
        cache's small arrays, or by decoding each frame once)."""
        return self._rotations(self._entries)

    def _rotations(self, entries: np.ndarray) -> np.ndarray:
        """``(len(entries), 3, 3)`` rotations of index entries. The entries must have depth
        pixels (the cache holds no others) and should be grouped by frame, so that the
        frame path decodes each frame once."""
        ix, out = self.index, np.empty((len(entries), 3, 3))
        for i, e in enumerate(entries):
            frame, row = int(ix.frame[e]), int(ix.row[e])
            if self.cache is not None:
                out[i] = self.cache.rotation(frame, row)
            else:
                if self._last is None or self._last[0] != frame:
                    self._last = (frame, self._frames.load(self._frames.frames[frame]))
                out[i] = self._last[1].T_cam_obj[row, :3, :3]
        return out

    def tilts(self) -> np.ndarray:
        """``(N,)`` degrees between each item's ``y`` axis and its frame's table normal
        (:func:`~cass.geometry.rest_pose.tilt_from_table` with class ids). The normal comes
        from all of the frame's instances with depth pixels, also those of unselected
        categories or with too few points, so a model of lying categories only still has
        the frame's bowls, cameras and laptops to read it from."""
        ix = self.index
        frames = ix.frame[self._entries]
        peers = np.flatnonzero(np.isin(ix.frame, np.unique(frames)) & (ix.n_valid > 0))
        R, peer_frames = self._rotations(peers), ix.frame[peers]
        tilt = np.full(len(ix), np.nan)
        for f in np.unique(frames):
            here = peer_frames == f
            tilt[peers[here]] = tilt_from_table(R[here], ix.class_id[peers[here]])
        return tilt[self._entries]

    def window(self, index: int) -> InstanceWindow:
        """The :class:`InstanceWindow` of item ``index`` (cache or frame, as items use)."""
        e = self._entries[index]
        frame, row = int(self.index.frame[e]), int(self.index.row[e])
        if self.cache is not None:
            return self.cache.window(frame, row)
        if self._last is not None and self._last[0] == frame:
            record = self._last[1]
        else:
            record = self._frames.load(self._frames.frames[frame])
            self._last = (frame, record)
        points = self._models.metric_points(record, row)
        return window_from_record(record, row, points, self.spec.margin, self.context)

    def __getitem__(self, key) -> dict:
        index, epoch_seed = self._key(key)
        window = self.window(index)
        return make_item(window, self.spec, self.augment, (self.seed, epoch_seed, index))

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_last"] = None
        return state

    def stale(self) -> bool:
        """Whether the split changed on disk since the index was built."""
        return split_fingerprint(self._frames) != self.index.fingerprint


def collate_instances(items: list[dict]) -> dict:
    """Stack instance items: tensors gain a leading batch dim, ``frame`` becomes a list."""
    import torch

    out = {}
    for k in items[0]:
        vals = [it[k] for it in items]
        out[k] = torch.stack(vals) if torch.is_tensor(vals[0]) else list(vals)
    return out
