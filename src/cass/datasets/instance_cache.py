"""A preprocessing cache of instance windows, so that training does not decode whole frames.

Decoding a 640x480 NOCS frame (4 PNGs, meta, ground truth) takes about 25 ms; an item
from this cache takes a few. :func:`build_instance_cache` cuts every annotated instance
with depth pixels into its :class:`~cass.datasets.window.InstanceWindow` (the square crop
box enlarged by ``context``, full resolution) and writes the windows into shard files::

    <cache_root>/<split>/cache.json            manifest: version, split fingerprint, margin,
                                               context, frames per shard, complete flag
    <cache_root>/<split>/shard_00000.npz ...   frames [k*F, (k+1)*F) of the split
    <cache_root>/<split>/index.npz             the split's InstanceIndex (by-product)

A shard is an uncompressed ``.npz``: the index entries of its frames, the ground truth of
its windows, and per window ``color_<j>``, ``depth_<j>``, ``mask_<j>`` (lossless PNG bytes
of the RGB crop in OpenCV's BGR order, of the uint16 millimetres and of the 0/1 mask; PNG
keeps the cache ~40% smaller than raw arrays for ~1.3 ms more per item) and ``model_<j>``
(``(N0, 3)`` float32). Items
made from the cache equal the direct path's bit for bit (same window, same builder),
augmentation included: the window keeps depth and mask around the crop, not only the
final points.

Shards are written atomically, so an interrupted build resumes where it stopped (a shard
file that exists is complete). A changed split (new fingerprint) or other ``margin`` /
``context`` starts the cache afresh. A shard that became unreadable raises
:class:`~cass.errors.InputError` naming it.
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from collections import OrderedDict
from pathlib import Path

import cv2
import numpy as np

from cass.atomic import atomic_write, atomic_write_text
from cass.datasets.encoding import encode_png
from cass.datasets.instance_index import (
    InstanceIndex,
    default_cache_root,
    frame_entries,
    index_path,
    require_frames,
    split_fingerprint,
)
from cass.datasets.model_points import ModelPointSource
from cass.datasets.reader import NocsDataset
from cass.datasets.window import InstanceWindow, window_from_record
from cass.errors import InputError

__all__ = [
    "build_instance_cache",
    "InstanceCache",
    "cache_folder",
    "CACHE_VERSION",
    "DEFAULT_CONTEXT",
]

CACHE_VERSION = 1
DEFAULT_CONTEXT = 1.25  # window side over crop side: room for crop jitter of ~10%
# what reading a damaged or truncated .npz shard raises
_READ_ERRORS = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error)
MANIFEST = "cache.json"
_SMALL = ("origin", "image_size", "K", "tight", "class_id", "instance_id", "handle")
_GT = ("R", "t", "size")
_ENTRY = ("frame", "row", "instance_id", "class_id", "handle", "n_valid", "model_id")


def cache_folder(root: str | Path, split: str, cache_root: str | Path | None = None) -> Path:
    """``<cache_root>/<split>`` (``cache_root`` defaults to ``<root>/cache``)."""
    return Path(cache_root or default_cache_root(root)) / split


def _shard_path(folder: Path, k: int) -> Path:
    return folder / f"shard_{k:05d}.npz"


def _config(fingerprint: str, margin: float, context: float, fps: int, n_frames: int) -> dict:
    return {
        "version": CACHE_VERSION,
        "fingerprint": fingerprint,
        "margin": float(margin),
        "context": float(context),
        "frames_per_shard": int(fps),
        "frames": int(n_frames),
    }


# --- writing -------------------------------------------------------------------------------

_WORKER: dict = {}  # per process: (root, split, camera_depth) -> (NocsDataset, ModelPointSource)


def _sources(root: str, split: str, camera_depth: str):
    key = (root, split, camera_depth)
    if key not in _WORKER:
        _WORKER.clear()
        ds = NocsDataset(root, split, camera_depth=camera_depth)
        _WORKER[key] = (ds, ModelPointSource(root, split, ds.kind))
    return _WORKER[key]


def _pack(windows: list[InstanceWindow], where: list[tuple[int, int]], entries: list[tuple]):
    n = len(windows)
    arrays: dict[str, np.ndarray] = {
        "w_frame": np.array([w[0] for w in where], np.int64).reshape(n),
        "w_row": np.array([w[1] for w in where], np.int64).reshape(n),
        "origin": np.array([w.origin for w in windows], np.int64).reshape(n, 2),
        "image_size": np.array([w.image_size for w in windows], np.int64).reshape(n, 2),
        "K": np.array([w.K for w in windows], np.float64).reshape(n, 3, 3),
        "tight": np.array([w.tight for w in windows], np.int64).reshape(n, 4),
        "class_id": np.array([w.class_id for w in windows], np.int64).reshape(n),
        "instance_id": np.array([w.instance_id for w in windows], np.int64).reshape(n),
        "handle": np.array([w.handle_visible for w in windows], bool).reshape(n),
        "R": np.array([w.R for w in windows], np.float64).reshape(n, 3, 3),
        "t": np.array([w.t for w in windows], np.float64).reshape(n, 3),
        "size": np.array([w.size for w in windows], np.float64).reshape(n, 3),
        "frame_name": np.array([w.frame for w in windows], dtype=str).reshape(n),
        "model_id": np.array([w.model_id for w in windows], dtype=str).reshape(n),
    }
    cols = list(zip(*entries, strict=True)) if entries else [()] * len(_ENTRY)
    for name, col in zip(_ENTRY, cols, strict=True):
        dtype = str if name == "model_id" else (bool if name == "handle" else np.int64)
        arrays[f"e_{name}"] = np.array(col, dtype=dtype)
    for j, w in enumerate(windows):
        arrays[f"color_{j}"] = np.frombuffer(encode_png(w.color[..., ::-1].copy()), np.uint8)
        arrays[f"depth_{j}"] = np.frombuffer(encode_png(w.depth_mm), np.uint8)
        arrays[f"mask_{j}"] = np.frombuffer(encode_png(w.mask.astype(np.uint8)), np.uint8)
        arrays[f"model_{j}"] = np.ascontiguousarray(w.model_points, np.float32)
    return arrays


def _write_shard(task) -> tuple[int, int]:
    """Write one shard; returns ``(k, windows written)``."""
    root, split, camera_depth, k, frames, margin, context, path, fingerprint = task
    ds, models = _sources(root, split, camera_depth)
    windows, where, entries = [], [], []
    for f in frames:
        rec = ds.load(ds.frames[f])
        for e in frame_entries(rec, f):
            entries.append(e)
            if e[5] > 0:  # n_valid: the instance has depth pixels
                row = e[1]
                pts = models.metric_points(rec, row)
                windows.append(window_from_record(rec, row, pts, margin, context))
                where.append((f, row))
    arrays = _pack(windows, where, entries)
    arrays["version"] = np.array(CACHE_VERSION)
    arrays["fingerprint"] = np.array(fingerprint)
    arrays["frames"] = np.array(frames, np.int64)
    atomic_write(path, lambda fh: np.savez(fh, **arrays))
    return k, len(windows)


def _shard_ok(path: Path, fingerprint: str, frames: list[int]) -> bool:
    """Quick check of an existing shard: readable header arrays of the expected content."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return (
                int(z["version"]) == CACHE_VERSION
                and str(z["fingerprint"]) == fingerprint
                and z["frames"].tolist() == list(frames)
            )
    except _READ_ERRORS:
        return False


