"""Where object masks come from, behind one interface.

A *frame segmenter* maps a :class:`~cass.datasets.record.FrameRecord` (a frame of a
NOCS-format split) to :class:`~cass.inference.records.Detection` objects:

- ``gt``: the frame's ground-truth masks and classes (score 1), the protocol of the
  "with ground-truth masks" tables;
- ``precomputed:PATH``: Mask R-CNN results saved per frame in the SPD format (``class_ids``,
  ``rois``, ``scores``, ``masks (H, W, N)``) or the DualPoseNet format (``pred_class_ids``,
  ``pred_bboxes``, ``pred_scores``, ``pred_masks``), found as
  ``results_<split>_<scene>_<frame>.pkl`` (split without ``camera_`` / ``real_``, as SPD
  names them, or in full) in ``PATH`` or in its subfolder of the split: SPD's
  ``mrcnn_results/val`` and ``mrcnn_results/real_test``, DualPoseNet's
  ``segmentation_results/CAMERA25`` and ``REAL275``, or the split's own name. This is the
  REAL275 protocol of CASS and SPD (which ranks by these detections' scores:
  :func:`~cass.inference.pipeline.auto_score`);
- ``builtin[:CHECKPOINT]``: our own :class:`cass.segmentation.BuiltinSegmenter` (the
  bundled one by default), which needs only RGB-D and so also runs on a user's images.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np

from cass.categories import CATEGORIES
from cass.errors import InputError
from cass.inference.records import Detection

__all__ = [
    "GtSegmenter",
    "PrecomputedSegmenter",
    "BuiltinFrameSegmenter",
    "make_segmenter",
    "detections_from_pickle",
]

SPD_KEYS = ("class_ids", "scores", "masks")
DUALPOSENET_KEYS = ("pred_class_ids", "pred_scores", "pred_masks")
# the subfolders of a results folder that hold a split's pickles, besides the split's name
SPLIT_FOLDERS = {
    "camera_train": ("train",),
    "camera_val": ("val", "CAMERA25"),  # SPD's mrcnn_results/val, DualPoseNet's CAMERA25
    "real_train": (),
    "real_test": ("REAL275",),  # SPD's mrcnn_results/real_test, DualPoseNet's REAL275
}
_MAX_CLASS_ID = max(c.id for c in CATEGORIES)


class GtSegmenter:
    """Ground-truth masks of a frame (annotated instances only), score 1."""

    name = "gt"

    def __call__(self, record) -> list[Detection]:
        return [
            Detection(int(c), 1.0, record.instance_mask(i), int(record.instance_ids[i]))
            for i, c in enumerate(record.class_ids)
        ]


def detections_from_pickle(data: dict, source: str, shape: tuple[int, int]) -> list[Detection]:
    """Detections from one SPD- or DualPoseNet-style Mask R-CNN result dict.

    Args:
        data: the unpickled dict.
        source: its file name, for messages.
        shape: ``(H, W)`` of the frame.

    Raises:
        InputError: neither format, or arrays of inconsistent sizes.
    """
    if not isinstance(data, dict):
        raise InputError(f"{source}: expected a dict, got {type(data).__name__}")
    if all(k in data for k in SPD_KEYS):
        keys = SPD_KEYS
    elif all(k in data for k in DUALPOSENET_KEYS):
        keys = DUALPOSENET_KEYS
    else:
        raise InputError(
            f"{source}: neither SPD ({', '.join(SPD_KEYS)}) nor DualPoseNet "
            f"({', '.join(DUALPOSENET_KEYS)}) Mask R-CNN keys; it has {sorted(data)}"
        )
    try:
        cls = np.asarray(data[keys[0]]).reshape(-1).astype(int)
        scores = np.asarray(data[keys[1]], dtype=np.float64).reshape(-1)
        masks = np.asarray(data[keys[2]])
    except (TypeError, ValueError) as exc:
        raise InputError(f"{source}: {', '.join(keys)}: not numeric arrays ({exc})") from None
    n = len(cls)
    if n == 0:
        return []
    bad = (cls < 1) | (cls > _MAX_CLASS_ID)
    if bad.any():
        raise InputError(
            f"{source}: key {keys[0]!r} holds {cls.tolist()}; expected NOCS class ids 1 to "
            f"{_MAX_CLASS_ID} ({', '.join(f'{c.id}={c.name}' for c in CATEGORIES)})"
        )
    if masks.ndim == 2 and n == 1:
        masks = masks[:, :, None]
    if masks.shape != (*shape, n) or len(scores) != n:
        raise InputError(
            f"{source}: {n} class ids, {len(scores)} scores and masks of shape "
            f"{masks.shape}; expected masks (H, W, N) = {(*shape, n)}"
        )
    return [Detection(int(cls[i]), float(scores[i]), masks[:, :, i].astype(bool)) for i in range(n)]


class PrecomputedSegmenter:
    """Mask R-CNN results from per-frame pickles (SPD or DualPoseNet format).

    Args:
        folder: the results folder.

    Raises:
        InputError: ``folder`` is not a directory (a missing frame fails when it is asked).
    """

    name = "precomputed"

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise InputError(f"precomputed segmentation {self.folder}: not a directory")
        self.source = str(self.folder.resolve())  # recorded with inference results

    def path_for(self, frame_name: str) -> Path:
        """The pickle of frame ``"<split>/<scene>/<frame>"``; InputError if none exists."""
        split, scene, frame = frame_name.split("/")[-3:]
        short = split.split("_")[-1]
        names = [f"results_{s}_{scene}_{frame}.pkl" for s in dict.fromkeys((short, split))]
        tried = []
        subfolders = (split, *SPLIT_FOLDERS.get(split, ()))
        for folder in (self.folder, *(self.folder / sub for sub in subfolders)):
            for name in names:
                p = folder / name
                if p.is_file():
                    return p
                tried.append(str(p))
        raise InputError(
            f"precomputed segmentation: no result for frame {frame_name} (tried {', '.join(tried)})"
        )

    def __call__(self, record) -> list[Detection]:
        path = self.path_for(record.name)
        try:
            with open(path, "rb") as f:
                data = pickle.load(f)
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError) as exc:
            raise InputError(f"{path}: not a readable pickle ({exc})") from None
        return detections_from_pickle(data, str(path), record.depth.shape)


class BuiltinFrameSegmenter:
    """The builtin segmenter on a frame record (see :class:`cass.segmentation.BuiltinSegmenter`)."""

    name = "builtin"

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        device: str = "cpu",
        backend: str = "torch",
        onnx_dir: str | Path | None = None,
    ):
        from cass.segmentation import BuiltinSegmenter

        if checkpoint is None:
            from cass.pretrained import segmenter_path

            checkpoint = segmenter_path()
        self.segmenter = BuiltinSegmenter.from_checkpoint(
            checkpoint, device=device, backend=backend, onnx_dir=onnx_dir
        )
        self.source = str(checkpoint)  # recorded with inference results

    def __call__(self, record) -> list[Detection]:
        return self.segmenter(record.color, record.depth, K=record.intrinsics.K)


def make_segmenter(
    spec: str, device: str = "cpu", backend: str = "torch", onnx_dir: str | Path | None = None
):
    """A frame segmenter from ``gt``, ``builtin[:CHECKPOINT]`` or ``precomputed:PATH``;
    ``backend`` and ``onnx_dir`` as for :meth:`cass.segmentation.BuiltinSegmenter.from_checkpoint`
    (the others have no network)."""
    kind, _, arg = spec.partition(":")
    if kind == "gt" and not arg:
        return GtSegmenter()
    if kind == "builtin":
        return BuiltinFrameSegmenter(arg or None, device, backend, onnx_dir)
    if kind == "precomputed" and arg:
        return PrecomputedSegmenter(arg)
    raise InputError(
        f"--segmenter {spec!r}: expected 'gt', 'builtin', 'builtin:CHECKPOINT' or "
        "'precomputed:PATH'"
    )
