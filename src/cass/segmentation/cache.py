"""A downscaled copy of a split for segmenter training, built once and held in memory.

Decoding a 640x480 frame takes ~25 ms; training reads thousands of frames per minute, so
each frame is decoded once, resized (:func:`cass.segmentation.inputs.resize_frame`) and its
instance mask reduced to a label map at head resolution
(:func:`cass.segmentation.targets.instance_labels`). Layout::

    <cache_root>/<split>/segmentation_<w>x<h>_s<stride>/manifest.json
    <cache_root>/<split>/segmentation_<w>x<h>_s<stride>/part_00000.npz ...

Each part (an uncompressed ``.npz`` written atomically) holds ``frames_per_part`` frames:
``rgb (F, h, w, 3)`` uint8, ``depth (F, h, w)`` uint16 millimetres, ``labels (F, h/s, w/s)``
uint8 and ``classes (F, MAX_INSTANCES)`` uint8 (class id of label ``k`` at ``k - 1``). An
interrupted build resumes at the first missing part; a changed split (its fingerprint) or
input configuration starts the cache afresh.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from cass.atomic import atomic_write, atomic_write_text
from cass.datasets.instance_index import default_cache_root, require_frames, split_fingerprint
from cass.datasets.reader import NocsDataset
from cass.errors import InputError
from cass.segmentation.inputs import InputConfig, input_size_for, resize_frame
from cass.segmentation.targets import instance_labels

__all__ = ["CACHE_VERSION", "MAX_INSTANCES", "cache_folder", "load_cache"]

CACHE_VERSION = 1
MAX_INSTANCES = 64
_ARRAYS = ("rgb", "depth", "labels", "classes")


def cache_folder(root, split: str, cfg: InputConfig, stride: int, cache_root=None) -> Path:
    """``<cache_root>/<split>/segmentation_<w>x<h>_s<stride>`` (default ``<root>/cache``)."""
    base = Path(cache_root) if cache_root else default_cache_root(root)
    return base / split / f"segmentation_{cfg.width}x{cfg.height}_s{stride}"


def _encode_frame(rec, cfg: InputConfig, stride: int) -> tuple:
    size = input_size_for(*rec.depth.shape, cfg)
    if size != (cfg.height, cfg.width):
        raise InputError(
            f"frame {rec.name}: its {rec.depth.shape[1]}x{rec.depth.shape[0]} image resizes to "
            f"{size[1]}x{size[0]}, not the input size {cfg.width}x{cfg.height}; set "
            "input.width / input.height to its aspect ratio"
        )
    if len(rec.instance_ids) > MAX_INSTANCES:
        raise InputError(f"frame {rec.name}: more than {MAX_INSTANCES} annotated instances")
    rgb, depth = resize_frame(rec.color, rec.depth, size, cfg.min_valid)
    depth_mm = np.clip(np.round(depth * 1000.0), 0, 65535).astype(np.uint16)
    labels = instance_labels(rec.mask, rec.instance_ids, (size[0] // stride, size[1] // stride))
    classes = np.zeros(MAX_INSTANCES, np.uint8)
    classes[: len(rec.class_ids)] = rec.class_ids
    return rgb, depth_mm, labels, classes


def _write_part(ds: NocsDataset, frames: range, path: Path, cfg: InputConfig, stride: int):
    cols = list(zip(*(_encode_frame(ds[i], cfg, stride) for i in frames), strict=True))
    arrays = {name: np.stack(col) for name, col in zip(_ARRAYS, cols, strict=True)}
    atomic_write(path, lambda f: np.savez(f, **arrays))


def _read_part(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in _ARRAYS}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(f"segmentation cache part {path}: unreadable ({exc}); delete it") from None


def load_cache(
    root,
    split: str,
    cfg: InputConfig,
    stride: int,
    cache_root=None,
    frames_per_part: int = 250,
    progress: bool = True,
) -> dict[str, np.ndarray]:
    """The cache of a split, built (or finished) first where needed.

    Args:
        root: dataset root.
        split: the split.
        cfg: input size and depth resizing.
        stride: the heads' stride (labels are ``(h / stride, w / stride)``).
        cache_root: where caches live (default ``<root>/cache``).
        frames_per_part: frames per part file.
        progress: show a progress bar while building.

    Returns:
        ``{"rgb", "depth", "labels", "classes"}`` over all frames (module doc).
    """
    from tqdm import tqdm

    ds = NocsDataset(root, split)
    require_frames(ds)
    folder = cache_folder(root, split, cfg, stride, cache_root)
    config = {
        "version": CACHE_VERSION,
        "fingerprint": split_fingerprint(ds),
        "input": cfg.to_dict(),
        "stride": int(stride),
        "frames": len(ds),
        "frames_per_part": int(frames_per_part),
    }
    try:
        old = json.loads((folder / "manifest.json").read_text())
    except (OSError, ValueError):
        old = None
    if old is None or {k: old.get(k) for k in config} != config:
        for p in folder.glob("part_*.npz"):
            p.unlink()
        try:
            atomic_write_text(folder / "manifest.json", json.dumps(config, indent=2))
        except PermissionError as exc:
            raise InputError(f"segmentation cache {folder}: {exc}; set data.cache_root") from None
    n_parts = -(-len(ds) // frames_per_part)
    paths = [folder / f"part_{k:05d}.npz" for k in range(n_parts)]
    todo = [k for k, p in enumerate(paths) if not p.is_file()]
    if todo:
        bar = tqdm(
            total=len(ds),
            initial=len(ds) - sum(len(_part_range(k, frames_per_part, len(ds))) for k in todo),
            unit="frame",
            desc=f"cache {split}",
            disable=not progress,
            dynamic_ncols=True,
        )
        for k in todo:
            frames = _part_range(k, frames_per_part, len(ds))
            _write_part(ds, frames, paths[k], cfg, stride)
            bar.update(len(frames))
        bar.close()
    return _read_parts(paths, len(ds))


def _read_parts(paths: list[Path], n: int) -> dict[str, np.ndarray]:
    """The parts' arrays joined, filled part by part into arrays of ``n`` frames (so the
    peak memory is the cache plus one part, not twice the cache)."""
    out, start = {}, 0
    for path in paths:
        part = _read_part(path)
        if not out:
            out = {k: np.empty((n, *part[k].shape[1:]), part[k].dtype) for k in _ARRAYS}
        stop = start + len(part["rgb"])
        for k in _ARRAYS:
            out[k][start:stop] = part[k]
        start = stop
    return out


def _part_range(k: int, per: int, n: int) -> range:
    return range(k * per, min((k + 1) * per, n))
