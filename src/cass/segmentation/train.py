"""The segmenter's training loop: AdamW, warm-up + cosine, atomic checkpoints, exact resume.

Two stages: the 2D network (:mod:`cass.segmentation.model`), then, unless
``category.enabled`` is false, the category network on its detections
(:mod:`cass.segmentation.category_train`). A run folder holds ``checkpoint.pt`` (the 2D
stage's full training state, written atomically every ``schedule.checkpoint_every``
iterations), ``category_checkpoint.pt`` (the second stage's), ``segmenter.pt`` (inference
only, both networks, see
:mod:`cass.segmentation.export`), ``config.yaml``, ``scalars.csv``, ``loss.png`` and, after
scoring, ``segmenter_eval.json`` / ``.md``. Resuming restores the weights, the optimiser,
the schedule, every generator and the batch position, so a killed run ends with the
weights of an uninterrupted one.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
import yaml

from cass.atomic import atomic_write_text
from cass.categories import NAMES
from cass.errors import InputError
from cass.segmentation.cache import load_cache
from cass.segmentation.category_net import CategoryRescorer
from cass.segmentation.category_samples import load_category_samples
from cass.segmentation.category_train import train_category
from cass.segmentation.config import SegmenterConfig, segmenter_config_to_dict
from cass.segmentation.data import SegBatches
from cass.segmentation.export import TRAIN_KIND, export_segmenter
from cass.segmentation.losses import segmentation_losses
from cass.segmentation.model import SegNet
from cass.training.checkpoint import (
    git_commit,
    load_checkpoint,
    restore_run_state,
    run_state,
    save_checkpoint,
)
from cass.training.logs import ScalarLog
from cass.training.trainer import select_device

__all__ = ["train_segmenter", "lr_factor", "score_run"]

_FIXED = ("model", "input")  # sections a resumed run must share with its checkpoint
CATEGORY_CHECKPOINT = "category_checkpoint.pt"  # the category stage's resumable state
CATEGORY_KIND = "segmenter-category"


def lr_factor(it: int, cfg: SegmenterConfig) -> float:
    """Learning-rate multiplier at iteration ``it``: linear warm-up, then cosine decay."""
    o, total = cfg.optim, max(cfg.schedule.iterations, 1)
    if it < o.warmup:
        return (it + 1) / o.warmup
    t = min((it - o.warmup) / max(total - o.warmup, 1), 1.0)
    return o.final_lr_scale + (1 - o.final_lr_scale) * 0.5 * (1 + math.cos(math.pi * t))


def _export_info(cfg: SegmenterConfig, iterations: int) -> dict:
    return {
        "net": cfg.model.to_dict(),
        "input": cfg.input.to_dict(),
        "post": cfg.post.to_dict(),
        "categories": list(NAMES[: cfg.model.num_classes]),
        "score_threshold": cfg.score_threshold,
        "git_commit": git_commit(),
        "iterations": int(iterations),
    }


def _check_resume(ckpt: dict, cfg: SegmenterConfig, path: Path) -> None:
    if ckpt.get("kind") != TRAIN_KIND:
        raise InputError(f"checkpoint {path}: not a cass train-segmenter checkpoint")
    mine = segmenter_config_to_dict(cfg)
    for section in _FIXED:
        theirs = ckpt["config"].get(section)
        if theirs != mine[section]:
            diff = sorted(k for k in mine[section] if theirs.get(k) != mine[section][k])
            raise InputError(
                f"checkpoint {path} was made with other {section} settings ({diff}); "
                "resume with the same config or use another --out"
            )


def train_segmenter(
    cfg: SegmenterConfig,
    out_dir: str | Path,
    resume: bool = False,
    progress: bool = True,
    step_hook: Callable[[int, dict], None] | None = None,
) -> dict:
    """Train (or resume) the segmenter and export ``segmenter.pt``.

    Args:
        cfg: the resolved configuration (``cfg.data.root`` must be set).
        out_dir: the run folder (module doc).
        resume: continue from ``out_dir/checkpoint.pt``.
        progress: show progress bars.
        step_hook: called with ``(iteration done, losses)`` after each iteration.

    Returns:
        ``{"iterations", "last" (mean losses of the last log interval), "sec_per_it"}``.
    """
    out = Path(out_dir)
    latest = out / "checkpoint.pt"
    if not cfg.data.root:
        raise InputError("no training data: give --data DIR (a NOCS-format tree)")
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a directory")
    if not resume and latest.exists():
        raise InputError(f"--out {out} already holds a run; add --resume or use another --out")
    if resume and not latest.is_file():
        raise InputError(f"--resume: no checkpoint in {out}")
    total = cfg.schedule.iterations
    if total < 1:
        raise InputError(f"schedule.iterations={total}: expected >= 1")
    out.mkdir(parents=True, exist_ok=True)

    device = select_device(cfg.device)
    random.seed(cfg.seed)
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    ckpt = None
    if resume:
        ckpt = load_checkpoint(latest, map_location=device)
        _check_resume(ckpt, cfg, latest)
    exported = out / "segmenter.pt"
    log = ScalarLog(out / "scalars.csv")
    atomic_write_text(
        out / "config.yaml", yaml.safe_dump(segmenter_config_to_dict(cfg), sort_keys=False)
    )
    last: dict[str, float] = {}
    t_all, n_all = time.perf_counter(), 0
    if ckpt is not None and int(ckpt["iteration"]) >= total:
        # the 2D stage is done: only the category stage may be left, which needs neither
        # the 2D network's training cache nor its optimiser
        net = SegNet(cfg.model)
        net.load_state_dict(ckpt["model"])
        trained = False
    else:
        net, last, n_all = _train_2d(cfg, out, ckpt, device, log, progress, step_hook)
        trained = True
    payload = {"model": net.state_dict(), **_export_info(cfg, total)}
    if trained or not exported.is_file():
        export_segmenter(exported, payload)
    if cfg.category.enabled:
        category = _category_stage(cfg, out, exported, device, resume, log, progress)
        export_segmenter(exported, {**payload, "category": category.to_dict()})
    log.flush()
    log.plot_stage(1, out / "loss.png")
    return {
        "iterations": total,
        "last": last,
        "sec_per_it": (time.perf_counter() - t_all) / max(n_all, 1),
    }


def _train_2d(
    cfg: SegmenterConfig, out: Path, ckpt: dict | None, device, log, progress: bool, step_hook
) -> tuple[SegNet, dict[str, float], int]:
    """The 2D network's stage, from scratch or from ``ckpt``: the trained network, the mean
    losses of the last log interval and the iterations run now."""
    from tqdm import tqdm

    latest = out / "checkpoint.pt"
    total = cfg.schedule.iterations
    cache = load_cache(
        cfg.data.root,
        cfg.data.train_split,
        cfg.input,
        cfg.model.out_stride,
        cfg.data.cache_root or None,
        progress=progress,
    )
    batches = SegBatches(
        cache,
        cfg.optim.batch_size,
        cfg.input,
        cfg.loss.sigma,
        cfg.seed,
        cfg.data.flip,
        cfg.data.color,
    )
    net = SegNet(cfg.model).to(device)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda it: lr_factor(it, cfg))
    start = 0
    if ckpt is not None:
        start = restore_run_state(ckpt, net, opt, sched, batches)
        log.truncate(start)

    def save(done: int) -> None:
        save_checkpoint(
            latest,
            {
                "kind": TRAIN_KIND,
                **run_state(net, opt, sched, batches, done),
                "config": segmenter_config_to_dict(cfg),
                "export": _export_info(cfg, done),
                "git_commit": git_commit(),
            },
        )
        log.flush()

    net.train()
    bar = tqdm(
        total=total,
        initial=min(start, total),
        desc="segmenter",
        unit="it",
        disable=not progress,
        dynamic_ncols=True,
    )
    sums: dict[str, float] = {}
    last: dict[str, float] = {}
    count, t0, n_all = 0, time.perf_counter(), 0
    for it in range(start, total):
        batch = {k: v.to(device) for k, v in next(batches).items()}
        losses = segmentation_losses(net(batch["input"]), batch, cfg.loss)
        if not torch.isfinite(losses["loss"]):
            values = {k: float(v) for k, v in losses.items()}
            raise InputError(
                f"non-finite segmenter loss at iteration {it}: {values}; the last good "
                f"checkpoint is {latest} (resume with --resume and a lower optim.lr)"
            )
        opt.zero_grad(set_to_none=True)
        losses["loss"].backward()
        if cfg.optim.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.optim.grad_clip)
        opt.step()
        sched.step()
        done = it + 1
        for k, v in losses.items():
            sums[k] = sums.get(k, 0.0) + float(v.detach())
        count += 1
        n_all += 1
        bar.update(1)
        if done % cfg.schedule.log_every == 0 or done == total:
            last = {k: v / count for k, v in sums.items()}
            last["lr"] = sched.get_last_lr()[0]
            last["sec_per_it"] = (time.perf_counter() - t0) / count
            log.add(1, done, done, last)
            bar.set_postfix({k: f"{v:.3g}" for k, v in last.items() if k != "lr"})
            sums, count, t0 = {}, 0, time.perf_counter()
        if cfg.schedule.eval_every and done % cfg.schedule.eval_every == 0 and done < total:
            scores = _validate(net, cfg, device)
            log.add(1, done, done, scores)
            net.train()
        if done % cfg.schedule.checkpoint_every == 0 or done == total:
            save(done)
        if step_hook is not None:
            step_hook(done, {k: float(v.detach()) for k, v in losses.items()})
    bar.close()
    return net, last, n_all


def _category_stage(
    cfg: SegmenterConfig, out: Path, exported: Path, device, resume: bool, log, progress: bool
) -> CategoryRescorer:
    """Train (or resume) the category network on the exported 2D network's detections of
    the train split (:mod:`cass.segmentation.category_train`)."""
    from cass.segmentation.segmenter import BuiltinSegmenter

    latest = out / CATEGORY_CHECKPOINT
    checkpoint = None
    if resume and latest.is_file():
        checkpoint = load_checkpoint(latest, map_location=device)
        if checkpoint.get("kind") != CATEGORY_KIND or checkpoint.get("config") != (
            mine := segmenter_config_to_dict(cfg)["category"]
        ):
            theirs = checkpoint.get("config") or {}
            diff = sorted(k for k in mine if theirs.get(k) != mine[k])
            raise InputError(
                f"checkpoint {latest} was made with other category settings ({diff}); "
                "resume with the same config or use another --out"
            )
    first = cfg.schedule.iterations  # the stage's rows are logged at steps first + done
    log.truncate(first + (int(checkpoint["iteration"]) if checkpoint else 0))
    seg2d = BuiltinSegmenter.from_checkpoint(exported, device=device)  # as inference sees it
    samples = load_category_samples(
        seg2d,
        cfg.data.root,
        cfg.data.train_split,
        cfg.category.sample_points,
        cfg.data.cache_root or None,
        progress=progress,
    )

    def save(state: dict) -> None:
        config = segmenter_config_to_dict(cfg)["category"]
        save_checkpoint(latest, {"kind": CATEGORY_KIND, **state, "config": config})
        log.flush()

    c = cfg.category
    net = train_category(
        samples,
        c,
        cfg.seed,
        device,
        checkpoint=checkpoint,
        save=save,
        log=lambda done, values: log.add(2, done, first + done, values),
        progress=progress,
    )
    return CategoryRescorer(net.cpu(), c.prob_weight, c.peak_weight)


def _validate(net: SegNet, cfg: SegmenterConfig, device) -> dict[str, float]:
    """AP50 / AP75 on ``data.val_split`` (first ``val_limit`` frames), for the scalar log."""
    from cass.segmentation.evaluate import evaluate_segmenter
    from cass.segmentation.segmenter import BuiltinSegmenter

    seg = BuiltinSegmenter(net, cfg.input, cfg.post, cfg.score_threshold, device)
    r = evaluate_segmenter(seg, cfg.data.root, cfg.data.val_split, cfg.data.val_limit or None)
    return {f"val/{k}": r["mean"][k] for k in ("AP50", "AP75")}


def score_run(
    out_dir: str | Path,
    root: str | Path,
    split: str,
    limit: int | None = None,
    device: str = "cpu",
    progress: bool = True,
) -> dict:
    """Score ``out_dir/segmenter.pt`` on a split; writes ``segmenter_eval.json`` / ``.md``."""
    from cass.segmentation.evaluate import evaluate_segmenter, write_report
    from cass.segmentation.segmenter import BuiltinSegmenter

    seg = BuiltinSegmenter.from_checkpoint(Path(out_dir) / "segmenter.pt", device=device)
    result = evaluate_segmenter(seg, root, split, limit, progress=progress)
    write_report(result, out_dir)
    return result
