"""Score a segmenter on a split of a NOCS-format tree and write the report.

``evaluate_segmenter`` runs the segmenter on full-size frames (it resizes inside, as in
use) with a low score threshold, so that the AP sees the whole ranking; precision and
recall are then taken at the segmenter's own ``score_threshold``. Distractors are not
ground truth: a detection on one is a false positive.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from cass.atomic import atomic_write_text
from cass.datasets.reader import NocsDataset
from cass.errors import InputError
from cass.segmentation.metrics import MaskAPEvaluator

__all__ = ["evaluate_segmenter", "write_report", "report_markdown"]

RANKING_THRESHOLD = 0.05  # the lowest score kept for the AP's ranking


def evaluate_segmenter(
    segmenter, dataset_root, split: str, limit: int | None = None, progress: bool = False
) -> dict:
    """Mask AP (IoU 0.5, 0.75, 0.5:0.95) per class and mean, precision and recall.

    Args:
        segmenter: a :class:`~cass.segmentation.segmenter.BuiltinSegmenter` (anything called
            ``segmenter(rgb, depth, score_threshold=...)`` returning Detections, with a
            ``score_threshold`` attribute).
        dataset_root: a NOCS-format tree.
        split: its split.
        limit: score the first ``limit`` frames only (None or 0: all).
        progress: show a progress bar.

    Returns:
        :meth:`MaskAPEvaluator.evaluate`'s dict plus ``split``, ``root`` and
        ``ms_per_frame`` (the segmenter's median time per frame).
    """
    from tqdm import tqdm

    ds = NocsDataset(dataset_root, split)
    n = len(ds) if not limit else min(int(limit), len(ds))
    if n == 0:
        raise InputError(f"split {split!r} of {dataset_root}: no complete frames to score")
    ranking = min(RANKING_THRESHOLD, segmenter.score_threshold)
    ev, times = MaskAPEvaluator(), []
    for i in tqdm(range(n), desc=f"score {split}", unit="frame", disable=not progress):
        rec = ds[i]
        t0 = time.perf_counter()
        dets = segmenter(rec.color, rec.depth, score_threshold=ranking)
        times.append(time.perf_counter() - t0)
        h, w = rec.mask.shape
        ev.process(
            [d.class_id for d in dets],
            [d.score for d in dets],
            np.array([d.mask for d in dets], bool).reshape(len(dets), h, w),
            rec.class_ids,
            np.array([rec.instance_mask(k) for k in range(len(rec.instance_ids))], bool).reshape(
                len(rec.instance_ids), h, w
            ),
        )
    result = ev.evaluate(segmenter.score_threshold)
    result.update(split=split, root=str(dataset_root), ms_per_frame=float(np.median(times) * 1000))
    return result


def _fmt(v: float) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.1f}"


def report_markdown(result: dict, title: str = "Segmenter") -> str:
    """A Markdown table of :func:`evaluate_segmenter`'s result (percentages)."""
    lines = [
        f"# {title}: mask AP on {result.get('split', '?')} ({result['frames']} frames)",
        "",
        f"Precision and recall at score >= {result['score_threshold']:g} and IoU 0.5. "
        f"Median segmenter time {result.get('ms_per_frame', float('nan')):.1f} ms per frame.",
        "",
        "| class | AP50 | AP75 | AP50:95 | precision | recall | GT | predictions |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, v in result["per_class"].items():
        lines.append(
            f"| {name} | {_fmt(v['AP50'])} | {_fmt(v['AP75'])} | {_fmt(v['AP'])} | "
            f"{_fmt(v['precision'])} | {_fmt(v['recall'])} | {v['n_gt']} | {v['n_pred']} |"
        )
    m = result["mean"]
    lines.append(
        f"| **mean** | {_fmt(m['AP50'])} | {_fmt(m['AP75'])} | {_fmt(m['AP'])} | "
        f"{_fmt(m['precision'])} | {_fmt(m['recall'])} | | |"
    )
    return "\n".join(lines) + "\n"


def _json_safe(x):
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_json_safe(v) for v in x]
    if isinstance(x, float) and math.isnan(x):
        return None
    return x


def write_report(result: dict, folder: str | Path, name: str = "segmenter_eval") -> Path:
    """Write ``<folder>/<name>.json`` and ``<name>.md`` atomically; returns the JSON path."""
    folder = Path(folder)
    path = folder / f"{name}.json"
    atomic_write_text(path, json.dumps(_json_safe(result), indent=2) + "\n")
    atomic_write_text(folder / f"{name}.md", report_markdown(result))
    return path
