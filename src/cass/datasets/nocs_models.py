"""The object models of the real NOCS data, read the way the NOCS and SPD releases read them.

Files under ``<root>/obj_models/`` (``<sub>`` is ``train`` / ``val`` for ``camera_train`` /
``camera_val`` and ``real_train`` / ``real_test`` for the Real splits):

- CAMERA: ``<sub>/<synset>/<model_id>/model.obj`` (normalised, box diagonal 1, and
  **mirrored in z** against the NOCS frame: SPD multiplies its points by ``(1, 1, -1)``)
  and ``bbox.txt`` beside it (two rows, the box's max and min corners; NOCS's
  ``dataset.py`` takes their difference as the instance's extents).
- Real: ``<sub>/<model_name>.obj`` (metric, in the NOCS frame) and ``<model_name>.txt``
  (its metric extents; NOCS divides them by their norm).
- SPD: ``<split>.pkl``, ``{model_id: (1024, 3) points}`` in NOCS units and the NOCS frame,
  **except mugs**, which SPD moves and rescales so that the body, not the handle's box, is
  centred: its points are ``scale * (p + shift)`` for NOCS-frame points ``p``, with
  ``mug_meta.pkl`` = ``{model_id: [shift (3,), scale]}``. SPD's ``_label.pkl`` poses of
  mugs follow that frame too: scale ``s / scale`` and translation ``t - s R shift`` for
  the NOCS-frame pose ``(s, R, t)``.

The functions here undo SPD's mug frame, so that everything cass reads is in the NOCS frame
(the frame of the ``gts/`` poses and of the NOCS maps).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cass.categories import by_id
from cass.datasets.pickles import load_pickle
from cass.errors import InputError

__all__ = [
    "MODEL_DIRS",
    "MUG_META",
    "MUG_CLASS_ID",
    "is_camera_split",
    "mesh_path",
    "box_path",
    "model_extents",
    "MugMeta",
    "mug_pose_to_nocs",
    "mug_points_to_nocs",
    "mug_size_to_nocs",
]

MODEL_DIRS = {
    "camera_train": "train",
    "camera_val": "val",
    "real_train": "real_train",
    "real_test": "real_test",
}
MUG_META = "mug_meta.pkl"
MUG_CLASS_ID = 6
CAMERA_MIRROR = np.array([1.0, 1.0, -1.0])  # CAMERA model.obj -> NOCS frame (and back)


def is_camera_split(split: str) -> bool:
    """Whether a NOCS split is CAMERA's (ShapeNet models in synset folders)."""
    return split.startswith("camera_")


def mesh_path(root: str | Path, split: str, class_id: int, model_id: str) -> Path:
    """The model mesh of an instance (it may not exist): CAMERA
    ``obj_models/<train|val>/<synset>/<model_id>/model.obj``, Real
    ``obj_models/<real_train|real_test>/<model_id>.obj``."""
    sub = Path(root) / "obj_models" / MODEL_DIRS.get(split, split)
    if is_camera_split(split):
        return sub / by_id(class_id).synset / model_id / "model.obj"
    return sub / f"{model_id}.obj"


def box_path(root: str | Path, split: str, class_id: int, model_id: str) -> Path:
    """The box file NOCS reads an instance's extents from: ``bbox.txt`` beside a CAMERA
    ``model.obj``, ``<model_id>.txt`` beside a Real one."""
    mesh = mesh_path(root, split, class_id, model_id)
    return mesh.with_name("bbox.txt") if is_camera_split(split) else mesh.with_suffix(".txt")


