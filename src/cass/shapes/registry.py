"""Procedural instances by ``(category, seed)``, and disjoint train/val/test seed ranges.

``make_shape(category, seed)`` is a pure function: the same seed gives the same mesh,
bit for bit (for a given numpy version). Each split owns its own range of seeds,

    train: [0, 1e6)    val: [1e6, 2e6)    test: [2e6, 3e6)

so the test split only ever holds instances unseen in training, as in REAL275.
"""

from __future__ import annotations

import importlib

import numpy as np

from cass.categories import NAMES
from cass.errors import InputError
from cass.shapes.mesh import Shape

__all__ = [
    "SHAPE_CATEGORIES",
    "SPLITS",
    "SEEDS_PER_SPLIT",
    "check_category",
    "check_seed",
    "make_shape",
    "make_shapes",
    "instance_seeds",
    "instance_name",
    "seed_of",
    "split_of_seed",
]

#: Categories with a procedural generator: the six NOCS ones and scene distractors.
SHAPE_CATEGORIES: tuple[str, ...] = NAMES + ("distractor",)
SPLITS: tuple[str, ...] = ("train", "val", "test")
SEEDS_PER_SPLIT = 1_000_000

_MODULES = {name: f"cass.shapes.{name}" for name in NAMES}
_MODULES["distractor"] = "cass.shapes.distractors"
# Decorrelates categories: seed 7 of a mug and seed 7 of a bowl share no random stream.
_SALT = {name: i + 1 for i, name in enumerate(SHAPE_CATEGORIES)}


def check_category(category: str) -> str:
    """Return the normalised category name, or raise :class:`InputError` naming the options."""
    if isinstance(category, str):
        name = category.strip().lower()
        if name in _MODULES:
            return name
    raise InputError(
        f"unknown category {category!r}; expected one of {', '.join(SHAPE_CATEGORIES)}"
    )


def check_seed(seed, name: str = "seed") -> int:
    """Return ``seed`` as an int, or raise :class:`InputError` unless it is an integer >= 0."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise InputError(f"{name} must be a non-negative integer, got {seed!r}")
    if seed < 0:
        raise InputError(f"{name} must be a non-negative integer, got {seed}")
    return int(seed)


def _check_split(split: str) -> str:
    if split not in SPLITS:
        raise InputError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    return split


def instance_name(seed: int) -> str:
    """The instance id of a procedural shape: ``"seed00042"``."""
    return f"seed{check_seed(seed):05d}"


def seed_of(instance: str) -> int:
    """Inverse of :func:`instance_name`: ``"seed00042"`` -> 42."""
    if not (isinstance(instance, str) and instance.startswith("seed") and instance[4:].isdigit()):
        raise InputError(f"instance {instance!r} is not a procedural id; expected 'seed<digits>'")
    return int(instance[4:])


def make_shape(category: str, seed: int) -> Shape:
    """Generate procedural instance ``seed`` of ``category``.

    Args:
        category: one of :data:`SHAPE_CATEGORIES` (``"bottle"`` ... ``"mug"``, ``"distractor"``).
        seed: non-negative integer; see :func:`instance_seeds` for the split ranges.

    Returns:
        A closed, coloured :class:`Shape` in the category's canonical frame, centred on its
        tight box, in metres. ``meta`` holds the generator parameters and
        ``meta["components"]`` the face range of every closed piece.

    Raises:
        InputError: unknown category or negative / non-integer seed.
    """
    category = check_category(category)
    seed = check_seed(seed)
    module = importlib.import_module(_MODULES[category])
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_SALT[category],)))
    builder, meta = module.generate(rng)
    meta = {"generator": category, "seed": seed, "split": split_of_seed(seed), **meta}
    return builder.build(category, instance_name(seed), meta)


def instance_seeds(split: str, n: int, start: int = 0) -> np.ndarray:
    """Seeds of ``n`` instances of a split: ``offset(split) + start + arange(n)``.

    Args:
        split: ``"train"``, ``"val"`` or ``"test"``.
        n: number of instances, > 0.
        start: index of the first instance within the split, >= 0.

    Returns:
        ``(n,)`` int64 seeds, all inside the split's own range.

    Raises:
        InputError: unknown split, ``n <= 0``, ``start < 0``, or a range past the split's
            :data:`SEEDS_PER_SPLIT` seeds.
    """
    _check_split(split)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0:
        raise InputError(f"n (number of instances) must be a positive integer, got {n!r}")
    start = check_seed(start, "start")
    if start + n > SEEDS_PER_SPLIT:
        raise InputError(
            f"instances [{start}, {start + n}) exceed the {SEEDS_PER_SPLIT} seeds of split "
            f"{split!r}"
        )
    return SPLITS.index(split) * SEEDS_PER_SPLIT + start + np.arange(n, dtype=np.int64)


def split_of_seed(seed: int) -> str | None:
    """The split whose range holds ``seed`` (``None`` past the last range)."""
    i = check_seed(seed) // SEEDS_PER_SPLIT
    return SPLITS[i] if i < len(SPLITS) else None


def make_shapes(category: str, split: str = "train", n: int = 1, start: int = 0) -> list[Shape]:
    """``[make_shape(category, s) for s in instance_seeds(split, n, start)]``."""
    category = check_category(category)
    return [make_shape(category, int(s)) for s in instance_seeds(split, n, start)]
