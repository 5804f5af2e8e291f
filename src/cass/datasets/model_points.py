"""Ground-truth canonical clouds of annotated instances: the ``model_points`` of an item.

Where they come from, by kind of dataset root:

- a ``cass generate`` tree: ``obj_models/<split>/<synset>/<model_id>/points.npy``, the
  ``(M, 3)`` metric cloud written with the frames (required: a missing file is an
  :class:`~cass.errors.InputError` naming it);
- the NOCS data (:mod:`cass.datasets.nocs_models`), always in the NOCS frame of the
  ``gts/`` poses, in order of preference:

  1. the model mesh: ``obj_models/<train|val>/<synset>/<model_id>/model.obj`` (CAMERA,
     mirrored back in z: the files are mirrored against the NOCS frame) or
     ``obj_models/<real_train|real_test>/<model_id>.obj`` (Real), sampled by area
     (:data:`MESH_POINTS` points, seeded by the model id) after centring it on its tight
     box and scaling its box diagonal to 1 (the NOCS normalisation);
  2. an SPD pickle ``obj_models/<split>.pkl`` (``camera_train``, ``camera_val``,
     ``real_train``, ``real_test``): ``{model_id: (N, 3)}`` in NOCS units; its mugs,
     which SPD re-centres on their bodies, are moved back with ``obj_models/mug_meta.pkl``;
  3. otherwise the instance's own NOCS-map values at its visible pixels, with a one-time
     warning: this is only the **visible** part of the surface, so a reconstruction loss
     against it rewards shapes that are open at the back.

  NOCS-unit points are made metric with the instance's scale ``s`` (the cube root of
  ``det`` of its ``sRT``), which also holds CAMERA's per-frame random model scales. For a
  union of splits (``camera_train+real_train``) each frame's models come from its own split.
"""

from __future__ import annotations

import warnings
import zlib
from pathlib import Path

import numpy as np

from cass.categories import by_id
from cass.datasets.nocs_models import (
    CAMERA_MIRROR,
    MUG_CLASS_ID,
    MugMeta,
    is_camera_split,
    mesh_path,
    mug_points_to_nocs,
)
from cass.datasets.pickles import load_pickle
from cass.datasets.record import FrameRecord
from cass.errors import InputError

__all__ = ["ModelPointSource", "MESH_POINTS", "FALLBACK_POINTS"]

MESH_POINTS = 2048  # points sampled on a NOCS model mesh (NOCS units)
FALLBACK_POINTS = 2048  # most NOCS-map points kept for an instance without a model


