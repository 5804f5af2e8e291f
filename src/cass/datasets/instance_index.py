"""The per-split index of annotated instances: (frame, row) -> class, handle, depth pixels.

Building it decodes every frame once (about 25 ms a 640x480 frame), so it is saved as
``<cache_root>/<split>/index.npz`` (atomically) and reused while the split's
:func:`split_fingerprint` is unchanged: the frame list and the size and modification time
of each frame's mask, depth and meta files (any re-generation rewrites them). A root that
cannot be written keeps the index in memory, with a warning.
"""

from __future__ import annotations

import hashlib
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cass.atomic import atomic_write
from cass.datasets.reader import NocsDataset
from cass.datasets.record import FrameRecord
from cass.errors import InputError

__all__ = [
    "InstanceIndex",
    "split_fingerprint",
    "frame_entries",
    "build_index",
    "load_or_build_index",
    "default_cache_root",
    "index_path",
    "require_frames",
    "INDEX_VERSION",
]

INDEX_VERSION = 1


def default_cache_root(root: str | Path) -> Path:
    """``<root>/cache``: where indices and instance caches live by default."""
    return Path(root) / "cache"


@dataclass
class InstanceIndex:
    """Every annotated instance of a split, in frame order then row order.

    Attributes:
        frames: ``F`` frame keys ``"<scene>/<frame>"`` in :attr:`NocsDataset.frames` order.
        frame: ``(N,)`` int64 position of each instance's frame in ``frames``.
        row: ``(N,)`` int64 annotated-instance row within its frame.
        instance_id: ``(N,)`` int64 id in the frame's mask.
        class_id: ``(N,)`` int64 NOCS class id.
        handle_visible: ``(N,)`` bool.
        n_valid: ``(N,)`` int64 mask pixels with depth > 0.
        model_id: ``(N,)`` str model ids.
        fingerprint: :func:`split_fingerprint` of the split it describes.
    """

    frames: np.ndarray
    frame: np.ndarray
    row: np.ndarray
    instance_id: np.ndarray
    class_id: np.ndarray
    handle_visible: np.ndarray
    n_valid: np.ndarray
    model_id: np.ndarray
    fingerprint: str

    def __len__(self) -> int:
        return len(self.frame)

    @classmethod
    def from_entries(cls, frames: list[str], entries: list[tuple], fingerprint: str):
        """From ``(frame, row, instance_id, class_id, handle_visible, n_valid, model_id)``."""
        cols = list(zip(*entries, strict=True)) if entries else [()] * 7
        return cls(
            frames=np.array(frames, dtype=str),
            frame=np.array(cols[0], np.int64),
            row=np.array(cols[1], np.int64),
            instance_id=np.array(cols[2], np.int64),
            class_id=np.array(cols[3], np.int64),
            handle_visible=np.array(cols[4], bool),
            n_valid=np.array(cols[5], np.int64),
            model_id=np.array(cols[6], dtype=str) if entries else np.array([], dtype=str),
            fingerprint=fingerprint,
        )

    def save(self, path: str | Path) -> None:
        """Write the index atomically as an ``.npz``."""
        arrays = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "fingerprint"}
        arrays["fingerprint"] = np.array(self.fingerprint)
        arrays["version"] = np.array(INDEX_VERSION)
        atomic_write(path, lambda f: np.savez(f, **arrays))

    @classmethod
    def load(cls, path: str | Path) -> InstanceIndex | None:
        """Read an index; ``None`` when it is unreadable or of another version."""
        try:
            with np.load(path, allow_pickle=False) as z:
                if int(z["version"]) != INDEX_VERSION:
                    return None
                kw = {k: z[k] for k in cls.__dataclass_fields__ if k != "fingerprint"}
                return cls(fingerprint=str(z["fingerprint"]), **kw)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            return None


def _frame_key(ref) -> str:
    """``"<scene>/<frame>"``, led by the frame's split within a union of splits."""
    return f"{ref.split}/{ref.scene}/{ref.frame}" if ref.split else f"{ref.scene}/{ref.frame}"


