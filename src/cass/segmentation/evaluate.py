"""Score a segmenter on a split of a NOCS-format tree and write the report.

``evaluate_segmenter`` runs the segmenter on full-size frames (it resizes inside, as in
use) with a low score threshold, so that the AP sees the whole ranking; precision, recall,
the confusion matrix and the recall by visible pixels are then taken at the segmenter's own
``score_threshold`` (:class:`~cass.segmentation.metrics.MaskAPEvaluator`). Distractors are
not ground truth: a detection on one is a false positive.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from cass.atomic import atomic_write, atomic_write_text
from cass.datasets.reader import NocsDataset
from cass.errors import InputError
from cass.segmentation.metrics import AIM_MIN_PIXELS, MaskAPEvaluator

__all__ = ["evaluate_segmenter", "write_report", "report_markdown", "plot_confusion"]

RANKING_THRESHOLD = 0.05  # the lowest score kept for the AP's ranking


def evaluate_segmenter(
    segmenter, dataset_root, split: str, limit: int | None = None, progress: bool = False
) -> dict:
    """Mask AP (IoU 0.5, 0.75, 0.5:0.95) per class, mean and class-agnostic; precision,
    recall, confusion matrix and recall by visible pixels at the segmenter's threshold.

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
        if getattr(segmenter, "takes_intrinsics", False):  # names objects from 3D
            dets = segmenter(rec.color, rec.depth, K=rec.intrinsics.K, score_threshold=ranking)
        else:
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


def _ap_row(name: str, v: dict, counts: bool = True) -> str:
    gt, pred = (v["n_gt"], v["n_pred"]) if counts else ("", "")
    return (
        f"| {name} | {_fmt(v['AP50'])} | {_fmt(v['AP75'])} | {_fmt(v['AP'])} | "
        f"{_fmt(v['precision'])} | {_fmt(v['recall'])} | {gt} | {pred} |"
    )


def report_markdown(result: dict, title: str = "Segmenter") -> str:
    """Markdown tables of :func:`evaluate_segmenter`'s result (percentages): mask AP, the
    confusion matrix, recall by visible pixels and the two aims."""
    thr = result["score_threshold"]
    lines = [
        f"# {title}: mask AP on {result.get('split', '?')} ({result['frames']} frames)",
        "",
        f"Precision and recall at score >= {thr:g} and IoU 0.5. Class-agnostic: classes "
        "ignored when matching, one ranking of all predictions. Median segmenter time "
        f"{result.get('ms_per_frame', float('nan')):.1f} ms per frame.",
        "",
        "| class | AP50 | AP75 | AP50:95 | precision | recall | GT | predictions |",
        "|---|---|---|---|---|---|---|---|",
        *(_ap_row(name, v) for name, v in result["per_class"].items()),
        _ap_row("**mean**", result["mean"], counts=False),
        _ap_row("**class-agnostic**", result["agnostic"]),
    ]
    conf, aims = result["confusion"], result["aims"]
    lines += [
        "",
        f"## Confusion (score >= {thr:g})",
        "",
        "Rows: the true class; columns: the class of the detection that overlaps the object "
        "best with mask IoU >= 0.5, whatever its class, or missed. False positives: "
        "detections that are no object's best overlap.",
        "",
        "| true \\ predicted | " + " | ".join(conf["columns"]) + " |",
        "|---" * (len(conf["columns"]) + 1) + "|",
        *(
            f"| {name} | " + " | ".join(str(n) for n in row) + " |"
            for name, row in zip(conf["classes"], conf["counts"], strict=True)
        ),
        "| *false positives* | "
        + " | ".join(str(conf["false_positives"][n]) for n in conf["classes"])
        + " | |",
        "",
        f"## Recall by visible pixels (score >= {thr:g}, IoU 0.5)",
        "",
        "| mask pixels | objects | recall | class-agnostic recall |",
        "|---|---|---|---|",
        *(
            f"| {b['pixels']} | {b['n']} | {_fmt(b['recall'])} | {_fmt(b['recall_agnostic'])} |"
            for b in result["recall_by_area"]
        ),
        "",
        "## Aims",
        "",
        f"- Recall of objects with >= {AIM_MIN_PIXELS} visible pixels: "
        f"{_fmt(aims['recall_400px'])}% of {aims['n_400px']} (aim >= 95%).",
        f"- Bottles, cans and mugs confused: {_fmt(aims['bottle_can_mug_confused'])}% of the "
        f"{aims['n_bottle_can_mug']} found are labelled as one of the other two (aim <= 2%).",
    ]
    return "\n".join(lines) + "\n"


def plot_confusion(result: dict, path: str | Path) -> Path:
    """Save the confusion matrix of :func:`evaluate_segmenter`'s result as a PNG, atomically:
    colours normalised per row (the share of the row's objects), counts in the cells, and
    the false positives as a last row."""
    from matplotlib.figure import Figure  # a bare Figure renders with Agg, pyplot untouched

    conf = result["confusion"]
    rows = [*conf["classes"], "false positives"]
    counts = np.zeros((len(rows), len(conf["columns"])), np.int64)
    counts[:-1] = np.asarray(conf["counts"], np.int64).reshape(len(rows) - 1, -1)
    counts[-1, :-1] = [conf["false_positives"][n] for n in conf["classes"]]
    share = counts / np.maximum(counts.sum(1, keepdims=True), 1)
    fig = Figure(figsize=(1.0 + 0.75 * len(conf["columns"]), 1.2 + 0.6 * len(rows)))
    ax = fig.subplots()
    ax.imshow(share, cmap="Blues", vmin=0.0, vmax=1.0)
    for (i, j), n in np.ndenumerate(counts):
        if (i, j) != (len(rows) - 1, len(conf["columns"]) - 1):  # no missed false positive
            colour = "white" if share[i, j] > 0.6 else "black"
            ax.text(j, i, str(n), ha="center", va="center", color=colour)
    ax.set_xticks(range(len(conf["columns"])), conf["columns"], rotation=45, ha="right")
    ax.set_yticks(range(len(rows)), rows)
    ax.set_xlabel("predicted class")
    ax.set_ylabel("true class")
    ax.set_title(f"{result.get('split', '?')}: score >= {result['score_threshold']:g}, IoU >= 0.5")
    fig.tight_layout()
    return atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=100))


def _json_safe(x):
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_json_safe(v) for v in x]
    if isinstance(x, float) and math.isnan(x):
        return None
    return x


def write_report(result: dict, folder: str | Path, name: str = "segmenter_eval") -> Path:
    """Write ``<folder>/<name>.json``, ``<name>.md`` and the confusion matrix
    (:func:`plot_confusion`) ``segmenter_confusion.png`` (``<name>`` less ``_eval``, then
    ``_confusion.png``) atomically; returns the JSON path."""
    folder = Path(folder)
    path = folder / f"{name}.json"
    atomic_write_text(path, json.dumps(_json_safe(result), indent=2) + "\n")
    atomic_write_text(folder / f"{name}.md", report_markdown(result))
    plot_confusion(result, folder / f"{name.removesuffix('_eval')}_confusion.png")
    return path