class ModelPointSource:
    """Finds the canonical metric cloud of each annotated instance of one split.

    Args:
        root: dataset root.
        split: the split (cass or NOCS name).
        kind: ``"cass"`` or ``"nocs"`` (:attr:`NocsDataset.kind`).
    """

    def __init__(self, root: str | Path, split: str, kind: str):
        self.root = Path(root)
        self.split = split
        self.kind = kind
        self._clouds: dict[str, np.ndarray] = {}  # per process: path or class/model -> cloud
        self._spd: dict | None = None
        self._mug_meta = MugMeta(self.root)
        self._parts: dict[str, ModelPointSource] = {}  # the splits of a union, by name
        self._warned = False

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        # reloaded lazily in worker processes
        state["_clouds"], state["_spd"], state["_parts"] = {}, None, {}
        state["_mug_meta"] = MugMeta(self.root)
        return state

    def points_path(self, class_id: int, model_id: str) -> Path:
        """``obj_models/<split>/<synset>/<model_id>/points.npy`` of a cass tree."""
        synset = by_id(class_id).synset
        return self.root / "obj_models" / self.split / synset / model_id / "points.npy"

    def check(self, class_id: int, model_id: str) -> None:
        """Raise :class:`InputError` when a cass tree lacks an instance's ``points.npy``."""
        if self.kind == "cass":
            path = self.points_path(class_id, model_id)
            if not path.is_file():
                raise InputError(
                    f"{path}: model points file not found (the canonical cloud of "
                    f"{by_id(class_id).name} {model_id!r}); regenerate the split with "
                    "cass generate"
                )

    def metric_points(self, record: FrameRecord, row: int) -> np.ndarray:
        """The ``(N0, 3)`` float32 canonical metric cloud of annotated instance ``row``."""
        if "+" in self.split:  # a union: the frame's own split, "<split>/<scene>/<frame>"
            part = record.name.split("/")[0]
            if part not in self._parts:
                self._parts[part] = ModelPointSource(self.root, part, self.kind)
            return self._parts[part].metric_points(record, row)
        class_id = int(record.class_ids[row])
        model_id = str(record.model_ids[row])
        if self.kind == "cass":
            return self._cass_points(class_id, model_id)
        s = float(np.cbrt(np.linalg.det(record.RTs[row][:3, :3])))
        unit = self._nocs_model(class_id, model_id)
        if unit is None:
            unit = self._from_nocs_map(record, row)
        return (unit * s).astype(np.float32)

    def _cass_points(self, class_id: int, model_id: str) -> np.ndarray:
        path = self.points_path(class_id, model_id)
        key = str(path)
        if key not in self._clouds:
            self.check(class_id, model_id)
            try:
                pts = np.load(path, allow_pickle=False)
            except (OSError, ValueError) as exc:
                raise InputError(f"{path}: not a readable .npy cloud ({exc})") from None
            if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
                raise InputError(f"{path}: expected an (M, 3) cloud, got shape {pts.shape}")
            if not np.all(np.isfinite(pts)):
                raise InputError(f"{path}: the cloud has non-finite values")
            self._clouds[key] = pts.astype(np.float32)
        return self._clouds[key]

    def _nocs_model(self, class_id: int, model_id: str) -> np.ndarray | None:
        """NOCS-unit cloud in the NOCS frame from the model mesh or an SPD pickle; None when
        there is neither."""
        key = f"{class_id}/{model_id}"
        if key not in self._clouds:
            mesh = mesh_path(self.root, self.split, class_id, model_id)
            if not mesh.is_file() and not is_camera_split(self.split):
                mesh = mesh.with_name(f"{model_id}_norm.obj")
            if mesh.is_file():
                pts = self._sample_mesh(mesh, class_id, model_id)
            else:
                pts = self._spd_points(class_id, model_id)
            if pts is None:
                return None
            self._clouds[key] = pts
        return self._clouds[key]

    def _sample_mesh(self, mesh: Path, class_id: int, model_id: str) -> np.ndarray:
        from cass.shapes.importer import load_mesh
        from cass.shapes.sampling import sample_surface

        shape = load_mesh(
            mesh, by_id(class_id).name, size=1.0, size_mode="diagonal", align_handle=False
        )
        seed = zlib.crc32(model_id.encode())
        pts = sample_surface(shape.vertices, shape.faces, MESH_POINTS, seed, name=str(mesh))
        pts = pts.points.astype(np.float64)
        if is_camera_split(self.split):
            pts = pts * CAMERA_MIRROR  # CAMERA's model.obj is mirrored in z against NOCS
        return pts.astype(np.float32)

    def _spd_points(self, class_id: int, model_id: str) -> np.ndarray | None:
        pkl = self.root / "obj_models" / f"{self.split}.pkl"
        if self._spd is None:
            self._spd = load_pickle(pkl) if pkl.is_file() else {}  # model_id -> (N, 3)
        if model_id not in self._spd:
            return None
        try:
            pts = np.asarray(self._spd[model_id], np.float64)
        except (TypeError, ValueError):
            pts = np.zeros((0,))
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0 or not np.isfinite(pts).all():
            raise InputError(
                f"{pkl}: model {model_id!r} has shape {pts.shape}; expected (N, 3) points"
            )
        if class_id == MUG_CLASS_ID:  # SPD re-centres mugs on their bodies: move them back
            shift, scale = self._mug_meta.get(model_id, str(pkl))
            pts = mug_points_to_nocs(pts, shift, scale)
        return pts.astype(np.float32)

    def _from_nocs_map(self, record: FrameRecord, row: int) -> np.ndarray:
        if not self._warned:
            self._warned = True
            warnings.warn(
                f"{self.root / 'obj_models'}: no model points or meshes for split "
                f"{self.split!r}; model_points come from each instance's NOCS map (its "
                "visible surface only, scaled to metres)",
                stacklevel=3,
            )
        m = record.instance_mask(row)
        pts = record.coord[m].astype(np.float32)
        if len(pts) > FALLBACK_POINTS:
            rng = np.random.default_rng(zlib.crc32(f"{record.name}/{row}".encode()))
            pts = pts[np.sort(rng.choice(len(pts), FALLBACK_POINTS, replace=False))]
        return pts
