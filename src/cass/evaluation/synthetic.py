"""Synthetic NOCS result records: plausible ground truth plus noisy detections.

For smoke tests, benchmarks and trying the evaluator without a model. Each frame has a few
objects standing upright on a table seen from above by a tilted camera (REAL275 has about
five per frame), with category-typical sizes; detections perturb the true poses and sizes,
sometimes confuse the class, duplicate or miss an object, and add false positives. Scores
are float32 rounded to 1e-4, so exact ties occur, as in real detector outputs. Half of the
poses carry their scale in the matrix (NOCS style ``s*R`` with normalised extents), half are
rigid with metric extents.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from cass.categories import CATEGORIES
from cass.evaluation.io import save_result

__all__ = ["TYPICAL_EXTENTS", "synthetic_frame", "synthetic_results", "write_synthetic_results"]

#: Typical metric extents (x, y, z) of each NOCS category, metres.
TYPICAL_EXTENTS = {
    1: (0.07, 0.20, 0.07),  # bottle
    2: (0.16, 0.07, 0.16),  # bowl
    3: (0.11, 0.09, 0.13),  # camera
    4: (0.065, 0.12, 0.065),  # can
    5: (0.33, 0.22, 0.28),  # laptop
    6: (0.12, 0.095, 0.09),  # mug
}
_CLASS_IDS = np.array([c.id for c in CATEGORIES])


def _pose(rotation: np.ndarray, translation: np.ndarray, extents: np.ndarray, scaled: bool):
    """sRT and box extents; with ``scaled`` the matrix carries the box diagonal as scale."""
    sRT = np.eye(4)
    if scaled:
        s = float(np.linalg.norm(extents))
        sRT[:3, :3] = s * rotation
        extents = extents / s
    else:
        sRT[:3, :3] = rotation
    sRT[:3, 3] = translation
    return sRT, extents


def _box_surface(extents: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, 3)`` points on the surface of a centred box."""
    pts = rng.uniform(-0.5, 0.5, size=(n, 3)) * extents
    face = rng.integers(0, 3, size=n)
    side = rng.choice([-0.5, 0.5], size=n)
    pts[np.arange(n), face] = side * extents[face]
    return pts


