"""Training the end network (``cass train-ends``): config, batches, loop, scores.

Each training example is a ground-truth pose made to look like an estimate (a random turn of
``rotation_noise_deg``, a shift of ``translation_noise_m``, extents scaled by up to
``size_jitter``; for bottles and cans also any turn about ``y``), turned end over end
(:data:`~cass.ends.model.LOOK_ALIKE`) half of the time, and labelled by whether it was.
Lying instances, the ones the estimator asks about, are drawn ``lying_weight`` times as
often as standing ones, which teach the same ends seen from elsewhere.

A run folder holds ``checkpoint.pt`` (the whole training state, written atomically every
``checkpoint_every`` iterations: ``--resume`` ends with the weights of an uninterrupted run),
``ends.pt`` (:mod:`cass.ends.classifier`), ``config.yaml``, ``scalars.csv``, ``loss.png`` and
``ends_eval.json``: the share of right answers on the ``val_split`` instances.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import yaml

from cass.atomic import atomic_write_text
from cass.categories import by_name, is_symmetric
from cass.ends.classifier import KIND, EndClassifier
from cass.ends.model import END_CATEGORIES, LOOK_ALIKE, EndNet, EndNetConfig, end_input
from cass.ends.samples import EndSamples, load_end_samples
from cass.errors import InputError
from cass.geometry.rotations import axis_angle_to_matrix
from cass.training.checkpoint import (
    git_commit,
    load_checkpoint,
    restore_run_state,
    run_state,
    save_checkpoint,
)
from cass.training.config import _coerce, read_yaml_mapping
from cass.training.logs import ScalarLog
from cass.training.trainer import select_device

__all__ = ["EndsConfig", "load_ends_config", "EndBatches", "train_ends", "score_ends"]

TRAIN_KIND = "ends-train"  # the ``kind`` of a resumable ``checkpoint.pt``
# what may differ between a run and its resumption: how long, how often it logs and saves,
# and where it runs; every other value changes the weights it ends with
_RESUME_MAY_CHANGE = (
    "iterations",
    "log_every",
    "checkpoint_every",
    "workers",
    "device",
    "cache_root",
)


@dataclass
class EndsConfig:
    """Everything an end-network run depends on (``cass train-ends --set key=value``).

    Attributes:
        width, points: the network (:class:`~cass.ends.model.EndNetConfig`).
        sample_points: observed points kept per instance in the sample cache.
        iterations, batch_size, lr, weight_decay: Adam's schedule; the rate falls x0.1
            from iteration ``decay_at``.
        lying_weight: how much more often a lying instance is drawn.
        rotation_noise_deg, translation_noise_m, size_jitter: how far an example's pose
            and extents are moved from the truth (the root mean square of the turn's angle
            and of the shift's length, Gaussian; a uniform factor in ``1 +- size_jitter``
            per axis).
        color_jitter: brightness factor in ``1 +- color_jitter``.
        train_split, val_split: the splits trained on and scored.
        cache_root: where the sample cache lives ("": ``<root>/cache``).
        log_every, checkpoint_every: iterations.
        workers: processes reading frames for the sample cache.
        seed, device: as for ``cass train``.
    """

    width: int = 128
    points: int = 256
    sample_points: int = 512
    iterations: int = 3000
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-5
    decay_at: int = 2100
    lying_weight: float = 4.0
    rotation_noise_deg: float = 6.0
    translation_noise_m: float = 0.01
    size_jitter: float = 0.15
    color_jitter: float = 0.3
    train_split: str = "train"
    val_split: str = "val"
    cache_root: str = ""
    log_every: int = 50
    checkpoint_every: int = 250
    workers: int = 1
    seed: int = 0
    device: str = "auto"

    def __post_init__(self) -> None:
        EndNetConfig(self.width, self.points)  # checks the sizes
        positive = ("iterations", "batch_size", "sample_points", "log_every", "workers")
        for name in (*positive, "checkpoint_every", "lr", "lying_weight"):
            if not getattr(self, name) > 0:
                raise InputError(f"ends config {name}={getattr(self, name)}: expected > 0")
        noises = ("decay_at", "rotation_noise_deg", "translation_noise_m", "size_jitter")
        for name in (*noises, "weight_decay"):
            if getattr(self, name) < 0:
                raise InputError(f"ends config {name}={getattr(self, name)}: expected >= 0")
        for name in ("size_jitter", "color_jitter"):
            if not 0 <= getattr(self, name) < 1:
                raise InputError(f"ends config {name}={getattr(self, name)}: expected in [0, 1)")
        if self.points > self.sample_points:
            raise InputError(
                f"ends config points={self.points} > sample_points={self.sample_points}"
            )

    @property
    def net(self) -> EndNetConfig:
        return EndNetConfig(self.width, self.points)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def load_ends_config(path: str | Path | None, overrides: list[str] | None = None) -> EndsConfig:
    """A YAML preset (or the defaults) with ``key=value`` overrides; unknown keys raise
    InputError naming them."""
    values = EndsConfig().to_dict()
    known = sorted(values)
    source = str(path or "defaults")
    where = {}  # key -> what set it, for the messages
    for key, value in read_yaml_mapping(path).items():
        if key not in values:
            raise InputError(f"{source}: unknown key {key!r}; expected one of {known}")
        values[key] = _named(source, lambda v=value, k=key: _coerce(v, values[k], k))
        where[key] = source
    for item in overrides or []:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep:
            raise InputError(f"override {item!r}: expected key=value, e.g. lr=3e-4")
        if key not in values:
            raise InputError(f"override {item!r}: unknown key {key!r}; expected one of {known}")
        values[key] = _named(f"override {item!r}", lambda r=raw, k=key: _coerce(r, values[k], k))
        where[key] = f"override {item!r}"
    try:
        return EndsConfig(**values)
    except InputError as exc:
        key = next((k for k in where if f" {k}=" in f" {exc}"), None)
        raise InputError(f"{where[key]}: {exc}" if key else str(exc)) from None


def _named(source: str, convert):
    """``convert()``, its InputError prefixed with ``source`` (the file or override)."""
    try:
        return convert()
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None


def _turn_noise(rng: np.random.Generator, cfg: EndsConfig) -> np.ndarray:
    """``(3, 3)``: a turn by a Gaussian rotation vector whose length has the root mean
    square ``rotation_noise_deg``, as an estimate's error would be."""
    return axis_angle_to_matrix(
        rng.normal(size=3) * np.radians(cfg.rotation_noise_deg) / np.sqrt(3)
    )


