"""A naive, loop-everywhere NOCS evaluation, and bit-for-bit comparisons of the fast one with it.

The ``naive_*`` functions re-implement the published reference evaluation (the NOCS
``compute_degree_cm_mAP`` / SPD ``compute_mAP`` pipeline, as NOCS.md describes it) the slow
way: per-pair scalar numpy calls, one Python loop per threshold, per prediction and per
ground truth, and the Python loop for the precision envelope. Two deliberate choices, both
matching what the published numbers were made with (numpy 1.x) rather than what the same
code would do under numpy 2:

- a float32 IoU is compared with a Python-float threshold in float64 (``float(iou)``);
- a NaN pose error never counts as a match (the reference's ``not (err > thr)`` lets NaN
  through; the fast evaluator documents the same rule).

``benchmarks/bench_evaluate.py`` times this module against :mod:`cass.evaluation`.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cass.evaluation import NocsEvaluator, synthetic_results, threshold_grids
from cass.evaluation.ap import average_precision
from cass.evaluation.iou import symmetric_box_iou
from cass.evaluation.matching import match_by_iou, match_by_pose
from cass.evaluation.pose_error import pose_errors

NAMES = ["BG", "bottle", "bowl", "camera", "can", "laptop", "mug"]


# -- the naive reference ------------------------------------------------------------------


def naive_corners(size):
    """(3, 8) corner columns in the reference order."""
    x, y, z = size[0] / 2, size[1] / 2, size[2] / 2
    rows = [
        [+x, +y, +z],
        [+x, +y, -z],
        [-x, +y, +z],
        [-x, +y, -z],
        [+x, -y, +z],
        [+x, -y, -z],
        [-x, -y, +z],
        [-x, -y, -z],
    ]
    return np.array(rows).transpose()


def naive_transform(points, sRT):
    homogeneous = np.vstack([points, np.ones((1, points.shape[1]), dtype=np.float32)])
    moved = sRT @ homogeneous
    return moved[:3, :] / moved[3, :]


def naive_box_iou(sRT_1, sRT_2, size_1, size_2, exact):
    c1 = naive_transform(naive_corners(size_1), sRT_1)
    c2 = naive_transform(naive_corners(size_2), sRT_2)
    axis = 1 if exact else 0  # the reference reduces over axis 0 (the 3 coordinates)
    max_1, min_1 = np.amax(c1, axis=axis), np.amin(c1, axis=axis)
    max_2, min_2 = np.amax(c2, axis=axis), np.amin(c2, axis=axis)
    low = np.maximum(min_1, min_2)
    high = np.minimum(max_1, max_2)
    if np.amin(high - low) < 0:
        inter = 0
    else:
        inter = np.prod(high - low)
    union = np.prod(max_1 - min_1) + np.prod(max_2 - min_2) - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return inter / union


def naive_symmetric(name, handle_visibility):
    return name in ("bottle", "bowl", "can") or (name == "mug" and handle_visibility == 0)


def naive_iou(sRT_1, sRT_2, size_1, size_2, name_1, name_2, handle_visibility, exact):
    if name_1 == name_2 and naive_symmetric(name_1, handle_visibility):
        best = 0
        for i in range(20):
            theta = 2 * math.pi * i / float(20)
            turn = np.array(
                [
                    [np.cos(theta), 0, np.sin(theta), 0],
                    [0, 1, 0, 0],
                    [-np.sin(theta), 0, np.cos(theta), 0],
                    [0, 0, 0, 1],
                ]
            )
            best = max(best, naive_box_iou(sRT_1 @ turn, sRT_2, size_1, size_2, exact))
        return best
    return naive_box_iou(sRT_1, sRT_2, size_1, size_2, exact)


def naive_rt_errors(sRT_1, sRT_2, class_id, handle_visibility):
    assert np.array_equal(sRT_1[3, :], np.array([0, 0, 0, 1]))
    assert np.array_equal(sRT_2[3, :], np.array([0, 0, 0, 1]))
    with np.errstate(invalid="ignore", divide="ignore"):
        R1 = sRT_1[:3, :3] / np.cbrt(np.linalg.det(sRT_1[:3, :3]))
        R2 = sRT_2[:3, :3] / np.cbrt(np.linalg.det(sRT_2[:3, :3]))
        if naive_symmetric(NAMES[class_id], handle_visibility):
            y = np.array([0, 1, 0])
            y1 = R1 @ y
            y2 = R2 @ y
            cos_theta = y1.dot(y2) / (np.linalg.norm(y1) * np.linalg.norm(y2))
        else:
            R = R1 @ R2.transpose()
            cos_theta = (np.trace(R) - 1) / 2
        theta = np.arccos(np.clip(cos_theta, -1.0, 1.0)) * 180 / np.pi
    shift = np.linalg.norm(sRT_1[:3, 3] - sRT_2[:3, 3]) * 100
    return np.array([theta, shift])


def naive_iou_matching(
    gt_ids,
    gt_RTs,
    gt_scales,
    gt_hv,
    pred_ids,
    pred_RTs,
    pred_scales,
    pred_scores,
    iou_thresholds,
    exact,
):
    n_pred, n_gt = len(pred_ids), len(gt_ids)
    order = np.zeros(0, dtype=np.int64)
    if n_pred:
        order = np.argsort(pred_scores)[::-1]
        pred_ids = pred_ids[order].copy()
        pred_scales = pred_scales[order].copy()
        pred_RTs = pred_RTs[order].copy()
    overlaps = np.zeros((n_pred, n_gt), dtype=np.float32)
    for i in range(n_pred):
        for j in range(n_gt):
            overlaps[i, j] = naive_iou(
                pred_RTs[i],
                gt_RTs[j],
                pred_scales[i],
                gt_scales[j],
                NAMES[pred_ids[i]],
                NAMES[gt_ids[j]],
                gt_hv[j],
                exact,
            )
    gt_matches, pred_matches = naive_match_overlaps(overlaps, pred_ids, gt_ids, iou_thresholds)
    return gt_matches, pred_matches, overlaps, order


def naive_match_overlaps(overlaps, pred_ids, gt_ids, iou_thresholds):
    n_pred, n_gt = overlaps.shape
    pred_matches = -1 * np.ones([len(iou_thresholds), n_pred])
    gt_matches = -1 * np.ones([len(iou_thresholds), n_gt])
    for s, thr in enumerate(iou_thresholds):
        for i in range(n_pred):
            candidates = np.argsort(overlaps[i])[::-1]
            negative = np.where(overlaps[i, candidates] < 0)[0]
            if negative.size > 0:
                candidates = candidates[: negative[0]]
            for j in candidates:
                if gt_matches[s, j] > -1:
                    continue
                iou = float(overlaps[i, j])  # float64 comparison, as numpy 1.x
                if iou < thr:
                    break
                if pred_ids[i] != gt_ids[j]:
                    continue
                if iou > thr:
                    gt_matches[s, j] = i
                    pred_matches[s, i] = j
                    break
    return gt_matches, pred_matches


def naive_pose_matching(errors, pred_ids, gt_ids, degree_thresholds, shift_thresholds):
    n_pred, n_gt = len(pred_ids), len(gt_ids)
    pred_matches = -1 * np.ones((len(degree_thresholds), len(shift_thresholds), n_pred))
    gt_matches = -1 * np.ones((len(degree_thresholds), len(shift_thresholds), n_gt))
    if n_pred == 0 or n_gt == 0:
        return gt_matches, pred_matches
    for d, deg in enumerate(degree_thresholds):
        for s, cm in enumerate(shift_thresholds):
            for i in range(n_pred):
                candidates = np.argsort(np.sum(errors[i, :, :], axis=-1))
                for j in candidates:
                    if gt_matches[d, s, j] > -1 or pred_ids[i] != gt_ids[j]:
                        continue
                    if not (errors[i, j, 0] <= deg and errors[i, j, 1] <= cm):
                        continue
                    gt_matches[d, s, j] = i
                    pred_matches[d, s, i] = j
                    break
    return gt_matches, pred_matches


def naive_ap(pred_match, pred_scores, gt_match):
    order = np.argsort(pred_scores)[::-1]
    pred_match = pred_match[order]
    with np.errstate(invalid="ignore", divide="ignore"):
        precisions = np.cumsum(pred_match > -1) / (np.arange(len(pred_match)) + 1)
        recalls = np.cumsum(pred_match > -1).astype(np.float32) / len(gt_match)
    precisions = np.concatenate([[0], precisions, [0]])
    recalls = np.concatenate([[0], recalls, [1]])
    for i in range(len(precisions) - 2, -1, -1):
        precisions[i] = np.maximum(precisions[i], precisions[i + 1])
    changes = np.where(recalls[:-1] != recalls[1:])[0] + 1
    return np.sum((recalls[changes] - recalls[changes - 1]) * precisions[changes])


def naive_compute_map(
    records,
    degree_thresholds,
    shift_thresholds,
    iou_thresholds,
    iou_pose_thres=0.1,
    use_matches_for_pose=True,
    exact=False,
):
    """The reference pipeline. Returns ``(iou_aps (8, T), pose_aps (8, D, S))``; row 0 is
    background, rows 1..6 the classes, row 7 the mean over rows 1..6 (NaN if one is NaN)."""
    degree_list = list(degree_thresholds) + [360]
    shift_list = list(shift_thresholds) + [100]
    iou_list = list(iou_thresholds)
    n_cls = len(NAMES)
    iou_pm = [np.zeros((len(iou_list), 0)) for _ in range(n_cls)]
    iou_ps = [np.zeros((len(iou_list), 0)) for _ in range(n_cls)]
    iou_gm = [np.zeros((len(iou_list), 0)) for _ in range(n_cls)]
    pose_pm = [np.zeros((len(degree_list), len(shift_list), 0)) for _ in range(n_cls)]
    pose_ps = [np.zeros((len(degree_list), len(shift_list), 0)) for _ in range(n_cls)]
    pose_gm = [np.zeros((len(degree_list), len(shift_list), 0)) for _ in range(n_cls)]
    for result in records:
        gt_ids = np.array(result["gt_class_ids"]).astype(np.int32)
        gt_RTs = np.array(result["gt_RTs"])
        gt_scales = np.array(result["gt_scales"])
        gt_hv = np.array(result.get("gt_handle_visibility", np.ones_like(gt_ids)))
        pred_ids = np.array(result["pred_class_ids"])
        pred_RTs = np.array(result["pred_RTs"])
        pred_scales = np.array(result["pred_scales"])
        pred_scores = np.array(result["pred_scores"])
        if len(gt_ids) == 0 and len(pred_ids) == 0:
            continue
        for c in range(1, n_cls):
            g = gt_ids == c
            p = pred_ids == c
            c_gt_ids = gt_ids[g] if len(gt_ids) else np.zeros(0)
            c_gt_RTs = gt_RTs[g] if len(gt_ids) else np.zeros((0, 4, 4))
            c_gt_scales = gt_scales[g] if len(gt_ids) else np.zeros((0, 3))
            if NAMES[c] != "mug":
                c_gt_hv = np.ones_like(c_gt_ids)
            else:
                c_gt_hv = gt_hv[g] if len(gt_ids) else np.ones(0)
            c_pred_ids = pred_ids[p] if len(pred_ids) else np.zeros(0)
            c_pred_RTs = pred_RTs[p] if len(pred_ids) else np.zeros((0, 4, 4))
            c_pred_scales = pred_scales[p] if len(pred_ids) else np.zeros((0, 3))
            c_pred_scores = pred_scores[p] if len(pred_ids) else np.zeros(0)
            gm, pm, _, order = naive_iou_matching(
                c_gt_ids.astype(int),
                c_gt_RTs,
                c_gt_scales,
                c_gt_hv,
                c_pred_ids.astype(int),
                c_pred_RTs,
                c_pred_scales,
                c_pred_scores,
                iou_list,
                exact,
            )
            if len(order):
                c_pred_ids = c_pred_ids[order]
                c_pred_RTs = c_pred_RTs[order]
                c_pred_scores = c_pred_scores[order]
            iou_pm[c] = np.concatenate((iou_pm[c], pm), axis=-1)
            iou_ps[c] = np.concatenate((iou_ps[c], np.tile(c_pred_scores, (len(iou_list), 1))), -1)
            iou_gm[c] = np.concatenate((iou_gm[c], gm), axis=-1)
            if use_matches_for_pose:
                k = iou_list.index(iou_pose_thres)
                keep_p = pm[k, :] > -1
                keep_g = gm[k, :] > -1
                c_pred_ids = c_pred_ids[keep_p] if len(keep_p) else np.zeros(0)
                c_pred_RTs = c_pred_RTs[keep_p] if len(keep_p) else np.zeros((0, 4, 4))
                c_pred_scores = c_pred_scores[keep_p] if len(keep_p) else np.zeros(0)
                c_gt_ids = c_gt_ids[keep_g] if len(keep_g) else np.zeros(0)
                c_gt_RTs = c_gt_RTs[keep_g] if len(keep_g) else np.zeros((0, 4, 4))
                c_gt_hv = c_gt_hv[keep_g] if len(keep_g) else np.zeros(0)
            errors = np.zeros((len(c_pred_ids), len(c_gt_ids), 2))
            for i in range(len(c_pred_ids)):
                for j in range(len(c_gt_ids)):
                    errors[i, j, :] = naive_rt_errors(
                        c_pred_RTs[i], c_gt_RTs[j], int(c_gt_ids[j]), c_gt_hv[j]
                    )
            gm, pm = naive_pose_matching(errors, c_pred_ids, c_gt_ids, degree_list, shift_list)
            pose_pm[c] = np.concatenate((pose_pm[c], pm), axis=-1)
            tile = np.tile(c_pred_scores, (len(degree_list), len(shift_list), 1))
            pose_ps[c] = np.concatenate((pose_ps[c], tile), axis=-1)
            pose_gm[c] = np.concatenate((pose_gm[c], gm), axis=-1)
    iou_aps = np.zeros((n_cls + 1, len(iou_list)))
    pose_aps = np.zeros((n_cls + 1, len(degree_list), len(shift_list)))
    for c in range(1, n_cls):
        for s in range(len(iou_list)):
            iou_aps[c, s] = naive_ap(iou_pm[c][s, :], iou_ps[c][s, :], iou_gm[c][s, :])
    iou_aps[-1, :] = np.mean(iou_aps[1:-1, :], axis=0)
    for i in range(len(degree_list)):
        for j in range(len(shift_list)):
            for c in range(1, n_cls):
                pose_aps[c, i, j] = naive_ap(
                    pose_pm[c][i, j, :], pose_ps[c][i, j, :], pose_gm[c][i, j, :]
                )
            pose_aps[-1, i, j] = np.mean(pose_aps[1:-1, i, j])
    return iou_aps, pose_aps


# -- helpers for the comparisons ----------------------------------------------------------


def _grid_lists(shift_max=10):
    return (
        list(range(61)),
        [i / 2 for i in range(int(2 * shift_max) + 1)],
        [i / 100 for i in range(101)],
    )


def _tie_heavy(records, rng):
    """Make exact ties likely: coarse scores, a duplicated ground truth, an exact IoU of 0.5."""
    out = []
    for k, r in enumerate(records):
        r = {key: (np.array(v) if isinstance(v, np.ndarray) else v) for key, v in r.items()}
        r["pred_scores"] = np.round(r["pred_scores"], 1).astype(np.float32)
        if k % 3 == 0 and len(r["gt_class_ids"]):
            for key in ("gt_class_ids", "gt_RTs", "gt_scales", "gt_handle_visibility"):
                r[key] = np.concatenate([r[key], r[key][:1]])
        if k % 4 == 0 and len(r["pred_class_ids"]):
            # prediction 0 becomes a box containing gt 0's box with twice its z extent
            r["pred_class_ids"][0] = r["gt_class_ids"][0]
            r["pred_RTs"][0] = r["gt_RTs"][0]
            r["pred_scales"][0] = r["gt_scales"][0] * np.array([1.0, 1.0, 2.0])
        out.append(r)
    return out


def _fast(records, **config):
    ev = NocsEvaluator(**config)
    ev.process_many(records)
    return ev.evaluate()


def _assert_bitwise_equal(report, naive_iou_aps, naive_pose_aps):
    """Per-class and mean APs identical to the last bit (classes all have ground truth)."""
    assert report.present.all()
    np.testing.assert_array_equal(report.iou_ap, naive_iou_aps[1:-1])
    np.testing.assert_array_equal(report.pose_ap, naive_pose_aps[1:-1])
    np.testing.assert_array_equal(report.mean_iou_ap, naive_iou_aps[-1])
    np.testing.assert_array_equal(report.mean_pose_ap, naive_pose_aps[-1])


@pytest.fixture(scope="module")
def random_records():
    rng = np.random.default_rng(7)
    return _tie_heavy(synthetic_results(36, seed=3, objects_per_frame=6), rng)


# -- the comparisons ----------------------------------------------------------------------


@pytest.mark.parametrize("exact", [False, True])
def test_pair_ious_bit_identical(random_records, exact):
    mode = "exact" if exact else "legacy"
    for r in random_records[:12]:
        gt_ids, pred_ids = r["gt_class_ids"], r["pred_class_ids"]
        for i in range(len(pred_ids)):
            for j in range(len(gt_ids)):
                hv = r["gt_handle_visibility"][j] if gt_ids[j] == 6 else 1
                same = pred_ids[i] == gt_ids[j]
                sym = same and naive_symmetric(NAMES[gt_ids[j]], hv)
                want = naive_iou(
                    r["pred_RTs"][i],
                    r["gt_RTs"][j],
                    r["pred_scales"][i],
                    r["gt_scales"][j],
                    NAMES[pred_ids[i]],
                    NAMES[gt_ids[j]],
                    hv,
                    exact,
                )
                got = symmetric_box_iou(
                    r["pred_RTs"][i : i + 1],
                    r["pred_scales"][i : i + 1],
                    r["gt_RTs"][j : j + 1],
                    r["gt_scales"][j : j + 1],
                    np.array([sym]),
                    mode,
                )
                assert got[0] == want or (np.isnan(got[0]) and np.isnan(want))


def test_pair_errors_bit_identical(random_records):
    for r in random_records[:12]:
        gt_ids = r["gt_class_ids"]
        for i in range(len(r["pred_class_ids"])):
            for j in range(len(gt_ids)):
                hv = r["gt_handle_visibility"][j] if gt_ids[j] == 6 else 1
                sym = naive_symmetric(NAMES[gt_ids[j]], hv)
                want = naive_rt_errors(r["pred_RTs"][i], r["gt_RTs"][j], int(gt_ids[j]), hv)
                got = pose_errors(r["pred_RTs"][i : i + 1], r["gt_RTs"][j : j + 1], np.array([sym]))
                np.testing.assert_array_equal(got[0], want)


def test_matching_functions_equal_naive_loops():
    rng = np.random.default_rng(11)
    degrees, shifts, ious = _grid_lists()
    degrees, shifts = degrees + [360], shifts + [100]
    for _ in range(40):
        n_p, n_g = rng.integers(0, 6), rng.integers(0, 6)
        iou = rng.choice([0.0, 0.25, 0.5, 0.3, 0.7, 0.9, 0.1], size=(n_p, n_g)).astype(np.float32)
        iou += rng.normal(scale=0.02, size=iou.shape).astype(np.float32) * (rng.random() < 0.5)
        ids = np.ones(n_p, int), np.ones(n_g, int)
        gm_naive, pm_naive = naive_match_overlaps(iou, ids[0], ids[1], ious)
        pm_fast, gm_fast = match_by_iou(iou, np.array(ious))
        np.testing.assert_array_equal(pm_fast, pm_naive)
        np.testing.assert_array_equal(gm_fast, gm_naive)

        err = np.stack(
            [
                rng.choice([1.0, 5.0, 9.5, 30.0], size=(n_p, n_g)),
                rng.choice([0.5, 2.0, 4.75, 12.0], size=(n_p, n_g)),
            ],
            axis=-1,
        )
        gm_naive, pm_naive = naive_pose_matching(err, ids[0], ids[1], degrees, shifts)
        pm_fast, gm_fast = match_by_pose(err, np.array(degrees, float), np.array(shifts))
        np.testing.assert_array_equal(pm_fast, pm_naive)
        np.testing.assert_array_equal(gm_fast, gm_naive)


def test_average_precision_equals_naive_loop():
    rng = np.random.default_rng(5)
    for n in [0, 1, 7, 130, 1000]:
        scores = np.round(rng.random(n), 2)
        matched = rng.random((4, n)) < rng.random((4, 1))
        n_gt = int(matched.sum(axis=1).max()) + int(rng.integers(0, 5)) + 1
        got = average_precision(matched, scores, n_gt)
        for r in range(4):
            pm = np.where(matched[r], 0.0, -1.0)
            assert got[r] == naive_ap(pm, scores, np.zeros(n_gt))


def test_naive_ap_toy_ranking():
    # ranked TP, FP, TP with 3 ground truths: AP = 1/3 * 1 + 1/3 * 2/3 = 5/9
    ap = naive_ap(np.array([0.0, -1.0, 1.0]), np.array([0.9, 0.8, 0.7]), np.zeros(3))
    assert ap == pytest.approx(5 / 9)


@pytest.mark.parametrize(
    "config",
    [
        {"iou_mode": "legacy", "batch_frames": 5},
        {"iou_mode": "exact"},
        {"iou_mode": "legacy", "use_matches_for_pose": False},
        {"iou_mode": "legacy", "shift_max": 15},
    ],
    ids=["legacy", "exact", "all-pairs-pose", "shift15"],
)
def test_evaluator_bitwise_equals_naive_pipeline(random_records, config):
    degrees, shifts, ious = _grid_lists(config.get("shift_max", 10))
    naive_iou_aps, naive_pose_aps = naive_compute_map(
        random_records,
        degrees,
        shifts,
        ious,
        use_matches_for_pose=config.get("use_matches_for_pose", True),
        exact=config["iou_mode"] == "exact",
    )
    report = _fast(random_records, **config)
    _assert_bitwise_equal(report, naive_iou_aps, naive_pose_aps)
    grids = threshold_grids(config.get("shift_max", 10))
    assert list(grids.shifts) == shifts + [100]
    assert list(grids.degrees) == degrees + [360]
    assert list(grids.iou) == ious
