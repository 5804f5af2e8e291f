"""Read NOCS-format data: cass-generated trees and the real NOCS CAMERA / REAL275 data.

Two kinds of root are understood:

- a tree written by ``cass generate`` (it has ``cass_dataset.json``); splits ``train``,
  ``val``, ``test``;
- the NOCS data root as distributed, in either folder spelling: SPD's (``CAMERA/``,
  ``Real/``) or the NOCS release's (``camera/``, ``real/``), beside ``camera_full_depths/``,
  ``gts/`` and ``obj_models/``; splits ``camera_train``, ``camera_val``, ``real_train``,
  ``real_test``, and unions of them such as ``camera_train+real_train``.

The quirks handled: CAMERA's 3-channel depth and its composed depth (preferred when
present), masks read from channel 2 with 255 (or 0) as background, the flipped z of the
NOCS map, both ``_meta.txt`` formats, frames with missing files (skipped and counted),
per-dataset intrinsics. Poses come, in order of preference, from a ground-truth pickle
(``gts/``, with the mugs' ``handle_visibility``), an SPD-style ``_label.pkl`` beside the
frame (class ids 1 to 6; SPD's re-centred mug poses put back in the NOCS frame with
``obj_models/mug_meta.pkl``), or a RANSAC Umeyama fit of the NOCS map against the depth
(how NOCS itself labels CAMERA's training frames). Box extents missing from those come from
the models' box files (:func:`~cass.datasets.nocs_models.model_extents`). Everything is
returned in the NOCS frame; a file that does not hold what its name says raises an
:class:`~cass.errors.InputError` naming it.
"""

from __future__ import annotations

import dataclasses
import json
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cass.categories import CATEGORIES, by_id
from cass.datasets.encoding import (
    coord_from_png,
    decode_png,
    depth_from_png,
    mask_from_png,
    parse_meta,
)
from cass.datasets.nocs_models import (
    MUG_CLASS_ID,
    MugMeta,
    box_path,
    model_extents,
    mug_pose_to_nocs,
    mug_size_to_nocs,
)
from cass.datasets.pickles import array_of, load_pickle, require_keys
from cass.datasets.record import FrameRecord
from cass.errors import InputError
from cass.geometry.alignment import ransac_umeyama
from cass.geometry.projection import CAMERA_INTRINSICS, REAL_INTRINSICS, Intrinsics, backproject

__all__ = ["NocsDataset", "FrameRef", "MANIFEST", "NOCS_SPLITS", "load_pickle"]

MANIFEST = "cass_dataset.json"


@dataclass(frozen=True)
class NocsSplit:
    """Where one split of the real NOCS data lives under the data root.

    Attributes:
        folders: the image folder in SPD's spelling, then in the NOCS release's.
        intrinsics: the camera.
        gts: ``gts/<gts>/results_<gts>_<scene>_<frame>.pkl``, as NOCS ``detect_eval.py``
            names them.
        composed: CAMERA's composed depth folder (``<scene>/<frame>_composed.png``).
    """

    folders: tuple[str, str]
    intrinsics: Intrinsics
    gts: str
    composed: str | None


NOCS_SPLITS = {
    "camera_train": NocsSplit(
        ("CAMERA/train", "camera/train"), CAMERA_INTRINSICS, "train", "camera_full_depths/train"
    ),
    "camera_val": NocsSplit(
        ("CAMERA/val", "camera/val"), CAMERA_INTRINSICS, "val", "camera_full_depths/val"
    ),
    "real_train": NocsSplit(("Real/train", "real/train"), REAL_INTRINSICS, "real_train", None),
    "real_test": NocsSplit(("Real/test", "real/test"), REAL_INTRINSICS, "real_test", None),
}
FILES = ("color", "depth", "mask", "coord", "meta")
_MAX_CLASS_ID = max(c.id for c in CATEGORIES)


