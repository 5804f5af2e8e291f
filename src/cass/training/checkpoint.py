"""Checkpoints: written atomically, holding everything an exact resume needs.

A checkpoint is a ``torch.save`` dict with the model and optimiser state, the scheduler,
the stage and iteration, every random generator's state, the data loader's position, the
resolved config, the git commit and the category list.
"""

from __future__ import annotations

import random
import subprocess
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from cass.atomic import atomic_write
from cass.errors import InputError

__all__ = [
    "save_checkpoint",
    "load_checkpoint",
    "rng_state",
    "set_rng_state",
    "git_commit",
    "check_compatible",
    "normalized_model_config",
    "describe_modules",
    "init_from_checkpoint",
]

FORMAT = "cass-checkpoint-v1"


def git_commit() -> str:
    """The commit of the cass source tree, or "unknown" outside a git checkout."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).parent,
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 else "unknown"


def rng_state() -> dict:
    """States of Python's, numpy's and torch's global generators (CUDA too when present)."""
    state = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    """Restore :func:`rng_state`'s generators (its tensors may have been loaded onto a GPU
    by ``map_location``; torch takes generator states as CPU byte tensors only)."""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"].cpu())
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([s.cpu() for s in state["cuda"]])


def run_state(model, optimizer, scheduler, batches, iteration: int) -> dict:
    """What a single-stage trainer (``train-ends``, ``train-segmenter``) needs to resume
    exactly: the weights, the optimiser and schedule, its batch sampler's
    ``state_dict()``, the generators and the iterations done."""
    return {
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict(),
        "batches": batches.state_dict(),
        "rng": rng_state(),
        "iteration": iteration,
    }


def restore_run_state(ckpt: dict, model, optimizer, scheduler, batches) -> int:
    """Load :func:`run_state`'s parts of ``ckpt`` into the objects; the iterations done."""
    model.load_state_dict(ckpt["model"])
    optimizer.load_state_dict(ckpt["optimizer"])
    scheduler.load_state_dict(ckpt["scheduler"])
    batches.load_state_dict(ckpt["batches"])
    set_rng_state(ckpt["rng"])
    return int(ckpt["iteration"])


def save_checkpoint(path: str | Path, payload: dict) -> None:
    """Write ``payload`` (plus the format tag) to ``path`` atomically."""
    data = {"format": FORMAT, **payload}
    atomic_write(path, lambda f: torch.save(data, f))