def _shift_noise(rng: np.random.Generator, cfg: EndsConfig) -> np.ndarray:
    """``(3,)`` metres: a Gaussian shift whose length has the root mean square
    ``translation_noise_m``."""
    return rng.normal(size=3) * cfg.translation_noise_m / np.sqrt(3)


def _example(
    samples: EndSamples, i: int, turned: bool, rng: np.random.Generator, cfg: EndsConfig
) -> np.ndarray:
    """``(points, 6)`` network input of sample ``i`` under a noisy, maybe turned, pose."""
    # the draws in this order, and the turn about y as an axis-angle, as the bundled
    # ends.pt was trained: the defaults then make that file again, bit for bit
    R = samples.R[i] @ _turn_noise(rng, cfg)
    if is_symmetric(by_name(END_CATEGORIES[samples.category[i]]).id):
        R = R @ axis_angle_to_matrix(np.array([0.0, rng.uniform(0, 2 * np.pi), 0.0]))
    if turned:
        R = R @ LOOK_ALIKE
    t = samples.t[i] + _shift_noise(rng, cfg)
    size = samples.size[i] * rng.uniform(1 - cfg.size_jitter, 1 + cfg.size_jitter, 3)
    pick = rng.choice(samples.points.shape[1], cfg.points, replace=False)
    gain = rng.uniform(1 - cfg.color_jitter, 1 + cfg.color_jitter)
    colors = np.clip(samples.colors[i, pick] * gain, 0, 255)
    return end_input(samples.points[i, pick], colors, R, t, size)


