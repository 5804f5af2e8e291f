"""Assemble a :class:`~cass.shapes.mesh.Shape` from closed mesh pieces with per-vertex materials.

Every procedural generator builds its object from a few closed pieces (a revolved body, a
swept handle, a rounded box, ...). :class:`MeshBuilder` collects them with their colours,
specular strength and part label, orients each piece outwards, concatenates them and
re-centres the result on its tight axis-aligned box, as the canonical frame requires.
"""

from __future__ import annotations

import numpy as np

from cass.shapes.mesh import PART_BODY, Shape

__all__ = ["MeshBuilder", "signed_volume", "orient_outward", "jsonable"]


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume enclosed by a closed triangle mesh (positive when faces point outwards).

    Args:
        vertices: ``(V, 3)`` positions.
        faces: ``(F, 3)`` vertex indices.

    Returns:
        The volume (cubic units of ``vertices``); negative for an inside-out mesh.
    """
    v = np.asarray(vertices, dtype=np.float64)
    tri = v[np.asarray(faces)]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


def orient_outward(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Return ``faces`` (``(F, 3)``) wound so that a consistently wound closed mesh points out."""
    faces = np.asarray(faces)
    if signed_volume(vertices, faces) < 0:
        return faces[:, ::-1].copy()
    return faces


def jsonable(value):
    """Convert numpy scalars/arrays (possibly nested in dicts/lists) to plain Python values."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float):
        return round(value, 6)
    return value


class MeshBuilder:
    """Collects closed pieces and turns them into one centred :class:`Shape`.

    Example::

        b = MeshBuilder()
        b.add("body", v, f, colors=(0.8, 0.1, 0.1), specular=0.5)
        shape = b.build("mug", "seed00001", meta={"kind": "tapered"})
    """

    def __init__(self, cover_depth: float = 1e-3) -> None:
        self._pieces: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]] = []
        self._solids: list[tuple[int, object]] = []
        self.cover_depth = float(cover_depth)

    @property
    def n_faces(self) -> int:
        """Number of triangles added so far."""
        return sum(len(p[2]) for p in self._pieces)

    def add(
        self,
        name: str,
        vertices: np.ndarray,
        faces: np.ndarray,
        colors,
        specular,
        part: int = PART_BODY,
        orient: bool = True,
        solid=None,
    ) -> None:
        """Add one closed piece.

        Args:
            name: piece name recorded in ``meta["components"]`` (``"body"``, ``"handle"``).
            vertices: ``(V, 3)`` positions in metres (any frame; the whole shape is re-centred).
            faces: ``(F, 3)`` indices into ``vertices``, consistently wound.
            colors: ``(3,)`` one albedo for the piece or ``(V, 3)`` per vertex, in [0, 1].
            specular: a scalar or ``(V,)`` specular strength in [0, 1].
            part: part label for all vertices (``PART_BODY`` or ``PART_HANDLE``).
            orient: flip the winding if the piece encloses a negative volume.
            solid: optional signed distance function of the piece (see
                :mod:`cass.shapes.solids`), in the same frame as ``vertices``. Faces of other
                pieces more than ``cover_depth`` inside it are flagged ``Shape.interior``.
        """
        v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        if orient:
            f = orient_outward(v, f)
        c = np.asarray(colors, dtype=np.float64)
        c = np.broadcast_to(c, (len(v), 3)) if c.ndim == 1 else c.reshape(len(v), 3)
        s = np.broadcast_to(np.asarray(specular, dtype=np.float64), (len(v),))
        if solid is not None:
            self._solids.append((len(self._pieces), solid))
        self._pieces.append((name, v, f, np.clip(c, 0, 1), np.clip(s, 0, 1), int(part)))

    def build(self, category: str, instance: str, meta: dict | None = None) -> Shape:
        """Concatenate the pieces, centre the tight box on the origin and return the Shape.

        Faces lying entirely (centroid and corners) deeper than ``cover_depth`` inside another
        piece that was added with a ``solid`` are flagged in ``Shape.interior`` (``None``
        when no piece has a solid).

        ``meta`` gets ``components``: one ``{"name", "part", "faces": [start, stop],
        "vertices": [start, stop]}`` record per piece, in the order they were added.
        """
        if not self._pieces:
            raise ValueError(f"{category}/{instance}: no mesh pieces were added")
        verts, faces, cols, spec, parts, comps = [], [], [], [], [], []
        nv = nf = 0
        for name, v, f, c, s, part in self._pieces:
            verts.append(v)
            faces.append(f + nv)
            cols.append(c)
            spec.append(s)
            parts.append(np.full(len(v), part, dtype=np.int32))
            comps.append(
                {
                    "name": name,
                    "part": part,
                    "faces": [nf, nf + len(f)],
                    "vertices": [nv, nv + len(v)],
                }
            )
            nv += len(v)
            nf += len(f)
        v = np.concatenate(verts)
        f = np.concatenate(faces)
        interior = None
        if self._solids:
            centroid = v[f].mean(1)
            owner = np.repeat(np.arange(len(self._pieces)), [len(p[2]) for p in self._pieces])
            interior = np.zeros(len(f), dtype=bool)
            for k, sdf in self._solids:
                # only centroids inside the solid's box (shrunk by the depth) can be covered
                lo = self._pieces[k][1].min(0) + self.cover_depth
                hi = self._pieces[k][1].max(0) - self.cover_depth
                near = np.all((centroid > lo) & (centroid < hi), axis=1)
                test = near & ~interior & (owner != k)
                if test.any():
                    # covered only if the whole face is: its centroid and its three corners
                    idx = np.nonzero(test)[0]
                    deep = sdf(centroid[idx]) < -self.cover_depth
                    idx = idx[deep]
                    corners = sdf(v[f[idx]].reshape(-1, 3)).reshape(-1, 3)
                    interior[idx[np.all(corners < -self.cover_depth, axis=1)]] = True
        v = v - (v.min(0) + v.max(0)) / 2.0
        meta = jsonable(dict(meta or {}))
        meta["components"] = comps
        return Shape(
            category=category,
            instance=instance,
            vertices=v,
            faces=f,
            colors=np.concatenate(cols),
            parts=np.concatenate(parts),
            specular=np.concatenate(spec),
            meta=meta,
            interior=interior,
        )
