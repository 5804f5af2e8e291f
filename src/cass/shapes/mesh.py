"""The shape record every part of cass exchanges: a coloured triangle mesh in canonical frame."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Shape", "PART_BODY", "PART_HANDLE"]

PART_BODY = 0
PART_HANDLE = 1  # mug handles: the renderer reports whether any handle pixel is visible


@dataclass
class Shape:
    """A triangle mesh of one object instance in its category's canonical frame.

    The frame is the NOCS one documented in :mod:`cass.categories` (y up, centred on the
    tight axis-aligned box) and the units are metres, so ``size`` is the metric extent.

    Attributes:
        category: category name (``"mug"``, ...).
        instance: instance identifier, unique within the category (``"seed00042"`` for
            procedural shapes, the file stem or ShapeNet model id for imported meshes).
        vertices: ``(V, 3)`` float32 vertex positions, metres.
        faces: ``(F, 3)`` int32 vertex indices, counter-clockwise seen from outside.
        colors: ``(V, 3)`` float32 albedo in [0, 1] (procedural labels/textures are baked
            into vertex colours).
        parts: ``(V,)`` int32 part label per vertex (``PART_BODY``, ``PART_HANDLE``).
        specular: ``(V,)`` float32 specular strength in [0, 1] (0 = matte, 1 = glossy).
        meta: free-form generator parameters (for reproducibility and debugging).
        interior: optional ``(F,)`` bool, true for faces covered by another closed part
            (e.g. the back of a lens sunk into a camera body). They stay in the mesh (the
            parts remain closed) but surface sampling skips them. ``None``: no such faces.
    """

    category: str
    instance: str
    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray
    parts: np.ndarray
    specular: np.ndarray
    meta: dict = field(default_factory=dict)
    interior: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float32)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int32)
        self.colors = np.ascontiguousarray(self.colors, dtype=np.float32)
        self.parts = np.ascontiguousarray(self.parts, dtype=np.int32)
        self.specular = np.ascontiguousarray(self.specular, dtype=np.float32)
        v = len(self.vertices)
        if self.vertices.shape != (v, 3) or self.faces.ndim != 2 or self.faces.shape[1] != 3:
            raise ValueError(
                f"shape {self.category}/{self.instance}: expected vertices (V,3) and faces "
                f"(F,3), got {self.vertices.shape} and {self.faces.shape}"
            )
        for name in ("colors", "parts", "specular"):
            arr = getattr(self, name)
            if len(arr) != v:
                raise ValueError(
                    f"shape {self.category}/{self.instance}: {name} has {len(arr)} rows, "
                    f"expected one per vertex ({v})"
                )
        if self.interior is not None:
            self.interior = np.ascontiguousarray(self.interior, dtype=bool)
            if self.interior.shape != (len(self.faces),):
                raise ValueError(
                    f"shape {self.category}/{self.instance}: interior has shape "
                    f"{self.interior.shape}, expected one flag per face ({len(self.faces)},)"
                )

    @property
    def size(self) -> np.ndarray:
        """``(3,)`` extent of the tight axis-aligned box, metres."""
        return (self.vertices.max(0) - self.vertices.min(0)).astype(np.float64)

    @property
    def key(self) -> str:
        """``"<category>/<instance>"``, unique across all shapes."""
        return f"{self.category}/{self.instance}"

    def copy(self) -> Shape:
        """A deep copy (arrays and ``meta``), safe to modify."""
        import copy

        return Shape(
            category=self.category,
            instance=self.instance,
            vertices=self.vertices.copy(),
            faces=self.faces.copy(),
            colors=self.colors.copy(),
            parts=self.parts.copy(),
            specular=self.specular.copy(),
            meta=copy.deepcopy(self.meta),
            interior=None if self.interior is None else self.interior.copy(),
        )

    def to_trimesh(self):
        """A ``trimesh.Trimesh`` of this shape (vertex colours as RGBA uint8, not processed)."""
        import trimesh

        rgba = np.concatenate(
            [np.round(np.clip(self.colors, 0, 1) * 255), np.full((len(self.colors), 1), 255)],
            axis=1,
        ).astype(np.uint8)
        return trimesh.Trimesh(self.vertices, self.faces, vertex_colors=rgba, process=False)
