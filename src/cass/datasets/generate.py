"""``cass generate``: synthesise a split of NOCS-format frames, in parallel, resumably.

Frames are grouped in scenes (one table and its objects, ``frames_per_scene`` viewpoints).
Scene ``s`` and frame ``f`` are pure functions of ``(seed, split, s, f)``, so the output is
the same bytes whatever the number of workers or shards, and a resumed job redoes exactly
the frames that were not complete. ``--shard i/n`` takes the scenes with ``s % n == i``.
"""

from __future__ import annotations

import functools
import json
import os
import zlib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from cass.atomic import atomic_write_text
from cass.categories import NAMES, resolve
from cass.datasets.reader import MANIFEST
from cass.datasets.scene import SceneConfig, make_scene, sample_camera
from cass.datasets.writer import frame_is_complete, model_is_complete, write_frame, write_model
from cass.errors import InputError
from cass.geometry.projection import Intrinsics
from cass.parallel import spawn_map

__all__ = ["GenerateConfig", "generate", "SPLITS", "DEFAULT_POOL"]

SPLITS = ("train", "val", "test")
SPLIT_INDEX = {s: i for i, s in enumerate(SPLITS)}
DEFAULT_POOL = {"train": 200, "val": 20, "test": 20}
DISTRACTOR_POOL = 100


@dataclass(frozen=True)
class GenerateConfig:
    """Everything that determines a split's content (``workers``/``shard`` do not).

    Attributes:
        out: dataset root.
        split: train, val or test (instance pools are disjoint across splits).
        frames: number of frames in the split.
        seed: master seed.
        categories: comma-separated category names, or "all".
        frames_per_scene: viewpoints rendered of each scene.
        instances: instances per category in the split's pool (0: the split's default).
        points: surface points per canonical model cloud.
        noise: whether depth-sensor and camera noise are applied.
        intrinsics: the camera; any OpenCV K.
        models: optional folder of user meshes (ShapeNetCore layout, per-category folders,
            NOCS ``*_norm.obj``; see :class:`cass.shapes.ModelDirectory`); its categories
            are drawn from it instead of the procedural generators.
        scene: scene sampling ranges.
        video: each scene is one continuous sequence of ``frames_per_scene`` frames at 30
            Hz along a smooth hand-held-like camera path
            (:func:`cass.datasets.camera_path.camera_path`), instead of independent
            viewpoints.
        moved: with ``video``, the share of sequences in which one object is pushed across
            the table (:func:`cass.datasets.object_motion.push_path`).
    """

    out: str
    split: str = "train"
    frames: int = 100
    seed: int = 0
    categories: str = "all"
    frames_per_scene: int = 5
    instances: int = 0
    points: int = 500
    noise: bool = True
    intrinsics: Intrinsics = Intrinsics(577.5, 577.5, 319.5, 239.5)
    models: str = ""
    scene: SceneConfig = field(default_factory=SceneConfig)
    video: bool = False
    moved: float = 0.0

    def validate(self) -> None:
        if self.split not in SPLITS:
            raise InputError(f"--split {self.split!r}: expected one of {list(SPLITS)}")
        for name in ("frames", "frames_per_scene", "points"):
            if getattr(self, name) < 1:
                raise InputError(f"--{name.replace('_', '-')} {getattr(self, name)}: must be >= 1")
        if self.instances < 0:
            raise InputError(f"--instances {self.instances}: must be >= 0")
        if self.seed < 0:
            raise InputError(f"--seed {self.seed}: must be >= 0")
        if not 0 <= self.moved <= 1:
            raise InputError(f"--moved {self.moved}: expected a share in [0, 1]")
        if self.moved and not self.video:
            raise InputError(f"--moved {self.moved}: objects are moved only in --video sequences")
        resolve(self.categories)
        if self.models:
            _model_source(self.models)  # raises InputError for a folder without models
        try:
            self.scene.validate()
        except ValueError as exc:
            raise InputError(str(exc)) from None

    @property
    def pool(self) -> int:
        return self.instances or DEFAULT_POOL[self.split]

    @property
    def scenes(self) -> int:
        return -(-self.frames // self.frames_per_scene)

    def frames_in_scene(self, scene: int) -> int:
        return min(self.frames_per_scene, self.frames - scene * self.frames_per_scene)

    def content(self) -> dict:
        """The arguments that fix the bytes written (saved in the split's manifest)."""
        d = asdict(self)
        d.pop("out")
        if not self.video:
            d.pop("video")  # manifests of still splits read as before
        if not self.moved:
            d.pop("moved")  # and of sequences where nothing moves
        return d


# --- per-process state (one renderer and one shape cache per worker) -------------------

_RENDERER: dict = {}  # intrinsics -> the process's Renderer (EGL contexts are per process)


def _worker_init() -> None:
    os.environ["LP_NUM_THREADS"] = "1"
    os.environ.setdefault("OMP_NUM_THREADS", "1")


@functools.lru_cache(maxsize=4096)
def _shape(category: str, seed: int):
    from cass.shapes.registry import make_shape

    return make_shape(category, seed)


@functools.lru_cache(maxsize=64)
def _pool_seeds(split: str, n: int) -> tuple[int, ...]:
    from cass.shapes.registry import instance_seeds

    return tuple(int(s) for s in instance_seeds(split, n))


@functools.lru_cache(maxsize=4)
def _model_source(root: str):
    from cass.shapes.library import ModelDirectory

    return ModelDirectory(root)


def _cloud_seed(shape) -> int:
    """Procedural instances use their seed (as shapes.canonical_clouds does), others a hash."""
    from cass.shapes.registry import seed_of

    if shape.instance.startswith("seed") and shape.instance[4:].isdigit():
        return seed_of(shape.instance)
    return zlib.crc32(shape.key.encode())


def _renderer(cfg: GenerateConfig):
    from cass.render.renderer import Renderer

    K = cfg.intrinsics
    if K not in _RENDERER:
        for old in _RENDERER.values():  # one context at a time
            old.release()
        _RENDERER.clear()
        _RENDERER[K] = Renderer(K.K, K.width, K.height)
    return _RENDERER[K]


def _render_scene(cfg: GenerateConfig, scene_idx: int) -> int:
    """Render the missing frames of one scene; returns how many were written."""
    from cass.datasets.synthesis import render_frame
    from cass.render.noise import DepthNoise
    from cass.shapes.sampling import sample_points

    todo = [
        f
        for f in range(cfg.frames_in_scene(scene_idx))
        if not frame_is_complete(cfg.out, cfg.split, scene_idx, f)
    ]
    if not todo:
        return 0
    split_id = SPLIT_INDEX[cfg.split]
    categories = resolve(cfg.categories)

    source = _model_source(cfg.models) if cfg.models else None

    def pick(category: str, rng: np.random.Generator):
        if source is not None and source.instances(category, cfg.split):
            return source.draw(category, rng, cfg.split)
        seeds = _pool_seeds(cfg.split, DISTRACTOR_POOL if category == "distractor" else cfg.pool)
        return _shape(category, seeds[int(rng.integers(len(seeds)))])

    rng = np.random.default_rng([cfg.seed, split_id, scene_idx])
    scene = make_scene(rng, categories, pick, cfg.scene, key=f"{cfg.split}/{scene_idx}")
    for obj in scene.objects:
        if obj.class_id > 0 and not model_is_complete(cfg.out, cfg.split, obj.shape):
            # the same cloud as shapes.canonical_clouds gives for this instance
            points = sample_points(obj.shape, cfg.points, seed=_cloud_seed(obj.shape))
            write_model(cfg.out, cfg.split, obj.shape, points)
    renderer = _renderer(cfg)
    noise = DepthNoise() if cfg.noise else None
    path = None
    if cfg.video:  # the whole sequence's path, so any frame is the same whatever is redone
        from cass.datasets.camera_path import camera_path

        prng = np.random.default_rng([cfg.seed, split_id, scene_idx, 2])
        path = camera_path(scene, prng, cfg.frames_per_scene, scene_cfg=cfg.scene)
    push = None
    if cfg.moved:  # drawn from the scene's own seed: any frame is the same whatever is redone
        from cass.datasets.object_motion import push_path

        mrng = np.random.default_rng([cfg.seed, split_id, scene_idx, 3])
        if mrng.random() < cfg.moved:
            push = push_path(scene, mrng, cfg.frames_per_scene)
        if push is not None:
            k, poses = push
            pushed_id = scene.objects[k].instance_id
    for f in todo:
        frng = np.random.default_rng([cfg.seed, split_id, scene_idx, f, 1])
        T_world_cam = sample_camera(scene, frng, cfg.scene) if path is None else path[f]
        frame_scene = scene
        if push is not None:
            objects = list(scene.objects)
            objects[k] = replace(objects[k], T_world_obj=poses[f])
            frame_scene = replace(scene, objects=objects)
        record = render_frame(
            renderer,
            frame_scene,
            T_world_cam,
            cfg.intrinsics,
            frng,
            f"{cfg.split}/{scene_idx:05d}/{f:04d}",
            noise,
        )
        if push is not None:  # which object moves, for scoring it apart
            record.moved = (record.instance_ids == pushed_id).astype(np.int32)
        write_frame(cfg.out, cfg.split, scene_idx, f, record)
    renderer.forget(prefix="background/")  # object meshes stay cached for the next scene
    return len(todo)


def _task(args) -> tuple[int, int]:
    cfg, scene_idx = args
    return scene_idx, _render_scene(cfg, scene_idx)


# --- the job -----------------------------------------------------------------------------


def _check_manifest(cfg: GenerateConfig) -> None:
    """Write the root and split manifests, or check an existing one matches ``cfg``."""
    root = Path(cfg.out)
    if root.exists() and not root.is_dir():
        raise InputError(f"--out {root}: exists and is not a directory")
    K = cfg.intrinsics
    intr = {"fx": K.fx, "fy": K.fy, "cx": K.cx, "cy": K.cy, "width": K.width, "height": K.height}
    manifest = root / MANIFEST
    if manifest.is_file():
        info = json.loads(manifest.read_text())
        if info.get("intrinsics") != intr:
            raise InputError(
                f"{manifest}: this dataset uses intrinsics {info.get('intrinsics')}"
                f"; asked for {intr}. Use another --out."
            )
    else:
        if root.is_dir() and any(root.iterdir()):
            raise InputError(f"--out {root}: not empty and not a cass dataset (no {MANIFEST})")
        atomic_write_text(
            manifest,
            json.dumps(
                {
                    "format": "cass-nocs",
                    "version": 1,
                    "categories": list(NAMES),
                    "intrinsics": intr,
                    "depth_unit": "mm",
                    "mask_background": 255,
                },
                indent=2,
            )
            + "\n",
        )
    split_manifest = root / cfg.split / "generation.json"
    content = json.loads(json.dumps(cfg.content()))
    if split_manifest.is_file():
        old = json.loads(split_manifest.read_text())
        if old != content:
            diff = sorted(k for k in content if old.get(k) != content[k])
            raise InputError(
                f"{split_manifest}: split {cfg.split!r} was generated with other "
                f"arguments (differ: {diff}); use the same ones to resume, or "
                "another --out"
            )
    else:
        atomic_write_text(split_manifest, json.dumps(content, indent=2) + "\n")


def generate(
    cfg: GenerateConfig, workers: int = 1, shard: tuple[int, int] = (0, 1), progress: bool = True
) -> dict:
    """Generate (or finish) the frames of ``cfg.split`` that belong to ``shard``.

    Returns:
        ``{"frames": frames in the shard, "written": newly written, "skipped": already
        complete}``.
    """
    from tqdm import tqdm

    cfg.validate()
    i, n = shard
    if not (n >= 1 and 0 <= i < n):
        raise InputError(f"--shard {i}/{n}: expected i/n with 0 <= i < n")
    if workers < 1:
        raise InputError(f"--workers {workers}: must be >= 1")
    _check_manifest(cfg)
    scenes = [s for s in range(cfg.scenes) if s % n == i]
    total = sum(cfg.frames_in_scene(s) for s in scenes)
    done = sum(
        frame_is_complete(cfg.out, cfg.split, s, f)
        for s in scenes
        for f in range(cfg.frames_in_scene(s))
    )
    pending = [
        s
        for s in scenes
        if any(
            not frame_is_complete(cfg.out, cfg.split, s, f) for f in range(cfg.frames_in_scene(s))
        )
    ]
    written = 0
    bar = tqdm(
        total=total,
        initial=done,
        unit="frame",
        desc=f"generate {cfg.split}",
        disable=not progress,
        dynamic_ncols=True,
    )
    try:
        if workers == 1:
            _worker_init()
            for s in pending:
                k = _render_scene(cfg, s)
                written += k
                bar.update(k)
        else:
            tasks = [(cfg, s) for s in pending]
            for _, k in spawn_map(_task, tasks, workers, ordered=False, initializer=_worker_init):
                written += k
                bar.update(k)
    finally:
        bar.close()
    return {"frames": total, "written": written, "skipped": done}
