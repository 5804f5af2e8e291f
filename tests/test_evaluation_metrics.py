"""Pose errors, symmetric IoU, matching, AP, reconstruction metrics and the evaluator."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cass.errors import InputError
from cass.evaluation import (
    NocsEvaluator,
    average_precision,
    chamfer_distance,
    earth_movers_distance,
    match_by_iou,
    match_by_pose,
    pose_errors,
    rotation_error_deg,
    symmetric_box_iou,
    synthetic_results,
    translation_error_cm,
)
from cass.evaluation.pose_error import remove_scale


def srt(rot=None, t=(0.0, 0.0, 0.8), scale=1.0):
    m = np.eye(4)
    m[:3, :3] = scale * (np.eye(3) if rot is None else rot)
    m[:3, 3] = t
    return m


def rot(axis, deg):
    return Rotation.from_euler(axis, deg, degrees=True).as_matrix()


# -- pose errors ------------------------------------------------------------------------


def test_rotation_error_known_angles_and_scale():
    gt = srt(rot("z", 20))
    pred = srt(rot("x", 90) @ rot("z", 20), scale=3.7)  # scale carried by the matrix
    err = rotation_error_deg(pred[None], gt[None], np.array([False]))
    assert err[0] == pytest.approx(90.0, abs=1e-9)
    # the trace can round to a hair under 3 (with scipy 1.17.1 it is 3 - 1.8e-15), which
    # arccos turns into ~2e-6 degrees; the reference does the same operations
    assert rotation_error_deg(gt[None], gt[None], np.array([False]))[0] == pytest.approx(
        0.0, abs=1e-5
    )


def test_symmetric_object_turned_about_y_has_zero_rotation_error():
    gt = srt(rot("x", -40) @ rot("y", 10))
    pred = srt(rot("x", -40) @ rot("y", 10 + 73), scale=0.2)
    sym = rotation_error_deg(pred[None], gt[None], np.array([True]))[0]
    plain = rotation_error_deg(pred[None], gt[None], np.array([False]))[0]
    assert sym == pytest.approx(0.0, abs=1e-6)
    assert plain == pytest.approx(73.0, abs=1e-9)


def test_translation_error_in_cm():
    err = translation_error_cm(srt(t=(0.03, 0.0, 0.84))[None], srt(t=(0.0, 0.0, 0.8))[None])
    assert err[0] == pytest.approx(5.0, abs=1e-9)


def test_clipped_cosine_never_gives_nan():
    e = 1e-6  # det 1, so no scale to remove, and a trace of 3 + 3e^2: a cosine above 1
    nearly = srt(np.diag([1 + e, 1 + e, (1 + e) ** -2]))
    assert np.trace(remove_scale(nearly)) > 3
    out = pose_errors(nearly[None], srt()[None], np.array([False]))
    assert np.isfinite(out).all() and out[0, 0] == 0.0


def test_nan_error_never_matches():
    singular = srt(np.zeros((3, 3)))
    err = pose_errors(singular[None], srt()[None], np.array([False]))
    assert np.isnan(err[0, 0])
    pred_match, gt_match = match_by_pose(err.reshape(1, 1, 2), [5, 360], [2, 100])
    assert (pred_match == -1).all() and (gt_match == -1).all()


# -- symmetric IoU ----------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["legacy", "exact"])
def test_symmetric_iou_tries_turns_about_y(mode):
    size = np.array([[0.08, 0.2, 0.05]])
    gt = srt(rot("x", -35) @ rot("y", 0))[None]
    pred = srt(rot("x", -35) @ rot("y", 18))[None]  # one turn of 2*pi/20 away
    sym = symmetric_box_iou(pred, size, gt, size, np.array([True]), mode)
    plain = symmetric_box_iou(pred, size, gt, size, np.array([False]), mode)
    assert sym[0] == pytest.approx(1.0, abs=1e-9)
    assert plain[0] < 0.99


# -- matching and AP ----------------------------------------------------------------------


def test_iou_match_is_strict_and_compares_in_float64():
    ious = np.array([[0.5], [0.1]], dtype=np.float32)
    thresholds = np.array([0.1, 0.49, 0.5])
    pred_match, gt_match = match_by_iou(ious, thresholds)
    # IoU exactly 0.5 does not pass threshold 0.5; it passes 0.49 and 0.1.
    np.testing.assert_array_equal(pred_match[:, 0], [0, 0, -1])
    # float32(0.1) = 0.10000000149 > 0.1 in float64: the second prediction would pass 0.1,
    # but the gt is taken by the higher-scored first prediction at that threshold.
    assert pred_match[0, 1] == -1
    pm, _ = match_by_iou(np.array([[0.1]], dtype=np.float32), np.array([0.1]))
    assert pm[0, 0] == 0


def test_iou_match_takes_best_free_gt_in_score_order():
    ious = np.array([[0.6, 0.8], [0.7, 0.75]], dtype=np.float32)
    pm, gm = match_by_iou(ious, np.array([0.5, 0.72]))
    np.testing.assert_array_equal(pm, [[1, 0], [1, -1]])
    np.testing.assert_array_equal(gm, [[1, 0], [-1, 0]])


def test_pose_match_first_free_gt_by_degree_plus_cm():
    errors = np.array([[[4.0, 1.0], [1.0, 3.0]]])  # sums 5 and 4: gt 1 visited first
    pm, _ = match_by_pose(errors, [5, 360], [2, 5, 100])
    np.testing.assert_array_equal(pm[:, :, 0], [[0, 1, 1], [0, 1, 1]])


def test_toy_ranking_ap():
    # scores 0.9 TP, 0.8 FP, 0.7 TP with 3 ground truths: 1/3 * 1 + 1/3 * 2/3 = 5/9
    matched = np.array([True, False, True])
    scores = np.array([0.9, 0.8, 0.7])
    assert average_precision(matched, scores, 3) == pytest.approx(5 / 9, abs=1e-7)
    assert average_precision(matched[::-1], scores[::-1], 3) == pytest.approx(5 / 9, abs=1e-7)
    assert average_precision(np.ones(4, bool), np.arange(4.0), 4) == 1.0
    assert average_precision(np.zeros(4, bool), np.arange(4.0), 4) == 0.0
    assert np.isnan(average_precision(np.zeros(4, bool), np.arange(4.0), 0))
    assert average_precision(np.zeros((2, 3, 0), bool), np.zeros(0), 5).shape == (2, 3)


# -- reconstruction -------------------------------------------------------------------------


def test_chamfer_and_emd_hand_cases():
    a = np.array([[0.0, 0.0, 0.0]])
    b = np.array([[1.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    assert chamfer_distance(a, b) == pytest.approx(1.0 + (1.0 + 9.0) / 2)
    assert chamfer_distance(a, b, squared=False) == pytest.approx(1.0 + (1.0 + 3.0) / 2)
    assert chamfer_distance(b, b) == 0.0
    p = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    q = np.array([[1.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    assert earth_movers_distance(p, q) == pytest.approx(1.0)
    rng = np.random.default_rng(0)
    cloud = rng.normal(size=(300, 3))
    assert earth_movers_distance(cloud, cloud[::-1].copy(), n_points=None) == 0.0


# -- the evaluator --------------------------------------------------------------------------


def perfect(records):
    out = []
    for r in records:
        r = dict(r)
        r["pred_class_ids"] = r["gt_class_ids"].copy()
        r["pred_RTs"] = r["gt_RTs"].copy()
        r["pred_scales"] = r["gt_scales"].copy()
        r["pred_scores"] = np.linspace(0.9, 0.5, len(r["gt_class_ids"])).astype(np.float32)
        out.append(r)
    return out


@pytest.fixture(scope="module")
def records():
    return synthetic_results(40, seed=21)


def evaluate(recs, **kw):
    ev = NocsEvaluator(**kw)
    ev.process_many(recs)
    return ev.evaluate()


def test_perfect_predictions_score_100(records):
    report = evaluate(perfect(records))
    for name, row in report.metrics.items():
        assert row is not None, name
        assert all(v == pytest.approx(100.0) for v in row.values()), (name, row)


def without_class(records, class_id):
    """The records with every ground truth and prediction of ``class_id`` taken out."""
    out = []
    for r in records:
        keep_g, keep_p = r["gt_class_ids"] != class_id, r["pred_class_ids"] != class_id
        r = dict(r)
        for k in ("gt_class_ids", "gt_RTs", "gt_scales", "gt_handle_visibility"):
            r[k] = r[k][keep_g]
        for k in ("pred_class_ids", "pred_RTs", "pred_scales", "pred_scores"):
            r[k] = r[k][keep_p]
        for k, keep in (("gt_clouds", keep_g), ("pred_clouds", keep_p)):
            if r.get(k) is not None:
                r[k] = [c for c, kept in zip(r[k], keep, strict=True) if kept]
        out.append(r)
    return out


def test_class_without_ground_truth_is_null_and_out_of_the_mean(records):
    report = evaluate(without_class(perfect(records), 5))
    assert report.metrics["laptop"] is None
    assert report.metrics["mean"]["IoU50"] == pytest.approx(100.0)
    assert report.to_dict()["curves"]["iou"]["laptop"] is None


def test_class_ids_score_a_selection_as_if_the_rest_were_never_there(records):
    everything = evaluate(records)
    chosen = evaluate(records, class_ids=(6, 1, 2, 3, 4))  # all but laptops, any order
    by_hand = evaluate(without_class(records, 5))
    assert chosen.metrics == by_hand.metrics and chosen.metrics["laptop"] is None
    assert chosen.metrics["mug"] == everything.metrics["mug"]  # matching is per class
    assert chosen.metrics["mean"] != everything.metrics["mean"]
    assert chosen.config["class_ids"] == (1, 2, 3, 4, 6)
    for bad in ((), (7,)):
        with pytest.raises(InputError, match="class_ids"):
            evaluate(records, class_ids=bad)


def test_batching_and_reset_change_nothing(records):
    a = evaluate(records, batch_frames=1)
    b = evaluate(records, batch_frames=256)
    np.testing.assert_array_equal(a.iou_ap, b.iou_ap)
    np.testing.assert_array_equal(a.pose_ap, b.pose_ap)
    ev = NocsEvaluator()
    ev.process_many(records[:5])
    ev.reset()
    ev.process_many(records)
    c = ev.evaluate()
    assert c.frames == len(records)
    np.testing.assert_array_equal(c.pose_ap, b.pose_ap)


def test_invariant_to_prediction_order_and_pose_representation(records):
    base = evaluate(records)
    rng = np.random.default_rng(4)
    shuffled = []
    for r in records:
        r = dict(r)
        perm = rng.permutation(len(r["pred_class_ids"]))
        for k in ("pred_class_ids", "pred_RTs", "pred_scales", "pred_scores", "pred_bboxes"):
            r[k] = r[k][perm]
        # move all scale into the extents: rigid matrices, metric sizes
        s = np.cbrt(np.linalg.det(r["pred_RTs"][:, :3, :3]))
        r["pred_RTs"] = r["pred_RTs"].copy()
        r["pred_RTs"][:, :3, :3] /= s[:, None, None]
        r["pred_scales"] = r["pred_scales"] * s[:, None]
        shuffled.append(r)
    other = evaluate(shuffled)
    # scores have ties, which the reference breaks by position: compare loosely
    np.testing.assert_allclose(other.iou_ap, base.iou_ap, atol=0.02)
    np.testing.assert_allclose(other.pose_ap, base.pose_ap, atol=0.02)


def test_legacy_and_exact_differ_only_through_iou(records):
    legacy = evaluate(records, iou_mode="legacy", use_matches_for_pose=False)
    exact = evaluate(records, iou_mode="exact", use_matches_for_pose=False)
    assert not np.array_equal(legacy.iou_ap, exact.iou_ap)
    np.testing.assert_array_equal(legacy.pose_ap, exact.pose_ap)
    assert legacy.to_dict()["iou_mode"] == "legacy" and exact.to_dict()["iou_mode"] == "exact"


def test_use_matches_for_pose_restricts_pose_matching(records):
    on = evaluate(records, use_matches_for_pose=True)
    off = evaluate(records, use_matches_for_pose=False)
    assert not np.array_equal(on.pose_ap, off.pose_ap)


def test_shift_grid_15cm(records):
    report = evaluate(records, shift_max=15)
    assert report.shift_thresholds[-2] == 15.0 and report.shift_thresholds[-1] == 100.0
    assert len(report.to_dict()["curves"]["translation"]["mean"]) == 31


def test_reconstruction_metrics_per_category():
    recs = synthetic_results(8, seed=2, with_clouds=True, cloud_points=64)
    report = evaluate(recs, emd_points=32)
    table = report.to_dict()["reconstruction"]
    assert table is not None and table["mean"]["pairs"] > 0
    for name, row in table.items():
        if row is not None:
            assert row["CD"] > 0 and row["EMD"] > 0 and row["CD_unsquared"] > 0, name
    assert "Shape reconstruction" in report.markdown()
