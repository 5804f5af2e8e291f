"""Training batches from the in-memory cache: random order, flips, colour jitter, targets.

A batch is a pure function of ``(seed, epoch, position)``: the frame order of an epoch is a
permutation drawn from ``(seed, epoch)`` and the augmentation of a batch from ``(seed,
epoch, position)``, so :meth:`SegBatches.state_dict` (three integers) is all an exact
resume needs.
"""

from __future__ import annotations

import numpy as np
import torch

from cass.datasets.augment import AugmentConfig, jitter_color
from cass.segmentation.inputs import InputConfig, normalize_input
from cass.segmentation.targets import frame_targets

__all__ = ["SegBatches", "make_sample"]

_COLOR = AugmentConfig()  # the instance pipeline's colour ranges


def make_sample(
    cache: dict[str, np.ndarray],
    i: int,
    input_cfg: InputConfig,
    sigma: float,
    flip: bool = False,
    rng: np.random.Generator | None = None,
) -> dict[str, np.ndarray]:
    """Input and targets of cached frame ``i``.

    Args:
        cache: :func:`cass.segmentation.cache.load_cache` arrays.
        i: frame index.
        input_cfg: input normalisation.
        sigma: centre Gaussian standard deviation, head pixels.
        flip: mirror left-right.
        rng: colour jitter generator (None: no jitter).

    Returns:
        ``input (5, h, w)`` float32 and :func:`~cass.segmentation.targets.frame_targets`.
    """
    rgb, depth, labels = cache["rgb"][i], cache["depth"][i], cache["labels"][i]
    if flip:
        rgb, depth, labels = rgb[:, ::-1], depth[:, ::-1], labels[:, ::-1]
    depth = depth.astype(np.float32) / 1000.0
    if rng is not None:
        rgb = jitter_color(rgb.astype(np.float32) / 255.0, _COLOR, rng)
    targets = frame_targets(np.ascontiguousarray(labels), cache["classes"][i], sigma)
    return {"input": normalize_input(rgb, depth, input_cfg), **targets}


class SegBatches:
    """Endless iterator of training batches (dicts of tensors, batch first).

    Args:
        cache: the cached arrays.
        batch_size: frames per batch.
        input_cfg: input normalisation.
        sigma: centre Gaussian standard deviation, head pixels.
        seed: base seed.
        flip: random horizontal flips.
        color: random colour jitter.
    """

    def __init__(
        self,
        cache: dict[str, np.ndarray],
        batch_size: int,
        input_cfg: InputConfig,
        sigma: float,
        seed: int = 0,
        flip: bool = True,
        color: bool = True,
    ):
        self.cache, self.batch_size = cache, batch_size
        self.input_cfg, self.sigma = input_cfg, sigma
        self.seed, self.flip, self.color = seed, flip, color
        self.n = len(cache["rgb"])
        self.epoch, self.position = 0, 0
        self._order = None

    def state_dict(self) -> dict:
        return {"seed": self.seed, "epoch": self.epoch, "position": self.position}

    def load_state_dict(self, state: dict) -> None:
        self.seed, self.epoch, self.position = state["seed"], state["epoch"], state["position"]
        self._order = None

    def _epoch_order(self) -> np.ndarray:
        if self._order is None:
            self._order = np.random.default_rng((self.seed, self.epoch)).permutation(self.n)
        return self._order

    def __iter__(self):
        return self

    def __next__(self) -> dict[str, torch.Tensor]:
        if self.position + self.batch_size > self.n:  # drop the incomplete last batch
            self.epoch, self.position, self._order = self.epoch + 1, 0, None
        idx = self._epoch_order()[self.position : self.position + self.batch_size]
        if len(idx) < self.batch_size:  # fewer frames than a batch: repeat them
            idx = np.resize(idx, self.batch_size)
        rng = np.random.default_rng((self.seed, self.epoch, self.position, 1))
        self.position += self.batch_size
        flips = rng.random(len(idx)) < 0.5
        samples = [
            make_sample(
                self.cache,
                int(i),
                self.input_cfg,
                self.sigma,
                flip=bool(self.flip and f),
                rng=rng if self.color else None,
            )
            for i, f in zip(idx, flips, strict=True)
        ]
        return {k: torch.from_numpy(np.stack([s[k] for s in samples])) for k in samples[0]}