def _read_manifest(folder: Path) -> dict | None:
    try:
        return json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return None


def build_instance_cache(
    root: str | Path,
    split: str,
    *,
    margin: float = 0.1,
    context: float = DEFAULT_CONTEXT,
    frames_per_shard: int = 16,
    camera_depth: str = "composed",
    cache_root: str | Path | None = None,
    workers: int = 1,
    progress: bool = True,
) -> dict:
    """Build (or finish) the instance cache of a split.

    Args:
        root: dataset root (a cass tree or the NOCS data).
        split: the split.
        margin: crop margin the windows are cut for (must match the dataset's).
        context: window side over the crop side (room for crop jitter).
        frames_per_shard: frames per shard file.
        camera_depth: passed to :class:`~cass.datasets.reader.NocsDataset`.
        cache_root: where caches live (default ``<root>/cache``).
        workers: processes decoding frames.
        progress: show a progress bar.

    Returns:
        ``{"shards", "written", "skipped", "instances", "bytes", "folder"}``.
    """
    from tqdm import tqdm

    if context < 1.0:
        raise InputError(f"context={context}: expected >= 1 (the window holds the crop)")
    if isinstance(frames_per_shard, bool) or int(frames_per_shard) < 1:
        raise InputError(f"frames_per_shard={frames_per_shard!r}: expected >= 1")
    if workers < 1:
        raise InputError(f"workers={workers}: expected >= 1")
    ds = NocsDataset(root, split, camera_depth=camera_depth)
    require_frames(ds)
    fingerprint = split_fingerprint(ds)
    folder = cache_folder(root, split, cache_root)
    config = _config(fingerprint, margin, context, frames_per_shard, len(ds))
    old = _read_manifest(folder)
    if old is not None and {k: old.get(k) for k in config} != config:
        for p in folder.glob("shard_*.npz"):  # another split content or cut: start afresh
            p.unlink()
    try:
        atomic_write_text(folder / MANIFEST, json.dumps({**config, "complete": False}, indent=2))
    except PermissionError as exc:
        raise InputError(f"instance cache {folder}: {exc}; give cache_root=") from None
    fps = int(frames_per_shard)
    n_shards = -(-len(ds) // fps)
    shard_frames = [list(range(k * fps, min((k + 1) * fps, len(ds)))) for k in range(n_shards)]
    todo = [
        (str(ds.root), split, camera_depth, k, frames, margin, context, path, fingerprint)
        for k, frames in enumerate(shard_frames)
        if not _shard_ok(path := _shard_path(folder, k), fingerprint, frames)
    ]
    bar = tqdm(
        total=n_shards,
        initial=n_shards - len(todo),
        unit="shard",
        desc=f"cache {split}",
        disable=not progress,
        dynamic_ncols=True,
    )
    try:
        if workers == 1:
            for task in todo:
                _write_shard(task)
                bar.update()
        else:
            from cass.parallel import spawn_map

            for _ in spawn_map(_write_shard, todo, workers, ordered=False):
                bar.update()
    finally:
        bar.close()

    # the index, from the shards' entries (no second decoding pass)
    entries: list[tuple] = []
    n_windows, n_bytes = 0, 0
    for k in range(n_shards):
        path = _shard_path(folder, k)
        n_bytes += path.stat().st_size
        with np.load(path, allow_pickle=False) as z:
            cols = [z[f"e_{name}"].tolist() for name in _ENTRY]
            n_windows += len(z["w_frame"])
        entries += list(zip(*cols, strict=True))
    frames = [f"{r.scene}/{r.frame}" for r in ds.frames]
    index = InstanceIndex.from_entries(frames, entries, fingerprint)
    ipath = index_path(ds, cache_root)
    current = InstanceIndex.load(ipath) if ipath.is_file() else None
    if current is None or current.fingerprint != fingerprint:
        index.save(ipath)
    summary = {"shards": n_shards, "instances": n_windows, "bytes": n_bytes}
    atomic_write_text(
        folder / MANIFEST, json.dumps({**config, "complete": True, **summary}, indent=2)
    )
    return {
        **summary,
        "written": len(todo),
        "skipped": n_shards - len(todo),
        "folder": str(folder),
    }


# --- reading -------------------------------------------------------------------------------


class InstanceCache:
    """Reads windows from a complete instance cache (see the module doc).

    Use :meth:`open`, which returns ``None`` (with the reason) for a missing, incomplete or
    stale cache.
    """

    # Shard files kept open per process. Training draws windows from random shards, and
    # reopening one parses its zip directory, so keeping many open makes batches faster
    # (measured: docs/results.md, Design choices). 256 stays far below the usual limit of
    # 1,024 open files per process.
    MAX_OPEN = 256

    def __init__(self, folder: Path, manifest: dict):
        self.folder = Path(folder)
        self.manifest = manifest
        self.frames_per_shard = int(manifest["frames_per_shard"])
        self._pid = None
        self._open: OrderedDict[int, np.lib.npyio.NpzFile] = OrderedDict()
        self._meta: dict[int, tuple[dict, dict]] = {}

    @classmethod
    def open(
        cls, folder: Path, fingerprint: str, margin: float, context: float, n_frames: int
    ) -> tuple[InstanceCache | None, str]:
        """The cache in ``folder`` if complete and made for this split content and cut."""
        manifest = _read_manifest(folder)
        if manifest is None:
            return None, f"no instance cache in {folder}"
        want = _config(fingerprint, margin, context, manifest.get("frames_per_shard", 0), n_frames)
        diff = sorted(k for k in want if manifest.get(k) != want[k])
        if diff:
            return None, f"instance cache {folder} is stale (differs in {diff}); rebuild it"
        if not manifest.get("complete"):
            return None, f"instance cache {folder} is incomplete (run build_instance_cache)"
        return cls(folder, manifest), ""

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_open"], state["_meta"], state["_pid"] = OrderedDict(), {}, None
        return state

    def close(self) -> None:
        """Close the shard files this process holds open."""
        for z in self._open.values():
            z.close()
        self._open.clear()

    def _corrupt(self, k: int, path: Path, exc: Exception) -> InputError:
        """Forget the open shard ``k`` and describe its damage."""
        self._open.pop(k, None)
        return InputError(
            f"{path}: corrupt instance-cache shard ({exc}); delete it and run "
            "build_instance_cache again (it rewrites only missing shards)"
        )

    def _shard(self, k: int):
        """The open shard ``k`` and its small arrays (per process: forked workers reopen)."""
        if self._pid != os.getpid():  # never share a parent's file handles
            self._open, self._meta, self._pid = OrderedDict(), {}, os.getpid()
        path = _shard_path(self.folder, k)
        try:
            if k not in self._open:
                self._open[k] = np.load(path, allow_pickle=False)
                if len(self._open) > self.MAX_OPEN:
                    self._open.popitem(last=False)[1].close()
            else:
                self._open.move_to_end(k)
            z = self._open[k]
            if k not in self._meta:
                small = {name: z[name] for name in (*_SMALL, *_GT, "frame_name", "model_id")}
                slots = {
                    (int(f), int(r)): j
                    for j, (f, r) in enumerate(zip(z["w_frame"], z["w_row"], strict=True))
                }
                self._meta[k] = (small, slots)
        except FileNotFoundError:
            raise InputError(f"{path}: instance-cache shard missing; rebuild the cache") from None
        except _READ_ERRORS as exc:
            raise self._corrupt(k, path, exc) from None
        return z, self._meta[k]

    def rotation(self, frame: int, row: int) -> np.ndarray:
        """``(3, 3)`` ground-truth rotation of instance ``row`` of frame ``frame`` (no image
        is decoded)."""
        k = frame // self.frames_per_shard
        _, (small, slots) = self._shard(k)
        j = slots.get((frame, row))
        if j is None:
            path = _shard_path(self.folder, k)
            raise InputError(f"{path}: no window for frame {frame} row {row}; rebuild the cache")
        return small["R"][j]

    def window(self, frame: int, row: int) -> InstanceWindow:
        """The window of annotated instance ``row`` of frame ``frame`` (split positions)."""
        k = frame // self.frames_per_shard
        z, (small, slots) = self._shard(k)
        path = _shard_path(self.folder, k)
        j = slots.get((frame, row))
        if j is None:
            raise InputError(f"{path}: no window for frame {frame} row {row}; rebuild the cache")
        try:
            color = np.ascontiguousarray(_decode(z[f"color_{j}"], cv2.IMREAD_COLOR)[..., ::-1])
            depth = _decode(z[f"depth_{j}"], cv2.IMREAD_UNCHANGED)
            mask = _decode(z[f"mask_{j}"], cv2.IMREAD_UNCHANGED).astype(bool)
            model = z[f"model_{j}"]
        except _READ_ERRORS as exc:
            raise self._corrupt(k, path, exc) from None
        if (
            depth.dtype != np.uint16
            or color.dtype != np.uint8
            or color.ndim != 3
            or not (color.shape[:2] == depth.shape == mask.shape)
        ):
            raise InputError(f"{path}: window {j} has inconsistent arrays; rebuild the cache")
        return InstanceWindow(
            color=color,
            depth_mm=depth,
            mask=mask,
            origin=small["origin"][j],
            image_size=tuple(int(v) for v in small["image_size"][j]),
            K=small["K"][j],
            tight=small["tight"][j],
            class_id=int(small["class_id"][j]),
            instance_id=int(small["instance_id"][j]),
            handle_visible=bool(small["handle"][j]),
            R=small["R"][j],
            t=small["t"][j],
            size=small["size"][j],
            model_points=model,
            frame=str(small["frame_name"][j]),
            model_id=str(small["model_id"][j]),
        )


def _decode(buf: np.ndarray, flags: int) -> np.ndarray:
    img = cv2.imdecode(buf, flags)
    if img is None:
        raise ValueError("a PNG member does not decode")
    return img
