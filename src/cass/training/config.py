"""Typed training configuration: YAML presets, command-line overrides, plain-dict round trip.

A config is a tree of dataclasses. ``load_config(path, overrides)`` reads a YAML preset
(``configs/tiny.yaml``, ``cpu.yaml``, ``paper.yaml``) and applies ``section.key=value``
overrides, so every value can be changed from the command line; unknown keys are errors
that name the key. The resolved config is saved in every checkpoint and run folder.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from cass.categories import by_name, resolve
from cass.datasets.augment import AugmentConfig
from cass.errors import InputError

__all__ = [
    "DataConfig",
    "parse_category_repeat",
    "OptimConfig",
    "ScheduleConfig",
    "TrainConfig",
    "load_config",
    "apply_overrides",
    "config_to_dict",
    "config_from_dict",
]


def parse_category_repeat(spec: str, categories: Sequence[str]) -> dict[int, int]:
    """``data.category_repeat``, e.g. ``"camera:2,mug:2"``, as ``{class id: repeats}``.

    Raises:
        InputError: on a malformed entry, an unknown category or one the run does not
            train (``categories``), or a count that is not an integer >= 1.
    """
    key = f"config data.category_repeat={spec!r}"
    out: dict[int, int] = {}
    for entry in (e.strip() for e in str(spec).split(",")):
        if not entry:
            continue
        name, sep, count = entry.partition(":")
        if not sep or not count.strip().isdigit() or int(count) < 1:
            raise InputError(f"{key}: expected 'category:count' entries, count >= 1; got {entry!r}")
        try:
            cat = by_name(name)
        except InputError as exc:
            raise InputError(f"{key}: {exc}") from None
        if cat.name not in categories:
            raise InputError(f"{key}: {cat.name} is not among data.categories {list(categories)}")
        out[cat.id] = int(count)
    return out


@dataclass
class DataConfig:
    """Where the data comes from and how batches are made."""

    root: str = ""  # dataset root (set by --data)
    train_split: str = "train"
    val_split: str = "val"
    categories: str = "all"
    crop_size: int = 128
    # resize every crop to crop_size (true), or keep the frame's pixels of a box that fits
    # in crop_size, the paper's unresized crops (false; cass.datasets.item.InputSpec.resize)
    resize: bool = True
    shapes_per_category: int = 200  # canonical training shapes (train-split seeds)
    rgbd_per_batch: int = 4  # the rest of the batch are canonical 3D shapes
    # stage 1's mix: "fixed" (rgbd_per_batch instances in every batch) or "random" (each
    # place an instance with probability rgbd_per_batch / batch_size, the paper's)
    mixing: str = "fixed"
    # instances per step in stages 2 and 3 (0: stage 1's loader serves every stage, its
    # shapes unused in stage 2); stage 3 adds batch_size - rgbd_per_batch shapes for L_CASS
    pose_batch: int = 0
    lying_repeat: int = 1  # draw instances lying on their side this many times per epoch
    category_repeat: str = ""  # e.g. "camera:2,mug:2": those categories' instances drawn 2x
    augment: bool = True  # master switch; the `augment` section picks the transforms
    num_workers: int = 0
    val_instances: int = 200  # instances scored at each validation (0: all)

    def __post_init__(self) -> None:  # bad values fail here, before any data is read
        if self.mixing not in ("fixed", "random"):
            raise InputError(f"config data.mixing={self.mixing!r}: expected 'fixed' or 'random'")
        p = self.pose_batch
        if isinstance(p, bool) or not isinstance(p, int) or p < 0:
            raise InputError(f"config data.pose_batch={p!r}: expected an integer >= 0")
        if self.mixing == "random" and p == 0:
            raise InputError(
                "config data.mixing=random: a random batch may hold no instance, so the pose "
                "stages need their own loader; set data.pose_batch (the paper: 8)"
            )
        r = self.lying_repeat
        if isinstance(r, bool) or not isinstance(r, int) or r < 1:
            raise InputError(f"config data.lying_repeat={r!r}: expected an integer >= 1")
        if self.category_repeat:
            parse_category_repeat(self.category_repeat, [c.name for c in resolve(self.categories)])


@dataclass
class OptimConfig:
    """Adam with a step decay, as in the paper."""

    lr: float = 1e-4
    beta1: float = 0.9
    beta2: float = 0.999
    weight_decay: float = 1e-6
    decay_every: int = 40000  # iterations; the learning rate is multiplied by decay_gamma
    stage2_decay_every: int = 0  # stage 2's own decay period (0: decay_every)
    decay_gamma: float = 0.1
    grad_clip: float = 0.0  # 0: off
    stage3_lr_scale: float = 0.1  # stage 3 fine-tunes at lr * this (1.0 degraded shapes)

    def __post_init__(self) -> None:
        if self.decay_every < 1:
            raise InputError(f"optim.decay_every={self.decay_every}: expected >= 1 iteration")
        if self.stage2_decay_every < 0:
            raise InputError(
                f"optim.stage2_decay_every={self.stage2_decay_every}: expected >= 1 "
                "iteration, or 0 for optim.decay_every"
            )


@dataclass
class ScheduleConfig:
    """Iterations per stage and how often to log, validate and checkpoint."""

    stage1: int = 80000  # VAE + view-factorising RGB-D embedding
    stage2: int = 80000  # pose-dependent features + pose head, VAE frozen
    stage3: int = 40000  # everything, fine-tuned
    batch_size: int = 8
    log_every: int = 50
    val_every: int = 5000
    checkpoint_every: int = 1000


@dataclass
class TrainConfig:
    """Everything a training run depends on."""

    model: dict = field(default_factory=dict)  # cass.models.ModelConfig fields
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    # training augmentation, cass.datasets.augment.AugmentConfig fields (used when
    # data.augment is true), e.g. --set augment.color=false
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    model_preset: str = "cpu"
    seed: int = 0
    device: str = "auto"  # auto | cpu | cuda | cuda:N
    amp: bool = True  # mixed precision on CUDA (ignored on CPU)
    deterministic: bool = False  # torch deterministic algorithms (slower on CUDA)

    def stage_iterations(self) -> tuple[int, int, int]:
        s = self.schedule
        return (s.stage1, s.stage2, s.stage3)


_SECTIONS = {
    "data": DataConfig,
    "optim": OptimConfig,
    "schedule": ScheduleConfig,
    "augment": AugmentConfig,
}


def config_to_dict(cfg: TrainConfig) -> dict:
    """Plain nested dict (YAML/JSON/checkpoint friendly)."""
    return dataclasses.asdict(cfg)


def _coerce(value, current, key: str):
    """Convert an override string (or YAML value) to the type of the current value."""
    if isinstance(value, str) and isinstance(current, float):
        try:  # YAML 1.1 reads "3e-4" as a string
            return float(value)
        except ValueError:
            raise InputError(f"config {key}={value!r}: expected a number") from None
    if isinstance(value, str) and not isinstance(current, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError:
            raise InputError(f"config {key}={value!r}: not a valid value") from None
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise InputError(f"config {key}={value!r}: expected true or false")
        return value
    if isinstance(current, int) and not isinstance(current, bool):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int) or isinstance(value, bool):
            raise InputError(f"config {key}={value!r}: expected an integer")
        return value
    if isinstance(current, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"config {key}={value!r}: expected a number")
        return float(value)
    if isinstance(current, str):
        return str(value)
    return value


def _parse_scalar(raw: str):
    """``"3e-4"`` -> 3e-4, ``"12"`` -> 12, ``"true"`` -> True, ``"[1, 2]"`` -> [1, 2]."""
    for kind in (int, float):
        try:
            return kind(raw)
        except ValueError:
            pass
    try:
        return yaml.safe_load(raw)
    except yaml.YAMLError:
        raise InputError(f"config value {raw!r}: not a valid value") from None


def config_from_dict(d: dict, source: str = "config") -> TrainConfig:
    """Build a :class:`TrainConfig` from a nested dict; unknown keys raise InputError."""
    cfg = TrainConfig()
    for key, value in (d or {}).items():
        if key in _SECTIONS:
            if not isinstance(value, dict):
                raise InputError(f"{source}: section {key!r} must be a mapping")
            section = getattr(cfg, key)
            names = {f.name for f in dataclasses.fields(section)}
            values = {}
            for k, v in value.items():
                if k not in names:
                    raise InputError(
                        f"{source}: unknown key {key}.{k}; expected one of {sorted(names)}"
                    )
                values[k] = _coerce(v, getattr(section, k), f"{key}.{k}")
            # replace() also builds frozen sections (augment) and runs their checks
            setattr(cfg, key, dataclasses.replace(section, **values))
        elif key == "model":
            if not isinstance(value, dict):
                raise InputError(f"{source}: section 'model' must be a mapping")
            cfg.model = dict(value)
        elif key in {f.name for f in dataclasses.fields(TrainConfig)}:
            setattr(cfg, key, _coerce(value, getattr(cfg, key), key))
        else:
            raise InputError(f"{source}: unknown key {key!r}")
    return cfg


def read_yaml_mapping(path: str | Path | None) -> dict:
    """The top-level mapping of a YAML preset (``{}`` for ``None``); errors name the file."""
    if path is None:
        return {}
    p = Path(path)
    if not p.is_file():
        raise InputError(f"--config {p}: file not found")
    try:
        d = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as exc:
        raise InputError(f"{p}: not valid YAML ({exc})") from None
    if not isinstance(d, dict):
        raise InputError(f"{p}: expected a mapping at the top level")
    return d


def override_targets(d: dict, overrides: list[str] | None):
    """Walk ``section.key=value`` strings through the nested dict ``d``.

    Yields ``(node, leaf, raw, key, item)``: the dict holding the key, its last name, the
    raw string value, the dotted key and the whole override, for the caller to check and
    set. An override without ``=`` or through an unknown section raises InputError.
    """
    for item in overrides or []:
        if "=" not in item:
            raise InputError(f"override {item!r}: expected key=value, e.g. optim.lr=3e-4")
        key, raw = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        node = d
        for p in parts[:-1]:
            if not isinstance(node.get(p), dict):
                raise InputError(f"override {item!r}: unknown section {p!r}")
            node = node[p]
        yield node, parts[-1], raw, key, item


def apply_overrides(cfg: TrainConfig, overrides: list[str]) -> TrainConfig:
    """Apply ``section.key=value`` strings (``model.latent_dim=128``, ``seed=3``)."""
    d = config_to_dict(cfg)
    for node, leaf, raw, key, item in override_targets(d, overrides):
        if key.split(".")[0] == "model":
            node[leaf] = _parse_scalar(raw)  # checked by ModelConfig.from_dict
        elif leaf not in node:
            raise InputError(f"override {item!r}: unknown key {key!r}")
        else:
            node[leaf] = _coerce(raw, node[leaf], key)
    return config_from_dict(d, "overrides")


def load_config(path: str | Path | None, overrides: list[str] | None = None) -> TrainConfig:
    """Read a YAML preset (or the defaults when ``path`` is None) and apply overrides."""
    d = read_yaml_mapping(path)
    return apply_overrides(config_from_dict(d, str(path or "defaults")), overrides or [])
