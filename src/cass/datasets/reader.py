"""Read NOCS-format data: cass-generated trees and the real NOCS CAMERA / REAL275 data.

Two kinds of root are understood:

- a tree written by ``cass generate`` (it has ``cass_dataset.json``); splits ``train``,
  ``val``, ``test``;
- the NOCS data root as distributed (``CAMERA/``, ``Real/``, ``camera_full_depths/``,
  ``gts/``, ``obj_models/``); splits ``camera_train``, ``camera_val``, ``real_train``,
  ``real_test``.

The quirks handled: CAMERA's 3-channel depth and its composed depth (preferred when
present), masks read from channel 2 with 255 (or 0) as background, the flipped z of the
NOCS map, both ``_meta.txt`` formats, frames with missing files (skipped and counted),
per-dataset intrinsics. Poses come, in order of preference, from a ground-truth pickle
(``gts/``), an SPD-style ``_label.pkl`` beside the frame, or a RANSAC Umeyama fit of the
NOCS map against the depth (how NOCS itself labels CAMERA's training frames).
"""

from __future__ import annotations

import json
import pickle
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cass.categories import by_id
from cass.datasets.encoding import (
    coord_from_png,
    decode_png,
    depth_from_png,
    mask_from_png,
    parse_meta,
)
from cass.datasets.record import FrameRecord
from cass.errors import InputError
from cass.geometry.alignment import ransac_umeyama
from cass.geometry.projection import CAMERA_INTRINSICS, REAL_INTRINSICS, Intrinsics, backproject

__all__ = ["NocsDataset", "FrameRef", "MANIFEST"]

MANIFEST = "cass_dataset.json"
NOCS_SPLITS = {
    "camera_train": ("CAMERA/train", CAMERA_INTRINSICS, "gts/train", "camera_full_depths/train"),
    "camera_val": ("CAMERA/val", CAMERA_INTRINSICS, "gts/val", "camera_full_depths/val"),
    "real_train": ("Real/train", REAL_INTRINSICS, "gts/real_train", None),
    "real_test": ("Real/test", REAL_INTRINSICS, "gts/real_test", None),
}
FILES = ("color", "depth", "mask", "coord", "meta")


@dataclass(frozen=True)
class FrameRef:
    """Where one frame lives: ``<folder>/<frame>_*``; ``scene`` is the folder name."""

    folder: Path
    scene: str
    frame: str

    def path(self, kind: str) -> Path:
        suffix = "_meta.txt" if kind == "meta" else f"_{kind}.png"
        return self.folder / f"{self.frame}{suffix}"


