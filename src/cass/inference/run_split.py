"""Inference over a split of a NOCS-format tree: one NOCS result pickle per frame.

The pickles hold the frame's ground truth (``gt_*``, with ``gt_clouds`` when the model
clouds are available) next to the predictions (``pred_*`` and ``pred_clouds``), so that
``cass evaluate`` scores the folder directly. Interrupted runs resume: a frame whose
pickle exists (pickles are written atomically) is not redone, as long as ``settings.json``
says the folder's results were made with the same data, segmenter, pipeline and
checkpoint; results made otherwise are refused, never mixed in.
"""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path

import numpy as np

from cass.atomic import atomic_write_text
from cass.datasets.model_points import ModelPointSource
from cass.datasets.reader import NocsDataset
from cass.errors import InputError
from cass.inference.estimator import UntrainedCategoryWarning
from cass.inference.pipeline import PIPELINE_REVISION, Pipeline, ProtocolWarning

__all__ = ["infer_split", "result_name", "check_settings", "run_settings", "frame_result"]


SETTINGS = "settings.json"  # what the results in a folder were made with


def checkpoint_sha256(path: str) -> str | None:
    """The SHA-256 of a checkpoint file, or None for none (an in-memory estimator)."""
    from cass.onnx.export import file_sha256

    return file_sha256(path) if Path(path).is_file() else None


def check_settings(out: Path, settings: dict, restart: bool) -> None:
    """Refuse (or, with ``restart``, clear) results in ``out`` made with other settings
    (``out/settings.json`` against ``settings``)."""
    done = list((out / "results").glob("results_*.pkl"))
    if not done:
        return
    path = out / SETTINGS
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        old = None  # made before settings were recorded, or damaged: unknown
    if isinstance(old, dict) and all(old.get(k) == v for k, v in settings.items()):
        return
    if restart:
        for f in [*done, *(out / "overlays").glob("*.png")]:
            f.unlink()
        return
    if not isinstance(old, dict):
        why = f"no readable {SETTINGS} says how they were made"
    else:
        key = next(k for k in settings if old.get(k) != settings[k])
        why = f"they were made with {key} {old.get(key)!r}, this run has {settings[key]!r}"
    raise InputError(
        f"--out {out}: holds {len(done)} results, but {why}; use another --out or delete "
        f"{out / 'results'}"
    )


def run_settings(estimator, root, split: str, segmenter, pipeline: Pipeline) -> dict:
    """What a folder of results is made with (its ``settings.json``): the data, split,
    segmenter, pipeline steps and revision, checkpoint and its hash, votes and backend."""
    return {
        "data": str(Path(root).resolve()),
        "split": split,
        "segmenter": getattr(segmenter, "name", type(segmenter).__name__),
        "segmenter_source": getattr(segmenter, "source", None),
        **pipeline.settings(),
        "pipeline": PIPELINE_REVISION,
        "checkpoint": estimator.source,
        "checkpoint_sha256": checkpoint_sha256(estimator.source),
        "votes": estimator.votes,
        "backend": estimator.backend,
    }


def result_name(frame_name: str) -> str:
    """``"<split>/<scene>/<frame>"`` -> ``results_<split>_<scene>_<frame>.pkl``."""
    split, scene, frame = frame_name.split("/")[-3:]
    return f"results_{split}_{scene}_{frame}.pkl"


def frame_result(objects, name: str, record, models: ModelPointSource) -> dict:
    """The NOCS result dict of a frame's estimates beside its ground truth, with the
    ground-truth clouds when the split's models have them (else a warning: CD is not
    scored)."""
    from cass.inference.outputs import nocs_result

    result = nocs_result(objects, name, gt=record.gt_dict())
    try:
        result["gt_clouds"] = [
            models.metric_points(record, i) for i in range(len(record.class_ids))
        ]
    except InputError as exc:
        warnings.warn(f"{record.name}: no ground-truth clouds, CD not scored ({exc})", stacklevel=3)
    return result


