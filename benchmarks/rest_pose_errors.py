"""Rotation errors of upright and lying objects: where the pose APs are lost.

    python benchmarks/rest_pose_errors.py RESULTS_DIR [--tilt 45]

RESULTS_DIR holds NOCS result pickles (``cass infer ... --out DIR`` writes them to
``DIR/results``). A frame's table normal is read from its ground-truth rotations and class
ids (:func:`cass.geometry.rest_pose.table_normal`); an object is *lying* when its own y axis
is more than ``--tilt`` degrees from it. Prints, per category and rest pose (and, for mugs, handle
visibility), the objects matched, the median rotation error and the shares within 10 and
beyond 45 degrees, from :func:`cass.evaluation.object_errors.object_errors`.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from cass.evaluation.io import load_results
from cass.evaluation.object_errors import object_errors
from cass.geometry.rest_pose import LYING_TILT_DEG, tilt_from_table


def rest_poses(gt_RTs: np.ndarray, class_ids: np.ndarray, tilt_deg: float) -> list[str]:
    """``"lying"`` or ``"upright"`` for each ``(N, 4, 4)`` ground-truth pose of one frame."""
    tilts = tilt_from_table(gt_RTs[:, :3, :3], class_ids)
    return ["lying" if a > tilt_deg else "upright" for a in tilts]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", help="folder of NOCS result pickles")
    ap.add_argument(
        "--tilt", type=float, default=LYING_TILT_DEG, help="degrees from the table normal"
    )
    args = ap.parse_args()
    errors = defaultdict(list)
    for frame in load_results(args.results):
        if len(frame.gt_class_ids) == 0:
            continue
        poses = rest_poses(frame.gt_RTs, frame.gt_class_ids, args.tilt)
        for g, row in enumerate(object_errors(frame)):
            key = (row["category"], poses[g])
            if row["category"] == "mug":
                key += ("handle seen" if frame.gt_handle_visible[g] else "handle hidden",)
            errors[key].append(row["rot_deg"])
    print("| category | rest pose | objects | matched | median rot (deg) | < 10 deg | > 45 deg |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for key in sorted(errors):
        e = np.array(errors[key])
        m = e[np.isfinite(e)]
        med, lo, hi = (
            (f"{np.median(m):.1f}", f"{(m < 10).mean():.0%}", f"{(m > 45).mean():.0%}")
            if len(m)
            else ("n/a",) * 3
        )
        pose = ", ".join(key[1:])
        print(f"| {key[0]} | {pose} | {len(e)} | {len(m)} | {med} | {lo} | {hi} |")


if __name__ == "__main__":
    main()