class NocsDataset:
    """Frames of one split of a NOCS-format tree, as :class:`FrameRecord` objects.

    Args:
        root: dataset root (a ``cass generate`` output or the NOCS data root).
        split: ``train|val|test`` for cass trees, ``camera_train|camera_val|real_train|
            real_test`` for the NOCS data.
        camera_depth: for CAMERA frames, ``"composed"`` (with the real background, used by
            SPD and later methods, when the file exists) or ``"synthetic"``.

    ``len(dataset)`` counts complete frames; ``dataset.skipped`` lists the incomplete ones.
    """

    def __init__(self, root: str | Path, split: str, camera_depth: str = "composed"):
        self.root = Path(root)
        self.split = split
        if not self.root.is_dir():
            raise InputError(f"dataset root {self.root}: not a directory")
        if camera_depth not in ("composed", "synthetic"):
            raise InputError(f"camera_depth={camera_depth!r}: expected 'composed' or 'synthetic'")
        self.camera_depth = camera_depth
        manifest = self.root / MANIFEST
        if manifest.is_file():
            self.kind = "cass"
            try:
                info = json.loads(manifest.read_text())
                k = info["intrinsics"]
                self.intrinsics = Intrinsics(
                    k["fx"], k["fy"], k["cx"], k["cy"], k["width"], k["height"]
                )
            except (json.JSONDecodeError, KeyError, TypeError) as exc:
                raise InputError(f"{manifest}: not a cass dataset manifest ({exc})") from None
            self.image_dir = self.root / split
            self.gt_dir = self.root / "gts" / split
            self.composed_dir = None
        elif split in NOCS_SPLITS:
            self.kind = "nocs"
            sub, self.intrinsics, gts, composed = NOCS_SPLITS[split]
            self.image_dir = self.root / sub
            self.gt_dir = self.root / gts
            self.composed_dir = self.root / composed if composed else None
        else:
            raise InputError(
                f"dataset root {self.root}: no {MANIFEST} (not a cass tree) and split "
                f"{split!r} is not a NOCS split; expected one of {sorted(NOCS_SPLITS)}"
            )
        if not self.image_dir.is_dir():
            raise InputError(f"split {split!r}: folder {self.image_dir} does not exist")
        self.frames, self.skipped = self._scan()

    def _scan(self) -> tuple[list[FrameRef], list[FrameRef]]:
        complete, skipped = [], []
        for folder in sorted(p for p in self.image_dir.iterdir() if p.is_dir()):
            for color in sorted(folder.glob("*_color.png")):
                ref = FrameRef(folder, folder.name, color.name[: -len("_color.png")])
                ok = all(ref.path(k).is_file() for k in FILES)
                if ok and self.kind == "cass":
                    ok = self._gt_path(ref).is_file()  # written last: marks a complete frame
                (complete if ok else skipped).append(ref)
        return complete, skipped

    def __len__(self) -> int:
        return len(self.frames)

    def __iter__(self) -> Iterator[FrameRecord]:
        for i in range(len(self)):
            yield self[i]

    def __getitem__(self, index: int) -> FrameRecord:
        return self.load(self.frames[index])

    def _gt_path(self, ref: FrameRef) -> Path:
        name = self.split if self.kind == "cass" else self.split.replace("camera_", "")
        return self.gt_dir / f"results_{name}_{ref.scene}_{ref.frame}.pkl"

    def load(self, ref: FrameRef) -> FrameRecord:
        """Read one frame; any problem raises :class:`InputError` naming the file."""
        bgr = decode_png(ref.path("color"), flags=1)  # cv2.IMREAD_COLOR
        color = np.ascontiguousarray(bgr[..., ::-1])
        depth = self._depth(ref)
        mask_path = ref.path("mask")
        mask = mask_from_png(decode_png(mask_path))
        coord = coord_from_png(decode_png(ref.path("coord"), flags=1), ref.path("coord"))
        meta_path = ref.path("meta")
        meta = {m.inst_id: m for m in parse_meta(meta_path.read_text(), meta_path)}
        if not (color.shape[:2] == depth.shape == mask.shape == coord.shape[:2]):
            raise InputError(
                f"{ref.folder / ref.frame}_*: image sizes differ (color {color.shape[:2]}, "
                f"depth {depth.shape}, mask {mask.shape}, coord {coord.shape[:2]})"
            )
        present = [int(i) for i in np.unique(mask) if i != 0]
        for i in present:
            if i not in meta:
                raise InputError(
                    f"{mask_path}: instance id {i} has no line in {meta_path.name} "
                    f"(it lists ids {sorted(meta)})"
                )
        annotated = [i for i in present if meta[i].cls_id > 0]
        for i in annotated:
            by_id(meta[i].cls_id)  # class ids must be known
        h, w = mask.shape
        K = self.intrinsics
        intr = Intrinsics(K.fx, K.fy, K.cx, K.cy, w, h)
        name = f"{self.split}/{ref.scene}/{ref.frame}"
        ann = self._annotations(ref, annotated, meta, mask, coord, depth, intr)
        return FrameRecord(
            name=name, color=color, depth=depth, mask=mask, coord=coord, intrinsics=intr, **ann
        )

    def _depth(self, ref: FrameRef) -> np.ndarray:
        path = ref.path("depth")
        if self.composed_dir is not None and self.camera_depth == "composed":
            composed = self.composed_dir / ref.scene / f"{ref.frame}_composed.png"
            if composed.is_file():
                path = composed
        return depth_from_png(decode_png(path), path)

    def _annotations(self, ref, annotated, meta, mask, coord, depth, intr) -> dict:
        gt_path = self._gt_path(ref)
        label_path = ref.folder / f"{ref.frame}_label.pkl"
        if gt_path.is_file():
            return _from_gt_pickle(gt_path, annotated, meta, mask)
        if label_path.is_file():
            return _from_label_pickle(label_path, annotated, meta, mask)
        return _from_nocs_fit(annotated, meta, mask, coord, depth, intr, ref.path("coord"))


def load_pickle(path: Path) -> dict:
    """Unpickle a dict; an unreadable file or another type raises InputError naming it."""
    try:
        with open(path, "rb") as f:
            data = pickle.load(f)
    except (pickle.UnpicklingError, EOFError, ValueError, AttributeError) as exc:
        raise InputError(f"{path}: not a readable pickle ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a dict, got {type(data).__name__}")
    return data


def _bboxes(mask: np.ndarray, ids: list[int]) -> np.ndarray:
    out = np.zeros((len(ids), 4), np.int32)
    for k, i in enumerate(ids):
        ys, xs = np.nonzero(mask == i)
        out[k] = (ys.min(), xs.min(), ys.max() + 1, xs.max() + 1)
    return out


