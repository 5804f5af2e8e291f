"""Configuration of ``cass train-segmenter``: typed sections, a YAML preset, overrides.

``load_segmenter_config(path, overrides)`` reads ``configs/segmenter.yaml`` (or the
defaults) and applies ``section.key=value`` overrides (``optim.lr=1e-3``,
``model.widths=[16,32,48,64,96]``); unknown keys are errors naming the key. Sections:
``model`` (:class:`~cass.segmentation.model.NetConfig`), ``category``
(:class:`~cass.segmentation.category_train.CategoryConfig`), ``input``
(:class:`~cass.segmentation.inputs.InputConfig`), ``post``
(:class:`~cass.segmentation.postprocess.PostConfig`), ``data``, ``loss``, ``optim``,
``schedule``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from cass.errors import InputError
from cass.segmentation.category_train import CategoryConfig
from cass.segmentation.inputs import InputConfig
from cass.segmentation.model import NetConfig
from cass.segmentation.postprocess import PostConfig
from cass.training.config import _coerce, override_targets, read_yaml_mapping

__all__ = [
    "SegDataConfig",
    "SegLossConfig",
    "SegOptimConfig",
    "SegScheduleConfig",
    "SegmenterConfig",
    "load_segmenter_config",
    "segmenter_config_to_dict",
    "segmenter_config_from_dict",
]


@dataclass
class SegDataConfig:
    """Data and augmentation.

    Attributes:
        root: dataset root (set by ``--data``).
        train_split: the split trained on.
        eval_split: the split scored at the end of training.
        eval_limit: frames scored (0: all).
        val_split: the split scored every ``schedule.eval_every`` iterations.
        val_limit: frames scored there (0: all).
        cache_root: where the downscaled cache lives ("": ``<root>/cache``).
        flip: random horizontal flips.
        color: colour jitter (ranges of :class:`cass.datasets.augment.AugmentConfig`).
    """

    root: str = ""
    train_split: str = "train"
    eval_split: str = "test"
    eval_limit: int = 0
    val_split: str = "val"
    val_limit: int = 50
    cache_root: str = ""
    flip: bool = True
    color: bool = True


@dataclass
class SegLossConfig:
    """Loss weights (Panoptic-DeepLab's structure).

    Attributes:
        semantic: weight of the pixel cross-entropy.
        foreground_weight: cross-entropy weight of object pixels relative to background.
        center: weight of the heatmap MSE.
        offset: weight of the offset L1 (head pixels) over object pixels.
        sigma: standard deviation of the centre Gaussians, head pixels.
    """

    semantic: float = 1.0
    foreground_weight: float = 3.0
    center: float = 200.0
    offset: float = 0.1
    sigma: float = 1.5


@dataclass
class SegOptimConfig:
    """AdamW with a linear warm-up and a cosine decay to ``lr * final_lr_scale``."""

    lr: float = 2e-3
    weight_decay: float = 1e-4
    batch_size: int = 8
    warmup: int = 100
    final_lr_scale: float = 0.05
    grad_clip: float = 5.0  # 0: off


@dataclass
class SegScheduleConfig:
    """Iterations and how often to log, checkpoint and score the val split (0: never)."""

    iterations: int = 4000
    log_every: int = 25
    checkpoint_every: int = 200
    eval_every: int = 0


@dataclass
class SegmenterConfig:
    """Everything a segmenter training run depends on."""

    model: NetConfig = field(default_factory=NetConfig)
    input: InputConfig = field(default_factory=InputConfig)
    post: PostConfig = field(default_factory=PostConfig)
    data: SegDataConfig = field(default_factory=SegDataConfig)
    loss: SegLossConfig = field(default_factory=SegLossConfig)
    optim: SegOptimConfig = field(default_factory=SegOptimConfig)
    schedule: SegScheduleConfig = field(default_factory=SegScheduleConfig)
    category: CategoryConfig = field(default_factory=CategoryConfig)
    score_threshold: float = 0.3
    seed: int = 0
    device: str = "auto"  # auto | cpu | cuda | cuda:N


_SECTIONS = {
    "model": NetConfig,
    "input": InputConfig,
    "post": PostConfig,
    "data": SegDataConfig,
    "loss": SegLossConfig,
    "optim": SegOptimConfig,
    "schedule": SegScheduleConfig,
    "category": CategoryConfig,
}


def segmenter_config_to_dict(cfg: SegmenterConfig) -> dict:
    """Plain nested dict (tuples as lists): YAML, JSON and checkpoint friendly."""
    d = dataclasses.asdict(cfg)
    d["model"] = cfg.model.to_dict()
    return d


def _section(cls, values: dict, source: str, name: str):
    if not isinstance(values, dict):
        raise InputError(f"{source}: section {name!r} must be a mapping")
    defaults = cls()
    names = {f.name for f in dataclasses.fields(cls)}
    kwargs = {}
    for k, v in values.items():
        if k not in names:
            raise InputError(f"{source}: unknown key {name}.{k}; expected one of {sorted(names)}")
        current = getattr(defaults, k)
        if isinstance(current, tuple):
            v = yaml.safe_load(v) if isinstance(v, str) else v
            if not isinstance(v, (list, tuple)) or not all(
                isinstance(x, int) and not isinstance(x, bool) for x in v
            ):
                raise InputError(f"{source}: {name}.{k}={v!r}: expected a list of integers")
            kwargs[k] = tuple(v)
        else:
            kwargs[k] = _coerce(v, current, f"{name}.{k}")
    return cls(**kwargs)


def segmenter_config_from_dict(d: dict, source: str = "config") -> SegmenterConfig:
    """Build a :class:`SegmenterConfig` from a nested dict; unknown keys raise InputError."""
    cfg = SegmenterConfig()
    top = {f.name for f in dataclasses.fields(SegmenterConfig)}
    for key, value in (d or {}).items():
        if key in _SECTIONS:
            setattr(cfg, key, _section(_SECTIONS[key], value, source, key))
        elif key in top:
            setattr(cfg, key, _coerce(value, getattr(cfg, key), key))
        else:
            raise InputError(f"{source}: unknown key {key!r}; expected one of {sorted(top)}")
    return cfg


def load_segmenter_config(
    path: str | Path | None, overrides: list[str] | None = None
) -> SegmenterConfig:
    """Read a YAML preset (or the defaults when ``path`` is None) and apply overrides."""
    d = read_yaml_mapping(path)
    d = segmenter_config_to_dict(segmenter_config_from_dict(d, str(path or "defaults")))
    for node, leaf, raw, key, item in override_targets(d, overrides):
        if leaf not in node:
            raise InputError(f"override {item!r}: unknown key {key!r}")
        node[leaf] = raw
    return segmenter_config_from_dict(d, "overrides")
