"""Mask AP (class-aware and class-agnostic), precision, recall, the confusion matrix and
the recall by visible pixels of hand-made predictions against hand-computed values; the
report files."""

import json

import cv2
import numpy as np
import pytest

from cass.errors import InputError
from cass.segmentation.evaluate import write_report
from cass.segmentation.metrics import (
    MaskAPEvaluator,
    best_overlaps,
    greedy_match,
    mask_ious,
    match_frame,
)

BOTTLE, BOWL, CAMERA, CAN, LAPTOP, MUG = 1, 2, 3, 4, 5, 6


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


def test_greedy_match_gives_the_ground_truth_and_best_overlaps_ignore_classes():
    ious = np.array([[0.9, 0.0], [0.0, 0.6], [0.0, 0.7]])
    m = greedy_match([1, 2, 2], [0.9, 0.5, 0.8], ious, [1, 2], thresholds=(0.5, 0.65))
    assert m.tolist() == [[0, -1, 1], [0, -1, 1]]
    assert greedy_match([1, 1, 1], [0.9, 0.5, 0.8], ious, [2, 2], thresholds=(0.5,)).max() == -1
    assert best_overlaps(ious).tolist() == [0, 2]
    assert best_overlaps(ious, min_iou=0.95).tolist() == [-1, -1]
    assert best_overlaps(np.zeros((0, 3))).tolist() == [-1, -1, -1]


def test_class_agnostic_ap_differs_when_a_class_is_wrong():
    # 8x8 frame: a bottle and a can; both masks found exactly, but the bottle labelled a can
    a, b = box(0, 4, 0, 4, (8, 8)), box(4, 8, 4, 8, (8, 8))
    ev = MaskAPEvaluator(thresholds=(0.5, 0.75))
    ev.process([CAN, CAN], [0.9, 0.8], np.array([a, b]), [BOTTLE, CAN], np.array([a, b]))
    r = ev.evaluate(score_threshold=0.5)
    # class-aware: bottle has no prediction (AP 0); can ranks FP 0.9 then TP 0.8 (AP 1/2)
    assert r["per_class"]["bottle"]["AP50"] == 0.0
    assert r["per_class"]["can"]["AP50"] == pytest.approx(0.5)
    assert r["mean"]["AP50"] == pytest.approx(0.25) and r["mean"]["AP"] == pytest.approx(0.25)
    assert r["mean"]["precision"] == pytest.approx(0.5) and r["mean"]["recall"] == 0.5
    # class-agnostic: both true positives of one ranking
    ag = r["agnostic"]
    assert ag["AP50"] == ag["AP75"] == ag["AP"] == 1.0
    assert ag["precision"] == ag["recall"] == 1.0 and ag["n_gt"] == ag["n_pred"] == 2
    # the bottle counts under "can": one of the two found bottles/cans/mugs is confused
    c = r["confusion"]
    assert c["classes"] == ["bottle", "can"] and c["columns"] == ["bottle", "can", "missed"]
    assert c["counts"] == [[0, 1, 0], [0, 1, 0]]
    assert c["false_positives"] == {"bottle": 0, "can": 0}
    assert r["aims"]["bottle_can_mug_confused"] == 0.5 and r["aims"]["n_bottle_can_mug"] == 2


def test_confusion_counts_misses_and_false_positives_at_the_threshold():
    s = (8, 8)
    mug, bowl, camera = box(0, 4, 0, 4, s), box(0, 4, 4, 8, s), box(4, 8, 0, 4, s)
    preds = [
        (MUG, 0.9, mug),  # found, right class
        (BOWL, 0.8, box(0, 1, 4, 8, s)),  # IoU 4/16 with the bowl: a miss and a false positive
        (LAPTOP, 0.2, camera),  # exact, but below the threshold: the camera is missed
        (CAN, 0.7, box(4, 8, 4, 8, s)),  # on nothing: a false positive
    ]
    ev = MaskAPEvaluator()
    ev.process(*map(np.array, zip(*preds, strict=True)), [MUG, BOWL, CAMERA], [mug, bowl, camera])
    c = ev.evaluate(score_threshold=0.3)["confusion"]
    assert c["classes"] == ["bowl", "camera", "can", "mug"]
    assert c["counts"] == [
        [0, 0, 0, 0, 1],  # bowl: missed
        [0, 0, 0, 0, 1],  # camera: missed (the laptop scores 0.2)
        [0, 0, 0, 0, 0],  # can: no ground truth
        [0, 0, 0, 1, 0],  # mug: found as a mug
    ]
    assert c["false_positives"] == {"bowl": 1, "camera": 0, "can": 1, "mug": 0}
    # at threshold 0.1 the laptop finds the camera, under the wrong class
    c = ev.evaluate(score_threshold=0.1)["confusion"]
    assert c["classes"] == ["bowl", "camera", "can", "laptop", "mug"]
    assert c["counts"][1] == [0, 0, 0, 1, 0, 0]
    # a frame without ground truth (an empty table): its detections are false positives
    ev.process(np.array([CAN]), np.array([0.9]), box(0, 4, 0, 4, s)[None], [], np.zeros((0, *s)))
    c = ev.evaluate(score_threshold=0.3)["confusion"]
    assert c["false_positives"]["can"] == 2