@dataclass(frozen=True)
class FrameRef:
    """Where one frame lives: ``<folder>/<frame>_*``; ``scene`` is the folder name and
    ``split`` the split it belongs to within a union of splits (``""`` otherwise)."""

    folder: Path
    scene: str
    frame: str
    split: str = ""

    def path(self, kind: str) -> Path:
        suffix = "_meta.txt" if kind == "meta" else f"_{kind}.png"
        return self.folder / f"{self.frame}{suffix}"


class NocsDataset:
    """Frames of one split of a NOCS-format tree, as :class:`FrameRecord` objects.

    Args:
        root: dataset root (a ``cass generate`` output or the NOCS data root).
        split: ``train|val|test`` for cass trees, ``camera_train|camera_val|real_train|
            real_test`` for the NOCS data, or several of those joined by ``+`` (e.g.
            ``camera_train+real_train``: their frames one after the other, each with its
            own split's intrinsics, ground truth and models).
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
        self.parts: dict[str, NocsDataset] = {}  # the splits of a union, by name
        self._mug_meta = MugMeta(self.root)
        self._warned: set[str] = set()
        if "+" in split:
            self._join(split.split("+"))
            return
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
            self._gt_name = split
            self.composed_dir = None
            if not self.image_dir.is_dir():
                raise InputError(f"split {split!r}: folder {self.image_dir} does not exist")
        elif split in NOCS_SPLITS:
            self.kind = "nocs"
            spec = NOCS_SPLITS[split]
            self.intrinsics = spec.intrinsics
            spd, nocs = (self.root / f for f in spec.folders)
            if not (spd.is_dir() or nocs.is_dir()):
                raise InputError(
                    f"split {split!r}: folder {spd} does not exist, nor {nocs} (the NOCS "
                    "release's spelling)"
                )
            self.image_dir = spd if spd.is_dir() else nocs
            self.gt_dir = self.root / "gts" / spec.gts
            self._gt_name = spec.gts
            self.composed_dir = self.root / spec.composed if spec.composed else None
        else:
            raise InputError(
                f"dataset root {self.root}: no {MANIFEST} (not a cass tree) and split "
                f"{split!r} is not a NOCS split; expected one of {sorted(NOCS_SPLITS)}"
            )
        self.frames, self.skipped = self._scan()

    def _join(self, names: list[str]) -> None:
        """A union of NOCS splits: the frames of each, their refs marked with the split."""
        if any(n not in NOCS_SPLITS for n in names) or len(set(names)) != len(names):
            raise InputError(
                f"split {self.split!r}: '+' joins different NOCS splits of one data root "
                f"({', '.join(sorted(NOCS_SPLITS))}), e.g. camera_train+real_train"
            )
        self.kind = "nocs"
        self.parts = {n: NocsDataset(self.root, n, self.camera_depth) for n in names}
        self.intrinsics = None  # each part has its own
        self.image_dir = self.root
        self.gt_dir = self.composed_dir = None
        self.frames = [
            dataclasses.replace(r, split=n) for n, d in self.parts.items() for r in d.frames
        ]
        self.skipped = [
            dataclasses.replace(r, split=n) for n, d in self.parts.items() for r in d.skipped
        ]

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
        return self.gt_dir / f"results_{self._gt_name}_{ref.scene}_{ref.frame}.pkl"

    def load(self, ref: FrameRef) -> FrameRecord:
        """Read one frame; any problem raises :class:`InputError` naming the file."""
        if self.parts:
            return self.parts[ref.split].load(ref)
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
        frame = _Frame(ref, annotated, meta, mask, coord, depth, intr)
        ann = self._annotations(frame)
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

    def _annotations(self, frame: _Frame) -> dict:
        gt_path = self._gt_path(frame.ref)
        label_path = frame.ref.folder / f"{frame.ref.frame}_label.pkl"
        if gt_path.is_file():
            return self._from_gt_pickle(gt_path, frame)
        if label_path.is_file():
            return self._from_label_pickle(label_path, frame)
        return self._from_nocs_fit(frame)

    # --- box extents and SPD's mugs --------------------------------------------------------

    def _box_extents(self, class_id: int, model_id: str) -> np.ndarray | None:
        """The model's normalised extents from its NOCS box file, or None."""
        if self.kind != "nocs":
            return None
        return model_extents(self.root, self.split, class_id, model_id)

    def _warn_once(self, key: str, message: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            warnings.warn(message, stacklevel=4)

    def _visible_extents(self, frame: _Frame, i: int, class_id: int, model_id: str, why: str):
        """Extents of instance ``i`` seen in its NOCS map (<= the true box), with a
        one-time warning naming the box file that would have given the true ones."""
        if self.kind == "nocs":
            self._warn_once(
                "extents",
                f"{why}; box extents of split {self.split!r} come from the NOCS map (its "
                f"visible part only, so they can be too small) where the model's box file "
                f"is missing, e.g. {box_path(self.root, self.split, class_id, model_id)}",
            )
        src = frame.coord[frame.mask == i]
        return 2 * np.abs(src).max(0) if len(src) else np.zeros(3)

    # --- the three sources of poses ----------------------------------------------------------

    def _from_gt_pickle(self, path: Path, frame: _Frame) -> dict:
        """NOCS ``gts/`` dict (``gt_RTs``, ``gt_class_ids``, ``gt_scales``, ``gt_bboxes`` and
        the mugs' ``handle_visibility``; cass trees add ``gt_instance_ids``,
        ``gt_model_ids``, ``gt_moved`` in sequences with a moved object, and write
        ``gt_handle_visibility``). Rows map to mask ids by
        ``gt_instance_ids`` or, as in the NOCS release, follow the ascending ids of the
        annotated instances, whose classes they must have."""
        gt = load_pickle(path)
        require_keys(gt, path, ("gt_RTs",), "a NOCS ground-truth pickle")
        RTs = array_of(gt, path, "gt_RTs", (4, 4), None, np.float64)
        n = len(RTs)
        annotated, meta = frame.annotated, frame.meta
        if gt.get("gt_instance_ids") is not None:
            ids = array_of(gt, path, "gt_instance_ids", (), n, np.int64).astype(np.int32)
        else:
            if len(annotated) != n:
                raise InputError(
                    f"{path}: {n} ground-truth poses (gt_RTs) but {len(annotated)} annotated "
                    f"instances (ids {annotated}) in {frame.ref.path('mask').name} and "
                    f"{frame.ref.path('meta').name}; NOCS's rows follow the ascending ids of "
                    "the annotated instances"
                )
            ids = np.array(annotated, np.int32).reshape(n)
        if gt.get("gt_class_ids") is not None:
            class_ids = array_of(gt, path, "gt_class_ids", (), n, np.int64).astype(np.int32)
        else:
            class_ids = np.array([meta[int(i)].cls_id for i in ids], np.int32).reshape(n)
        _check_class_ids(class_ids, path, "gt_class_ids")
        if self.kind == "nocs" and gt.get("gt_instance_ids") is None:
            _check_classes_match(class_ids, ids, meta, path, "gt_class_ids")
        models = gt.get("gt_model_ids")
        if models is None:
            models = [meta[int(i)].model_id if int(i) in meta else "" for i in ids]
        models = [str(m) for m in models]
        if len(models) != n:
            raise InputError(f"{path}: key 'gt_model_ids': {len(models)} ids for {n} rows")
        if gt.get("gt_scales") is not None:
            scales = array_of(gt, path, "gt_scales", (3,), n, np.float64)
        else:
            boxes = [
                self._box_extents(int(c), str(m)) for c, m in zip(class_ids, models, strict=True)
            ]
            if n and any(b is None for b in boxes):
                raise InputError(
                    f"{path}: no key 'gt_scales', and not every instance has its model's box "
                    "file to read them from"
                )
            scales = np.array(boxes, np.float64).reshape(n, 3)
        bboxes = gt.get("gt_bboxes")
        if bboxes is None:
            bboxes = _bboxes(frame.mask, list(ids))
        else:
            bboxes = array_of(gt, path, "gt_bboxes", (4,), n, np.float64).astype(np.int32)
        moved = gt.get("gt_moved")
        if moved is not None:
            moved = array_of(gt, path, "gt_moved", (), n, np.int64).astype(np.int32)
        return dict(
            moved=moved,
            instance_ids=ids,
            class_ids=class_ids,
            model_ids=models,
            RTs=RTs,
            scales=scales,
            handle_visibility=_handle_visibility(gt, path, n),
            bboxes=bboxes,
        )

    def _from_label_pickle(self, path: Path, frame: _Frame) -> dict:
        """SPD's ``_label.pkl`` (``preprocess/pose_data.py``): ``instance_ids``,
        ``class_ids`` (1 to 6), ``model_list``, ``scales`` (the box diagonal), ``rotations``,
        ``translations``, and in test labels ``size`` (SPD's model extents) and
        ``handle_visibility``. Mug poses are in SPD's re-centred frame: they are put back
        in the NOCS frame with ``obj_models/mug_meta.pkl``. Extents come from the models'
        box files, else from ``size``, else from the NOCS map."""
        lab = load_pickle(path)
        require_keys(
            lab,
            path,
            ("instance_ids", "class_ids", "rotations", "translations", "scales"),
            "an SPD _label.pkl",
        )
        ids = array_of(lab, path, "instance_ids", (), None, np.int64).astype(np.int32)
        n = len(ids)
        stray = [int(i) for i in ids if int(i) not in frame.annotated]
        if stray:
            raise InputError(
                f"{path}: key 'instance_ids' has {stray}, which are not annotated instances "
                f"of the frame (its mask and {frame.ref.path('meta').name} have "
                f"{frame.annotated})"
            )
        class_ids = array_of(lab, path, "class_ids", (), n, np.int64).astype(np.int32)
        _check_class_ids(class_ids, path, "class_ids")
        _check_classes_match(class_ids, ids, frame.meta, path, "class_ids")
        R = array_of(lab, path, "rotations", (3, 3), n, np.float64)
        t = array_of(lab, path, "translations", (3,), n, np.float64)
        s = array_of(lab, path, "scales", (), n, np.float64)
        models = lab.get("model_list")
        if models is None:
            models = [frame.meta[int(i)].model_id for i in ids]
        models = [str(m) for m in models]
        if len(models) != n:
            raise InputError(f"{path}: key 'model_list': {len(models)} names for {n} instances")
        size = None
        if lab.get("size") is not None:
            size = array_of(lab, path, "size", (3,), n, np.float64)
        RTs = np.tile(np.eye(4), (n, 1, 1))
        scales = np.zeros((n, 3))
        for k in range(n):
            cid, model = int(class_ids[k]), models[k]
            s_k, t_k, size_k = s[k], t[k], None if size is None else size[k]
            if cid == MUG_CLASS_ID:
                shift, mug_scale = self._mug_meta.get(model, str(path))
                s_k, t_k = mug_pose_to_nocs(R[k], t_k, s_k, shift, mug_scale)
                if size_k is not None:
                    size_k = mug_size_to_nocs(size_k, shift, mug_scale)
            RTs[k, :3, :3] = R[k] * s_k
            RTs[k, :3, 3] = t_k
            box = self._box_extents(cid, model)
            if box is None and size_k is not None:
                box = size_k
            if box is None:
                why = f"{path}: no key 'size' (SPD writes it in test labels only)"
                box = self._visible_extents(frame, int(ids[k]), cid, model, why)
            scales[k] = box
        return dict(
            instance_ids=ids,
            class_ids=class_ids,
            model_ids=models,
            RTs=RTs,
            scales=scales,
            handle_visibility=_handle_visibility(lab, path, n),
            bboxes=_bboxes(frame.mask, list(ids)),
        )

    def _from_nocs_fit(self, frame: _Frame) -> dict:
        """Poses by RANSAC Umeyama between NOCS map and depth; extents from the models' box
        files, else from the NOCS map."""
        ids, RTs, scales = [], [], []
        rng = np.random.default_rng(0)
        coord_path = frame.ref.path("coord")
        for i in frame.annotated:
            m = (frame.mask == i) & (frame.depth > 0)
            if m.sum() < 3:
                warnings.warn(
                    f"{coord_path}: instance {i} has < 3 depth pixels; no pose", stacklevel=4
                )
                continue
            pts, pix = backproject(frame.depth, frame.intr.K, m)
            src = frame.coord[pix[:, 0], pix[:, 1]].astype(np.float64)
            fit = ransac_umeyama(src, pts, rng)
            cid, model = frame.meta[i].cls_id, frame.meta[i].model_id
            box = self._box_extents(cid, model)
            ids.append(i)
            RTs.append(fit.matrix)
            scales.append(2 * np.abs(src).max(0) if box is None else box)  # visible <= true
        n = len(ids)
        return dict(
            instance_ids=np.array(ids, np.int32),
            class_ids=np.array([frame.meta[i].cls_id for i in ids], np.int32),
            model_ids=[frame.meta[i].model_id for i in ids],
            RTs=np.array(RTs, np.float64).reshape(n, 4, 4),
            scales=np.array(scales, np.float64).reshape(n, 3),
            handle_visibility=np.ones(n, np.int32),
            bboxes=_bboxes(frame.mask, ids),
        )


@dataclass
class _Frame:
    """What the pose sources read of one decoded frame."""

    ref: FrameRef
    annotated: list[int]  # mask ids with a class > 0, ascending
    meta: dict
    mask: np.ndarray
    coord: np.ndarray
    depth: np.ndarray
    intr: Intrinsics


def _bboxes(mask: np.ndarray, ids: list[int]) -> np.ndarray:
    out = np.zeros((len(ids), 4), np.int32)
    for k, i in enumerate(ids):
        ys, xs = np.nonzero(mask == i)
        if len(ys):
            out[k] = (ys.min(), xs.min(), ys.max() + 1, xs.max() + 1)
    return out


def _check_class_ids(class_ids: np.ndarray, path: Path, key: str) -> None:
    bad = (class_ids < 1) | (class_ids > _MAX_CLASS_ID)
    if bad.any():
        raise InputError(
            f"{path}: key {key!r} holds {class_ids.tolist()}; expected NOCS class ids 1 to "
            f"{_MAX_CLASS_ID} ({', '.join(f'{c.id}={c.name}' for c in CATEGORIES)})"
        )


def _check_classes_match(class_ids, ids, meta: dict, path: Path, key: str) -> None:
    """The classes a pickle gives its rows must be those the frame's meta gives them."""
    expected = np.array([meta[int(i)].cls_id for i in ids], np.int32)
    if not np.array_equal(class_ids, expected):
        hint = ""
        if np.array_equal(class_ids + 1, expected):
            hint = " (they are the meta's minus 1; NOCS and SPD store class ids 1 to 6)"
        raise InputError(
            f"{path}: key {key!r} gives instances {[int(i) for i in ids]} the classes "
            f"{class_ids.tolist()}, but the frame's _meta.txt gives them "
            f"{expected.tolist()}{hint}"
        )


def _handle_visibility(data: dict, path: Path, n: int) -> np.ndarray:
    """``(n,)`` int: the mugs' handle visibility under NOCS's key ``handle_visibility`` or
    cass's ``gt_handle_visibility``; all 1 when neither is there (as NOCS reads it)."""
    found = {
        k: array_of(data, path, k, (), n, np.float64)
        for k in ("gt_handle_visibility", "handle_visibility")
        if data.get(k) is not None
    }
    if len(found) == 2 and not np.array_equal(*found.values()):
        raise InputError(
            f"{path}: keys 'gt_handle_visibility' and 'handle_visibility' disagree "
            f"({found['gt_handle_visibility'].tolist()} against "
            f"{found['handle_visibility'].tolist()})"
        )
    if not found:
        return np.ones(n, np.int32)
    return (next(iter(found.values())) != 0).astype(np.int32)
