"""Import users' own meshes (OBJ / PLY / STL / GLB / glTF / OFF) and ShapeNet models as Shapes.

An imported mesh is brought into its category's canonical frame (:mod:`cass.categories`):
optionally turned so its up axis is +y, centred on its tight box, and scaled to a metric
size. The size comes from, in order: ``extents`` given by the caller, a NOCS ``<name>.txt``
beside a ``<name>_norm.obj`` (the real models' metric extents), ``size`` (the longest
extent, the diagonal, the height or the width in metres, or ``"random"`` for a size typical
of the category), else the file's own units (refused when they are implausible for
metres). Colours come from the file (vertex or face colours, or textures and material
colours sampled at the vertices, after subdividing coarse textured meshes); a mesh without
colours gets a plausible random colour of its category. Mug handles are put on +x and their
vertices labelled ``PART_HANDLE``.

ShapeNetCore's frame is y up and matches NOCS up to scale, so ShapeNet models need no turn.
"""

from __future__ import annotations

import os
import re
import zlib
from pathlib import Path

import numpy as np

from cass.errors import InputError
from cass.shapes import materials as mat
from cass.shapes.mesh import PART_BODY, PART_HANDLE, Shape
from cass.shapes.sizes import plausible_longest

__all__ = [
    "MESH_EXTENSIONS",
    "SIZE_MODES",
    "load_mesh",
    "read_nocs_extents",
    "shapenet_path",
    "shapenet_model_ids",
    "load_shapenet",
    "align_mug_handle",
    "label_mug_handle",
]

MESH_EXTENSIONS = (".obj", ".ply", ".stl", ".glb", ".gltf", ".off")
SIZE_MODES = ("longest", "diagonal", "height", "width")
_UP = {
    "y": np.eye(3),
    "z": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),  # +z -> +y
    "-z": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    "x": np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),  # +x -> +y
    "-y": np.diag([1.0, -1.0, -1.0]),
}
_SPECULAR = {"bottle": 0.8, "bowl": 0.5, "camera": 0.35, "can": 0.8, "laptop": 0.5, "mug": 0.6}
_NAME = re.compile(r"^[a-z0-9][a-z0-9_\-]*$")


def _check_category(category) -> str:
    if not isinstance(category, str) or not _NAME.match(category.strip().lower()):
        raise InputError(
            f"category {category!r}: expected a lower-case name such as 'mug' "
            "(letters, digits, '_' or '-')"
        )
    return category.strip().lower()


def read_nocs_extents(path: str | os.PathLike) -> np.ndarray:
    """Read the metric extents ``(3,)`` from a NOCS ``<name>_norm.txt`` (three numbers, metres)."""
    path = Path(path)
    try:
        vals = np.array(path.read_text().split(), dtype=np.float64)
    except (OSError, ValueError) as exc:
        raise InputError(
            f"{path}: cannot read the model extents ({exc}); expected 3 numbers"
        ) from None
    if vals.shape != (3,) or not np.all(np.isfinite(vals)) or np.any(vals <= 0):
        raise InputError(f"{path}: expected 3 positive extents in metres, got {vals.tolist()}")
    return vals


def _uniform_subdivide_uv(v: np.ndarray, f: np.ndarray, uv: np.ndarray, max_faces: int):
    """Split every face in four while the mesh stays under ``max_faces`` and is coarse."""
    from trimesh import remesh

    diag = float(np.linalg.norm(v.max(0) - v.min(0))) or 1.0
    while len(f) * 4 <= max_faces:
        edges = np.linalg.norm(v[f[:, [1, 2, 0]]] - v[f], axis=2)
        if float(np.median(edges)) < diag / 80:
            break
        v, f, attr = remesh.subdivide(v, f, vertex_attributes={"uv": uv})
        uv = attr["uv"]
    return v, f, uv


