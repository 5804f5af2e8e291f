"""Mask AP, precision and recall of hand-made predictions against hand-computed values."""

import numpy as np
import pytest

from cass.segmentation.metrics import MaskAPEvaluator, mask_ious, match_frame


def box(y0, y1, x0, x1, shape=(10, 10)):
    m = np.zeros(shape, bool)
    m[y0:y1, x0:x1] = True
    return m


def test_mask_ious():
    a, b = box(0, 4, 0, 4), box(0, 4, 2, 6)  # 8 shared pixels of 24
    np.testing.assert_allclose(mask_ious(np.array([a, b]), np.array([b])), [[8 / 24], [1.0]])
    assert mask_ious(np.zeros((0, 10, 10), bool), np.array([a])).shape == (0, 1)


def test_greedy_matching_by_score():
    # two predictions on the same ground truth: only the higher-scoring one matches
    ious = np.array([[0.9], [0.95]])
    m = match_frame([1, 1], [0.4, 0.8], ious, [1], thresholds=(0.5,))
    assert m.tolist() == [[False, True]]
    # another class never matches
    assert not match_frame([2], [0.9], np.array([[1.0]]), [1], thresholds=(0.5,)).any()


def test_ap_with_a_false_positive_and_a_miss():
    ev = MaskAPEvaluator(thresholds=(0.5, 0.75))
    g1, g2, g3 = box(0, 4, 0, 4), box(5, 9, 5, 9), box(0, 3, 6, 10)
    # frame 1: bottles g1, g2 and a bowl g3
    ev.process(
        pred_classes=[1, 1, 2],
        pred_scores=[0.9, 0.7, 0.6],
        pred_masks=np.array([g1, box(0, 4, 1, 4), g3]),  # 2nd: IoU 0.75 with g1, a duplicate
        gt_classes=[1, 1, 2],
        gt_masks=np.array([g1, g2, g3]),
    )
    # frame 2: one bottle, found with IoU 0.6 (matches at 0.5 only); a bowl false positive
    g4 = box(0, 5, 0, 2)  # 10 pixels; the prediction has 6 of them
    ev.process([1, 2], [0.8, 0.2], np.array([box(0, 3, 0, 2), box(6, 8, 6, 8)]), [1], [g4])
    r = ev.evaluate(score_threshold=0.5)
    # bottle ranking 0.9 TP, 0.8 TP@0.5 / FP@0.75, 0.7 FP; 3 ground truths
    # AP50 = 1/3 * 1 + 1/3 * 1 = 2/3; AP75 = 1/3 * 1 = 1/3
    bottle = r["per_class"]["bottle"]
    assert bottle["AP50"] == pytest.approx(2 / 3) and bottle["AP75"] == pytest.approx(1 / 3)
    # bowl: 0.6 TP, 0.2 FP; one ground truth: AP 1
    bowl = r["per_class"]["bowl"]
    assert bowl["AP50"] == pytest.approx(1.0) and bowl["AP75"] == pytest.approx(1.0)
    assert r["mean"]["AP50"] == pytest.approx((2 / 3 + 1) / 2)
    assert r["mean"]["AP75"] == pytest.approx((1 / 3 + 1) / 2)
    # at score >= 0.5: 4 predictions, 3 true positives at IoU 0.5; 4 ground truths
    assert r["mean"]["precision"] == pytest.approx(3 / 4)
    assert r["mean"]["recall"] == pytest.approx(3 / 4)
    assert bottle["precision"] == pytest.approx(2 / 3) and bottle["recall"] == pytest.approx(2 / 3)
    assert bowl["n_pred"] == 1 and bowl["n_gt"] == 1


def test_class_without_ground_truth_is_left_out_of_the_mean():
    ev = MaskAPEvaluator(thresholds=(0.5, 0.75))
    g = box(0, 4, 0, 4)
    ev.process([1, 3], [0.9, 0.9], np.array([g, box(6, 9, 6, 9)]), [1], np.array([g]))
    r = ev.evaluate()
    assert np.isnan(r["per_class"]["camera"]["AP50"])
    assert r["mean"]["AP50"] == 1.0 and r["mean"]["precision"] == 0.5