def synthetic_frame(
    rng: np.random.Generator,
    objects_per_frame: float = 5.0,
    with_clouds: bool = False,
    cloud_points: int = 256,
) -> dict:
    """One synthetic result record (the dict keys of :mod:`cass.evaluation.io`).

    Args:
        rng: random generator.
        objects_per_frame: mean number of ground-truth objects.
        with_clouds: also add ``gt_clouds`` and ``pred_clouds`` (canonical, metric).
        cloud_points: points per ground-truth cloud.

    Returns:
        A record dict with float64 poses/extents, int32 class ids and float32 scores.
    """
    n_gt = int(np.clip(1 + rng.poisson(max(objects_per_frame - 1, 0)), 1, 12))
    tilt = Rotation.from_euler("x", -rng.uniform(30, 60), degrees=True).as_matrix()
    gt_ids = rng.choice(_CLASS_IDS, size=n_gt)
    gt_RTs, gt_scales, gt_metric, hv, gt_clouds = [], [], [], [], []
    for cls in gt_ids:
        extents = np.asarray(TYPICAL_EXTENTS[int(cls)]) * rng.uniform(0.8, 1.2, size=3)
        rot = tilt @ Rotation.from_euler("y", rng.uniform(0, 360), degrees=True).as_matrix()
        t = np.array([rng.uniform(-0.25, 0.25), rng.uniform(-0.12, 0.12), rng.uniform(0.5, 1.1)])
        sRT, ext = _pose(rot, t, extents, scaled=bool(rng.random() < 0.5))
        gt_RTs.append(sRT)
        gt_scales.append(ext)
        gt_metric.append((rot, t, extents))
        hv.append(0 if (cls == 6 and rng.random() < 0.3) else 1)
        if with_clouds:
            gt_clouds.append(_box_surface(extents, cloud_points, rng))

    pred_ids, pred_RTs, pred_scales, scores, pred_clouds = [], [], [], [], []

    def add(cls, rot, t, extents, score, cloud):
        sRT, ext = _pose(rot, t, extents, scaled=bool(rng.random() < 0.5))
        pred_ids.append(cls)
        pred_RTs.append(sRT)
        pred_scales.append(ext)
        scores.append(score)
        pred_clouds.append(cloud)

    for k, cls in enumerate(gt_ids):
        if rng.random() > 0.92:
            continue  # missed
        rot, t, extents = gt_metric[k]
        copies = 2 if rng.random() < 0.05 else 1
        for copy in range(copies):
            sigma = rng.uniform(2.0, 15.0) * (1 + 2 * copy)
            noise = Rotation.from_rotvec(rng.normal(size=3) * np.deg2rad(sigma) / np.sqrt(3))
            p_rot = noise.as_matrix() @ rot
            p_t = t + rng.normal(scale=0.015 * (1 + copy), size=3)
            p_ext = extents * rng.normal(1.0, 0.1, size=3).clip(0.5, 1.5)
            p_cls = int(cls) if rng.random() < 0.95 else int(rng.choice(_CLASS_IDS))
            score = rng.beta(5, 2) if copy == 0 else rng.beta(2, 4)
            cloud = None
            if with_clouds:
                m = int(rng.integers(cloud_points // 2, cloud_points + 1))
                cloud = _box_surface(p_ext, m, rng) + rng.normal(scale=0.003, size=(m, 3))
            add(p_cls, p_rot, p_t, p_ext, score, cloud)
    for _ in range(rng.poisson(0.5)):
        cls = int(rng.choice(_CLASS_IDS))
        extents = np.asarray(TYPICAL_EXTENTS[cls]) * rng.uniform(0.7, 1.3, size=3)
        rot = tilt @ Rotation.from_euler("y", rng.uniform(0, 360), degrees=True).as_matrix()
        t = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.15, 0.15), rng.uniform(0.45, 1.2)])
        cloud = _box_surface(extents, cloud_points // 2, rng) if with_clouds else None
        add(cls, rot, t, extents, rng.beta(1.5, 5), cloud)

    n_pred = len(pred_ids)
    record = {
        "gt_class_ids": gt_ids.astype(np.int32),
        "gt_bboxes": np.sort(rng.integers(0, 480, size=(n_gt, 4)), axis=1).astype(np.int32),
        "gt_RTs": np.array(gt_RTs, dtype=np.float64).reshape(n_gt, 4, 4),
        "gt_scales": np.array(gt_scales, dtype=np.float64).reshape(n_gt, 3),
        "gt_handle_visibility": np.array(hv, dtype=np.int64),
        "pred_class_ids": np.array(pred_ids, dtype=np.int32),
        "pred_bboxes": np.sort(rng.integers(0, 480, size=(n_pred, 4)), axis=1).astype(np.int32),
        "pred_RTs": np.array(pred_RTs, dtype=np.float64).reshape(n_pred, 4, 4),
        "pred_scales": np.array(pred_scales, dtype=np.float64).reshape(n_pred, 3),
        "pred_scores": np.round(np.array(scores, dtype=np.float64), 4).astype(np.float32),
    }
    if with_clouds:
        record["gt_clouds"] = gt_clouds
        record["pred_clouds"] = pred_clouds
    return record


def synthetic_results(
    n_frames: int,
    seed: int = 0,
    objects_per_frame: float = 5.0,
    with_clouds: bool = False,
    cloud_points: int = 256,
) -> list[dict]:
    """``n_frames`` synthetic result records (see :func:`synthetic_frame`)."""
    rng = np.random.default_rng(seed)
    return [
        synthetic_frame(rng, objects_per_frame, with_clouds, cloud_points) for _ in range(n_frames)
    ]


def write_synthetic_results(
    directory: str | os.PathLike,
    n_frames: int,
    seed: int = 0,
    objects_per_frame: float = 5.0,
    with_clouds: bool = False,
    cloud_points: int = 256,
    frames_per_scene: int = 500,
) -> list[Path]:
    """Write synthetic records as ``results_test_scene_<k>_<frame>.pkl`` files.

    Returns:
        The paths written, in the evaluator's (sorted) reading order.
    """
    directory = Path(directory)
    records = synthetic_results(n_frames, seed, objects_per_frame, with_clouds, cloud_points)
    paths = []
    for n, record in enumerate(records):
        scene, frame = divmod(n, frames_per_scene)
        name = f"results_test_scene_{scene + 1}_{frame:04d}.pkl"
        paths.append(save_result(directory / name, record))
    return sorted(paths, key=str)
