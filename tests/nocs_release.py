"""A tiny copy of the real NOCS data, in the exact layout the releases read and write.

Written from what the NOCS release (``dataset.py``, ``detect_eval.py``, ``utils.py``) and
SPD (``preprocess/pose_data.py``, ``preprocess/shape_data.py``, ``evaluate.py``,
``lib/utils.py``) load and save, in our own code and without importing cass, so that the
reader is checked against the releases' conventions rather than against itself:

- folders in either spelling: the NOCS release's ``camera/``, ``real/`` or SPD's
  ``CAMERA/``, ``Real/``; CAMERA scenes ``NNNNN``, Real scenes ``scene_N``; frames
  ``NNNN_{color,depth,mask,coord}.png``, ``NNNN_meta.txt``, 640x480;
- ``_color.png`` 8-bit BGR; ``_depth.png`` uint16 mm (Real) or CAMERA's 8-bit 3-channel
  form (depth = channel 1 * 256 + channel 2 in OpenCV order, 32001 = none) with
  ``camera_full_depths/<sub>/<scene>/<frame>_composed.png`` (uint16 mm, with background);
  ``_mask.png`` 3 channels, ids in channel 2, 255 background; ``_coord.png`` BGR of
  ``(x, y, 1 - z)`` in [0, 1]; ``_meta.txt`` ``id cls synset model`` (CAMERA, class 0 a
  distractor) or ``id cls name`` (Real);
- ``gts/{val,real_test}/results_{val,real_test}_<scene>_<frame>.pkl``: ``gt_class_ids``,
  ``gt_bboxes``, ``gt_RTs``, ``gt_scales`` and NOCS's key ``handle_visibility``;
- SPD's ``_label.pkl``: train style (``class_ids`` a list of 1 to 6, ``bboxes``,
  ``scales``, ``rotations``, ``translations`` float32, ``instance_ids``, ``model_list``) and
  test style (also ``size``, ``poses``, ``handle_visibility``), mugs relabelled into SPD's
  body-centred frame with ``obj_models/mug_meta.pkl``;
- models: CAMERA ``obj_models/{train,val}/<synset>/<id>/model.obj`` (normalised, mirrored
  in z) with ``bbox.txt`` (max row, min row); Real ``obj_models/real_{train,test}/<name>.obj``
  (metric, NOCS frame) with ``<name>.txt`` (metric extents); SPD's
  ``obj_models/<split>.pkl`` (NOCS units, un-mirrored, mugs re-centred);
- Mask R-CNN results: SPD's ``mrcnn_results/{val,real_test}/results_{val,test}_*.pkl``
  (``class_ids``, ``rois``, ``scores``, ``masks`` (H, W, N) bool) and DualPoseNet's
  ``segmentation_results/REAL275/results_test_*.pkl`` (``pred_*`` and ``gt_*``).

Shapes are unions of axis-aligned boxes, so a cloud's box is known exactly: a generic one
with a bump on its +z side off-centre in x (a z mirror moves it), and mugs with a handle
on +x (SPD's re-centring moves them).
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

H, W = 480, 640
CAMERA_K = (577.5, 577.5, 319.5, 239.5)
REAL_K = (591.0125, 590.16775, 322.525, 244.11084)
SYNSETS = {1: "02876657", 2: "02880940", 3: "02942699", 4: "02946921", 5: "03642806", 6: "03797390"}
NO_DEPTH = 32001


def generic_boxes(a, b, c, d):
    """Box x [-a, a], y [-b, b], z [-c, c - d] plus a bump x [a/3, a], z [c - d, c]: tight
    box centred, and not symmetric in z."""
    return [((-a, -b, -c), (a, b, c - d)), ((a / 3, -b / 4, c - d), (a, b / 4, c))]


def mug_boxes(a, b, h):
    """Body x [-a, a - h], z [-r, r] (r = a - h/2), handle x [a - h, a] on +x."""
    r = a - h / 2
    return [((-a, -b, -r), (a - h, b, r)), ((a - h, -b / 2, -r / 4), (a, b / 2, r / 4))]


@dataclass
class Model:
    """One model: its boxes in the NOCS frame, NOCS units (tight box diagonal 1)."""

    class_id: int
    name: str
    boxes: list
    metric_diagonal: float  # Real models: the metric size the .obj is stored at

    @property
    def extents(self) -> np.ndarray:
        lo = np.min([b[0] for b in self.boxes], 0)
        hi = np.max([b[1] for b in self.boxes], 0)
        return hi - lo

    def mesh(self):
        """``(V, 3)`` vertices and ``(F, 3)`` faces of the union of the boxes."""
        corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
        quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
        verts, faces = [], []
        for lo, hi in self.boxes:
            base = len(verts) * 8
            lo, hi = np.array(lo), np.array(hi)
            verts.append(lo + corners * (hi - lo))
            for q in quads:
                faces += [
                    (base + q[0], base + q[1], base + q[2]),
                    (base + q[0], base + q[2], base + q[3]),
                ]
        return np.concatenate(verts), np.array(faces)

    def points(self, n: int, seed: int) -> np.ndarray:
        """``(8B + n, 3)`` NOCS-frame points on the surface: every box corner (so the cloud's
        box is the model's exactly) and ``n`` more by area."""
        v, f = self.mesh()
        tri = v[f]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        rng = np.random.default_rng(seed)
        pick = rng.choice(len(f), n, p=area / area.sum())
        u, w = rng.random((2, n, 1))
        su = np.sqrt(u)
        p = (1 - su) * tri[pick, 0] + su * (1 - w) * tri[pick, 1] + su * w * tri[pick, 2]
        return np.concatenate([v, p])


def normalised(class_id: int, name: str, boxes, metric_diagonal: float) -> Model:
    boxes = [(np.array(lo, float), np.array(hi, float)) for lo, hi in boxes]
    diag = np.linalg.norm(np.max([b[1] for b in boxes], 0) - np.min([b[0] for b in boxes], 0))
    return Model(class_id, name, [(lo / diag, hi / diag) for lo, hi in boxes], metric_diagonal)


def spd_mug_meta(points: np.ndarray) -> tuple[np.ndarray, float]:
    """SPD's ``shape_data.py`` re-centring of a mug: shift along x, then unit diagonal."""
    shift = np.array([(points[:, 2].min() - points[:, 2].max()) / 2 - points[:, 0].min(), 0, 0])
    size = 2 * np.abs(points + shift).max(0)
    return shift, float(1 / np.linalg.norm(size))


@dataclass
class Instance:
    inst_id: int
    model: Model
    rect: tuple  # y1, x1, y2, x2 of its mask
    R: np.ndarray
    t: np.ndarray
    s: float  # metric box diagonal (NOCS frame)
    handle: int = 1
    score: float = 0.9  # its Mask R-CNN detection score

    @property
    def sRT(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.s * self.R
        T[:3, 3] = self.t
        return T


@dataclass
class Frame:
    split: str  # camera_train | camera_val | real_train | real_test
    scene: str
    frame: str
    instances: list
    distractor: tuple | None = None  # (inst_id, rect): a class-0 object in the mask

    @property
    def annotated(self) -> list:
        return sorted(self.instances, key=lambda i: i.inst_id)


@dataclass
class Release:
    """What the fixture wrote: its frames and models, and where."""

    root: Path
    spelling: str
    frames: dict = field(default_factory=dict)  # split -> [Frame]
    models: dict = field(default_factory=dict)  # split -> {name: Model}
    mug_meta: dict = field(default_factory=dict)  # name -> (shift, scale)

    def frame(self, split: str) -> Frame:
        return self.frames[split][0]

    def folder(self, split: str) -> Path:
        camera = split.startswith("camera")
        sub = split.split("_")[1]
        top = (
            ("CAMERA" if camera else "Real")
            if self.spelling == "spd"
            else ("camera" if camera else "real")
        )
        return self.root / top / sub


def rotation(seed: int) -> np.ndarray:
    v = np.random.default_rng(seed).normal(size=3)
    return cv2.Rodrigues(v / np.linalg.norm(v) * 0.9)[0]


def _scene_models() -> dict:
    return {
        "real_test": {
            "bottle_red_norm": normalised(1, "bottle_red_norm", generic_boxes(3, 10, 3, 0.5), 0.21),
            "camera_canon_norm": normalised(
                3, "camera_canon_norm", generic_boxes(6, 4, 4, 1.5), 0.14
            ),
            "can_tall_norm": normalised(4, "can_tall_norm", generic_boxes(3, 6, 3, 0.3), 0.15),
            "can_short_norm": normalised(4, "can_short_norm", generic_boxes(3, 4, 3, 0.3), 0.12),
            "mug_white_green_norm": normalised(
                6, "mug_white_green_norm", mug_boxes(6, 4.5, 2), 0.16
            ),
        },
        "real_train": {
            "mug_daniel_norm": normalised(6, "mug_daniel_norm", mug_boxes(5.5, 5, 1.8), 0.15),
            "bowl_blue_norm": normalised(2, "bowl_blue_norm", generic_boxes(8, 3, 8, 0.5), 0.18),
        },
        "camera_val": {
            "5d72df6bc7e93e6dd0cd466c08863ebd": normalised(
                3, "5d72df6bc7e93e6dd0cd466c08863ebd", generic_boxes(5, 4, 3, 1.2), 1.0
            ),
            "9af98540f45411467246665d3d3724c": normalised(
                6, "9af98540f45411467246665d3d3724c", mug_boxes(6, 5, 2.2), 1.0
            ),
        },
        "camera_train": {
            "1a1c0a8d4bad82169f0594e65f756cf5": normalised(
                1, "1a1c0a8d4bad82169f0594e65f756cf5", generic_boxes(2.5, 9, 2.5, 0.4), 1.0
            ),
        },
    }


def _frames(models: dict) -> dict:
    rt, rtr, cv, ct = (models[k] for k in ("real_test", "real_train", "camera_val", "camera_train"))

    def inst(i, model, rect, seed, t, s, handle=1, score=0.9):
        return Instance(i, model, rect, rotation(seed), np.array(t, float), s, handle, score)

    return {
        "real_test": [
            Frame(
                "real_test",
                "scene_1",
                "0000",
                [  # classes [1, 3, 4, 4, 6]; the mug's handle is hidden
                    inst(
                        1,
                        rt["bottle_red_norm"],
                        (40, 30, 160, 110),
                        1,
                        (-0.2, -0.1, 0.9),
                        0.21,
                        score=0.918,
                    ),
                    inst(
                        2,
                        rt["camera_canon_norm"],
                        (40, 150, 140, 260),
                        2,
                        (-0.05, -0.1, 0.95),
                        0.14,
                        score=0.85,
                    ),
                    inst(
                        3,
                        rt["can_tall_norm"],
                        (200, 40, 300, 120),
                        3,
                        (-0.2, 0.05, 0.85),
                        0.15,
                        score=0.77,
                    ),
                    inst(
                        4,
                        rt["can_short_norm"],
                        (200, 160, 280, 240),
                        4,
                        (-0.05, 0.05, 0.9),
                        0.12,
                        score=0.64,
                    ),
                    inst(
                        5,
                        rt["mug_white_green_norm"],
                        (300, 300, 420, 440),
                        5,
                        (0.1, 0.1, 0.8),
                        0.16,
                        0,
                        0.55,
                    ),
                ],
            )
        ],
        "real_train": [
            Frame(
                "real_train",
                "scene_2",
                "0000",
                [
                    inst(
                        1, rtr["mug_daniel_norm"], (100, 100, 220, 230), 11, (0.0, 0.0, 0.7), 0.15
                    ),
                    inst(2, rtr["bowl_blue_norm"], (250, 300, 350, 460), 12, (0.1, 0.1, 0.8), 0.18),
                ],
            )
        ],
        "camera_val": [
            Frame(
                "camera_val",
                "00000",
                "0000",
                [
                    inst(
                        1,
                        cv["5d72df6bc7e93e6dd0cd466c08863ebd"],
                        (60, 60, 180, 200),
                        21,
                        (-0.1, -0.05, 0.9),
                        0.17,
                        score=0.97,
                    ),
                    inst(
                        3,
                        cv["9af98540f45411467246665d3d3724c"],
                        (250, 350, 380, 500),
                        22,
                        (0.15, 0.1, 1.0),
                        0.13,
                        score=0.88,
                    ),
                ],
                distractor=(2, (300, 60, 360, 200)),
            )
        ],
        "camera_train": [
            Frame(
                "camera_train",
                "00000",
                "0000",
                [
                    inst(
                        1,
                        ct["1a1c0a8d4bad82169f0594e65f756cf5"],
                        (80, 80, 240, 160),
                        31,
                        (0.0, 0.0, 0.8),
                        0.22,
                    )
                ],
            )
        ],
    }


def _write_png(path: Path, image: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), image), path


def _dump(path: Path, data) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        pickle.dump(data, f)


def _write_obj(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in v] + [
        f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f
    ]
    path.write_text("\n".join(lines) + "\n")


def _frame_images(fr: Frame, camera: bool):
    rng = np.random.default_rng(7)
    color = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    ids = np.full((H, W), 255, np.uint8)
    mm = np.zeros((H, W), np.uint16)
    coord = np.zeros((H, W, 3), np.uint8)
    for k, ins in enumerate(fr.instances):
        y1, x1, y2, x2 = ins.rect
        ids[y1:y2, x1:x2] = ins.inst_id
        mm[y1:y2, x1:x2] = 650 + 40 * k
        ext = ins.model.extents
        xs = np.linspace(-ext[0] / 2, ext[0] / 2, x2 - x1)
        ys = np.linspace(ext[1] / 2, -ext[1] / 2, y2 - y1)
        # the NOCS recipe read backwards: (R, G, B) = (x, y, 1 - z) + 0.5 ... as BGR
        coord[y1:y2, x1:x2, 2] = np.round((xs[None, :] + 0.5) * 255)
        coord[y1:y2, x1:x2, 1] = np.round((ys[:, None] + 0.5) * 255)
        coord[y1:y2, x1:x2, 0] = np.round((0.5 - ext[2] / 2) * 255)
    if fr.distractor:
        i, (y1, x1, y2, x2) = fr.distractor
        ids[y1:y2, x1:x2] = i
        mm[y1:y2, x1:x2] = 900
    if camera:  # objects only, 32001 elsewhere, in channels 1 (high byte) and 2 (low byte)
        raw = np.where(ids == 255, NO_DEPTH, mm).astype(np.uint32)
        depth = np.zeros((H, W, 3), np.uint8)
        depth[..., 1], depth[..., 2] = raw // 256, raw % 256
    else:
        depth = np.where(ids == 255, 1200, mm).astype(np.uint16)
    composed = np.where(ids == 255, 1500, mm).astype(np.uint16)
    return color, depth, np.stack([ids, ids, ids], -1), coord, composed


def _spd_label(rel: Release, fr: Frame, test_style: bool) -> dict:
    """SPD's ``_label.pkl`` of a frame: mugs relabelled into SPD's body-centred frame."""
    ins = fr.annotated
    R = np.array([i.R for i in ins])
    t = np.array([i.t for i in ins])
    s = np.array([i.s for i in ins])
    size = []
    for k, i in enumerate(ins):
        ext = i.model.extents
        if i.model.class_id == 6:
            shift, scale = rel.mug_meta[i.model.name]
            t[k] = t[k] - s[k] * R[k] @ shift
            s[k] = s[k] / scale
            size.append(scale * (ext + 2 * np.abs(shift)))  # 2 max |points| in SPD's frame
        else:
            size.append(ext)
    label = {
        "class_ids": [i.model.class_id for i in ins],  # int list, 1 to 6
        "bboxes": np.array([i.rect for i in ins], np.int32),
        "scales": s.astype(np.float32),
        "rotations": R.astype(np.float32),
        "translations": t.astype(np.float32),
        "instance_ids": [i.inst_id for i in ins],
        "model_list": [i.model.name for i in ins],
    }
    if test_style:
        poses = np.tile(np.eye(4, dtype=np.float32), (len(ins), 1, 1))
        poses[:, :3, :3] = s[:, None, None] * R
        poses[:, :3, 3] = t
        label.update(
            class_ids=np.array(label["class_ids"]),
            size=np.array(size),
            poses=poses,
            handle_visibility=np.array([i.handle for i in ins]),
        )
    return label


def write_release(root: str | Path, spelling: str = "nocs") -> Release:
    """Write the fixture under ``root`` in the NOCS release's (``"nocs"``) or SPD's
    (``"spd"``) folder spelling and return what it wrote."""
    root = Path(root)
    models = _scene_models()
    rel = Release(root, spelling, _frames(models), models)
    obj = root / "obj_models"
    for split, by_name in models.items():
        camera = split.startswith("camera")
        sub = split.split("_")[1] if camera else split
        spd_points = {}
        for name, m in by_name.items():
            pts = m.points(1016, seed=len(name))
            if m.class_id == 6:
                rel.mug_meta[name] = spd_mug_meta(pts)
                shift, scale = rel.mug_meta[name]
                pts = scale * (pts + shift)
            spd_points[name] = pts.astype(np.float32)
            v, f = m.mesh()
            if camera:  # ShapeNet files: normalised, mirrored in z against NOCS
                folder = obj / sub / SYNSETS[m.class_id] / name
                _write_obj(folder / "model.obj", v * [1, 1, -1], f)
                hi, lo = (v * [1, 1, -1]).max(0), (v * [1, 1, -1]).min(0)
                (folder / "bbox.txt").write_text(
                    f"{hi[0]} {hi[1]} {hi[2]}\n{lo[0]} {lo[1]} {lo[2]}\n"
                )
            else:  # scanned: metric, NOCS frame, with the metric extents beside
                _write_obj(obj / sub / f"{name}.obj", v * m.metric_diagonal, f)
                e = m.extents * m.metric_diagonal
                (obj / sub / f"{name}.txt").write_text(f"{e[0]} {e[1]} {e[2]}\n")
        _dump(obj / f"{split}.pkl", spd_points)
    _dump(obj / "mug_meta.pkl", {k: [v[0], v[1]] for k, v in rel.mug_meta.items()})

    for split, frames in rel.frames.items():
        camera = split.startswith("camera")
        for fr in frames:
            folder = rel.folder(split) / fr.scene
            stem = folder / fr.frame
            color, depth, mask, coord, composed = _frame_images(fr, camera)
            _write_png(Path(f"{stem}_color.png"), color)
            _write_png(Path(f"{stem}_depth.png"), depth)
            _write_png(Path(f"{stem}_mask.png"), mask)
            _write_png(Path(f"{stem}_coord.png"), coord)
            if camera:
                sub = split.split("_")[1]
                _write_png(
                    root / "camera_full_depths" / sub / fr.scene / f"{fr.frame}_composed.png",
                    composed,
                )
            lines = []
            for i in sorted(
                fr.instances + ([fr.distractor] if fr.distractor else []),
                key=lambda x: x.inst_id if isinstance(x, Instance) else x[0],
            ):
                if isinstance(i, Instance):
                    name, cls = i.model.name, i.model.class_id
                    lines.append(
                        f"{i.inst_id} {cls} {SYNSETS[cls]} {name}"
                        if camera
                        else f"{i.inst_id} {cls} {name}"
                    )
                else:
                    lines.append(f"{i[0]} 0 03211117 distractor_tv")
            Path(f"{stem}_meta.txt").write_text("\n".join(lines) + "\n")
            test_split = split in ("camera_val", "real_test")
            label = _spd_label(rel, fr, test_style=test_split)
            _dump(Path(f"{stem}_label.pkl"), label)
            ins = fr.annotated
            if test_split:  # NOCS's gts/: rows in ascending instance id, NOCS frame
                name = "val" if camera else "real_test"
                _dump(
                    root / "gts" / name / f"results_{name}_{fr.scene}_{fr.frame}.pkl",
                    {
                        "image_path": f"{rel.folder(split)}/{fr.scene}/{fr.frame}",
                        "gt_class_ids": np.array([i.model.class_id for i in ins], np.int32),
                        "gt_bboxes": np.array([i.rect for i in ins], np.int32),
                        "gt_RTs": np.array([i.sRT for i in ins]),
                        "gt_scales": np.array([i.model.extents for i in ins]),
                        "handle_visibility": np.array([i.handle for i in ins]),
                    },
                )
                masks = np.stack([mask[..., 2] == i.inst_id for i in ins], -1)
                spd = {
                    "class_ids": np.array([i.model.class_id for i in ins], np.int32),
                    "rois": np.array([i.rect for i in ins], np.int32),
                    "scores": np.array([i.score for i in ins], np.float32),
                    "masks": masks,
                }
                short = "val" if camera else "test"
                _dump(
                    root
                    / "mrcnn_results"
                    / ("val" if camera else "real_test")
                    / f"results_{short}_{fr.scene}_{fr.frame}.pkl",
                    spd,
                )
                if not camera:  # DualPoseNet's segmentation results
                    _dump(
                        root
                        / "segmentation_results"
                        / "REAL275"
                        / f"results_test_{fr.scene}_{fr.frame}.pkl",
                        {
                            "image_path": f"data/real/test/{fr.scene}/{fr.frame}",
                            "gt_class_ids": spd["class_ids"],
                            "gt_bboxes": spd["rois"],
                            "gt_RTs": np.array([i.sRT for i in ins]),
                            "gt_scales": np.array([i.model.extents for i in ins]),
                            "gt_handle_visibility": np.array([i.handle for i in ins]),
                            "pred_class_ids": spd["class_ids"],
                            "pred_bboxes": spd["rois"],
                            "pred_scores": spd["scores"],
                            "pred_masks": masks,
                        },
                    )
    return rel
