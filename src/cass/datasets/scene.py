"""Scene synthesis: objects resting on a table in a room, lights, and camera viewpoints.

World frame: y up, the table top is the plane y = 0, its centre the origin. Everything is
drawn from a ``numpy.random.Generator``, so a scene is a pure function of its seed.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import trimesh

from cass.categories import CATEGORIES, Category
from cass.geometry.rotations import rotation_about_y
from cass.render.textures import random_texture
from cass.shapes.mesh import Shape

__all__ = [
    "SceneConfig",
    "PlacedObject",
    "Scene",
    "make_scene",
    "sample_camera",
    "look_at",
]


@dataclass(frozen=True)
class SceneConfig:
    """Ranges the scene sampler draws from (metres, degrees)."""

    objects: tuple[int, int] = (1, 6)
    distractors: tuple[int, int] = (0, 3)
    camera_distance: tuple[float, float] = (0.4, 1.3)
    camera_elevation_deg: tuple[float, float] = (20.0, 70.0)
    camera_roll_deg: float = 5.0
    table_size: tuple[float, float] = (0.9, 1.8)
    table_height: tuple[float, float] = (0.68, 0.8)
    lying_probability: float = 0.2  # bottles, cans, mugs
    gap: float = 0.01  # free space between footprints

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first impossible range."""
        for name in (
            "objects",
            "distractors",
            "camera_distance",
            "camera_elevation_deg",
            "table_size",
            "table_height",
        ):
            lo, hi = getattr(self, name)
            if not (0 <= lo <= hi):
                raise ValueError(f"scene config {name}={lo, hi}: expected 0 <= low <= high")
        if self.objects[0] < 1 or self.objects[1] > 254:
            raise ValueError(f"scene config objects={self.objects}: expected 1 <= n <= 254")
        if self.camera_distance[0] <= 0.1:
            raise ValueError("scene config camera_distance must exceed 0.1 m")
        if not 0 < self.camera_elevation_deg[1] < 90:
            raise ValueError("scene config camera_elevation_deg must lie in (0, 90)")


@dataclass
class PlacedObject:
    """A shape resting in the world.

    Attributes:
        shape: the mesh in canonical frame.
        class_id: NOCS class id, 0 for distractors.
        T_world_obj: ``(4, 4)`` rigid transform, metres.
        instance_id: id in the mask (1..254).
    """

    shape: Shape
    class_id: int
    T_world_obj: np.ndarray
    instance_id: int


@dataclass
class Scene:
    """A table-top scene; cameras are sampled per frame with :func:`sample_camera`."""

    objects: list[PlacedObject]
    background: list[tuple[Shape, dict]]  # (mesh in world frame, render options)
    lights_world: list[tuple[np.ndarray, np.ndarray]]  # (position, colour)
    ambient: np.ndarray
    table_half: tuple[float, float]
    focus: np.ndarray = field(default_factory=lambda: np.zeros(3))


def _solid(mesh: trimesh.Trimesh, key: str, color, specular: float) -> Shape:
    v = len(mesh.vertices)
    return Shape(
        category="background",
        instance=key,
        vertices=mesh.vertices,
        faces=mesh.faces,
        colors=np.tile(np.asarray(color, np.float32), (v, 1)),
        parts=np.zeros(v, np.int32),
        specular=np.full(v, specular, np.float32),
    )


def _background(rng: np.random.Generator, cfg: SceneConfig, key: str):
    """Table (top, legs), floor and walls, each with a random textured material.

    Returns:
        ``[(shape, render options)]``, the table's half extents ``(x, z)`` and its height.
    """
    w, d = rng.uniform(*cfg.table_size), rng.uniform(*cfg.table_size) * 0.7
    height = rng.uniform(*cfg.table_height)
    thick = rng.uniform(0.025, 0.05)
    parts = []

    def add(mesh, name, kinds, scale, specular, tint=None):
        opts = {}
        if kinds:
            tex_key, tex = random_texture(rng, kinds)
            opts = {"texture": tex, "texture_key": tex_key, "texture_scale": scale}
        if tint is None:  # vary the bank textures' colours
            tint = rng.uniform(0.7, 1.0) * rng.uniform(0.85, 1.0, 3)
        parts.append((_solid(mesh, f"{key}/{name}", tint, specular), opts))

    top = trimesh.creation.box((w, thick, d))
    top.apply_translation((0, -thick / 2, 0))
    add(
        top,
        "table",
        ("wood", "wood", "mottled", "tiles", "plain"),
        rng.uniform(0.3, 1.5),
        rng.uniform(0.0, 0.4),
    )
    leg_color = rng.uniform(0.1, 0.6, 3)
    for sx in (-1, 1):
        for sz in (-1, 1):
            leg = trimesh.creation.box((0.05, height - thick, 0.05))
            leg.apply_translation(
                (sx * (w / 2 - 0.06), -thick - (height - thick) / 2, sz * (d / 2 - 0.06))
            )
            add(leg, f"leg{sx}{sz}", (), 1.0, 0.2, leg_color)
    room = rng.uniform(3.0, 5.0)
    floor = trimesh.creation.box((2 * room, 0.02, 2 * room))
    floor.apply_translation((0, -height - 0.01, 0))
    add(floor, "floor", ("tiles", "wood", "mottled"), rng.uniform(0.2, 1.0), 0.1)
    wall_h = 2.8
    wall_key, wall_texture = random_texture(rng, ("plain", "stripes", "mottled"))
    wall_scale = rng.uniform(0.2, 0.8)
    wall_tint = rng.uniform(0.75, 1.0) * rng.uniform(0.85, 1.0, 3)
    for axis in (0, 2):
        for sign in (-1, 1):
            ext = [2 * room, wall_h, 2 * room]
            ext[axis] = 0.02
            wall = trimesh.creation.box(ext)
            off = [0.0, -height + wall_h / 2, 0.0]
            off[axis] = sign * room
            wall.apply_translation(off)
            opts = {"texture": wall_texture, "texture_key": wall_key, "texture_scale": wall_scale}
            parts.append((_solid(wall, f"{key}/wall{axis}{sign}", wall_tint, 0.0), opts))
    return parts, (w / 2, d / 2), height


