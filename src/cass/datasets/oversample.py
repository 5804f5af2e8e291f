"""Oversampling: a view of a dataset in which chosen items occur several times per epoch.

Used to draw rare training instances (objects lying on their side, about one in ten) more
often without touching the sampler: :class:`~cass.datasets.mixing.MixedBatchSampler` permutes
the view's indices as it would any dataset's, so batches stay a pure function of the seed
and the iteration, and resuming stays exact.
"""

from __future__ import annotations

import numpy as np
from torch.utils.data import Dataset

from cass.errors import InputError

__all__ = ["RepeatedItems"]


class RepeatedItems(Dataset):
    """Item ``i`` of ``base`` appears ``repeats[i]`` times (``sum(repeats)`` items in all).

    Keys are ``(index, epoch_seed)`` as for :class:`~cass.datasets.instances.InstanceDataset`.
    Copy ``c`` of an item is built with an epoch seed derived from ``(epoch_seed, c)``, so the
    copies of one epoch differ in their random draws (points, augmentation); copy 0 uses
    ``epoch_seed`` itself, so all-ones repeats give exactly the base dataset's items.

    Args:
        base: a dataset taking ``(index, epoch_seed)`` keys.
        repeats: ``(len(base),)`` integers >= 1.
    """

    def __init__(self, base: Dataset, repeats):
        r = np.asarray(repeats)
        if r.shape != (len(base),) or not np.issubdtype(r.dtype, np.integer) or (r < 1).any():
            raise InputError(
                f"repeats: expected {len(base)} integers >= 1 (one per item), got shape "
                f"{r.shape}, dtype {r.dtype}"
            )
        self.base = base
        self.source = np.repeat(np.arange(len(base)), r)  # base index of each view item
        starts = np.cumsum(r) - r
        self.copy = np.arange(len(self.source)) - np.repeat(starts, r)  # copy number

    def __len__(self) -> int:
        return len(self.source)

    def __getitem__(self, key) -> dict:
        index, epoch_seed = key
        if not 0 <= int(index) < len(self):
            raise IndexError(f"item {index} out of range for {len(self)} items")
        copy = int(self.copy[index])
        if copy:
            epoch_seed = int(np.random.SeedSequence([int(epoch_seed), copy]).generate_state(1)[0])
        return self.base[(int(self.source[index]), epoch_seed)]