def _require(data: dict, path: Path, keys: tuple[str, ...]) -> None:
    missing = [k for k in keys if k not in data]
    if missing:
        raise InputError(f"{path}: missing key(s) {missing}; found {sorted(data)}")


def _from_gt_pickle(path: Path, annotated, meta, mask) -> dict:
    """NOCS ``gts/`` dict. Rows map to mask ids by ``gt_instance_ids`` (cass) or, as in the
    NOCS release, by ascending instance id among the annotated instances."""
    gt = load_pickle(path)
    _require(gt, path, ("gt_class_ids", "gt_RTs", "gt_scales"))
    class_ids = np.asarray(gt["gt_class_ids"], np.int32).reshape(-1)
    n = len(class_ids)
    ids = gt.get("gt_instance_ids")
    ids = np.asarray(ids, np.int32) if ids is not None else np.array(annotated[:n], np.int32)
    if len(ids) != n:
        raise InputError(
            f"{path}: {n} ground-truth rows but {len(ids)} annotated instances in the mask and meta"
        )
    RTs = np.asarray(gt["gt_RTs"], np.float64).reshape(n, 4, 4)
    scales = np.asarray(gt["gt_scales"], np.float64).reshape(n, 3)
    handles = np.asarray(gt.get("gt_handle_visibility", np.ones(n)), np.int32).reshape(n)
    bboxes = gt.get("gt_bboxes")
    bboxes = _bboxes(mask, list(ids)) if bboxes is None else np.asarray(bboxes, np.int32)
    models = gt.get("gt_model_ids") or [
        meta[int(i)].model_id if int(i) in meta else "" for i in ids
    ]
    return dict(
        instance_ids=ids,
        class_ids=class_ids,
        model_ids=list(models),
        RTs=RTs,
        scales=scales,
        handle_visibility=handles,
        bboxes=bboxes.reshape(n, 4),
    )


def _from_label_pickle(path: Path, annotated, meta, mask) -> dict:
    """SPD's ``_label.pkl``: instance_ids, class_ids (0-based), rotations, translations,
    scales (the metric diagonal), sizes (normalised extents), model_list."""
    lab = load_pickle(path)
    _require(
        lab, path, ("instance_ids", "class_ids", "rotations", "translations", "scales", "sizes")
    )
    ids = np.asarray(lab["instance_ids"], np.int32)
    n = len(ids)
    RTs = np.tile(np.eye(4), (n, 1, 1))
    s = np.asarray(lab["scales"], np.float64).reshape(n)
    RTs[:, :3, :3] = np.asarray(lab["rotations"], np.float64).reshape(n, 3, 3) * s[:, None, None]
    RTs[:, :3, 3] = np.asarray(lab["translations"], np.float64).reshape(n, 3)
    return dict(
        instance_ids=ids,
        class_ids=np.asarray(lab["class_ids"], np.int32) + 1,  # SPD stores class id - 1
        model_ids=list(lab.get("model_list", [meta[int(i)].model_id for i in ids])),
        RTs=RTs,
        scales=np.asarray(lab["sizes"], np.float64).reshape(n, 3),
        handle_visibility=np.ones(n, np.int32),
        bboxes=_bboxes(mask, list(ids)),
    )


def _from_nocs_fit(annotated, meta, mask, coord, depth, intr, coord_path) -> dict:
    """Poses by RANSAC Umeyama between NOCS map and depth; extents from the NOCS map."""
    ids, RTs, scales = [], [], []
    rng = np.random.default_rng(0)
    for i in annotated:
        m = (mask == i) & (depth > 0)
        if m.sum() < 3:
            warnings.warn(f"{coord_path}: instance {i} has < 3 depth pixels; no pose", stacklevel=3)
            continue
        pts, pix = backproject(depth, intr.K, m)
        src = coord[pix[:, 0], pix[:, 1]].astype(np.float64)
        fit = ransac_umeyama(src, pts, rng)
        ext = 2 * np.abs(src).max(0)
        ids.append(i)
        RTs.append(fit.matrix)
        scales.append(ext)  # visible extent in NOCS units (<= the true box)
    n = len(ids)
    return dict(
        instance_ids=np.array(ids, np.int32),
        class_ids=np.array([meta[i].cls_id for i in ids], np.int32),
        model_ids=[meta[i].model_id for i in ids],
        RTs=np.array(RTs, np.float64).reshape(n, 4, 4),
        scales=np.array(scales, np.float64).reshape(n, 3),
        handle_visibility=np.ones(n, np.int32),
        bboxes=_bboxes(mask, ids),
    )
