"""Errors of objects cut by the image border against those inside it: where the IoU APs go.

    python benchmarks/border_errors.py RESULTS_DIR [--image-size 640x480]

RESULTS_DIR holds NOCS result pickles with ``gt_bboxes`` (``cass infer ... --out DIR``
writes them to ``DIR/results``). An object is *cut* when its ground-truth box touches an
edge of the image. Prints, per category and for all objects, each group's count, the
shares of objects whose best same-class prediction reaches 3D IoU 0.25 and 0.5, and the
median rotation and translation errors (from
:func:`cass.evaluation.object_errors.object_errors`).
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from cass.errors import InputError
from cass.evaluation.io import find_result_files, read_result_records, validate_record
from cass.evaluation.object_errors import object_errors


def cut_by_border(bboxes: np.ndarray, width: int, height: int) -> np.ndarray:
    """``(N,)`` bool: which ``(N, 4)`` boxes ``(y1, x1, y2, x2)`` (exclusive ends) touch
    an edge of a ``width`` x ``height`` image."""
    b = np.asarray(bboxes).reshape(-1, 4)
    return (b[:, 0] <= 0) | (b[:, 1] <= 0) | (b[:, 2] >= height) | (b[:, 3] >= width)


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


if __name__ == "__main__":
    main()