class EndBatches:
    """Endless training batches ``(x (B, P, 6), category (B,), turned (B,) float)``; its
    generator state is saved with the checkpoint (:meth:`state_dict`)."""

    def __init__(self, samples: EndSamples, cfg: EndsConfig):
        self.samples, self.cfg = samples, cfg
        weight = np.where(samples.lying, cfg.lying_weight, 1.0)
        self.p = weight / weight.sum()
        self.rng = np.random.default_rng(cfg.seed)

    def __iter__(self):
        return self

    def __next__(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        index = self.rng.choice(len(self.samples), self.cfg.batch_size, p=self.p)
        turned = self.rng.random(len(index)) < 0.5
        x = [
            _example(self.samples, i, f, self.rng, self.cfg)
            for i, f in zip(index, turned, strict=True)
        ]
        return (
            torch.from_numpy(np.stack(x)),
            torch.from_numpy(self.samples.category[index]),
            torch.from_numpy(turned.astype(np.float32)),
        )

    def state_dict(self) -> dict:
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]


def score_ends(
    classifier: EndClassifier, samples: EndSamples, cfg: EndsConfig, seed: int = 1
) -> dict[str, float]:
    """The share of right answers of ``classifier`` on ``samples``, each asked twice: under
    a noisy estimate of its pose on the right end and on the wrong one (the rotation and
    translation noise of training; the true extents and colours).
    ``{"<category>/lying", "<category>/all", "lying", "all"}``, the last two over every
    category's instances; a category without lying instances has no ``/lying`` key."""
    rng = np.random.default_rng(seed)
    right = np.zeros((len(samples), 2), bool)
    for i in range(len(samples)):
        category = END_CATEGORIES[samples.category[i]]
        for turned in (False, True):
            R = samples.R[i] @ _turn_noise(rng, cfg)
            R = R @ LOOK_ALIKE if turned else R
            t = samples.t[i] + _shift_noise(rng, cfg)
            logit = classifier.turn_logit(
                category, samples.points[i], samples.colors[i], R, t, samples.size[i], seed=i
            )
            right[i, int(turned)] = (logit > 0) == turned
    scores: dict[str, float] = {}
    for k, name in enumerate(END_CATEGORIES):
        mine = samples.category == k
        if mine.any():
            scores[f"{name}/all"] = float(right[mine].mean())
        if (mine & samples.lying).any():
            scores[f"{name}/lying"] = float(right[mine & samples.lying].mean())
    scores["all"] = float(right.mean())
    if samples.lying.any():
        scores["lying"] = float(right[samples.lying].mean())
    return scores


def _check_resume(ckpt: dict, cfg: EndsConfig, path: Path) -> None:
    if ckpt.get("kind") != TRAIN_KIND:
        raise InputError(f"checkpoint {path}: not a cass train-ends checkpoint")
    theirs, mine = ckpt["config"], cfg.to_dict()
    diff = [k for k in mine if k not in _RESUME_MAY_CHANGE and theirs.get(k) != mine[k]]
    if diff:
        was = ", ".join(f"{k}={theirs.get(k)!r} (now {mine[k]!r})" for k in diff)
        raise InputError(
            f"checkpoint {path} was made with {was}; resume with the same config or use "
            "another --out"
        )