def _geometry_colors(geom, max_faces: int):
    """``(vertices, faces, colours or None)`` of one trimesh geometry, colours in [0, 1]."""
    v = np.asarray(geom.vertices, dtype=np.float64)
    f = np.asarray(geom.faces, dtype=np.int64)
    vis = geom.visual
    kind = getattr(vis, "kind", None)
    if kind == "texture":
        material = vis.material
        image = getattr(material, "image", None)
        if image is None:
            image = getattr(material, "baseColorTexture", None)
        uv = None if vis.uv is None else np.asarray(vis.uv, dtype=np.float64)
        factor = np.ones(3)
        base = getattr(material, "baseColorFactor", None)
        if base is not None:
            factor = np.asarray(base, dtype=np.float64)[:3] / (255.0 if np.max(base) > 1 else 1.0)
        if image is not None and uv is not None and len(uv) == len(v):
            from trimesh.visual.color import uv_to_color

            v, f, uv = _uniform_subdivide_uv(v, f, uv, max_faces)
            rgba = uv_to_color(uv, image)
            return v, f, np.asarray(rgba, np.float64)[:, :3] / 255.0 * factor
        main = np.asarray(material.main_color, dtype=np.float64)[:3]
        if not np.array_equal(main, [102, 102, 102]):  # trimesh's "no colour given" grey
            return v, f, np.broadcast_to(main / 255.0, (len(v), 3)).copy()
        return v, f, None
    if kind in ("vertex", "face"):
        return v, f, np.asarray(vis.vertex_colors, dtype=np.float64)[:, :3] / 255.0
    return v, f, None


def _read(path: Path, max_faces: int):
    import trimesh

    try:
        scene = trimesh.load(str(path), force="scene", process=False)
    except Exception as exc:  # trimesh raises many types for corrupt files
        raise InputError(
            f"{path}: cannot read the mesh ({type(exc).__name__}: {exc}); "
            f"expected a valid {path.suffix.lower()[1:].upper()} file"
        ) from None
    verts, faces, cols, has_color = [], [], [], []
    nv = 0
    for node in scene.graph.nodes_geometry:
        transform, name = scene.graph[node]
        geom = scene.geometry.get(name)
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue
        v, f, c = _geometry_colors(geom, max_faces)
        v = v @ np.asarray(transform)[:3, :3].T + np.asarray(transform)[:3, 3]
        verts.append(v)
        faces.append(f + nv)
        cols.append(c)
        has_color.append(c is not None)
        nv += len(v)
    if not faces:
        raise InputError(f"{path}: the file holds no triangles (empty mesh or only points/lines)")
    return verts, faces, cols, has_color


def align_mug_handle(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, int]:
    """Turn a y-up mug about y so that its handle points along +x.

    The handle lies along the longer horizontal extent of the box (a quarter turn puts
    that on x), on the side away from the body: the body holds most of the surface area,
    so the area-weighted centroid of a mug centred on its box lies on the body's side
    (negative x when the handle is on +x). Meshes without a clear handle (horizontal
    extents within 6 %) are left as they are.

    Args:
        vertices: ``(V, 3)`` y-up positions, centred on the tight box.
        faces: ``(F, 3)`` triangles.

    Returns:
        The turned ``(V, 3)`` positions and the turn in quarter turns (0-3) about +y.
    """
    v = np.asarray(vertices, dtype=np.float64)
    ext = v.max(0) - v.min(0)
    turns = 0
    if ext[2] > ext[0] * 1.06:  # handle along z: a quarter turn brings it onto x
        v = v[:, [2, 1, 0]] * np.array([1.0, 1.0, -1.0])  # (x, y, z) -> (z, y, -x)
        turns = 1
        ext = v.max(0) - v.min(0)
    if ext[0] <= ext[2] * 1.06:
        return v, turns
    tri = v[np.asarray(faces)]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    centre = v.min(0)[0] + ext[0] / 2
    if float((tri.mean(1)[:, 0] - centre) @ area) > 0:
        v = v * np.array([-1.0, 1.0, -1.0])  # half turn about y
        turns += 2
    return v, turns % 4


def label_mug_handle(vertices: np.ndarray) -> np.ndarray:
    """``(V,)`` part labels of a canonical mug: ``PART_HANDLE`` beyond the body on +x.

    The body is taken as a cylinder whose radius is half the z extent, touching the -x
    side of the box; vertices farther than 3 % beyond its radius on the +x side belong to
    the handle.
    """
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = v.min(0), v.max(0)
    radius = (hi[2] - lo[2]) / 2
    parts = np.full(len(v), PART_BODY, dtype=np.int32)
    if hi[0] - lo[0] <= 2 * radius * 1.06:
        return parts
    cx, cz = lo[0] + radius, (lo[2] + hi[2]) / 2
    dist = np.hypot(v[:, 0] - cx, v[:, 2] - cz)
    parts[(dist > radius * 1.03) & (v[:, 0] > cx)] = PART_HANDLE
    return parts


