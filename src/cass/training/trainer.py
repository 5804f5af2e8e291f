"""The three-stage CASS training loop: stages, optimiser, checkpoints, exact resume, DDP.

Stage 1 trains the VAE and the view-factorising RGB-D embedding, stage 2 the
pose-dependent feature extractors and the pose head with the VAE frozen, stage 3
fine-tunes everything (the paper's protocol). Each stage has its own Adam optimiser and
step decay. Checkpoints hold the full training state, so ``resume=True`` continues a
killed run and ends with exactly the weights of an uninterrupted one.
"""

from __future__ import annotations

import math
import os
import random
import time
from collections.abc import Callable, Sequence
from contextlib import nullcontext
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from cass.atomic import atomic_write_text
from cass.categories import by_id, resolve
from cass.errors import InputError
from cass.training import distributed
from cass.training.checkpoint import (
    check_compatible,
    describe_modules,
    git_commit,
    init_from_checkpoint,
    load_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from cass.training.config import TrainConfig, config_to_dict, parse_category_repeat
from cass.training.logs import ScalarLog

if TYPE_CHECKING:
    from cass.datasets.augment import AugmentConfig

__all__ = ["train", "TrainingError", "select_device", "build_model", "to_device"]

STAGES = (1, 2, 3)


class TrainingError(RuntimeError):
    """Training cannot go on (e.g. a non-finite loss); the message says where and why."""


def select_device(name: str, local_rank: int = 0) -> torch.device:
    """``auto`` -> CUDA (the local rank's GPU) when available, else CPU."""
    if name == "auto":
        name = f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise InputError(f"device={name!r}: CUDA is not available on this machine")
    return torch.device(name)


def build_model(cfg: TrainConfig):
    """The network of the config's preset with its ``model`` overrides applied (a CassNet,
    or the NOCS baseline with ``model.method=nocs``), and its config as a dict."""
    from cass.models import ModelConfig, build_net

    mcfg = ModelConfig.preset(cfg.model_preset).to_dict()
    mcfg.update(cfg.model)
    model_config = ModelConfig.from_dict(mcfg)
    return build_net(model_config), model_config.to_dict()


def to_device(batch: dict, device: torch.device) -> dict:
    """Move the tensors of a batch dict to ``device`` (other values stay as they are)."""
    return {
        k: v.to(device, non_blocking=True) if torch.is_tensor(v) else v for k, v in batch.items()
    }


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def build_instances(
    cfg: TrainConfig,
    model_config: dict,
    split: str,
    augment: AugmentConfig | None,
    info: distributed.DistInfo,
):
    """The split's InstanceDataset, with its decoded-instance cache built first (rank 0)."""
    import torch.distributed as dist

    from cass.datasets.instances import InstanceDataset, build_instance_cache

    d = cfg.data
    if info.is_main:
        build_instance_cache(d.root, split, progress=False)  # resumable; fast when complete
    if info.enabled:
        dist.barrier()
    cats = None if d.categories == "all" else [c.name for c in resolve(d.categories)]
    # point counts come from the model config, the single source of truth
    dataset = InstanceDataset(
        d.root,
        split,
        crop_size=d.crop_size,
        n_points=model_config["n_obs_points"],
        n_model_points=model_config["n_points"],
        augment=augment or False,
        categories=cats,
        resize=d.resize,
    )
    unknown = sorted(
        {int(c) for c in dataset.class_ids} - set(range(1, model_config["num_classes"] + 1))
    )
    if unknown:
        raise InputError(
            f"{d.root}/{split} holds class ids {unknown}, which the model "
            f"config (num_classes={model_config['num_classes']}) lacks"
        )
    return dataset


def oversample(
    instances,
    lying_repeat: int,
    category_repeat: str,
    categories: Sequence[str],
    info: distributed.DistInfo,
):
    """A view of ``instances`` in which some occur several times per epoch: those lying on
    their side (``y`` axis more than :data:`~cass.geometry.rest_pose.LYING_TILT_DEG` from
    the frame's table normal) ``lying_repeat`` times, those of the categories in
    ``category_repeat`` (:func:`~cass.training.config.parse_category_repeat`;
    ``categories``: the run's) that many times, and a lying instance of such a category
    the product. No repeats: ``instances`` itself. Both counts come checked from
    :class:`~cass.training.config.DataConfig`."""
    from cass.datasets.oversample import RepeatedItems
    from cass.geometry.rest_pose import LYING_TILT_DEG

    per_class = parse_category_repeat(category_repeat, categories)
    repeats = np.ones(len(instances), np.int64)
    lying = None
    if lying_repeat > 1:
        lying = instances.tilts() > LYING_TILT_DEG
        repeats[lying] *= lying_repeat
    for cid, count in per_class.items():
        repeats[instances.class_ids == cid] *= count
    if (repeats == 1).all():
        return instances
    view = RepeatedItems(instances, repeats)
    if info.is_main:
        if lying is not None:
            share = repeats[lying].sum() / len(view)
            print(
                f"data.lying_repeat={lying_repeat}: {int(lying.sum())} of {len(lying)} training "
                f"instances lie on their side and make {share:.0%} of the draws"
            )
        for cid, count in per_class.items():
            rows = instances.class_ids == cid
            print(
                f"data.category_repeat: {int(rows.sum())} {by_id(cid).name} instances "
                f"drawn {count}x make {repeats[rows].sum() / len(view):.0%} of the draws"
            )
    return view


def _build_loaders(cfg: TrainConfig, model_config: dict, info: distributed.DistInfo):
    from cass.training.loaders import StageLoaders

    d = cfg.data
    augment = cfg.augment if d.augment else None
    instances = build_instances(cfg, model_config, d.train_split, augment, info)
    cats = [c.name for c in resolve(d.categories)]
    instances = oversample(instances, d.lying_repeat, d.category_repeat, cats, info)
    return StageLoaders(cfg, model_config, instances, info)


class _Run:
    """State and helpers of one training run (one process; rank 0 writes files)."""

    def __init__(self, cfg: TrainConfig, out: Path, info: distributed.DistInfo, device):
        self.cfg, self.out, self.info, self.device = cfg, out, info, device
        self.categories = [c.name for c in resolve(cfg.data.categories)]
        self.log = ScalarLog(out / "scalars.csv")
        self.step = 0  # global iteration count over all stages
        self.init: str | None = None  # the --init checkpoint, recorded in every checkpoint
        self.init_skip: list[str] = []  # the modules --init did not copy

    @property
    def latest(self) -> Path:
        return self.out / "checkpoint.pt"

    def save(
        self,
        model,
        optimizer,
        scheduler,
        scaler,
        stage,
        iteration,
        loader,
        model_config,
        path: Path | None = None,
    ) -> None:
        if not self.info.is_main:
            return
        net = model.module if hasattr(model, "module") else model
        payload = {
            "model": net.state_dict(),
            "optimizer": optimizer.state_dict(),
            "scheduler": scheduler.state_dict(),
            "scaler": scaler.state_dict() if scaler is not None else None,
            "stage": stage,
            "iteration": iteration,
            "step": self.step,
            "rng": rng_state(),
            "loader": loader.state_dict(),
            "config": config_to_dict(self.cfg),
            "model_config": model_config,
            "categories": self.categories,
            "git_commit": git_commit(),
            "init": self.init,
            "init_skip": self.init_skip,
        }
        save_checkpoint(path or self.latest, payload)
        self.log.truncate(self.step)
        self.log.flush()


def _stage_optimizer(net, cfg: TrainConfig, stage: int):
    params = [p for m in net.stage_modules(stage) for p in m.parameters() if p.requires_grad]
    o = cfg.optim
    lr = o.lr * (o.stage3_lr_scale if stage == 3 else 1.0)
    decay_every = o.decay_every
    if stage == 2 and o.stage2_decay_every > 0:
        decay_every = o.stage2_decay_every
    optimizer = torch.optim.Adam(
        params, lr=lr, betas=(o.beta1, o.beta2), weight_decay=o.weight_decay
    )
    scheduler = torch.optim.lr_scheduler.StepLR(
        optimizer, step_size=decay_every, gamma=o.decay_gamma
    )
    return optimizer, scheduler


def _check_finite(losses: dict, info, stage: int, it: int, run: _Run) -> None:
    """Stop every rank when any rank's loss is not finite, before the weights change."""
    finite = torch.isfinite(losses["loss"].detach()).float()
    if distributed.all_reduce_mean(finite, info).item() < 1.0:
        values = {k: float(v.detach()) for k, v in losses.items()}
        raise TrainingError(
            f"non-finite loss at stage {stage}, iteration {it} (step {run.step}): {values}; "
            f"the last good checkpoint is {run.latest} (resume with --resume, e.g. with a "
            "lower optim.lr)"
        )


def _optimizer_step(loss, optimizer, scaler, grad_clip: float) -> None:
    """Backward, optional gradient clipping, and the step (with AMP's scaler on CUDA)."""
    optimizer.zero_grad(set_to_none=True)
    if scaler is not None:
        scaler.scale(loss).backward()
        scaler.unscale_(optimizer)
    else:
        loss.backward()
    if grad_clip > 0:
        params = [p for g in optimizer.param_groups for p in g["params"]]
        torch.nn.utils.clip_grad_norm_(params, grad_clip)
    if scaler is not None:
        scaler.step(optimizer)
        scaler.update()
    else:
        optimizer.step()


def train(
    cfg: TrainConfig,
    out_dir: str | Path,
    resume: bool = False,
    progress: bool = True,
    step_hook: Callable[[int], None] | None = None,
    validate_fn=None,
    init: str | Path | None = None,
    init_skip: Sequence[str] = (),
) -> dict:
    """Run (or resume) the three training stages.

    Args:
        cfg: the resolved configuration (``cfg.data.root`` must be set).
        out_dir: run folder: ``checkpoint.pt`` (latest), ``stage<k>.pt``, ``model.pt`` (final
            weights for inference), ``config.yaml``, ``scalars.csv``, ``loss_stage<k>.png``.
        resume: continue from ``out_dir/checkpoint.pt``.
        progress: show a progress bar.
        step_hook: called with the global step after each iteration (tests, time limits).
        validate_fn: ``(net, step) -> dict of scalars``, run every ``val_every`` iterations
            and at the end of each stage on rank 0 (see :func:`cass.training.validate`).
        init: a checkpoint to start a new run from (:func:`init_from_checkpoint`); stages
            given 0 iterations are skipped, so ``schedule.stage1=0`` trains the pose on a
            finished stage 1. Not with ``resume`` (the run's own checkpoint has the weights).
        init_skip: modules whose tensors ``init`` leaves at their initialisation.

    Returns:
        ``{"step": global steps done, "last": {name: value} of the last logged losses}``.
    """
    from tqdm import tqdm

    out = Path(out_dir)
    if not cfg.data.root:
        raise InputError("no training data: give --data DIR (a NOCS-format tree)")
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a directory")
    if not resume and (out / "checkpoint.pt").exists():
        raise InputError(f"--out {out} already holds a run; add --resume or use another --out")
    if resume and not (out / "checkpoint.pt").is_file():
        raise InputError(f"--resume: no checkpoint in {out}")
    if resume and init is not None:
        raise InputError("--init starts a new run; --resume continues one (give one of them)")
    if init_skip and init is None:
        raise InputError("--init-skip names modules not to copy from --init; give --init too")
    out.mkdir(parents=True, exist_ok=True)

    device = select_device(cfg.device, int(os.environ.get("LOCAL_RANK", 0)))
    info = distributed.init(device)
    if device.type == "cuda":
        torch.cuda.set_device(device)
    _seed_everything(cfg.seed + info.rank)
    if cfg.deterministic:
        torch.use_deterministic_algorithms(True, warn_only=True)
    run = _Run(cfg, out, info, device)
    net, model_config = build_model(cfg)
    if init is not None:
        warm = init_from_checkpoint(net, init, run.categories, init_skip)
        if info.is_main and warm["skipped"]:
            print(
                f"--init {init}: {len(warm['skipped'])} tensors keep their initialisation: "
                f"{describe_modules(warm['skipped'])}"
            )
        if info.is_main and warm["widened"]:
            print(
                f"--init {init}: {len(warm['widened'])} tensors widened, their new input "
                f"channels at zero: {describe_modules(warm['widened'])}"
            )
        run.init, run.init_skip = str(init), list(init_skip)
    net.to(device)
    loaders = _build_loaders(cfg, model_config, info)
    if info.is_main:
        import yaml

        atomic_write_text(out / "config.yaml", yaml.safe_dump(config_to_dict(cfg), sort_keys=False))

    start_stage, start_iter, ckpt = STAGES[0], 0, None
    if resume:
        ckpt = load_checkpoint(run.latest, map_location=device)
        check_compatible(ckpt, model_config, run.categories, run.latest)
        net.load_state_dict(ckpt["model"])
        start_stage, start_iter, run.step = ckpt["stage"], ckpt["iteration"], ckpt["step"]
        run.init, run.init_skip = ckpt.get("init"), list(ckpt.get("init_skip", []))
        loaders.for_stage(start_stage).load_state_dict(ckpt["loader"])
        run.log.truncate(run.step)

    use_amp = cfg.amp and device.type == "cuda"
    iterations = dict(zip(STAGES, cfg.stage_iterations(), strict=True))
    last: dict[str, float] = {}
    for stage in STAGES:
        total = iterations[stage]
        if stage < start_stage or total <= 0:
            continue
        net.set_stage(stage)
        loader = loaders.for_stage(stage)
        model = net
        if info.enabled:
            model = torch.nn.parallel.DistributedDataParallel(
                net,
                device_ids=[device.index] if device.type == "cuda" else None,
                find_unused_parameters=True,
            )
        optimizer, scheduler = _stage_optimizer(net, cfg, stage)
        scaler = torch.amp.GradScaler("cuda") if use_amp else None
        first = start_iter if stage == start_stage else 0
        if ckpt is not None and stage == start_stage:
            optimizer.load_state_dict(ckpt["optimizer"])
            scheduler.load_state_dict(ckpt["scheduler"])
            if scaler is not None and ckpt.get("scaler"):
                scaler.load_state_dict(ckpt["scaler"])
            set_rng_state(ckpt["rng"])
            ckpt = None
        if first >= total:
            continue
        bar = tqdm(
            total=total,
            initial=first,
            desc=f"stage {stage}",
            unit="it",
            disable=not (progress and info.is_main),
            dynamic_ncols=True,
        )
        sums: dict[str, float] = {}
        count, t0 = 0, time.perf_counter()
        for it in range(first, total):
            batch = to_device(next(loader), device)
            autocast = torch.autocast("cuda", dtype=torch.float16) if use_amp else nullcontext()
            with autocast:
                losses = model(batch, stage)
            loss = losses["loss"]
            _check_finite(losses, info, stage, it, run)
            _optimizer_step(loss, optimizer, scaler, cfg.optim.grad_clip)
            scheduler.step()
            run.step += 1
            for k, v in losses.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            count += 1
            bar.update(1)
            done = it + 1
            if done % cfg.schedule.log_every == 0 or done == total:
                last = {k: v / count for k, v in sums.items()}
                last["lr"] = scheduler.get_last_lr()[0]
                last["sec_per_it"] = (time.perf_counter() - t0) / count
                run.log.add(stage, done, run.step, last)
                bar.set_postfix({k: f"{v:.4g}" for k, v in last.items() if k != "lr"})
                sums, count, t0 = {}, 0, time.perf_counter()
            if (
                validate_fn is not None
                and info.is_main
                and (done % cfg.schedule.val_every == 0 or done == total)
            ):
                scores = validate_fn(net, run.step)
                run.log.add(stage, done, run.step, {f"val/{k}": v for k, v in scores.items()})
                net.set_stage(stage)  # validation switched to eval mode
            if done % cfg.schedule.checkpoint_every == 0 or done == total:
                run.save(model, optimizer, scheduler, scaler, stage, done, loader, model_config)
            if step_hook is not None:
                step_hook(run.step)
        bar.close()
        loader.close()  # its workers; a later next() restarts them where it stopped
        spread = distributed.parameter_spread(net, info)  # every rank takes part
        if info.enabled:
            run.log.add(stage, total, run.step, {"dist/param_spread": spread})
            if spread > 0:
                raise TrainingError(
                    f"DDP replicas diverged by {spread:g} at the end of stage {stage}"
                )
        if info.is_main:
            run.save(
                model,
                optimizer,
                scheduler,
                scaler,
                stage,
                total,
                loader,
                model_config,
                path=out / f"stage{stage}.pt",
            )
            run.log.plot_stage(stage, out / f"loss_stage{stage}.png")
    if info.is_main:
        save_checkpoint(
            out / "model.pt",
            {
                "model": net.state_dict(),
                "model_config": model_config,
                "categories": run.categories,
                "config": config_to_dict(cfg),
                "git_commit": git_commit(),
                "step": run.step,
                "init": run.init,
                "init_skip": run.init_skip,
            },
        )
    loaders.close()
    distributed.shutdown()
    return {"step": run.step, "last": {k: v for k, v in last.items() if math.isfinite(v)}}
