"""Torch dataset of canonical 3D shape clouds: the 3D-encoding half of the CASS mixed batch.

The paper trains its VAE on ShapeNet models sampled to ``M = 500`` points in the canonical
frame at metric size. Here the shape set is, per category, the first ``n_per_category``
procedural instances of a split (:func:`cass.shapes.canonical_clouds`); the train split's
scenes draw their instances from the first 200 of them (``cass generate``'s default pool),
so the shape set covers the instances seen in the frames and more.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from cass.categories import by_id, resolve
from cass.errors import InputError

__all__ = ["ShapeCloudDataset", "collate_shapes"]


class ShapeCloudDataset(Dataset):
    """Canonical metric point clouds of procedural shape instances.

    Args:
        categories: names, a comma list, or ``None``/``"all"`` for the six categories.
        split: the shape seeds' split (``"train"``, ``"val"``, ``"test"``).
        n_per_category: instances per category.
        m: points per item.
        resample: draw each item's ``m`` points afresh for every epoch seed from a pool of
            ``pool * m`` surface points per instance (else the item is the instance's fixed
            ``canonical_clouds`` cloud).
        pool: pool size factor when ``resample`` is set.
        seed: base seed of the per-item generators.
        progress: show a progress bar while the clouds are sampled (about 7 ms a shape).

    An item key is an index or ``(index, epoch_seed)`` (as for
    :class:`~cass.datasets.instances.InstanceDataset`). Item::

        shapes          (m, 3) float32  canonical cloud, metres
        shape_class_id  ()     int64    NOCS class id
    """

    def __init__(
        self,
        categories=None,
        split: str = "train",
        n_per_category: int = 200,
        m: int = 500,
        *,
        resample: bool = False,
        pool: int = 4,
        seed: int = 0,
        progress: bool = False,
    ):
        from tqdm import tqdm

        from cass.shapes.sampling import canonical_clouds

        cats = resolve(categories)
        for name, v in (("n_per_category", n_per_category), ("m", m), ("pool", pool)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"{name}={v!r}: expected a positive integer")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise InputError(f"seed={seed!r}: expected a non-negative integer")
        self.m, self.resample, self.seed, self.epoch = int(m), bool(resample), int(seed), 0
        self.categories = tuple(c.name for c in cats)
        k = self.m * (int(pool) if self.resample else 1)
        clouds, ids = [], []
        for c in tqdm(cats, desc=f"shapes {split}", unit="category", disable=not progress):
            clouds.append(canonical_clouds(c.name, split, int(n_per_category), k))
            ids.append(np.full(int(n_per_category), c.id, np.int64))
        self.clouds = np.concatenate(clouds)  # (N, k, 3)
        self.class_ids = np.concatenate(ids)  # (N,)

    @classmethod
    def from_arrays(
        cls, clouds: np.ndarray, class_ids: np.ndarray, m: int | None = None, *, seed: int = 0
    ) -> ShapeCloudDataset:
        """A shape set from given clouds (e.g. sampled ShapeNet models).

        Args:
            clouds: ``(N, K, 3)`` canonical metric clouds.
            class_ids: ``(N,)`` NOCS class ids.
            m: points per item; ``None`` (or ``K``) uses the clouds as they are, a smaller
                ``m`` draws ``m`` of the ``K`` points per epoch seed.
            seed: base seed of the per-item generators.
        """
        clouds = np.asarray(clouds, np.float32)
        class_ids = np.asarray(class_ids, np.int64).reshape(-1)
        if clouds.ndim != 3 or clouds.shape[2] != 3 or len(clouds) != len(class_ids):
            raise InputError(
                f"clouds {clouds.shape} / class_ids {class_ids.shape}: expected (N, K, 3) / (N,)"
            )
        if len(clouds) == 0:
            raise InputError("clouds: the shape set is empty")
        m = clouds.shape[1] if m is None else int(m)
        if not 1 <= m <= clouds.shape[1]:
            raise InputError(f"m={m}: expected 1..{clouds.shape[1]} (points per given cloud)")
        self = cls.__new__(cls)
        self.m, self.resample, self.seed, self.epoch = m, m < clouds.shape[1], int(seed), 0
        self.clouds, self.class_ids = clouds, class_ids
        self.categories = tuple(by_id(c).name for c in sorted(set(class_ids.tolist())))
        return self

    def __len__(self) -> int:
        return len(self.clouds)

    def set_epoch(self, epoch_seed: int) -> None:
        """The epoch seed used for integer keys."""
        self.epoch = int(epoch_seed)

    def __getitem__(self, key) -> dict:
        if isinstance(key, (tuple, list)):
            index, epoch_seed = int(key[0]), int(key[1])
        else:
            index, epoch_seed = int(key), self.epoch
        if index < 0:
            index += len(self)
        if not 0 <= index < len(self):
            raise IndexError(f"shape index {key!r} out of range for {len(self)} shapes")
        cloud = self.clouds[index]
        if self.resample:
            rng = np.random.default_rng([self.seed, epoch_seed, index])
            cloud = cloud[np.sort(rng.choice(len(cloud), self.m, replace=False))]
        return {
            "shapes": torch.from_numpy(np.array(cloud, np.float32)),
            "shape_class_id": torch.tensor(int(self.class_ids[index]), dtype=torch.int64),
        }


def collate_shapes(items: list[dict]) -> dict:
    """Stack shape items: ``shapes (B, m, 3)``, ``shape_class_id (B,)``."""
    return {k: torch.stack([it[k] for it in items]) for k in ("shapes", "shape_class_id")}
