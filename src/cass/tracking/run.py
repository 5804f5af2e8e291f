"""Running the tracker over a split's sequences, or over one's own frames.

Over a split (:func:`track_split`), each scene of a NOCS-format tree is one sequence, its
frames in order (as ``cass generate --video`` writes them): one NOCS result pickle per frame
under ``out/results/`` (with ``pred_track_ids``), so that ``cass evaluate out/results``
scores it, and ``out/tracking.json`` / ``tracking.md`` with the tracking metrics
(:mod:`cass.tracking.metrics`). An interrupted run resumes by sequence: a sequence recorded
in ``out/sequences.json`` is read back, as long as ``out/settings.json`` says its results
were made with the same settings (otherwise they are refused, never mixed in). Over one's
own frames (:func:`track_images`): per-frame JSON and overlay images, and a GIF of the
overlays on request.
"""

from __future__ import annotations

import json
import time
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

from cass.atomic import atomic_write_text
from cass.errors import InputError
from cass.inference.records import Detection
from cass.tracking.tracker import Tracker, TrackerConfig

__all__ = ["track_split", "track_images", "gt_noise_estimates", "write_reports", "INITS"]

INITS = ("estimator", "gt-noise")
GIF_WIDTH = 320  # pixels: the width of overlays.gif
SEQUENCES = "sequences.json"  # per finished sequence: frames, seconds, network runs


