"""Training the category network, the second stage of ``cass train-segmenter``.

The samples are the 2D network's detections on the train split
(:mod:`cass.segmentation.category_samples`); each batch draws ``points`` of each
detection's stored points and jitters the colours' brightness. The loss is the cross-entropy
over ``1 + C`` classes. ``prob_weight`` and ``peak_weight`` (how the answer joins the 2D
network's, :class:`~cass.segmentation.category_net.CategoryRescorer`) are not learned: they
are chosen on the val split (measured: docs/results.md, The builtin segmenter).

The stage writes ``category_checkpoint.pt`` (resumable state, every ``checkpoint_every``
iterations) in the run folder; ``--resume`` ends with the weights of an uninterrupted run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from cass.errors import InputError
from cass.segmentation.category_net import (
    CategoryNet,
    CategoryNetConfig,
    CategoryRescorer,
    table_channels,
)
from cass.segmentation.category_samples import CategorySamples

__all__ = ["CategoryConfig", "CategoryBatches", "train_category", "category_accuracy"]


@dataclass
class CategoryConfig:
    """The category stage (``--set category.<key>=value``).

    Attributes:
        enabled: train the stage (false: the segmenter names objects by the 2D network).
        width, points, table: the network
            (:class:`~cass.segmentation.category_net.CategoryNetConfig`).
        sample_points: depth points stored per detection in the sample cache.
        iterations, batch_size, lr, weight_decay: Adam's schedule; the rate falls x0.1 from
            iteration ``decay_at``.
        color_jitter: brightness factor in ``1 +- color_jitter``.
        prob_weight, peak_weight: how the answer joins the 2D network's.
        checkpoint_every, log_every: iterations.
    """

    enabled: bool = True
    width: int = 64
    points: int = 256
    table: bool = False
    sample_points: int = 512
    iterations: int = 2000
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-5
    decay_at: int = 1400
    color_jitter: float = 0.3
    prob_weight: float = 0.5
    peak_weight: float = 0.0
    checkpoint_every: int = 250
    log_every: int = 50

    def __post_init__(self) -> None:
        CategoryNetConfig(self.width, self.points, table=self.table)  # checks the sizes
        for name in ("iterations", "batch_size", "sample_points", "lr", "checkpoint_every"):
            if not getattr(self, name) > 0:
                raise InputError(f"category.{name}={getattr(self, name)}: expected > 0")
        for name in ("weight_decay", "decay_at", "prob_weight", "peak_weight"):
            if getattr(self, name) < 0:
                raise InputError(f"category.{name}={getattr(self, name)}: expected >= 0")
        if not 0 <= self.color_jitter < 1:
            raise InputError(f"category.color_jitter={self.color_jitter}: expected in [0, 1)")
        if self.points > self.sample_points:
            raise InputError(
                f"category.points={self.points}: expected <= category.sample_points "
                f"({self.sample_points})"
            )


class CategoryBatches:
    """Seeded, resumable batches of samples: ``(B, points, 6 or 8)`` inputs and ``(B,)``
    labels.

    Each epoch visits every sample once in a permutation of ``(seed, epoch)``; a batch's
    point draws and colour jitter come from ``(seed, epoch, position)``.
    """

    def __init__(self, samples: CategorySamples, cfg: CategoryConfig, seed: int):
        if len(samples) < cfg.batch_size:
            raise InputError(
                f"category stage: {len(samples)} training detections, fewer than "
                f"category.batch_size={cfg.batch_size}"
            )
        self.samples, self.cfg, self.seed = samples, cfg, seed
        self.epoch, self.position = 0, 0

    def state_dict(self) -> dict:
        return {"seed": self.seed, "epoch": self.epoch, "position": self.position}

    def load_state_dict(self, state: dict) -> None:
        self.seed, self.epoch, self.position = state["seed"], state["epoch"], state["position"]

    def __iter__(self):
        return self

    def __next__(self) -> tuple[torch.Tensor, torch.Tensor]:
        n, b = len(self.samples), self.cfg.batch_size
        if self.position + b > n:
            self.epoch, self.position = self.epoch + 1, 0
        order = np.random.default_rng((self.seed, self.epoch)).permutation(n)
        idx = order[self.position : self.position + b]
        rng = np.random.default_rng((self.seed, self.epoch, self.position))
        self.position += b
        cfg = self.cfg
        return batch_inputs(self.samples, idx, cfg.points, rng, cfg.color_jitter, cfg.table)


def batch_inputs(
    samples: CategorySamples,
    idx: np.ndarray,
    n: int,
    rng,
    color_jitter: float = 0.0,
    table: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(B, n, 6)`` float32 inputs (as :func:`category_input` makes them; ``(B, n, 8)``
    with ``table``) of samples ``idx`` and their ``(B,)`` int64 labels."""
    P = samples.points.shape[1]
    pick = np.argsort(rng.random((len(idx), P)), axis=1)[:, :n]
    xyz = np.take_along_axis(samples.points[idx], pick[..., None], 1)
    xyz = xyz - np.median(samples.points[idx], axis=1, keepdims=True)
    rgb = np.take_along_axis(samples.colors[idx], pick[..., None], 1).astype(np.float32) / 255
    if color_jitter:
        rgb = np.clip(rgb * rng.uniform(1 - color_jitter, 1 + color_jitter, (len(idx), 1, 1)), 0, 1)
    channels = [xyz, rgb - 0.5]
    if table:
        channels.append(table_channels(np.take_along_axis(samples.height[idx], pick, 1), n))
    x = np.concatenate(channels, 2).astype(np.float32)
    return torch.from_numpy(x), torch.from_numpy(samples.label[idx])


