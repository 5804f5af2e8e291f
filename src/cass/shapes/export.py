"""Writing shapes and clouds to disk: OBJ / PLY meshes with vertex colours, PLY / .npy clouds.

Every file is written atomically: into a temporary file in the same folder, then renamed
over the target with :func:`os.replace`, so a reader never sees half a file. The writers
are deterministic (same shape, same bytes).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cass.atomic import atomic_write
from cass.errors import InputError
from cass.shapes.mesh import Shape

__all__ = ["write_mesh", "write_obj", "write_ply", "write_cloud"]


def _rgb8(colors: np.ndarray) -> np.ndarray:
    return np.clip(np.round(np.asarray(colors, np.float64) * 255.0), 0, 255).astype(np.uint8)


def write_obj(shape: Shape, path: str | os.PathLike) -> Path:
    """Write ``shape`` as a Wavefront OBJ with per-vertex colours (``v x y z r g b``).

    The colour extension is read by trimesh, MeshLab, Open3D and Blender.
    """

    def write(fh):
        data = np.hstack([shape.vertices.astype(np.float64), shape.colors.astype(np.float64)])
        faces = shape.faces.astype(np.int64) + 1
        # one %-format over the whole array: ~4x faster than np.savetxt's per-row loop
        text = (
            f"# cass shape {shape.key}\n"
            f"# {len(shape.vertices)} vertices, {len(shape.faces)} faces, metres\n"
            + ("v %.6f %.6f %.6f %.4f %.4f %.4f\n" * len(data)) % tuple(data.ravel())
            + ("f %d %d %d\n" * len(faces)) % tuple(faces.ravel())
        )
        fh.write(text.encode("ascii"))

    return atomic_write(path, write)


def write_ply(shape: Shape, path: str | os.PathLike) -> Path:
    """Write ``shape`` as a binary little-endian PLY mesh.

    Vertex properties: ``x y z`` (float), ``red green blue`` (uchar), ``specular`` (float)
    and ``part`` (uchar); faces as ``vertex_indices`` lists.
    """
    v = len(shape.vertices)
    vert = np.empty(
        v,
        dtype=[
            ("x", "<f4"),
            ("y", "<f4"),
            ("z", "<f4"),
            ("red", "u1"),
            ("green", "u1"),
            ("blue", "u1"),
            ("specular", "<f4"),
            ("part", "u1"),
        ],
    )
    vert["x"], vert["y"], vert["z"] = shape.vertices.T
    rgb = _rgb8(shape.colors)
    vert["red"], vert["green"], vert["blue"] = rgb.T
    vert["specular"] = shape.specular
    vert["part"] = np.clip(shape.parts, 0, 255)
    face = np.empty(len(shape.faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face["n"] = 3
    face["i"] = shape.faces
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"comment cass shape {shape.key} (metres)\n"
        f"element vertex {v}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        "property float specular\nproperty uchar part\n"
        f"element face {len(shape.faces)}\n"
        "property list uchar int vertex_indices\nend_header\n"
    )

    def write(fh):
        fh.write(header.encode("ascii"))
        fh.write(vert.tobytes())
        fh.write(face.tobytes())

    return atomic_write(path, write)


def write_mesh(shape: Shape, path: str | os.PathLike) -> Path:
    """Write ``shape`` as OBJ or PLY, chosen by the extension of ``path``."""
    ext = Path(path).suffix.lower()
    if ext == ".obj":
        return write_obj(shape, path)
    if ext == ".ply":
        return write_ply(shape, path)
    raise InputError(
        f"mesh output {str(path)!r}: unsupported extension {ext!r}; expected .obj or .ply"
    )


def write_cloud(
    points: np.ndarray, path: str | os.PathLike, colors: np.ndarray | None = None
) -> Path:
    """Write a point cloud as ``.npy`` (the ``(N, 3)`` float32 array) or binary PLY.

    Args:
        points: ``(N, 3)`` positions (metres).
        path: destination ending in ``.npy`` or ``.ply``.
        colors: optional ``(N, 3)`` colours in [0, 1] (PLY only).
    """
    pts = np.asarray(points, dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"cloud for {str(path)!r}: expected points (N, 3), got {pts.shape}")
    ext = Path(path).suffix.lower()
    if ext == ".npy":
        return atomic_write(path, lambda fh: np.save(fh, pts, allow_pickle=False))
    if ext != ".ply":
        raise InputError(
            f"cloud output {str(path)!r}: unsupported extension {ext!r}; expected .npy or .ply"
        )
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    rec = np.empty(len(pts), dtype=fields)
    rec["x"], rec["y"], rec["z"] = pts.T
    props = "property float x\nproperty float y\nproperty float z\n"
    if colors is not None:
        rgb = _rgb8(np.asarray(colors).reshape(len(pts), 3))
        rec["red"], rec["green"], rec["blue"] = rgb.T
        props += "property uchar red\nproperty uchar green\nproperty uchar blue\n"
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment cass point cloud (metres)\n"
        f"element vertex {len(pts)}\n{props}end_header\n"
    )

    def write(fh):
        fh.write(header.encode("ascii"))
        fh.write(rec.tobytes())

    return atomic_write(path, write)