def gt_noise_estimates(estimator, record, rng: np.random.Generator, noise=(5.0, 0.02)):
    """The first frame's objects for ``--init gt-noise``: the network's reconstruction and
    size from the ground-truth mask, at the ground-truth pose moved by noise (a rotation
    about a random axis by up to ``noise[0]`` degrees and a shift in a random direction by
    up to ``noise[1]`` metres, both uniform).

    Returns:
        A list of :class:`~cass.inference.records.ObjectEstimate`.
    """
    from cass.geometry.rotations import axis_angle_to_matrix

    dets = [
        Detection(int(c), 1.0, record.mask == i, int(i))
        for c, i in zip(record.class_ids, record.instance_ids, strict=True)
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        objects = estimator.predict(record.color, record.depth, record.intrinsics, detections=dets)
    by_mask = {id(o.mask): o for o in objects}
    out = []
    for g, det in enumerate(dets):
        obj = by_mask.get(id(det.mask))
        if obj is None:
            continue
        sRT = record.RTs[g]
        R = sRT[:3, :3] / np.cbrt(np.linalg.det(sRT[:3, :3]))
        axis = rng.normal(size=3)
        angle = np.deg2rad(rng.uniform(0, noise[0]))
        shift = rng.normal(size=3)
        shift *= rng.uniform(0, noise[1]) / np.linalg.norm(shift)
        obj.R = R @ axis_angle_to_matrix(axis / np.linalg.norm(axis) * angle)
        obj.t = sRT[:3, 3] + shift
        out.append(obj)
    return out


def _sequences(dataset) -> dict[str, list]:
    seqs = defaultdict(list)
    for ref in dataset.frames:
        seqs[ref.scene].append(ref)
    return {s: sorted(refs, key=lambda r: r.frame) for s, refs in sorted(seqs.items())}


def write_reports(out: Path, report: dict) -> None:
    """``out/tracking.json`` and ``out/tracking.md`` of a report."""
    from cass.tracking.report import markdown

    atomic_write_text(out / "tracking.json", json.dumps(report, indent=2) + "\n")
    atomic_write_text(out / "tracking.md", markdown(report))


def track_split(
    estimator,
    root,
    split: str,
    segmenter,
    out_dir,
    *,
    config: TrackerConfig | None = None,
    pipeline=None,
    init: str = "estimator",
    noise: tuple[float, float] = (5.0, 0.02),
    limit: int | None = None,
    overlays: int = 0,
    progress: bool = True,
    seed: int = 0,
    restart: bool = False,
) -> dict:
    """Track every sequence of ``root/split`` and write the results and the metrics.

    Args:
        estimator: an :class:`~cass.inference.estimator.Estimator`.
        root, split: a NOCS-format tree (``cass generate --video``).
        segmenter: a frame segmenter (:func:`cass.inference.segmenters.make_segmenter`).
        out_dir: gets ``results/*.pkl``, ``tracking.json``, ``tracking.md``,
            ``overlays/<scene>_<frame>.png`` of the first ``overlays`` frames of each sequence.
        config: the tracker's settings.
        pipeline: the estimator's steps (default :class:`Pipeline()`).
        init: ``"estimator"`` (tracks start from the segmenter and network) or
            ``"gt-noise"`` (from the first frame's ground truth with ``noise``; no births).
        noise: ``(degrees, metres)`` of ``gt-noise`` (see :func:`gt_noise_estimates`).
        limit: the first ``limit`` sequences only.
        seed: the ``gt-noise`` seed (sequence ``k`` draws from ``(seed, k)``).
        restart: when ``out_dir`` holds results made with other settings, delete them and
            start over; otherwise that is an error. Finished sequences of the same settings
            are always reused.

    Returns:
        The report (also in ``tracking.json``): ``metrics``, ``sequences``, ``classes``,
        ``settings``.
    """
    from tqdm import tqdm

    from cass.datasets.model_points import ModelPointSource
    from cass.datasets.reader import NocsDataset
    from cass.evaluation.io import read_result_records, save_result
    from cass.inference.outputs import draw_overlay
    from cass.inference.pipeline import Pipeline
    from cass.inference.run_split import (
        SETTINGS,
        check_settings,
        frame_result,
        result_name,
        run_settings,
    )
    from cass.tracking.metrics import TrackingEvaluator
    from cass.viz import write_rgb_png

    config = TrackerConfig() if config is None else config
    if init not in INITS:
        raise InputError(f"--init {init!r}: expected one of {list(INITS)}")
    seg_name = getattr(segmenter, "name", type(segmenter).__name__)
    pipeline = estimator.resolve(
        (Pipeline() if pipeline is None else pipeline).for_segmenter(seg_name)
    )
    dataset = NocsDataset(root, split)
    if len(dataset) == 0:
        raise InputError(f"{root}/{split}: no complete frames")
    seqs = _sequences(dataset)
    if limit is not None:
        seqs = dict(list(seqs.items())[: int(limit)])
    if init == "gt-noise":
        from dataclasses import replace

        config = replace(config, births=False)
    out = Path(out_dir)
    settings = {
        **run_settings(estimator, root, split, segmenter, pipeline),
        "init": init,
        "noise": list(noise) if init == "gt-noise" else None,
        "seed": seed if init == "gt-noise" else None,
        "tracker": {k: getattr(config, k) for k in config.__dataclass_fields__},
    }
    check_settings(out, settings, restart)
    done = _read_sequences(out) if (out / SETTINGS).is_file() else {}
    (out / "results").mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / SETTINGS, json.dumps(settings, indent=2) + "\n")
    models = ModelPointSource(root, split, dataset.kind)
    current = {}

    class _FrameSegmenter:  # the tracker gives (rgb, depth, K); this one reads the record
        takes_intrinsics = True

        def __call__(self, rgb, depth, K):
            return segmenter(current["record"])

    tracker = Tracker(estimator, _FrameSegmenter(), config=config, pipeline=pipeline)
    evaluator = TrackingEvaluator()
    bar = tqdm(total=sum(len(v) for v in seqs.values()), unit="frame", disable=not progress)
    for index, (scene, refs) in enumerate(seqs.items()):
        names = [f"{split}/{ref.scene}/{ref.frame}" for ref in refs]
        paths = [out / "results" / result_name(name) for name in names]
        if scene in done and all(path.is_file() for path in paths):
            for ref, path in zip(refs, paths, strict=True):
                (result,) = read_result_records(path)
                evaluator.process(result, ref.scene, int(ref.frame))
            bar.update(len(refs))
            continue
        tracker.reset()
        rng = np.random.default_rng((seed, index))
        spent = 0.0
        for k, (ref, name, path) in enumerate(zip(refs, names, paths, strict=True)):
            record = dataset.load(ref)
            current["record"] = record
            t0 = time.perf_counter()
            if k == 0 and init == "gt-noise":
                tracker.add(gt_noise_estimates(estimator, record, rng, noise))
            objects = tracker.update(record.color, record.depth, record.intrinsics)
            spent += time.perf_counter() - t0
            result = frame_result(objects, name, record, models)
            result["pred_track_ids"] = np.array([o.track_id for o in objects], np.int32)
            save_result(path, result)
            evaluator.process(result, ref.scene, int(ref.frame))
            if k < overlays:
                overlay = out / "overlays" / f"{ref.scene}_{ref.frame}.png"
                overlay.parent.mkdir(exist_ok=True)
                image = draw_overlay(record.color, record.intrinsics.K, objects)
                _label_tracks(image, record.intrinsics.K, objects)
                write_rgb_png(overlay, image)
            bar.update(1)
        done[scene] = {
            "frames": len(refs),
            "seconds": spent,
            "estimates": tracker.stats["estimates"],
        }
        atomic_write_text(out / SEQUENCES, json.dumps(done, indent=2) + "\n")
    bar.close()
    report = evaluator.evaluate()
    runs = [done[scene] for scene in seqs]
    seconds, frames = sum(r["seconds"] for r in runs), sum(r["frames"] for r in runs)
    report["metrics"]["frames_per_second"] = round(frames / seconds, 2) if seconds else None
    for scene in seqs:
        n, s = done[scene]["frames"], done[scene]["seconds"]
        report["sequences"][scene]["frames_per_second"] = round(n / s, 2) if s else None
    report["settings"] = {
        **settings,
        "data": str(root),
        "sequences": len(seqs),
        "frames": frames,
        "objects_estimated": sum(r["estimates"] for r in runs),
    }
    write_reports(out, report)
    return report