def load_mesh(
    path: str | os.PathLike,
    category: str,
    *,
    size: float | str | None = None,
    size_mode: str = "longest",
    extents=None,
    up: str = "y",
    rotation=None,
    instance: str | None = None,
    seed: int | None = None,
    specular: float | None = None,
    max_texture_faces: int = 40000,
    align_handle: bool = True,
) -> Shape:
    """Load a mesh file as a :class:`Shape` in the canonical frame of ``category``.

    Args:
        path: an ``.obj``, ``.ply``, ``.stl``, ``.glb``, ``.gltf`` or ``.off`` file.
        category: category name (``"mug"``, ... or a user category).
        size: target metric size: a positive number of metres measured as ``size_mode``
            says, or ``"random"`` for a size typical of the category.
        size_mode: what ``size`` measures: ``"longest"`` extent, box ``"diagonal"``,
            ``"height"`` (y extent) or ``"width"`` (x extent).
        extents: ``(3,)`` metric extents of the object; the mesh is scaled uniformly so its
            box diagonal matches theirs (how NOCS stores real models).
        up: the file's up axis (``"y"``, ``"z"``, ``"-z"``, ``"x"``, ``"-y"``); turned to +y.
        rotation: optional ``(3, 3)`` rotation applied after ``up`` (file frame -> canonical).
        instance: instance id (default: the file stem).
        seed: seed for the random colour / size (default: derived from the instance id).
        specular: specular strength for all vertices (default: typical of the category).
        max_texture_faces: textured meshes are subdivided up to this many faces so that
            vertex colours can follow the texture.
        align_handle: for mugs, turn the mesh about y to put the handle on +x.

    Returns:
        The imported :class:`Shape`; ``meta`` records the source, scale and colour origin.

    Raises:
        InputError: missing or unsupported file, unreadable or empty mesh, bad size
            arguments, or file units that are implausible as metres with no size given.
    """
    path = Path(path)
    category = _check_category(category)
    ext = path.suffix.lower()
    if ext not in MESH_EXTENSIONS:
        raise InputError(
            f"{path}: unsupported mesh format {ext or '(no extension)'!r}; "
            f"expected one of {', '.join(MESH_EXTENSIONS)}"
        )
    if path.is_dir():
        raise InputError(
            f"{path}: is a folder; expected a mesh file (use ModelDirectory for folders)"
        )
    if not path.is_file():
        raise InputError(f"{path}: mesh file not found")
    if size_mode not in SIZE_MODES:
        raise InputError(f"size_mode {size_mode!r}: expected one of {', '.join(SIZE_MODES)}")
    if up not in _UP:
        raise InputError(f"up {up!r}: expected one of {', '.join(_UP)}")
    instance = instance or path.stem
    if seed is None:
        seed = zlib.crc32(f"{category}/{instance}".encode())
    rng = np.random.default_rng(seed)

    verts, faces, cols, has_color = _read(path, max_texture_faces)
    v = np.concatenate(verts)
    f = np.concatenate(faces)
    if not np.all(np.isfinite(v)):
        raise InputError(f"{path}: the mesh has non-finite (NaN/inf) vertex coordinates")
    if np.any(f < 0) or np.any(f >= len(v)):
        raise InputError(f"{path}: the mesh has face indices outside its {len(v)} vertices")

    v = v @ _UP[up].T
    if rotation is not None:
        r = np.asarray(rotation, dtype=np.float64)
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-5):
            raise InputError(f"rotation: expected a (3, 3) rotation matrix, got shape {r.shape}")
        v = v @ r.T
    v = v - (v.min(0) + v.max(0)) / 2
    turns = 0
    if category == "mug" and align_handle:
        v, turns = align_mug_handle(v, f)
        v = v - (v.min(0) + v.max(0)) / 2
    cur = v.max(0) - v.min(0)
    if not np.linalg.norm(cur) > 0:
        raise InputError(f"{path}: the mesh is degenerate (all vertices at one point)")

    # -- metric scale ----------------------------------------------------------------------
    source = "file units"
    if extents is None and size is None and path.stem.endswith("_norm"):
        txt = path.with_suffix(".txt")
        if txt.is_file():
            extents = read_nocs_extents(txt)
            source = f"extents from {txt.name}"
    if extents is not None:
        e = np.asarray(extents, dtype=np.float64).reshape(-1)
        if e.shape != (3,) or not np.all(np.isfinite(e)) or np.any(e <= 0):
            raise InputError(
                f"extents: expected 3 positive numbers (metres), got {np.ravel(extents).tolist()}"
            )
        scale = float(np.linalg.norm(e) / np.linalg.norm(cur))
        source = source if source != "file units" else "extents"
    elif size is not None:
        if isinstance(size, str):
            if size != "random":
                raise InputError(f"size {size!r}: expected a positive number of metres or 'random'")
            target = plausible_longest(category, rng)
            measured = float(cur.max())
            source = "random plausible longest extent"
        else:
            try:
                target = float(size)
            except (TypeError, ValueError):
                raise InputError(f"size {size!r}: expected a positive number of metres") from None
            if not np.isfinite(target) or target <= 0:
                raise InputError(f"size {size!r}: expected a positive number of metres")
            measured = {
                "longest": float(cur.max()),
                "diagonal": float(np.linalg.norm(cur)),
                "height": float(cur[1]),
                "width": float(cur[0]),
            }[size_mode]
            if measured <= 0:
                raise InputError(f"{path}: the mesh has zero {size_mode}; choose another size_mode")
            source = f"size {target} m ({size_mode})"
        scale = target / measured
    else:
        diag = float(np.linalg.norm(cur))
        if not 0.005 <= diag <= 5.0:
            raise InputError(
                f"{path}: its box diagonal is {diag:g} file units, implausible as metres; "
                "give size= (metres, e.g. size=0.12 for the longest extent) or extents="
            )
        scale = 1.0
    v = v * scale

    # -- colours, parts, specular ----------------------------------------------------------
    default = mat.category_color(rng, category)
    c = np.concatenate(
        [
            ci if ci is not None else np.broadcast_to(default, (len(vi), 3))
            for vi, ci in zip(verts, cols, strict=True)
        ]
    )
    parts = label_mug_handle(v) if category == "mug" else np.full(len(v), PART_BODY, np.int32)
    spec = _SPECULAR.get(category, 0.4) if specular is None else float(specular)
    meta = {
        "source": str(path),
        "scale": scale,
        "scale_source": source,
        "up": up,
        "handle_turns": turns,
        "colors": "file" if all(has_color) else ("partly file" if any(has_color) else "random"),
        "components": [],
    }
    return Shape(
        category=category,
        instance=instance,
        vertices=v,
        faces=f,
        colors=np.clip(c, 0.0, 1.0),
        parts=parts,
        specular=np.full(len(v), np.clip(spec, 0.0, 1.0)),
        meta=meta,
    )


