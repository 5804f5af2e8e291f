"""Training samples of the end network: each bottle's, can's and mug's observed points.

:func:`collect_end_samples` reads a NOCS-format split once and keeps, for each annotated
instance of :data:`~cass.ends.model.END_CATEGORIES` with at least :data:`MIN_PIXELS`
depth pixels in its mask, ``points`` of them (drawn without replacement where there are
enough) with their colours and the instance's ground-truth pose and metric size.
:func:`load_end_samples` caches the result in ``<root>/cache/ends/<split>_<points>.npz``
(written atomically, keyed by the split's fingerprint, its colour images and the point
count), so a second run of ``cass train-ends`` does not read the frames again.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from cass.atomic import atomic_write
from cass.categories import by_id
from cass.datasets.instance_index import default_cache_root, require_frames, split_fingerprint
from cass.datasets.reader import NocsDataset
from cass.ends.model import END_CATEGORIES
from cass.errors import InputError
from cass.geometry.projection import backproject_mask
from cass.geometry.rest_pose import LYING_TILT_DEG, tilt_from_table
from cass.parallel import spawn_map

__all__ = ["EndSamples", "collect_end_samples", "load_end_samples", "MIN_PIXELS"]

MIN_PIXELS = 50  # fewer depth pixels than this: the instance is left out
_READS = ("mask", "depth", "meta", "color")  # the files whose change makes the cache stale
_VERSION = 3  # 2: the key covers the colour images too; 3: in the split fingerprint


@dataclass
class EndSamples:
    """S instances, P points each.

    Attributes:
        points: ``(S, P, 3)`` float32 camera frame, metres.
        colors: ``(S, P, 3)`` uint8 RGB.
        R: ``(S, 3, 3)`` camera <- object. t: ``(S, 3)`` box centres. size: ``(S, 3)``
            metric box extents.
        category: ``(S,)`` int64 index into :data:`~cass.ends.model.END_CATEGORIES`.
        lying: ``(S,)`` bool: ``y`` more than ``LYING_TILT_DEG`` from the table normal.
    """

    points: np.ndarray
    colors: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: np.ndarray
    category: np.ndarray
    lying: np.ndarray

    def __len__(self) -> int:
        return len(self.category)

    @classmethod
    def concat(cls, parts: list[EndSamples]) -> EndSamples:
        """The instances of every part, in order (the parts must share ``P``)."""
        return cls(
            **{f.name: np.concatenate([getattr(x, f.name) for x in parts]) for f in fields(cls)}
        )


def _chunk_samples(task: tuple[str, str, str, list[int], int]) -> tuple[int, list[tuple]]:
    root, split, camera_depth, frames, n_points = task
    ds = NocsDataset(root, split, camera_depth=camera_depth)
    return len(frames), [row for i in frames for row in _frame_samples(ds, i, n_points)]


def _frame_samples(ds: NocsDataset, i: int, n_points: int) -> list[tuple]:
    record = ds[i]
    if len(record.class_ids) == 0:
        return []
    rng = np.random.default_rng(i)
    scale = np.cbrt(np.linalg.det(record.RTs[:, :3, :3]))
    rotations = record.RTs[:, :3, :3] / scale[:, None, None]
    tilts = tilt_from_table(rotations, record.class_ids)
    rows = []
    for k, cid in enumerate(record.class_ids):
        name = by_id(int(cid)).name
        if name not in END_CATEGORIES:
            continue
        mask = (record.mask == record.instance_ids[k]) & (record.depth > 0)
        if mask.sum() < MIN_PIXELS:
            continue
        points, pixels = backproject_mask(record.depth, record.intrinsics.K, mask)
        pick = rng.choice(len(points), n_points, replace=len(points) < n_points)
        rows.append(
            (
                points[pick].astype(np.float32),
                record.color[pixels[pick, 0], pixels[pick, 1]],
                rotations[k],
                record.RTs[k, :3, 3],
                scale[k] * record.scales[k],
                END_CATEGORIES.index(name),
                tilts[k] > LYING_TILT_DEG,
            )
        )
    return rows


def collect_end_samples(
    ds: NocsDataset, n_points: int = 512, workers: int = 1, progress: bool = False
) -> EndSamples:
    """Every usable bottle, can and mug of ``ds`` (module doc); ``workers`` processes read
    the frames. Raises InputError for a split without frames or without such instances."""
    from tqdm import tqdm

    require_frames(ds)
    rows: list[tuple] = []
    bar = tqdm(total=len(ds), unit="frame", desc=f"end samples {ds.split}", disable=not progress)
    try:
        if workers <= 1:
            for i in range(len(ds)):
                rows += _frame_samples(ds, i, n_points)
                bar.update()
        else:
            step = 32
            tasks = [
                (str(ds.root), ds.split, ds.camera_depth, list(range(i, min(i + step, len(ds)))))
                + (n_points,)
                for i in range(0, len(ds), step)
            ]
            for done, part in spawn_map(_chunk_samples, tasks, workers):
                rows += part
                bar.update(done)
    finally:
        bar.close()
    if not rows:
        raise InputError(
            f"split {ds.split!r} of {ds.root}: no {', '.join(END_CATEGORIES)} with at least "
            f"{MIN_PIXELS} depth pixels; the end network has nothing to learn from"
        )
    columns = list(zip(*rows, strict=True))
    names = [f.name for f in fields(EndSamples)]
    types = (np.float32, np.uint8, np.float64, np.float64, np.float64, np.int64, bool)
    return EndSamples(
        **{n: np.asarray(np.stack(c), t) for n, c, t in zip(names, columns, types, strict=True)}
    )


def load_end_samples(
    root: str | Path,
    split: str,
    n_points: int = 512,
    workers: int = 1,
    cache_root: str | Path | None = None,
    progress: bool = False,
) -> EndSamples:
    """:func:`collect_end_samples` of ``root``'s ``split``, through the cache of the module
    doc (a stale or unreadable cache file is made again)."""
    ds = NocsDataset(root, split)
    require_frames(ds)
    path = Path(cache_root or default_cache_root(root)) / "ends" / f"{split}_{n_points}.npz"
    key = f"{_VERSION}|{split_fingerprint(ds, _READS)}|{n_points}"
    if path.is_file():
        try:
            with np.load(path) as data:
                if str(data["key"]) == key:
                    return EndSamples(**{f.name: data[f.name] for f in fields(EndSamples)})
        except (OSError, ValueError, KeyError):
            pass  # damaged or from another version: make it again
    samples = collect_end_samples(ds, n_points, workers, progress)
    arrays = {f.name: getattr(samples, f.name) for f in fields(EndSamples)}
    atomic_write(path, lambda f: np.savez(f, key=np.array(key), **arrays))
    return samples