def _read_sequences(out: Path) -> dict:
    """The finished sequences recorded in ``out/sequences.json`` (none if it is missing or
    unreadable: those sequences are run again)."""
    try:
        done = json.loads((out / SEQUENCES).read_text())
    except (OSError, ValueError):
        return {}
    return done if isinstance(done, dict) else {}


def track_images(
    estimator,
    rgb_paths: list[str],
    depth_paths: list[str],
    intrinsics,
    segmenter,
    out_dir,
    *,
    config: TrackerConfig | None = None,
    pipeline=None,
    depth_scale: float = 0.001,
    gif: bool = False,
    mp4: bool = False,
    fps: float = 30.0,
    progress: bool = True,
) -> dict:
    """Track one's own sequence of frames (sorted file lists of equal length).

    Writes ``out/frames/<i:05d>.json`` (the objects with their track ids),
    ``out/overlays/<i:05d>.png``, with ``gif`` ``out/overlays.gif`` and with ``mp4``
    ``out/overlays.mp4`` (MPEG-4 Part 2, full size, at ``fps``).

    Returns:
        ``{"frames": n, "tracks": distinct track ids, "frames_per_second": ...}``.
    """
    from tqdm import tqdm

    from cass.inference import outputs
    from cass.inference.images import read_depth, read_rgb
    from cass.inference.inputs import check_frame, resolve_intrinsics
    from cass.viz import write_rgb_png

    if not rgb_paths:
        raise InputError("--rgb: no files match")
    if len(rgb_paths) != len(depth_paths):
        raise InputError(
            f"--rgb matches {len(rgb_paths)} files but --depth {len(depth_paths)}: expected one "
            "depth image per colour image"
        )
    config = TrackerConfig() if config is None else config
    out = Path(out_dir)
    (out / "frames").mkdir(parents=True, exist_ok=True)
    (out / "overlays").mkdir(exist_ok=True)
    tracker = Tracker(estimator, segmenter, config=config, pipeline=pipeline)
    ids, seconds, pictures = set(), 0.0, []
    video = Mp4Writer(out / "overlays.mp4", fps) if mp4 else None
    for i, (rp, dp) in enumerate(
        tqdm(list(zip(rgb_paths, depth_paths, strict=True)), unit="frame", disable=not progress)
    ):
        rgb, depth = check_frame(
            read_rgb(rp), read_depth(dp, depth_scale), (f"--rgb {rp}", f"--depth {dp}")
        )
        intr = resolve_intrinsics(intrinsics, depth.shape[1], depth.shape[0])
        t0 = time.perf_counter()
        objects = tracker.update(rgb, depth, intr)
        seconds += time.perf_counter() - t0
        ids.update(o.track_id for o in objects)
        report = outputs.detections_json(
            objects, intrinsics=intr, image_size=depth.shape, extra={"rgb": rp, "depth": dp}
        )
        outputs.write_json(out / "frames" / f"{i:05d}.json", report)
        image = outputs.draw_overlay(rgb, intr.K, objects)
        _label_tracks(image, intr.K, objects)
        write_rgb_png(out / "overlays" / f"{i:05d}.png", image)
        if gif:  # kept small: a long sequence's full-size frames would fill the memory
            pictures.append(gif_frame(image))
        if video is not None:
            video.write(image)
    if gif:
        write_gif(out / "overlays.gif", pictures, fps)
    if video is not None:
        video.close()
    n = len(rgb_paths)
    return {
        "frames": n,
        "tracks": len(ids),
        "frames_per_second": round(n / seconds, 2) if seconds else None,
    }


