"""What a perfect end-over-end choice for lying bottles, cans and mugs would be worth.

    python benchmarks/end_oracle.py RESULTS_DIR [--tilt 45]

RESULTS_DIR holds NOCS result pickles (``cass infer ... --out DIR`` writes them to
``DIR/results``). For each ground truth of a category that lies on its side (bottle, can,
mug; more than ``--tilt`` degrees from the frame's table normal, as in
``rest_pose_errors.py``), its best same-class prediction by 3D IoU is replaced by its own
look-alike turn when that turn is nearer the ground truth: the half turn about the table
normal for bottles and cans (what :func:`cass.inference.table.choose_end` tries), about
the mug's own x axis for mugs (:func:`cass.inference.table.choose_mug_end`). The box
centre and extents stay. Prints how many were turned, then the NOCS APs of the results as
they are and with the oracle's turns, scored the same way (legacy IoU, whose boxes are not
invariant to the turn, so the IoU APs move too).
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from cass.categories import by_id
from cass.evaluation import NocsEvaluator, load_results, pose_errors
from cass.evaluation.io import FrameResult
from cass.evaluation.object_errors import gt_ious
from cass.geometry.rest_pose import LYING_TILT_DEG, table_normal, tilt_from_table
from cass.geometry.rotations import axis_angle_to_matrix

ENDS = ("bottle", "can", "mug")


def look_alike(R: np.ndarray, category: str, normal: np.ndarray) -> np.ndarray:
    """The ``(3, 3)`` turn of a lying object's rotation ``R`` that looks nearly alike."""
    if category == "mug":
        return R @ np.diag([1.0, -1.0, -1.0])
    return axis_angle_to_matrix(np.asarray(normal, np.float64) * np.pi) @ R


def oracle_ends(frame: FrameResult, tilt_deg: float) -> tuple[FrameResult, dict[str, list[int]]]:
    """A copy of ``frame`` whose lying bottles', cans' and mugs' predictions are on the end
    nearer their ground truth, and ``{category: [turned, lying matched]}``."""
    counts = {c: [0, 0] for c in ENDS}
    if len(frame.gt_class_ids) == 0:
        return frame, counts
    pred_RTs = frame.pred_RTs.copy()
    rotations = frame.gt_RTs[:, :3, :3]
    tilts = tilt_from_table(rotations, frame.gt_class_ids)
    y = rotations[:, :, 1] / np.linalg.norm(rotations[:, :, 1], axis=1, keepdims=True)
    normal = table_normal(y, frame.gt_class_ids)
    for g, cid in enumerate(frame.gt_class_ids):
        name = by_id(int(cid)).name
        cand = np.flatnonzero(frame.pred_class_ids == cid)
        if name not in ENDS or tilts[g] <= tilt_deg or not len(cand):
            continue
        ious = gt_ious(frame, g, pred_RTs[cand], frame.pred_scales[cand])
        best = cand[int(np.argmax(ious))]
        sRT = pred_RTs[best]
        scale = np.cbrt(np.linalg.det(sRT[:3, :3]))
        turned = sRT.copy()
        turned[:3, :3] = look_alike(sRT[:3, :3] / scale, name, normal) * scale
        symmetric = np.array([name != "mug" or not frame.gt_handle_visible[g]])
        errors = pose_errors(np.stack([sRT, turned]), frame.gt_RTs[[g, g]], symmetric[[0, 0]])
        counts[name][1] += 1
        if errors[1, 0] < errors[0, 0]:
            pred_RTs[best] = turned
            counts[name][0] += 1
    return dataclasses.replace(frame, pred_RTs=pred_RTs), counts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", help="folder of NOCS result pickles")
    ap.add_argument(
        "--tilt", type=float, default=LYING_TILT_DEG, help="degrees from the table normal"
    )
    args = ap.parse_args()
    as_is, oracle = NocsEvaluator(iou_mode="legacy"), NocsEvaluator(iou_mode="legacy")
    totals = {c: [0, 0] for c in ENDS}
    for frame in load_results(args.results):
        frame = dataclasses.replace(frame, pred_clouds=None, gt_clouds=None)  # APs only
        as_is.process(frame)
        turned, counts = oracle_ends(frame, args.tilt)
        oracle.process(turned)
        for c in ENDS:
            totals[c] = [a + b for a, b in zip(totals[c], counts[c], strict=True)]
    print(
        "lying objects turned by the oracle / matched: "
        + ", ".join(f"{c} {t} / {n}" for c, (t, n) in totals.items())
    )
    for label, ev in (("as they are", as_is), ("ends chosen by the oracle", oracle)):
        print(f"\n## {label}\n")
        print(ev.evaluate().markdown())


if __name__ == "__main__":
    main()
