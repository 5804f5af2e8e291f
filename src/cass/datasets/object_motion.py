"""An object pushed across the table during a video sequence.

For ``cass generate --video --moved P``: in a share ``P`` of the sequences one annotated
object slides along the table and turns about the vertical while the camera moves, as a
hand pushing it would move it. The push starts between a quarter and a half of the sequence
and lasts :data:`DURATION_S` seconds (less if the sequence ends first), with a smooth start
and stop (a cosine ease). It goes :data:`DISTANCE_M` metres away from the nearest other
object, shortened so that it stays on the table and keeps its distance from the others,
and turns by up to :data:`TURN_DEG` degrees. The object stays on the table (its height and
its tilt do not change), so its ground truth is exact in every frame.
"""

from __future__ import annotations

import numpy as np

from cass.datasets.scene import Scene
from cass.geometry.rotations import rotation_about_y

__all__ = ["push_path", "DURATION_S", "DISTANCE_M", "TURN_DEG"]

DURATION_S = (0.8, 1.5)  # seconds the push lasts
DISTANCE_M = (0.05, 0.15)  # metres it slides
TURN_DEG = 45.0  # at most this many degrees about the vertical, either way


def _plane_distances(others: list[np.ndarray], p: np.ndarray) -> np.ndarray:
    """``(len(others),)`` table-plane distances from ``p`` to the ``others``' centres."""
    d = np.asarray(others).reshape(-1, 3)[:, [0, 2]] - p[[0, 2]]
    return np.sqrt((d * d).sum(1))


def _clear_distance(others: list[np.ndarray], p: np.ndarray) -> float:
    """The smallest table-plane distance from ``p`` to the ``others``' centres."""
    return float(_plane_distances(others, p).min()) if others else np.inf


def push_path(
    scene: Scene, rng: np.random.Generator, frames: int, fps: float = 30.0
) -> tuple[int, np.ndarray] | None:
    """The pushed object and its world poses over a sequence.

    Args:
        scene: the scene (y is up; the table top is the plane y = 0).
        rng: the push's random generator.
        frames: the sequence length.
        fps: frames per second.

    Returns:
        ``(index into scene.objects, (frames, 4, 4) T_world_obj per frame)``, or ``None``
        when the scene has no annotated object or the sequence is too short to push one.
    """
    movable = [i for i, o in enumerate(scene.objects) if o.class_id > 0]
    start = int(rng.integers(frames // 4, max(frames // 2, frames // 4 + 1)))
    length = min(int(round(rng.uniform(*DURATION_S) * fps)), frames - 1 - start)
    if not movable or length < 2:
        return None
    k = movable[int(rng.integers(len(movable)))]
    T0 = scene.objects[k].T_world_obj
    p0 = T0[:3, 3]
    others = [o.T_world_obj[:3, 3] for i, o in enumerate(scene.objects) if i != k]
    if others:  # away from the nearest other object, give or take 45 degrees
        near = others[int(np.argmin(_plane_distances(others, p0)))]
        away = (p0 - near)[[0, 2]]
        heading = np.arctan2(away[1], away[0]) + rng.uniform(-np.pi / 4, np.pi / 4)
    else:
        heading = rng.uniform(-np.pi, np.pi)
    direction = np.array([np.cos(heading), 0.0, np.sin(heading)])
    distance = rng.uniform(*DISTANCE_M)
    turn = np.deg2rad(rng.uniform(-TURN_DEG, TURN_DEG))
    hx, hz = scene.table_half
    clearance = _clear_distance(others, p0)
    while distance > 0.005:  # on the table, and no nearer the others than it was
        end = p0 + distance * direction
        if abs(end[0]) < hx - 0.05 and abs(end[2]) < hz - 0.05:
            if _clear_distance(others, end) >= clearance:
                break
        distance *= 0.7
    else:
        distance = 0.0
    poses = np.repeat(T0[None], frames, axis=0)
    for f in range(start, frames):
        u = min((f - start) / length, 1.0)
        ease = 0.5 - 0.5 * np.cos(np.pi * u)
        poses[f, :3, :3] = rotation_about_y(turn * ease) @ T0[:3, :3]
        poses[f, :3, 3] = p0 + distance * ease * direction
    return k, poses