def load_checkpoint(path: str | Path, map_location="cpu") -> dict:
    """Read a checkpoint; a missing, truncated or foreign file raises InputError."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"checkpoint {p}: file not found")
    try:
        data = torch.load(p, map_location=map_location, weights_only=False)
    except Exception as exc:  # torch raises many types for a damaged file
        raise InputError(f"checkpoint {p}: not a readable checkpoint ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(f"checkpoint {p}: not a cass checkpoint (format {FORMAT} expected)")
    return data


def normalized_model_config(d: dict, path: str | Path = "checkpoint") -> dict:
    """A stored model config with the keys it predates filled with their defaults.

    Raises:
        InputError: naming ``path``, on a key or value this cass does not know (e.g. a
            checkpoint written by a newer version).
    """
    from cass.models import ModelConfig

    try:
        return ModelConfig.from_dict(d).to_dict()
    except InputError as exc:
        raise InputError(f"checkpoint {path}: {exc}") from None


def check_compatible(ckpt: dict, model_config: dict, categories: list[str], path) -> None:
    """Refuse a checkpoint made for another model configuration or category list."""
    theirs = normalized_model_config(ckpt.get("model_config", {}), path)
    diff = sorted(
        k for k in set(theirs) | set(model_config) if theirs.get(k) != model_config.get(k)
    )
    if diff:
        details = ", ".join(
            f"{k}: {theirs.get(k)!r} in the checkpoint, {model_config.get(k)!r} asked"
            for k in diff[:4]
        )
        raise InputError(f"checkpoint {path} was made for another model config ({details})")
    if list(ckpt.get("categories", [])) != list(categories):
        raise InputError(
            f"checkpoint {path} was made for categories {ckpt.get('categories')}, "
            f"this run uses {list(categories)}"
        )


def describe_modules(names: list[str], most: int = 4) -> str:
    """A short account of state-dict entries by module, for messages.

    Up to ``most`` modules are named (``"pose_head.rotation.6"``); more are counted per
    top-level module (``"geo_encoder (30 tensors)"``).
    """
    modules = sorted({n.rsplit(".", 1)[0] for n in names})
    if len(modules) <= most:
        return ", ".join(modules)
    tops: dict[str, int] = {}
    for n in names:
        top = n.split(".", 1)[0]
        tops[top] = tops.get(top, 0) + 1
    return ", ".join(f"{t} ({c} tensors)" for t, c in sorted(tops.items()))


def init_from_checkpoint(
    net: torch.nn.Module,
    path: str | Path,
    categories: list[str],
    skip: Sequence[str] = (),
) -> dict:
    """Warm start: copy every tensor of a checkpoint's model whose name and shape match.

    For fine-tuning a trained model with another loss or schedule, or starting a later
    stage from an earlier run's weights. A layer weight that the network names in
    ``net.appended_inputs(checkpoint's model config)`` (:meth:`CassNet.appended_inputs`:
    e.g. a dense head given per-pixel features, which go last) is *widened*: the
    checkpoint's columns come first and the new ones start at zero, so the layer computes
    what it did until training moves them. Tensors the checkpoint lacks or
    holds with another shape (e.g. a pose head with another rotation output) keep their
    initialisation, and so do those of the modules in ``skip`` (e.g. a pose head trained
    on other features, which is a poor start for new ones).

    Args:
        net: the network to fill (its current state is the fallback).
        path: a cass checkpoint (training checkpoint, ``stage<k>.pt``, ``model.pt``).
        categories: this run's category names; the checkpoint's must be the same.
        skip: module names (``pose_head``, ``pose_head.rotation``) whose tensors are not
            copied; each must name a module of ``net``.

    Returns:
        ``{"loaded": [names], "widened": [names], "skipped": [names]}``; ``loaded``
        includes the widened.

    Raises:
        InputError: on an unreadable file, another category list or an unknown ``skip``.
    """
    modules = dict(net.named_modules())
    unknown = [m for m in skip if m not in modules or not m]
    if unknown:
        top = sorted(n for n in modules if n and "." not in n)
        raise InputError(
            f"--init-skip {unknown[0]!r}: no such module; the network's are {', '.join(top)}"
        )
    ckpt = load_checkpoint(path)
    if list(ckpt.get("categories", [])) != list(categories):
        raise InputError(
            f"--init {path}: made for categories {ckpt.get('categories')}, this run uses "
            f"{list(categories)}"
        )
    theirs = ckpt.get("model")
    if not isinstance(theirs, dict):
        raise InputError(f"--init {path}: the checkpoint holds no 'model' weights")
    state = net.state_dict()
    appendable = set(_appended_inputs(net, ckpt, path))
    prefixes = tuple(f"{m}." for m in skip)
    copies: dict[str, torch.Tensor] = {}
    widened = []
    for k, v in state.items():
        if k not in theirs or k.startswith(prefixes):
            continue
        if theirs[k].shape == v.shape:
            copies[k] = theirs[k]
        elif k in appendable and _narrower_inputs(theirs[k], v):
            wide = torch.zeros_like(v)
            wide[:, : theirs[k].shape[1]] = theirs[k]
            copies[k] = wide
            widened.append(k)
    if not copies:
        raise InputError(f"--init {path}: no tensor matches this model in name and shape")
    state.update(copies)
    net.load_state_dict(state)
    loaded = list(copies)
    return {"loaded": loaded, "widened": widened, "skipped": sorted(set(state) - set(loaded))}


def _appended_inputs(net: torch.nn.Module, ckpt: dict, path: str | Path) -> list[str]:
    """The weights ``net`` may widen against the checkpoint's model config (none if it
    has no ``appended_inputs`` or the checkpoint no ``model_config``)."""
    if not hasattr(net, "appended_inputs") or "model_config" not in ckpt:
        return []
    from cass.models import ModelConfig

    old = ModelConfig.from_dict(normalized_model_config(ckpt["model_config"], path))
    return net.appended_inputs(old)


def _narrower_inputs(theirs: torch.Tensor, ours: torch.Tensor) -> bool:
    """Whether a layer weight differs from ours only by fewer input channels (dim 1)."""
    if theirs.ndim < 2 or theirs.ndim != ours.ndim or theirs.shape[1] >= ours.shape[1]:
        return False
    return theirs.shape[0] == ours.shape[0] and theirs.shape[2:] == ours.shape[2:]
