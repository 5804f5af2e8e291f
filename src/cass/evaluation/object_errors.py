"""Per-object errors behind the APs: rotation, translation and size of each ground truth.

The NOCS APs say how many objects pass a threshold; these say by how much the others miss.
``cass evaluate DIR --object-errors`` prints their per-class medians.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from cass.categories import CATEGORIES, by_id, is_symmetric
from cass.evaluation.io import FrameResult
from cass.evaluation.iou import symmetric_box_iou
from cass.evaluation.pose_error import pose_errors

__all__ = ["object_errors", "gt_ious", "median_errors", "median_errors_markdown"]

ERROR_KEYS = ("rot_deg", "trans_cm", "size_err_cm")


def gt_ious(frame: FrameResult, g: int, pred_RTs: np.ndarray, pred_scales: np.ndarray):
    """Legacy IoUs (with the NOCS symmetry rule) of ground truth ``g`` against posed boxes.

    Args:
        frame: the frame (ground truth ``g``'s pose, extents, class and handle).
        g: the ground truth's index.
        pred_RTs: ``(k, 4, 4)`` sRT of the boxes. pred_scales: ``(k, 3)`` their extents.

    Returns:
        ``(k,)`` float64.
    """
    k = len(pred_RTs)
    sym = is_symmetric(int(frame.gt_class_ids[g]), bool(frame.gt_handle_visible[g]))
    return symmetric_box_iou(
        pred_RTs,
        pred_scales,
        np.repeat(frame.gt_RTs[g : g + 1], k, 0),
        np.repeat(frame.gt_scales[g : g + 1], k, 0),
        np.full(k, sym),
    )


def object_errors(frame: FrameResult) -> list[dict]:
    """Each ground-truth object's best same-class prediction (by 3D IoU) and its errors.

    Returns:
        One row per ground truth: ``category``, ``iou`` (legacy IoU with the symmetry
        rule, 0 if no prediction), ``rot_deg``, ``trans_cm`` (NaN when unmatched), and
        ``size_err_cm``, the largest extent error.
    """
    rows = []
    for g, cid in enumerate(frame.gt_class_ids):
        sym = is_symmetric(int(cid), bool(frame.gt_handle_visible[g]))
        row = {
            "category": by_id(int(cid)).name,
            "iou": 0.0,
            "rot_deg": np.nan,
            "trans_cm": np.nan,
            "size_err_cm": np.nan,
        }
        cand = np.flatnonzero(frame.pred_class_ids == cid)
        if len(cand):
            ious = gt_ious(frame, g, frame.pred_RTs[cand], frame.pred_scales[cand])
            best = cand[int(np.argmax(ious))]
            err = pose_errors(
                frame.pred_RTs[best : best + 1], frame.gt_RTs[g : g + 1], np.array([sym])
            )
            # metric extents: an sRT block may carry the scale (NOCS ground truths do)
            gs = frame.gt_scales[g] * np.cbrt(np.linalg.det(frame.gt_RTs[g, :3, :3]))
            ps = frame.pred_scales[best] * np.cbrt(np.linalg.det(frame.pred_RTs[best, :3, :3]))
            row.update(
                iou=float(ious.max()),
                rot_deg=float(err[0, 0]),
                trans_cm=float(err[0, 1]),
                size_err_cm=float(np.abs(ps - gs).max() * 100),
            )
        rows.append(row)
    return rows


def median_errors(rows: Iterable[dict]) -> dict[str, dict[str, float]]:
    """Per-class and overall medians of :func:`object_errors` rows.

    Unmatched ground truths (no prediction of their class) are counted but left out of
    the medians.

    Returns:
        ``{category or "all": {"n": objects, "matched": with a prediction, "iou": median,
        "rot_deg": ..., "trans_cm": ..., "size_err_cm": ...}}`` for the categories present.
    """
    rows = list(rows)
    groups = {c.name: [r for r in rows if r["category"] == c.name] for c in CATEGORIES}
    groups["all"] = rows
    out = {}
    for name, group in groups.items():
        if not group:
            continue
        matched = [r for r in group if np.isfinite(r["rot_deg"])]
        entry = {"n": len(group), "matched": len(matched)}
        for key in ("iou", *ERROR_KEYS):
            entry[key] = float(np.median([r[key] for r in matched])) if matched else float("nan")
        out[name] = entry
    return out


def median_errors_markdown(medians: dict[str, dict[str, float]]) -> str:
    """A Markdown table of :func:`median_errors`."""
    lines = [
        "| category | objects | matched | median IoU3D | median rot (deg) | median t (cm) "
        "| median worst-axis size (cm) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, e in medians.items():
        label = f"**{name}**" if name == "all" else name
        lines.append(
            f"| {label} | {e['n']} | {e['matched']} | {e['iou'] * 100:.1f} | "
            f"{e['rot_deg']:.1f} | {e['trans_cm']:.2f} | {e['size_err_cm']:.2f} |"
        )
    return "\n".join(lines) + "\n"