def shapenet_path(root: str | os.PathLike, synset: str, model_id: str) -> Path:
    """The mesh of a ShapeNetCore model: ``v2`` layout first, then ``v1``.

    ``<root>/<synset>/<model_id>/models/model_normalized.obj`` (v2) or
    ``<root>/<synset>/<model_id>/model.obj`` (v1, and NOCS's ``obj_models`` copies).
    """
    base = Path(root) / synset / model_id
    for rel in ("models/model_normalized.obj", "model.obj"):
        if (base / rel).is_file():
            return base / rel
    raise InputError(
        f"ShapeNet model {synset}/{model_id}: no models/model_normalized.obj or model.obj "
        f"under {base}"
    )


def shapenet_model_ids(root: str | os.PathLike, category: str) -> list[str]:
    """Sorted ids of the models of ``category`` (a NOCS category) under a ShapeNetCore root."""
    from cass.categories import by_name

    root = Path(root)
    if not root.is_dir():
        raise InputError(f"ShapeNet root {str(root)!r}: not a directory")
    folder = root / by_name(category).synset
    if not folder.is_dir():
        return []
    return sorted(
        d.name
        for d in folder.iterdir()
        if (d / "models" / "model_normalized.obj").is_file() or (d / "model.obj").is_file()
    )


def load_shapenet(
    root: str | os.PathLike, category: str, model_id: str, size: float | str = "random", **kwargs
) -> Shape:
    """Load ShapeNetCore model ``model_id`` of a NOCS category as a canonical metric Shape.

    ShapeNet models are normalised (unit diagonal) and y up like NOCS, so only the scale
    has to be chosen: ``size`` in metres (see :func:`load_mesh`) or ``"random"`` (default)
    for a size typical of the category, drawn reproducibly from the model id.

    Args:
        root: the ShapeNetCore folder holding ``<synset>/`` folders.
        category: NOCS category name.
        model_id: the model's folder name.
        size: target size; other keyword arguments go to :func:`load_mesh`.
    """
    from cass.categories import by_name

    synset = by_name(category).synset
    return load_mesh(
        shapenet_path(root, synset, model_id), category, size=size, instance=model_id, **kwargs
    )
