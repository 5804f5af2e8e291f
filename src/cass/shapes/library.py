"""Where scenes get their object instances: procedural generators or a folder of user models.

Both sources answer the same four questions, so scene code does not care which it has::

    source.categories()                    -> names it can provide
    source.instances(category, split)      -> instance ids
    source.load(category, instance)        -> Shape
    source.draw(category, rng, split)      -> a random Shape of that split

:class:`ModelDirectory` reads a folder of meshes in any of these layouts, mixed freely:

- ShapeNetCore: ``<root>/<synset>/<model_id>/models/model_normalized.obj`` (or the v1 /
  NOCS ``obj_models`` copy ``.../<model_id>/model.obj``); sized at random within the
  category's typical range (ShapeNet models are unit-normalised) unless told otherwise;
- per-category folders: ``<root>/<category>/<anything>.{obj,ply,stl,glb,gltf,off}``;
- NOCS real models: ``<category>_<name>_norm.obj`` with the metric ``<...>_norm.txt``;
- a user category: ``<root>/<new_category>/...`` (a lower-case folder name).

A folder named ``train``, ``val``, ``test``, ``real_train`` or ``real_test`` on a model's
path puts it in that split (``real_*`` -> ``train`` / ``test``); other models are split
80/10/10 by a hash of their id, so the assignment is stable and the splits disjoint.
Metric sizes can also be given in ``<root>/sizes.json``: ``{"<category>/<instance>":
longest_extent_m or [sx, sy, sz]}``.
"""

from __future__ import annotations

import json
import os
import re
import zlib
from collections import OrderedDict
from pathlib import Path

import numpy as np

from cass.categories import CATEGORIES, NAMES
from cass.errors import InputError
from cass.shapes.importer import MESH_EXTENSIONS, load_mesh
from cass.shapes.mesh import Shape
from cass.shapes.registry import (
    SEEDS_PER_SPLIT,
    SHAPE_CATEGORIES,
    SPLITS,
    check_category,
    instance_name,
    instance_seeds,
    make_shape,
    seed_of,
)

__all__ = ["ProceduralSource", "ModelDirectory", "hash_split"]

_SYNSETS = {c.synset: c.name for c in CATEGORIES}
_USER_CATEGORY = re.compile(r"^[a-z][a-z0-9_\-]*$")
_SPLIT_DIRS = {
    "train": "train",
    "val": "val",
    "test": "test",
    "real_train": "train",
    "real_test": "test",
}


def _check_split(split: str | None) -> str | None:
    if split is not None and split not in SPLITS:
        raise InputError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)} or None")
    return split


def hash_split(key: str, fractions=(0.8, 0.1, 0.1)) -> str:
    """Stable split of an instance id: ``train`` / ``val`` / ``test`` by a CRC32 of ``key``."""
    x = (zlib.crc32(key.encode()) % 10_000) / 10_000
    cum = np.cumsum(fractions) / np.sum(fractions)
    return SPLITS[int(np.searchsorted(cum, x, side="right"))]


class ProceduralSource:
    """Procedural instances from :func:`cass.shapes.make_shape` (an unbounded supply)."""

    def categories(self) -> tuple[str, ...]:
        """All procedural categories, distractors included."""
        return SHAPE_CATEGORIES

    def instances(
        self, category: str, split: str = "train", n: int = 100, start: int = 0
    ) -> list[str]:
        """Ids of ``n`` instances of the split (``"seed00042"``, ...)."""
        check_category(category)
        return [instance_name(int(s)) for s in instance_seeds(split, n, start)]

    def load(self, category: str, instance: str) -> Shape:
        """The instance with id ``instance`` (``"seed<digits>"``)."""
        return make_shape(category, seed_of(instance))

    def draw(self, category: str, rng: np.random.Generator, split: str | None = "train") -> Shape:
        """A random instance of the split (any split's seeds when ``split`` is None)."""
        _check_split(split)
        if split is None:
            seed = int(rng.integers(0, len(SPLITS) * SEEDS_PER_SPLIT))
        else:
            seed = int(instance_seeds(split, 1, int(rng.integers(0, SEEDS_PER_SPLIT)))[0])
        return make_shape(category, seed)