def test_recall_by_visible_pixels_and_the_aims():
    s = (40, 40)
    bottle, can, bowl = box(0, 20, 0, 20, s), box(20, 40, 0, 25, s), box(0, 10, 30, 40, s)
    ev = MaskAPEvaluator()
    # the bottle (400 px) found; the can (500 px) found as a mug; the bowl (100 px) missed
    ev.process(
        [BOTTLE, MUG],
        [0.9, 0.8],
        np.array([bottle, can]),
        [BOTTLE, CAN, BOWL],
        np.array([bottle, can, bowl]),
    )
    r = ev.evaluate(score_threshold=0.3)
    bins = {b["pixels"]: b for b in r["recall_by_area"]}
    assert list(bins) == ["<400", "400-1000", "1000-3000", "3000-10000", ">=10000"]
    assert bins["<400"]["n"] == 1 and bins["<400"]["recall"] == 0.0
    assert bins["400-1000"]["n"] == 2 and bins["400-1000"]["recall"] == 0.5
    assert bins["400-1000"]["recall_agnostic"] == 1.0
    assert bins[">=10000"]["n"] == 0 and np.isnan(bins[">=10000"]["recall"])
    assert bins[">=10000"]["min"] == 10000 and bins[">=10000"]["max"] is None
    assert r["aims"]["recall_400px"] == 0.5 and r["aims"]["n_400px"] == 2
    assert r["aims"]["bottle_can_mug_confused"] == 0.5 and r["aims"]["n_bottle_can_mug"] == 2
    # bins of one's own, on 8x8 masks: areas 16, 4 and 2
    ev = MaskAPEvaluator(area_bins=(4, 16))
    g = np.array([box(0, 4, 0, 4, (8, 8)), box(6, 8, 6, 8, (8, 8)), box(5, 6, 0, 2, (8, 8))])
    ev.process([CAN], [0.9], g[1:2], [CAN, CAN, CAN], g)
    assert [(b["pixels"], b["n"], b["recall"]) for b in ev.evaluate()["recall_by_area"]] == [
        ("<4", 1, 0.0),
        ("4-16", 1, 1.0),
        (">=16", 1, 0.0),
    ]
    with pytest.raises(InputError, match="area_bins"):
        MaskAPEvaluator(area_bins=(400, 100))


def test_bad_arrays_are_named_and_no_frames_score_nan():
    ev = MaskAPEvaluator()
    with pytest.raises(InputError, match="gt_masks"):
        ev.process([1], [0.9], np.zeros((1, 8, 8), bool), [1], np.zeros((1, 4, 4), bool))
    with pytest.raises(InputError, match="pred_masks"):
        ev.process([1, 2], [0.9], np.zeros((2, 8, 8), bool), [], np.zeros((0, 8, 8), bool))
    r = ev.evaluate()
    assert r["frames"] == 0 and np.isnan(r["agnostic"]["AP50"]) and r["confusion"]["counts"] == []
    assert np.isnan(r["aims"]["recall_400px"])


def test_report_files(tmp_path):
    a, b = box(0, 4, 0, 4, (8, 8)), box(4, 8, 4, 8, (8, 8))
    ev = MaskAPEvaluator()
    ev.process(
        [CAN, CAN, MUG],
        [0.9, 0.8, 0.7],
        np.array([a, b, box(0, 2, 6, 8, (8, 8))]),
        [BOTTLE, CAN],
        np.array([a, b]),
    )
    result = {**ev.evaluate(), "split": "val", "ms_per_frame": 1.0}
    path = write_report(result, tmp_path)
    assert path == tmp_path / "segmenter_eval.json"
    report = json.loads(path.read_text())
    assert report["confusion"]["counts"] == [[0, 1, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0]]
    assert report["confusion"]["false_positives"] == {"bottle": 0, "can": 0, "mug": 1}
    assert report["aims"]["recall_400px"] is None  # NaN: no object has 400 pixels
    md = (tmp_path / "segmenter_eval.md").read_text()
    assert "| **class-agnostic** | 100.0 |" in md
    assert "| true \\ predicted | bottle | can | mug | missed |" in md
    assert "| bottle | 0 | 1 | 0 | 0 |" in md and "| *false positives* | 0 | 0 | 1 | |" in md
    assert "| <400 | 2 | 50.0 | 100.0 |" in md
    png = tmp_path / "segmenter_confusion.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = cv2.imread(str(png))
    assert img is not None and img.shape[0] > 100 and img.shape[1] > 100
    assert not list(tmp_path.glob(".*"))  # no temporary file left