def model_extents(root: str | Path, split: str, class_id: int, model_id: str) -> np.ndarray | None:
    """``(3,)`` normalised box extents (diagonal 1) of an instance, from its box file as NOCS
    reads it, or ``None`` when there is no box file.

    Raises:
        InputError: naming the file, when it does not hold 3 positive extents (Real) or a
            max and a min corner (CAMERA).
    """
    path = box_path(root, split, class_id, model_id)
    if not path.is_file():
        return None
    try:
        values = np.array(path.read_text().split(), dtype=np.float64)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot read the model's box ({exc})") from None
    if is_camera_split(split):
        if values.shape != (6,):
            raise InputError(
                f"{path}: expected two rows of 3 numbers (the box's max and min corners), "
                f"got {values.size} numbers"
            )
        extents = values[:3] - values[3:]
    else:
        if values.shape != (3,):
            raise InputError(
                f"{path}: expected 3 numbers (the model's metric extents), got {values.size}"
            )
        extents = values
    if not (np.all(np.isfinite(extents)) and np.all(extents > 0)):
        raise InputError(f"{path}: expected positive extents, got {extents.tolist()}")
    return extents / np.linalg.norm(extents)


class MugMeta:
    """SPD's ``obj_models/mug_meta.pkl``, loaded on first use.

    Args:
        root: the NOCS data root.
    """

    def __init__(self, root: str | Path):
        self.path = Path(root) / "obj_models" / MUG_META
        self._data: dict | None = None

    def get(self, model_id: str, needed_by: str) -> tuple[np.ndarray, float]:
        """``(shift (3,), scale)`` of mug ``model_id``.

        Args:
            model_id: the mug's model id or name.
            needed_by: the file whose mug needs it, for messages.

        Raises:
            InputError: the file is missing, unreadable, or lacks the model.
        """
        if self._data is None:
            if not self.path.is_file():
                raise InputError(
                    f"{needed_by}: mug {model_id!r} is in SPD's re-centred mug frame; "
                    f"{self.path} (written by SPD with it) is needed to put it back in the "
                    "NOCS frame, and does not exist"
                )
            self._data = load_pickle(self.path)
        if model_id not in self._data:
            raise InputError(
                f"{self.path}: no entry for mug {model_id!r} (needed by {needed_by}); it has "
                f"{len(self._data)} mugs"
            )
        entry = self._data[model_id]
        try:
            shift = np.asarray(entry[0], np.float64).reshape(3)
            scale = float(np.asarray(entry[1]).reshape(()))
        except (TypeError, ValueError, IndexError):
            raise InputError(
                f"{self.path}: entry {model_id!r} is not [shift (3,), scale]"
            ) from None
        if not (np.all(np.isfinite(shift)) and np.isfinite(scale) and scale > 0):
            raise InputError(f"{self.path}: entry {model_id!r} has a bad shift or scale")
        return shift, scale


def mug_pose_to_nocs(
    R: np.ndarray, t: np.ndarray, s: float, shift: np.ndarray, scale: float
) -> tuple[float, np.ndarray]:
    """Undo SPD's mug relabelling of a pose: ``(s, t)`` in SPD's mug frame -> the NOCS
    frame's ``(s_nocs, t_nocs)`` (the rotation is unchanged).

    Args:
        R: ``(3, 3)`` rotation; t: ``(3,)`` translation, metres; s: SPD's scale.
        shift, scale: the mug's :class:`MugMeta` entry.
    """
    s_nocs = float(s) * scale
    return s_nocs, np.asarray(t, np.float64) + s_nocs * (np.asarray(R, np.float64) @ shift)


def mug_points_to_nocs(points: np.ndarray, shift: np.ndarray, scale: float) -> np.ndarray:
    """``(N, 3)`` SPD mug points (``scale * (p + shift)``) -> NOCS-frame points ``p``."""
    return np.asarray(points, np.float64) / scale - shift


def mug_size_to_nocs(size: np.ndarray, shift: np.ndarray, scale: float) -> np.ndarray:
    """SPD's ``size`` of a mug (``2 max |points|`` per axis in its frame) -> the NOCS box
    extents: the NOCS box is centred, so shifting it by ``shift`` grows each ``2 max |x|``
    by ``2 |shift|``."""
    return np.asarray(size, np.float64) / scale - 2 * np.abs(shift)
