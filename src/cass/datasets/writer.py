"""Write frames, ground truth and models in the NOCS on-disk layout.

Layout written under ``root`` (``<split>`` is train, val or test)::

    cass_dataset.json                       manifest: format, intrinsics, generation arguments
    <split>/<scene:05d>/<frame:04d>_color.png, _depth.png, _mask.png, _coord.png, _meta.txt
    gts/<split>/results_<split>_<scene:05d>_<frame:04d>.pkl   NOCS ground-truth dict
    obj_models/<split>/<synset>/<model_id>/model.obj          metric canonical mesh
    obj_models/<split>/<synset>/<model_id>/points.npy         (M, 3) float32 surface cloud
    obj_models/<split>/<synset>/<model_id>/size.txt           metric extents "sx sy sz"

Depth is uint16 millimetres (Real style). Every file is written atomically and the
ground-truth pickle last, so its presence marks a complete frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cass.atomic import atomic_write_bytes, atomic_write_pickle, atomic_write_text
from cass.categories import by_id, by_name
from cass.datasets.encoding import (
    MetaLine,
    coord_to_png,
    depth_to_png16,
    encode_png,
    format_meta,
    mask_to_png,
)
from cass.datasets.record import FrameRecord

__all__ = [
    "model_is_complete",
    "frame_paths",
    "write_frame",
    "frame_is_complete",
    "model_dir",
    "write_model",
    "DISTRACTOR_SYNSET",
]

DISTRACTOR_SYNSET = "00000000"


def frame_paths(root: str | Path, split: str, scene: int, frame: int) -> dict[str, Path]:
    """Paths of one frame's files, keyed ``color, depth, mask, coord, meta, gt``."""
    root = Path(root)
    stem = root / split / f"{scene:05d}" / f"{frame:04d}"
    paths = {k: Path(f"{stem}_{k}.png") for k in ("color", "depth", "mask", "coord")}
    paths["meta"] = Path(f"{stem}_meta.txt")
    paths["gt"] = root / "gts" / split / f"results_{split}_{scene:05d}_{frame:04d}.pkl"
    return paths


def frame_is_complete(root: str | Path, split: str, scene: int, frame: int) -> bool:
    """True when every file of the frame exists (the ground truth is written last)."""
    return all(p.is_file() for p in frame_paths(root, split, scene, frame).values())


def write_frame(root: str | Path, split: str, scene: int, frame: int, record: FrameRecord) -> None:
    """Write ``record`` as frame ``frame`` of scene ``scene``; the gt pickle goes last."""
    paths = frame_paths(root, split, scene, frame)
    atomic_write_bytes(paths["color"], encode_png(np.ascontiguousarray(record.color[..., ::-1])))
    atomic_write_bytes(paths["depth"], encode_png(depth_to_png16(record.depth)))
    atomic_write_bytes(paths["mask"], encode_png(mask_to_png(record.mask)))
    valid = np.isin(record.mask, record.instance_ids)
    atomic_write_bytes(paths["coord"], encode_png(coord_to_png(record.coord, valid)))
    meta = [
        MetaLine(i, c, by_id(c).synset, m)
        for i, c, m in zip(record.instance_ids, record.class_ids, record.model_ids, strict=True)
    ]
    meta += [MetaLine(i, 0, DISTRACTOR_SYNSET, m) for i, m in record.extras.get("distractors", [])]
    atomic_write_text(paths["meta"], format_meta(sorted(meta)))
    gt = record.gt_dict()
    gt["image_path"] = f"{split}/{scene:05d}/{frame:04d}"
    atomic_write_pickle(paths["gt"], gt)


def model_dir(root: str | Path, split: str, category: str, model_id: str) -> Path:
    """Folder of one instance's model files."""
    return Path(root) / "obj_models" / split / by_name(category).synset / model_id


def model_is_complete(root: str | Path, split: str, shape) -> bool:
    """True when the model files of ``shape`` exist (``points.npy`` is written last)."""
    return (model_dir(root, split, shape.category, shape.instance) / "points.npy").is_file()


def write_model(root: str | Path, split: str, shape, points: np.ndarray) -> None:
    """Write a shape's canonical mesh (OBJ), surface cloud ``(M, 3)`` and metric size."""
    from cass.shapes.export import write_cloud, write_mesh

    folder = model_dir(root, split, shape.category, shape.instance)
    write_mesh(shape, folder / "model.obj")
    atomic_write_text(folder / "size.txt", " ".join(f"{v:.6f}" for v in shape.size) + "\n")
    write_cloud(points, folder / "points.npy")
