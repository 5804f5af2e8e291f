"""Render a synthetic scene from one viewpoint into a fully annotated :class:`FrameRecord`."""

from __future__ import annotations

import cv2
import numpy as np
from scipy.ndimage import find_objects

from cass.datasets.record import FrameRecord
from cass.datasets.scene import Scene
from cass.geometry.projection import Intrinsics
from cass.geometry.transforms import invert_srt
from cass.render.noise import DepthNoise, apply_depth_noise, gaussian_noise
from cass.render.renderer import Light, Renderer, RenderItem
from cass.shapes.mesh import PART_HANDLE

__all__ = ["render_frame", "MIN_VISIBLE_PIXELS"]

MIN_VISIBLE_PIXELS = 64  # smaller instances are dropped from the annotation and the mask
DEFAULT_NOISE = DepthNoise()


def _camera_noise(color: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Slight optical blur and sensor noise on the colour image."""
    img = cv2.GaussianBlur(color, (0, 0), rng.uniform(0.4, 0.8))
    noise = cv2.multiply(gaussian_noise(img.shape, rng), rng.uniform(1.0, 3.0))
    return cv2.add(img, noise, dtype=cv2.CV_8U)  # rounds and saturates


def render_frame(
    renderer: Renderer,
    scene: Scene,
    T_world_cam: np.ndarray,
    intrinsics: Intrinsics,
    rng: np.random.Generator,
    name: str,
    noise: DepthNoise | None = DEFAULT_NOISE,
) -> FrameRecord:
    """Render ``scene`` seen from ``T_world_cam`` with perfect ground truth.

    Args:
        renderer: a renderer built for ``intrinsics``.
        scene: the scene.
        T_world_cam: ``(4, 4)`` camera pose (OpenCV axes).
        intrinsics: the camera.
        rng: the frame's generator (lighting jitter, noise).
        name: the record's name.
        noise: depth-sensor model, or ``None`` for perfect depth (and a clean colour image).
    """
    T_cam_world = invert_srt(T_world_cam)
    # objects first, then table, floor, walls: front to back, so the depth test rejects
    # hidden background fragments before shading them
    items = [
        RenderItem(obj.shape, T_cam_world @ obj.T_world_obj, obj.instance_id, nocs=obj.class_id > 0)
        for obj in scene.objects
    ]
    items += [RenderItem(shape, T_cam_world, **opts) for shape, opts in scene.background]
    lights = [Light(T_cam_world[:3, :3] @ p + T_cam_world[:3, 3], c) for p, c in scene.lights_world]
    raw = renderer.render(items, lights, scene.ambient)

    # one pass over the image for every per-instance statistic
    counts = np.bincount(raw.instance.ravel(), minlength=256)
    kept = np.zeros(256, np.int32)  # instance id -> id in the mask (0: dropped)
    for obj in scene.objects:
        if counts[obj.instance_id] >= MIN_VISIBLE_PIXELS:
            kept[obj.instance_id] = obj.instance_id
    mask = kept[raw.instance]
    rows = [o for o in scene.objects if o.class_id > 0 and kept[o.instance_id]]
    handle_pixels = np.bincount(mask[raw.part == PART_HANDLE], minlength=256)
    boxes = find_objects(mask, max_label=255)  # slices of each id's bounding box

    coord = np.where(raw.nocs_valid[..., None] & (mask[..., None] > 0), raw.nocs, 0.0)
    color = raw.color if noise is None else _camera_noise(raw.color, rng)
    depth = (
        raw.depth
        if noise is None
        else apply_depth_noise(
            raw.depth, raw.color, intrinsics.K, rng, noise, incidence=raw.incidence
        )
    )
    RTs, scales, handles, bboxes = [], [], [], []
    for obj in rows:
        size = obj.shape.size
        diag = float(np.linalg.norm(size))
        T = T_cam_world @ obj.T_world_obj
        T[:3, :3] *= diag
        RTs.append(T)
        scales.append(size / diag)
        hidden_handle = obj.shape.category == "mug" and handle_pixels[obj.instance_id] == 0
        handles.append(0 if hidden_handle else 1)
        ys, xs = boxes[obj.instance_id - 1]
        bboxes.append((ys.start, xs.start, ys.stop, xs.stop))
    n = len(rows)
    return FrameRecord(
        name=name,
        color=color,
        depth=depth.astype(np.float32),
        mask=mask,
        coord=coord.astype(np.float32),
        intrinsics=intrinsics,
        instance_ids=np.array([o.instance_id for o in rows], np.int32),
        class_ids=np.array([o.class_id for o in rows], np.int32),
        model_ids=[o.shape.instance for o in rows],
        RTs=np.array(RTs, np.float64).reshape(n, 4, 4),
        scales=np.array(scales, np.float64).reshape(n, 3),
        handle_visibility=np.array(handles, np.int32),
        bboxes=np.array(bboxes, np.int32).reshape(n, 4),
        extras={
            "distractors": [
                (o.instance_id, o.shape.instance)
                for o in scene.objects
                if o.class_id == 0 and kept[o.instance_id]
            ]
        },
    )