def train_ends(
    cfg: EndsConfig,
    roots: str | Path | Sequence[str | Path],
    out_dir: str | Path,
    resume: bool = False,
    progress=True,
) -> dict:
    """Train (or resume) the end network on the ``train_split`` of one dataset root or the
    union of several (each scored on its ``val_split`` too) and write the run folder
    (module doc). A resumed run must see as many training instances as it started with.

    Returns:
        ``{"iterations", "loss" (mean of the last log interval), "sec_per_it", "scores"}``.
    """
    from tqdm import tqdm

    out = Path(out_dir)
    latest = out / "checkpoint.pt"
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a directory")
    if not resume and latest.exists():
        raise InputError(f"--out {out} already holds a run; add --resume or use another --out")
    if resume and not latest.is_file():
        raise InputError(f"--resume: no checkpoint in {out}")
    device = select_device(cfg.device)
    torch.manual_seed(cfg.seed)
    roots = [roots] if isinstance(roots, str | Path) else list(roots)
    if cfg.cache_root and len(roots) > 1:
        raise InputError(
            f"ends config cache_root={cfg.cache_root!r} with {len(roots)} data roots: their "
            "caches would share file names; leave cache_root empty (each root keeps its own)"
        )
    cache = cfg.cache_root or None
    train, val = (
        EndSamples.concat(
            [
                load_end_samples(r, split, cfg.sample_points, cfg.workers, cache, progress)
                for r in roots
            ]
        )
        for split in (cfg.train_split, cfg.val_split)
    )
    out.mkdir(parents=True, exist_ok=True)
    net = EndNet(cfg.net).to(device)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda it: 0.1 if it >= cfg.decay_at else 1.0)
    batches = EndBatches(train, cfg)
    log = ScalarLog(out / "scalars.csv")
    start = 0
    if resume:
        ckpt = load_checkpoint(latest, map_location=device)
        _check_resume(ckpt, cfg, latest)
        if ckpt.get("train_instances", len(train)) != len(train):
            raise InputError(
                f"checkpoint {latest} was trained on {ckpt['train_instances']} instances, "
                f"--data {' '.join(map(str, roots))} has {len(train)}; resume with the same "
                "data or use another --out"
            )
        start = restore_run_state(ckpt, net, opt, sched, batches)
        log.truncate(start)
    atomic_write_text(out / "config.yaml", yaml.safe_dump(cfg.to_dict(), sort_keys=False))

    def save(done: int) -> None:
        save_checkpoint(
            latest,
            {
                "kind": TRAIN_KIND,
                **run_state(net, opt, sched, batches, done),
                "train_instances": len(train),
                "config": cfg.to_dict(),
                "git_commit": git_commit(),
            },
        )
        log.flush()

    loss_fn = torch.nn.BCEWithLogitsLoss()
    net.train()
    bar = tqdm(total=cfg.iterations, initial=start, desc="ends", unit="it", disable=not progress)
    total, count, t0, t_all = 0.0, 0, time.perf_counter(), time.perf_counter()
    last = float("nan")
    for it in range(start, cfg.iterations):
        x, category, turned = (v.to(device) for v in next(batches))
        loss = loss_fn(net(x, category), turned)
        if not torch.isfinite(loss):
            raise InputError(
                f"non-finite end-network loss at iteration {it}; the last good checkpoint is "
                f"{latest} (resume with --resume and a lower lr)"
            )
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        done = it + 1
        total, count = total + float(loss.detach()), count + 1
        bar.update(1)
        if done % cfg.log_every == 0 or done == cfg.iterations:
            last = total / count
            sec = (time.perf_counter() - t0) / count
            log.add(1, done, done, {"loss": last, "lr": sched.get_last_lr()[0], "sec_per_it": sec})
            bar.set_postfix(loss=f"{last:.3g}")
            total, count, t0 = 0.0, 0, time.perf_counter()
        if done % cfg.checkpoint_every == 0 or done == cfg.iterations:
            save(done)
    bar.close()
    n_run = cfg.iterations - start
    sec_per_it = (time.perf_counter() - t_all) / max(n_run, 1)
    export = out / "ends.pt"
    if n_run > 0 or not export.is_file():
        save_checkpoint(
            export,
            {
                "kind": KIND,
                "model": net.state_dict(),
                "net": cfg.net.to_dict(),
                "categories": list(END_CATEGORIES),
                "iterations": cfg.iterations,
                "git_commit": git_commit(),
            },
        )
    log.flush()
    log.plot_stage(1, out / "loss.png")
    scores = score_ends(EndClassifier.from_file(export, device), val, cfg)
    atomic_write_text(out / "ends_eval.json", json.dumps(scores, indent=2) + "\n")
    return {
        "iterations": cfg.iterations,
        "loss": last,
        "sec_per_it": sec_per_it,
        "scores": scores,
    }