_LYING = frozenset(c.name for c in CATEGORIES if c.lies)  # bottle, can, mug


def _rest_rotation(
    shape: Shape, category: str, rng: np.random.Generator, lying_probability: float
) -> np.ndarray:
    """A stable resting orientation on a horizontal table: upright or on its side, any yaw."""
    R = np.eye(3)
    if category in _LYING and rng.random() < lying_probability:
        # on its side: the y axis becomes horizontal; the mug handle (on +x) stays sideways
        a = np.pi / 2 * rng.choice([-1.0, 1.0])
        R = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    elif category == "distractor":
        R = _random_face_down(rng)
    return rotation_about_y(rng.uniform(0, 2 * np.pi)) @ R


def _random_face_down(rng: np.random.Generator) -> np.ndarray:
    """One of the six axis-aligned orientations (box-like distractors rest on a face)."""
    options = [
        np.eye(3),
        np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
        np.array([[0, -1.0, 0], [1, 0, 0], [0, 0, 1]]),
    ]
    return options[int(rng.integers(len(options)))]


def make_scene(
    rng: np.random.Generator,
    categories: Sequence[Category],
    pick_instance: Callable[[str, np.random.Generator], Shape],
    cfg: SceneConfig = SceneConfig(),
    key: str = "scene",
) -> Scene:
    """Sample a table-top scene.

    Args:
        rng: the scene's random generator.
        categories: categories objects are drawn from (uniformly, with repetition).
        pick_instance: ``(category name, rng) -> Shape`` returning an instance of the split's
            pool (``"distractor"`` for distractors).
        cfg: sampling ranges.
        key: a unique prefix for the background meshes (the renderer caches by key).
    """
    background, (hx, hz), _ = _background(rng, cfg, key)
    n_obj = int(rng.integers(cfg.objects[0], cfg.objects[1] + 1))
    n_dis = int(rng.integers(cfg.distractors[0], cfg.distractors[1] + 1))
    wanted = [(categories[int(rng.integers(len(categories)))], True) for _ in range(n_obj)]
    wanted += [(None, False) for _ in range(n_dis)]
    # objects first, so clutter never crowds the annotated instances off the table
    footprints: list[tuple[float, float, float]] = []
    placed: list[PlacedObject] = []
    # keep objects near the centre so the camera can frame them all
    spread = min(hx, hz, 0.45)
    for cat, annotated in wanted:
        name = cat.name if annotated else "distractor"
        shape = pick_instance(name, rng)
        R = _rest_rotation(shape, name, rng, cfg.lying_probability)
        v = shape.vertices.astype(np.float64) @ R.T
        lift = -v[:, 1].min()
        radius = float(np.sqrt((v[:, 0] ** 2 + v[:, 2] ** 2).max()))
        for _ in range(60):
            x, z = rng.uniform(-spread, spread, 2)
            if all(
                (x - fx) ** 2 + (z - fz) ** 2 > (radius + fr + cfg.gap) ** 2
                for fx, fz, fr in footprints
            ):
                break
        else:
            continue  # no free spot: leave this object out
        footprints.append((x, z, radius))
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = (x, lift, z)
        placed.append(PlacedObject(shape, cat.id if annotated else 0, T, len(placed) + 1))
    lights = []  # a key light and a fill light, of random placement, colour and strength
    for strength in (rng.uniform(0.8, 1.4), rng.uniform(0.1, 0.7)):
        pos = np.array([rng.uniform(-1.5, 1.5), rng.uniform(0.6, 2.0), rng.uniform(-1.5, 1.5)])
        temp = rng.uniform(0.0, 1.0)  # warm .. cool white
        lights.append((pos, np.array([1.0, 0.92 + 0.08 * temp, 0.8 + 0.2 * temp]) * strength))
    ambient = np.full(3, rng.uniform(0.25, 0.5)) * rng.uniform(0.9, 1.1, 3)
    anchors = [o.T_world_obj[:3, 3] for o in placed if o.class_id > 0] or [np.zeros(3)]
    focus = np.mean(anchors, axis=0)
    focus[1] = 0.03
    return Scene(placed, background, lights, ambient, (hx, hz), focus)


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """``(4, 4)`` T_world_cam of an OpenCV camera at ``eye`` looking at ``target``."""
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def sample_camera(scene: Scene, rng: np.random.Generator, cfg: SceneConfig = SceneConfig()):
    """A viewpoint looking at the scene's objects from a realistic height and distance.

    Returns:
        ``(4, 4)`` T_world_cam (OpenCV camera axes).
    """
    dist = rng.uniform(*cfg.camera_distance)
    elev = np.deg2rad(rng.uniform(*cfg.camera_elevation_deg))
    azim = rng.uniform(0, 2 * np.pi)
    target = scene.focus + np.array([rng.normal(0, 0.04), 0.0, rng.normal(0, 0.04)])
    eye = target + dist * np.array(
        [np.cos(elev) * np.sin(azim), np.sin(elev), np.cos(elev) * np.cos(azim)]
    )
    T = look_at(eye, target)
    roll = np.deg2rad(rng.uniform(-cfg.camera_roll_deg, cfg.camera_roll_deg))
    c, s = np.cos(roll), np.sin(roll)
    T[:3, :3] = T[:3, :3] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return T
