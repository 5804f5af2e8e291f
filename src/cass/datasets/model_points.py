"""Ground-truth canonical clouds of annotated instances: the ``model_points`` of an item.

Where they come from, by kind of dataset root:

- a ``cass generate`` tree: ``obj_models/<split>/<synset>/<model_id>/points.npy``, the
  ``(M, 3)`` metric cloud written with the frames (required: a missing file is an
  :class:`~cass.errors.InputError` naming it);
- the NOCS data, in order of preference:

  1. an SPD-style pickle ``obj_models/<split>.pkl`` (``camera_train``, ``camera_val``,
     ``real_train``, ``real_test``): ``{model_id: (N, 3)}`` in NOCS units;
  2. the model mesh: ``obj_models/<train|val>/<synset>/<model_id>/model.obj`` (CAMERA) or
     ``obj_models/<real_train|real_test>/<model_id>.obj`` (Real), sampled by area
     (:data:`MESH_POINTS` points, seeded by the model id) after centring it on its tight
     box and scaling its box diagonal to 1 (the NOCS normalisation);
  3. otherwise the instance's own NOCS-map values at its visible pixels, with a one-time
     warning: this is only the **visible** part of the surface, so a reconstruction loss
     against it rewards shapes that are open at the back.

  NOCS-unit points are made metric with the instance's scale ``s`` (the cube root of
  ``det`` of its ``sRT``), which also holds CAMERA's per-frame random model scales.
"""

from __future__ import annotations

import warnings
import zlib
from pathlib import Path

import numpy as np

from cass.categories import by_id
from cass.datasets.reader import load_pickle
from cass.datasets.record import FrameRecord
from cass.errors import InputError

__all__ = ["ModelPointSource", "MESH_POINTS", "FALLBACK_POINTS"]

MESH_POINTS = 2048  # points sampled on a NOCS model mesh (NOCS units)
FALLBACK_POINTS = 2048  # most NOCS-map points kept for an instance without a model
_NOCS_MODEL_DIRS = {
    "camera_train": "train",
    "camera_val": "val",
    "real_train": "real_train",
    "real_test": "real_test",
}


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
        self._warned = False

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_clouds"], state["_spd"] = {}, None  # reloaded lazily in worker processes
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
        """NOCS-unit cloud from an SPD pickle or a model mesh; None when there is neither."""
        key = f"{class_id}/{model_id}"
        if key in self._clouds:
            return self._clouds[key]
        models = self.root / "obj_models"
        if self._spd is None:
            pkl = models / f"{self.split}.pkl"
            self._spd = {}
            if pkl.is_file():
                self._spd = load_pickle(pkl)  # SPD's dict: model_id -> (N, 3) points
        if model_id in self._spd:
            pts = np.asarray(self._spd[model_id], np.float32)
            if pts.ndim != 2 or pts.shape[1] != 3:
                raise InputError(
                    f"{models / (self.split + '.pkl')}: model {model_id!r} has shape "
                    f"{pts.shape}; expected (N, 3)"
                )
            self._clouds[key] = pts
            return pts
        sub = _NOCS_MODEL_DIRS.get(self.split, self.split)
        candidates = [
            models / sub / by_id(class_id).synset / model_id / "model.obj",
            models / sub / f"{model_id}.obj",
            models / sub / f"{model_id}_norm.obj",
        ]
        mesh = next((p for p in candidates if p.is_file()), None)
        if mesh is None:
            return None
        from cass.shapes.importer import load_mesh
        from cass.shapes.sampling import sample_surface

        shape = load_mesh(
            mesh, by_id(class_id).name, size=1.0, size_mode="diagonal", align_handle=False
        )
        seed = zlib.crc32(model_id.encode())
        pts = sample_surface(shape.vertices, shape.faces, MESH_POINTS, seed, name=str(mesh))
        self._clouds[key] = pts.points.astype(np.float32)
        return self._clouds[key]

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