def infer_split(
    estimator,
    root: str | Path,
    split: str,
    segmenter,
    out_dir: str | Path,
    *,
    pipeline: Pipeline | None = None,
    limit: int | None = None,
    overlays: int = 0,
    progress: bool = True,
    restart: bool = False,
) -> dict:
    """Run ``estimator`` on every frame of ``root/split`` and write result pickles.

    Args:
        estimator: a :class:`~cass.inference.estimator.Estimator`.
        root, split: the dataset (see :class:`~cass.datasets.reader.NocsDataset`).
        segmenter: a frame segmenter (:func:`~cass.inference.segmenters.make_segmenter`).
        out_dir: where ``results/*.pkl``, ``overlays/*.png`` and ``summary.json`` go.
        pipeline: the steps after the network (default :class:`Pipeline()`; see
            :meth:`~cass.inference.estimator.Estimator.predict`). ``score="auto"`` ranks
            a ``precomputed`` segmenter's detections by their own scores (the REAL275
            protocol) and other segmenters' by the joint score
            (:meth:`~cass.inference.pipeline.Pipeline.for_segmenter`); ``"joint"`` with
            precomputed detections warns (:class:`~cass.inference.pipeline.ProtocolWarning`).
            ``refine``, ``shape``, ``ends`` and ``score`` ``"auto"`` are recorded as what
            they stand for (:meth:`~cass.inference.estimator.Estimator.resolve`).
        limit: the first ``limit`` frames only.
        overlays: write overlay images of the first ``overlays`` frames.
        restart: when ``out_dir`` holds results made with other settings (data, split,
            segmenter, pipeline, pipeline revision, checkpoint, end network), delete
            them and start over; otherwise that is an error. Results made with the same
            settings are always reused.

    Returns:
        The summary: frames done / skipped / reused and median times in ms.
    """
    from tqdm import tqdm

    from cass.evaluation.io import save_result
    from cass.inference.outputs import draw_overlay
    from cass.viz import write_rgb_png

    seg_name = getattr(segmenter, "name", type(segmenter).__name__)
    pipeline = (Pipeline() if pipeline is None else pipeline).for_segmenter(seg_name)
    if seg_name == "precomputed" and pipeline.score == "joint":
        warnings.warn(
            "score 'joint': the precomputed Mask R-CNN detections are ranked by detection "
            "score x pose confidence, not by the detector's score as the REAL275 protocol "
            "ranks them (use score 'detection', or 'auto', for the protocol)",
            ProtocolWarning,
            stacklevel=2,
        )
    pipeline = estimator.resolve(pipeline)  # a bad spec fails before any frame is read
    dataset = NocsDataset(root, split)
    if len(dataset) == 0:
        raise InputError(f"{root}/{split}: no complete frames")
    out = Path(out_dir)
    results = out / "results"
    settings = run_settings(estimator, root, split, segmenter, pipeline)
    if pipeline.ends == "network":
        settings["end_network"] = estimator.end_network.source
        settings["end_network_sha256"] = checkpoint_sha256(estimator.end_network.source)
    check_settings(out, settings, restart)
    results.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / SETTINGS, json.dumps(settings, indent=2) + "\n")
    models = ModelPointSource(root, split, dataset.kind)
    n = len(dataset) if limit is None else min(int(limit), len(dataset))
    seg_ms, est_ms, reused, objects_total = [], [], 0, 0
    for index in tqdm(range(n), desc=f"infer {split}", unit="frame", disable=not progress):
        ref = dataset.frames[index]
        name = f"{split}/{ref.scene}/{ref.frame}"
        path = results / result_name(name)
        overlay = out / "overlays" / f"{ref.scene}_{ref.frame}.png"
        if path.is_file() and (index >= overlays or overlay.is_file()):
            reused += 1
            continue
        record = dataset.load(ref)
        t0 = time.perf_counter()
        detections = segmenter(record)
        t1 = time.perf_counter()
        with warnings.catch_warnings():
            # a model of some categories estimates those; the other objects stay unmatched
            # ground truth, which `cass evaluate --categories` leaves out
            warnings.simplefilter("ignore", UntrainedCategoryWarning)
            objects = estimator.predict(
                record.color,
                record.depth,
                record.intrinsics,
                detections=detections,
                pipeline=pipeline,
            )
        t2 = time.perf_counter()
        seg_ms.append((t1 - t0) * 1e3)
        est_ms.append((t2 - t1) * 1e3)
        objects_total += len(objects)
        save_result(path, frame_result(objects, name, record, models))
        if index < overlays:
            image = draw_overlay(record.color, record.intrinsics.K, objects)
            overlay.parent.mkdir(exist_ok=True)
            write_rgb_png(overlay, image)
    summary = {
        "data": str(root),
        "split": split,
        "segmenter": seg_name,
        **pipeline.settings(),
        "checkpoint": estimator.source,
        "frames": n,
        "frames_run": len(seg_ms),
        "frames_reused": reused,
        "objects": objects_total,
        "median_segment_ms": float(np.median(seg_ms)) if seg_ms else None,
        "median_estimate_ms": float(np.median(est_ms)) if est_ms else None,
    }
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary
