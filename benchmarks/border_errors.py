"""Errors of objects cut by the image border against those inside it: where the IoU APs go.

    python benchmarks/border_errors.py RESULTS_DIR [--image-size 640x480] [--swap]

RESULTS_DIR holds NOCS result pickles with ``gt_bboxes`` (``cass infer ... --out DIR``
writes them to ``DIR/results``). An object is *cut* when its ground-truth box touches an
edge of the image. Prints, per category and for all objects, each group's count, the
shares of objects whose best same-class prediction reaches 3D IoU 0.25 and 0.5, and the
median rotation and translation errors (from
:func:`cass.evaluation.object_errors.object_errors`).

``--swap`` adds a second table: the share reaching IoU 0.5 when one part of every
prediction (its size, translation, rotation, or rotation and translation) is replaced by
the ground truth's, which says which part holds the misses.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from cass.errors import InputError
from cass.evaluation.io import FrameResult, find_result_files, read_result_records, validate_record
from cass.evaluation.object_errors import gt_ious, object_errors

#: the parts of a prediction that ``--swap`` replaces by the ground truth's
SWAPS = ("size", "translation", "rotation", "rotation+translation")


def cut_by_border(bboxes: np.ndarray, width: int, height: int) -> np.ndarray:
    """``(N,)`` bool: which ``(N, 4)`` boxes ``(y1, x1, y2, x2)`` (exclusive ends) touch
    an edge of a ``width`` x ``height`` image."""
    b = np.asarray(bboxes).reshape(-1, 4)
    return (b[:, 0] <= 0) | (b[:, 1] <= 0) | (b[:, 2] >= height) | (b[:, 3] >= width)


def best_iou_with_true(frame: FrameResult, g: int, part: str | None = None) -> float:
    """Best legacy IoU (NOCS symmetry rule) of ground truth ``g`` over the same-class
    predictions, each with ``part`` (one of :data:`SWAPS`, or None for none) replaced by
    the ground truth's; 0 when there is no such prediction. Scale carried by an sRT block
    is kept apart from its rotation, so a swapped size is the true metric extents."""
    if part is not None and part not in SWAPS:
        raise InputError(f"part={part!r}: expected one of {list(SWAPS)}")
    cand = np.flatnonzero(frame.pred_class_ids == frame.gt_class_ids[g])
    if not len(cand):
        return 0.0
    RTs, scales = frame.pred_RTs[cand].copy(), frame.pred_scales[cand].copy()
    gt_RT, gt_scale = frame.gt_RTs[g], frame.gt_scales[g]
    s_pred = np.cbrt(np.linalg.det(RTs[:, :3, :3]))  # (k,)
    s_gt = np.cbrt(np.linalg.det(gt_RT[:3, :3]))
    if part == "size":
        scales = (gt_scale * s_gt)[None] / s_pred[:, None]
    if part in ("rotation", "rotation+translation"):
        RTs[:, :3, :3] = s_pred[:, None, None] * (gt_RT[:3, :3] / s_gt)[None]
    if part in ("translation", "rotation+translation"):
        RTs[:, :3, 3] = gt_RT[:3, 3]
    return float(gt_ious(frame, g, RTs, scales).max())


def _records(directory):
    for path in find_result_files(directory):
        records = read_result_records(path)
        for k, record in enumerate(records):
            where = str(path) if len(records) == 1 else f"{path}[{k}]"  # as load_result_file
            frame = validate_record(record, where)
            boxes = np.asarray(record.get("gt_bboxes", np.zeros((0, 4)))).reshape(-1, 4)
            if len(boxes) != len(frame.gt_class_ids):
                raise InputError(
                    f"{where}: 'gt_bboxes' has {len(boxes)} boxes for "
                    f"{len(frame.gt_class_ids)} ground truths (needed to tell cut objects)"
                )
            yield frame, boxes


def _row(name: str, group: str, rows: list[dict]) -> str:
    iou = np.array([r["iou"] for r in rows])
    rot = np.array([r["rot_deg"] for r in rows])
    trans = np.array([r["trans_cm"] for r in rows])

    def med(x):
        x = x[np.isfinite(x)]
        return f"{np.median(x):.1f}" if len(x) else "n/a"

    return (
        f"| {name} | {group} | {len(rows)} | {(iou >= 0.25).mean():.0%} | "
        f"{(iou >= 0.5).mean():.0%} | {med(rot)} | {med(trans)} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", help="folder of NOCS result pickles")
    ap.add_argument("--image-size", default="640x480", metavar="WxH", help="frame size")
    ap.add_argument(
        "--swap", action="store_true", help="also the IoU 0.5 shares with true parts swapped in"
    )
    args = ap.parse_args()
    try:
        width, height = (int(v) for v in args.image_size.lower().split("x"))
    except ValueError:
        raise SystemExit(f"--image-size {args.image_size!r}: expected WxH, e.g. 640x480") from None
    groups = defaultdict(list)
    for frame, bboxes in _records(args.results):
        cut = cut_by_border(bboxes, width, height)
        for g, row in enumerate(object_errors(frame)):
            group = "cut" if cut[g] else "inside"
            if args.swap:
                row = {**row, **{p: best_iou_with_true(frame, g, p) for p in SWAPS}}
            groups[(row["category"], group)].append(row)
            groups[("all", group)].append(row)
    print(
        "| category | objects | n | IoU >= 0.25 | IoU >= 0.5 | median rot (deg) | median t (cm) |"
    )
    print("|---|---|---:|---:|---:|---:|---:|")
    names = sorted({k[0] for k in groups} - {"all"}) + ["all"]
    for name in names:
        for group in ("inside", "cut"):
            if groups[(name, group)]:
                print(_row(name, group, groups[(name, group)]))
    if args.swap:
        print("\nShare at IoU >= 0.5 with the true part swapped in:\n")
        print("| category | objects | n | as predicted | " + " | ".join(SWAPS) + " |")
        print("|---|---|---:|---:|" + "---:|" * len(SWAPS))
        for name in names:
            for group in ("inside", "cut"):
                if rows := groups[(name, group)]:
                    shares = [np.mean([r[k] >= 0.5 for r in rows]) for k in ("iou", *SWAPS)]
                    cells = " | ".join(f"{v:.0%}" for v in shares)
                    print(f"| {name} | {group} | {len(rows)} | {cells} |")


if __name__ == "__main__":
    main()