def _label_tracks(image: np.ndarray, K: np.ndarray, objects) -> None:
    """Write each object's track id at its projected centre, in place."""
    import cv2

    from cass.geometry.projection import project

    for o in objects:
        if o.t[2] <= 0:
            continue
        u, v = project(o.t[None], K)[0]
        cv2.putText(
            image,
            f"#{o.track_id}",
            (int(u), int(v)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.6,
            (255, 255, 255),
            2,
            cv2.LINE_AA,
        )


def gif_frame(image: np.ndarray, width: int = GIF_WIDTH):
    """One ``(H, W, 3)`` uint8 RGB image as a GIF frame: a Pillow palette image scaled to
    ``width``."""
    from PIL import Image

    pil = Image.fromarray(image)
    pil = pil.resize((width, max(1, round(image.shape[0] * width / image.shape[1]))))
    return pil.convert("P", palette=Image.ADAPTIVE)


def write_gif(path: Path, frames: list, fps: float) -> Path:
    """An animated GIF of :func:`gif_frame` frames at ``fps``, written atomically."""
    import io

    from cass.atomic import atomic_write_bytes

    buf = io.BytesIO()
    frames[0].save(
        buf,
        format="GIF",
        save_all=True,
        append_images=frames[1:],
        duration=max(20, round(1000 / fps)),
        loop=0,
    )
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)


class Mp4Writer:
    """An MP4 video (OpenCV's ``mp4v`` codec) of RGB frames, written to a partial file and
    renamed into place by :meth:`close`; frames of another size are scaled to the first's."""

    def __init__(self, path: Path, fps: float):
        self.path, self.fps = Path(path), float(fps)
        self.partial = self.path.with_name(f".{self.path.stem}.partial.mp4")
        self._writer, self._size = None, None

    def write(self, image: np.ndarray) -> None:
        """Add ``image (H, W, 3)`` uint8 RGB."""
        import cv2

        if self._writer is None:
            self._size = (image.shape[1], image.shape[0])
            fourcc = cv2.VideoWriter_fourcc(*"mp4v")
            self._writer = cv2.VideoWriter(str(self.partial), fourcc, self.fps, self._size)
            if not self._writer.isOpened():
                raise InputError(f"{self.path}: OpenCV cannot write an MP4 video here")
        if (image.shape[1], image.shape[0]) != self._size:
            image = cv2.resize(image, self._size, interpolation=cv2.INTER_AREA)
        self._writer.write(np.ascontiguousarray(image[..., ::-1]))

    def close(self) -> Path:
        """Finish the file and move it into place."""
        import os

        if self._writer is not None:
            self._writer.release()
            os.replace(self.partial, self.path)
        return self.path