def train_category(
    samples: CategorySamples,
    cfg: CategoryConfig,
    seed: int,
    device,
    checkpoint=None,
    save=None,
    log=None,
    progress: bool = False,
) -> CategoryNet:
    """Train a :class:`CategoryNet` on ``samples``.

    Args:
        samples: the training detections.
        cfg: the stage's config. seed: the run's seed. device: where to train.
        checkpoint: a :func:`~cass.training.checkpoint.run_state` dict to resume from.
        save: called as ``save(state_dict)`` every ``checkpoint_every`` iterations and at
            the end, with :func:`~cass.training.checkpoint.run_state`'s dict.
        log: called as ``log(iteration, {name: value})`` every ``log_every`` iterations.
        progress: show a progress bar.

    Returns:
        The trained network, in eval mode.
    """
    from tqdm import tqdm

    from cass.training.checkpoint import restore_run_state, run_state

    torch.manual_seed(seed)
    classes = samples.class_probs.shape[1]
    net = CategoryNet(CategoryNetConfig(cfg.width, cfg.points, classes, cfg.table)).to(device)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=max(cfg.decay_at, 1), gamma=0.1)
    if cfg.decay_at == 0:
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda _: 1.0)
    batches = CategoryBatches(samples, cfg, seed)
    start = restore_run_state(checkpoint, net, opt, sched, batches) if checkpoint else 0
    net.train()
    sums, count, t0 = 0.0, 0, time.perf_counter()
    for it in tqdm(
        range(start, cfg.iterations),
        initial=start,
        total=cfg.iterations,
        desc="category",
        unit="it",
        disable=not progress,
    ):
        x, y = next(batches)
        loss = torch.nn.functional.cross_entropy(net(x.to(device)), y.to(device))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        done = it + 1
        sums, count = sums + float(loss.detach()), count + 1
        if log is not None and (done % cfg.log_every == 0 or done == cfg.iterations):
            log(
                done,
                {
                    "category/loss": sums / count,
                    "category/sec_per_it": (time.perf_counter() - t0) / count,
                },
            )
            sums, count, t0 = 0.0, 0, time.perf_counter()
        if save is not None and (done % cfg.checkpoint_every == 0 or done == cfg.iterations):
            save(run_state(net, opt, sched, batches, done))
    return net.eval()


def category_accuracy(rescorer: CategoryRescorer, samples: CategorySamples) -> dict:
    """How the rescorer names the objects among ``samples`` against the 2D network.

    Returns:
        ``{"objects": n, "right": share named right, "right_2d": the 2D network's share,
        "rejected": share of non-objects scored below 0.3}``.
    """
    rng = np.random.default_rng(0)
    config = rescorer.net.config
    x, y = batch_inputs(samples, np.arange(len(samples)), config.points, rng, table=config.table)
    p = np.concatenate([rescorer.probabilities(c.numpy()) for c in torch.split(x, 256)])
    probs, scores = rescorer.combine(p, samples.class_probs.astype(np.float64), samples.peak)
    y = y.numpy()
    obj = y > 0
    return {
        "objects": int(obj.sum()),
        "right": float((probs[obj].argmax(1) + 1 == y[obj]).mean()),
        "right_2d": float((samples.class_probs[obj].argmax(1) + 1 == y[obj]).mean()),
        "rejected": float((scores[~obj] < 0.3).mean()) if (~obj).any() else float("nan"),
    }