def split_fingerprint(ds: NocsDataset, kinds: tuple[str, ...] = ("mask", "depth", "meta")) -> str:
    """A digest of a split's frame list and of the stats (size, mtime) of its frames' files
    of ``kinds`` (by default what the instance index reads; add ``"color"`` for a cache of
    colours)."""
    h = hashlib.sha1(f"{INDEX_VERSION}|{ds.kind}|{ds.split}|{ds.camera_depth}".encode())
    manifest = ds.image_dir / "generation.json"
    if manifest.is_file():
        h.update(manifest.read_bytes())
    for ref in ds.frames:
        h.update(_frame_key(ref).encode())
        for kind in kinds:
            st = ref.path(kind).stat()
            h.update(f"|{st.st_size}|{st.st_mtime_ns}".encode())
    return h.hexdigest()


def frame_entries(record: FrameRecord, frame: int) -> list[tuple]:
    """Index entries of one decoded frame (one per annotated instance, in row order)."""
    ids = np.asarray(record.mask, np.int64)
    valid = np.bincount(ids[record.depth > 0].ravel(), minlength=256)
    out = []
    for row, iid in enumerate(record.instance_ids):
        out.append(
            (
                frame,
                row,
                int(iid),
                int(record.class_ids[row]),
                bool(record.handle_visibility[row]),
                int(valid[int(iid)]) if int(iid) < len(valid) else 0,
                str(record.model_ids[row]),
            )
        )
    return out


def _index_worker(args) -> tuple[int, list[tuple]]:
    root, split, camera_depth, frames = args
    ds = NocsDataset(root, split, camera_depth=camera_depth)
    out = []
    for k in frames:
        out += frame_entries(ds.load(ds.frames[k]), k)
    return len(frames), out


def build_index(
    ds: NocsDataset, workers: int = 1, progress: bool = False, fingerprint: str | None = None
) -> InstanceIndex:
    """Decode every frame of ``ds`` and list its annotated instances.

    Args:
        ds: the split.
        workers: processes to decode frames with.
        progress: show a progress bar.
        fingerprint: the split's :func:`split_fingerprint`, when already computed.
    """
    from tqdm import tqdm

    fingerprint = fingerprint or split_fingerprint(ds)
    frames = [_frame_key(r) for r in ds.frames]
    entries: list[tuple] = []
    bar = tqdm(total=len(ds), unit="frame", desc=f"index {ds.split}", disable=not progress)
    try:
        if workers <= 1:
            for k in range(len(ds)):
                entries += frame_entries(ds.load(ds.frames[k]), k)
                bar.update()
        else:
            from cass.parallel import spawn_map

            step = 32
            chunks = [list(range(i, min(i + step, len(ds)))) for i in range(0, len(ds), step)]
            tasks = [(str(ds.root), ds.split, ds.camera_depth, c) for c in chunks]
            for done, part in spawn_map(_index_worker, tasks, workers):
                entries += part
                bar.update(done)
    finally:
        bar.close()
    return InstanceIndex.from_entries(frames, entries, fingerprint)


def require_frames(ds: NocsDataset) -> None:
    """Raise :class:`InputError` for a split without complete frames."""
    if len(ds) == 0:
        raise InputError(
            f"split {ds.split!r}: {ds.image_dir} holds no complete frames"
            + (f" ({len(ds.skipped)} incomplete ones skipped)" if ds.skipped else "")
        )


def index_path(ds: NocsDataset, cache_root: str | Path | None = None) -> Path:
    """``<cache_root>/<split>/index.npz`` (``cache_root`` defaults to ``<root>/cache``)."""
    return Path(cache_root or default_cache_root(ds.root)) / ds.split / "index.npz"


def load_or_build_index(
    ds: NocsDataset,
    cache_root: str | Path | None = None,
    workers: int = 1,
    progress: bool = False,
) -> InstanceIndex:
    """The split's index from ``<cache_root>/<split>/index.npz``, (re)built when missing or
    stale and then saved (a read-only location keeps it in memory, with a warning)."""
    require_frames(ds)
    path = index_path(ds, cache_root)
    fingerprint = split_fingerprint(ds)
    if path.is_file():
        index = InstanceIndex.load(path)
        if index is not None and index.fingerprint == fingerprint:
            return index
    index = build_index(ds, workers=workers, progress=progress, fingerprint=fingerprint)
    try:
        index.save(path)
    except PermissionError as exc:
        warnings.warn(f"{exc}; the instance index of {ds.split!r} stays in memory", stacklevel=2)
    return index
