"""Tracking metrics against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from cass.evaluation.io import save_result
from cass.tracking.metrics import evaluate_folder, evaluate_records, frame_key, match_frame
from cass.tracking.report import markdown

SIZE = np.array([0.1, 0.2, 0.1])  # metric extents
DIAG = float(np.linalg.norm(SIZE))


def _rot_z(deg):
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def _frame(preds, cls=3, pred_cls=None, ids=None, gt_t=(0.0, 0.0, 0.8)):
    """One frame: a ground-truth camera (class 3, not symmetric) at ``gt_t`` and predictions
    given as (rotation about z in degrees, shift (3,) in metres)."""
    gt = np.eye(4)
    gt[:3, :3] *= DIAG
    gt[:3, 3] = gt_t
    RTs = []
    for deg, shift in preds:
        T = np.eye(4)
        T[:3, :3] = _rot_z(deg)
        T[:3, 3] = np.asarray(gt_t) + np.asarray(shift)
        RTs.append(T)
    n = len(preds)
    rec = {
        "image_path": "test/00000/0000",
        "gt_class_ids": np.array([cls], np.int32),
        "gt_RTs": gt[None],
        "gt_scales": (SIZE / DIAG)[None],
        "gt_handle_visibility": np.ones(1, np.int32),
        "gt_instance_ids": np.array([7], np.int32),
        "gt_bboxes": np.zeros((1, 4), np.int32),
        "pred_class_ids": np.full(n, cls if pred_cls is None else pred_cls, np.int32),
        "pred_RTs": np.array(RTs).reshape(n, 4, 4),
        "pred_scales": np.tile(SIZE, (n, 1)),
        "pred_scores": np.ones(n, np.float32),
        "pred_bboxes": np.zeros((n, 4), np.int32),
    }
    if ids is not None:
        rec["pred_track_ids"] = np.array(ids, np.int32)
    return rec


def test_hand_computed_sequence():
    frames = [
        _frame([(0.0, (0, 0, 0))], ids=[1]),  # exact
        _frame([(10.0, (0, 0, 0))], ids=[1]),  # 10 deg off: a failure at 5 deg
        _frame([(0.0, (0.03, 0, 0))], ids=[2]),  # 3 cm off, another track: a switch
        _frame([(0.0, (0.03, 0, 0))], ids=[2]),  # the same again: no jitter
    ]
    r = evaluate_records((f, "00000", k) for k, f in enumerate(frames))["metrics"]
    assert r["object_frames"] == 4 and r["objects"] == 1
    assert r["5deg5cm"] == pytest.approx(75.0)
    assert r["rot_deg"] == pytest.approx(2.5, abs=1e-3)
    assert r["trans_cm"] == pytest.approx(1.5, abs=1e-3)
    assert r["iou25"] == pytest.approx(100.0)
    assert r["id_switches"] == 1
    assert r["identity_kept"] == 0.0
    # jitter over (0, 1) [same track] and (2, 3); (1, 2) changes track
    assert r["jitter_deg"] == pytest.approx(5.0, abs=1e-3)
    assert r["jitter_mm"] == pytest.approx(0.0, abs=1e-6)


def test_misses_wrong_classes_and_far_predictions_are_failures():
    frames = [
        _frame([]),  # nothing found
        _frame([(0.0, (0, 0, 0))], pred_cls=1),  # a bottle where the camera is
        _frame([(0.0, (0.6 * DIAG, 0, 0))]),  # farther than half the diagonal: no match
        _frame([(0.0, (0.01, 0, 0)), (0.0, (0.002, 0, 0))]),  # the nearer one matches
    ]
    r = evaluate_records((f, "s", k) for k, f in enumerate(frames))["metrics"]
    assert r["matched"] == pytest.approx(25.0)
    assert r["5deg5cm"] == pytest.approx(25.0)
    assert r["trans_cm"] == pytest.approx(0.2, abs=1e-6)
    assert r["id_switches"] is None and r["identity_kept"] is None  # no track ids


def test_symmetric_objects_ignore_the_spin():
    f = _frame([(0.0, (0, 0, 0))], cls=1)
    f["pred_RTs"][0, :3, :3] = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]])  # 90 deg about y
    r = evaluate_records([(f, "s", 0)])["metrics"]
    assert r["rot_deg"] == pytest.approx(0.0, abs=1e-6)


def test_match_frame_is_an_assignment_by_distance():
    gt = np.tile(np.eye(4), (2, 1, 1))
    gt[:, :3, :3] *= 0.2
    gt[0, :3, 3], gt[1, :3, 3] = (0, 0, 1), (0.05, 0, 1)
    pred = np.tile(np.eye(4), (2, 1, 1))
    pred[0, :3, 3], pred[1, :3, 3] = (0.045, 0, 1), (0.0, 0.01, 1)
    pairs = match_frame(np.array([3, 3]), gt, np.array([3, 3]), pred)
    assert sorted(pairs) == [(0, 1), (1, 0)]


def test_folder_report_and_frame_names(tmp_path):
    for k in range(3):
        rec = _frame([(0.0, (0, 0, 0))], ids=[4])
        rec["image_path"] = f"test/00003/{k:04d}"
        save_result(tmp_path / f"results_test_00003_{k:04d}.pkl", rec)
    r = evaluate_folder(tmp_path)
    assert list(r["sequences"]) == ["00003"] and r["metrics"]["identity_kept"] == 100.0
    assert list(r["classes"]) == ["camera"]
    assert "| 00003 |" in markdown(r)
    assert frame_key("real_test/scene_1/0012") == ("scene_1", 12)


def test_moved_objects_are_scored_apart():
    """Sequence a: a moved object, exact in one frame of two; sequence b: one at rest, exact."""
    moved = [_frame([(0.0, (0, 0, 0))], ids=[1]), _frame([(20.0, (0, 0, 0))], ids=[1])]
    for f in moved:
        f["gt_moved"] = np.ones(1, np.int32)
    still = [_frame([(0.0, (0, 0, 0))], ids=[1]) for _ in range(3)]
    items = [(f, "a", k) for k, f in enumerate(moved)] + [(f, "b", k) for k, f in enumerate(still)]
    report = evaluate_records(items)
    assert report["metrics"]["5deg5cm"] == pytest.approx(80.0)
    m, rest = report["motion"]["moved"], report["motion"]["at rest"]
    assert (m["objects"], m["object_frames"], m["5deg5cm"]) == (1, 2, 50.0)
    assert (rest["objects"], rest["object_frames"], rest["5deg5cm"]) == (1, 3, 100.0)
    assert "Moved objects" in markdown(report)
    plain = evaluate_records((f, "b", k) for k, f in enumerate(still))
    assert "motion" not in plain and "Moved objects" not in markdown(plain)