class ModelDirectory:
    """User meshes under a folder, indexed by category, instance id and split.

    Args:
        root: the folder to scan (recursively).
        size: metric size for every model (see :func:`~cass.shapes.importer.load_mesh`);
            ``None`` (default) uses ``sizes.json``, NOCS ``_norm.txt`` extents, a random
            typical size for ShapeNet models, else the files' own units.
        size_mode: what ``size`` measures (``"longest"``, ``"diagonal"``, ...).
        up: up axis of the files (``"y"`` for ShapeNet / NOCS).
        cache: number of loaded shapes kept in memory.

    Raises:
        InputError: ``root`` is not a folder, or holds no mesh of a known category.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        size: float | str | None = None,
        size_mode: str = "longest",
        up: str = "y",
        cache: int = 64,
    ) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise InputError(f"model directory {str(self.root)!r}: not a folder")
        self.size, self.size_mode, self.up = size, size_mode, up
        self._cache: OrderedDict[tuple[str, str], Shape] = OrderedDict()
        self._cache_size = max(int(cache), 0)
        self._sizes = self._read_sizes()
        # category -> instance -> (path, split, is_shapenet)
        self._index: dict[str, dict[str, tuple[Path, str, bool]]] = {}
        self._scan()
        if not self._index:
            raise InputError(
                f"model directory {str(self.root)!r}: no meshes ({', '.join(MESH_EXTENSIONS)}) "
                "found under ShapeNet synset folders, category folders or <category>_*.obj names"
            )

    def _read_sizes(self) -> dict:
        path = self.root / "sizes.json"
        if not path.is_file():
            return {}
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"{path}: cannot read ({exc}); expected a JSON object") from None
        if not isinstance(data, dict):
            raise InputError(f"{path}: expected a JSON object {{'<category>/<instance>': size}}")
        return data

    def _classify(self, rel: Path) -> tuple[str, str, str, bool] | None:
        """``(category, instance, split, shapenet)`` of a mesh path relative to the root."""
        parts = rel.parts
        split = next((_SPLIT_DIRS[p] for p in parts[:-1] if p in _SPLIT_DIRS), None)
        for i, p in enumerate(parts[:-1]):
            if p in _SYNSETS and i + 1 < len(parts) - 1:
                name = parts[-1]
                if name not in ("model_normalized.obj", "model.obj"):
                    return None
                return _SYNSETS[p], parts[i + 1], split, True
        stem = Path(parts[-1]).stem
        for p in parts[:-1]:
            if p.lower() in SHAPE_CATEGORIES or p.lower() in NAMES:
                return p.lower(), stem, split, False
        low = stem.lower()
        for name in NAMES:
            if low.startswith(name + "_") or low.startswith(name + "-"):
                return name, stem, split, False
        # a user category: the first folder on the path that is not a split folder
        for p in parts[:-1]:
            if p not in _SPLIT_DIRS and _USER_CATEGORY.match(p):
                return p, stem, split, False
        return None

    def _scan(self) -> None:
        for dirpath, dirnames, filenames in os.walk(self.root):
            dirnames.sort()
            for fn in sorted(filenames):
                if Path(fn).suffix.lower() not in MESH_EXTENSIONS:
                    continue
                path = Path(dirpath) / fn
                found = self._classify(path.relative_to(self.root))
                if found is None:
                    continue
                category, instance, split, shapenet = found
                insts = self._index.setdefault(category, {})
                if instance in insts:  # same stem twice: use the relative path as the id
                    instance = (
                        path.relative_to(self.root).with_suffix("").as_posix().replace("/", "__")
                    )
                split = split or hash_split(f"{category}/{instance}")
                insts[instance] = (path, split, shapenet)

    def categories(self) -> tuple[str, ...]:
        """Categories with at least one model, sorted."""
        return tuple(sorted(self._index))

    def instances(self, category: str, split: str | None = None) -> list[str]:
        """Sorted instance ids of ``category`` (all splits when ``split`` is None)."""
        _check_split(split)
        insts = self._index.get(category.strip().lower(), {})
        return sorted(k for k, (_, s, _) in insts.items() if split is None or s == split)

    def path(self, category: str, instance: str) -> Path:
        """The mesh file of an instance."""
        try:
            return self._index[category][instance][0]
        except KeyError:
            raise InputError(
                f"model directory {str(self.root)!r}: no {category!r} instance {instance!r}"
            ) from None

    def load(self, category: str, instance: str) -> Shape:
        """Load one instance as a canonical metric Shape.

        Loaded shapes are cached and shared between calls: copy before modifying one.
        """
        key = (category, instance)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        path = self.path(category, instance)
        shapenet = self._index[category][instance][2]
        size, extents = self.size, None
        given = self._sizes.get(f"{category}/{instance}")
        if size is None and given is not None:
            if isinstance(given, (list, tuple)):
                extents = given
            else:
                size = given
        if size is None and extents is None and shapenet:
            size = "random"
        shape = load_mesh(
            path,
            category,
            size=size,
            size_mode=self.size_mode,
            extents=extents,
            up=self.up,
            instance=instance,
        )
        shape.meta["split"] = self._index[category][instance][1]
        if self._cache_size:
            self._cache[key] = shape
            while len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
        return shape

    def draw(self, category: str, rng: np.random.Generator, split: str | None = None) -> Shape:
        """A random instance of ``category`` (and ``split``), loaded."""
        names = self.instances(category, split)
        if not names:
            raise InputError(
                f"model directory {str(self.root)!r}: no {category!r} models"
                + (f" in split {split!r}" if split else "")
            )
        return self.load(category, names[int(rng.integers(len(names)))])
