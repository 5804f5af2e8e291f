"""Per-object errors against hand-computed cases, their medians, and `evaluate --object-errors`."""

import math

import numpy as np

from cass.evaluation.io import validate_record
from cass.evaluation.object_errors import median_errors, median_errors_markdown, object_errors
from cass.evaluation.synthetic import write_synthetic_results


def pose(R, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def rot_y(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def frame(pred_class=3):
    gt = pose(np.eye(3), [0.0, 0.0, 0.5])
    # a camera (not symmetric) turned 30 degrees about y, 2 cm off, 1 cm too wide; a mug
    # with a hidden handle (symmetric) turned 90 degrees about y; a can nothing predicts
    record = {
        "gt_class_ids": np.array([3, 6, 4]),
        "gt_RTs": np.stack([gt, gt, gt]),
        "gt_scales": np.array([[0.10, 0.08, 0.07], [0.12, 0.11, 0.08], [0.06, 0.12, 0.06]]),
        "gt_handle_visibility": np.array([1, 0, 1]),
        "pred_class_ids": np.array([pred_class, 6]),
        "pred_RTs": np.stack([pose(rot_y(30), [0.02, 0.0, 0.5]), pose(rot_y(90), [0.0, 0.0, 0.5])]),
        "pred_scales": np.array([[0.11, 0.08, 0.07], [0.12, 0.11, 0.08]]),
        "pred_scores": np.array([0.9, 0.8], np.float32),
    }
    return validate_record(record, "hand.pkl")


def test_object_errors_hand_computed():
    cam, mug, can = object_errors(frame())
    assert cam["category"] == "camera" and math.isclose(cam["rot_deg"], 30.0, abs_tol=1e-6)
    assert math.isclose(cam["trans_cm"], 2.0, abs_tol=1e-6)
    assert math.isclose(cam["size_err_cm"], 1.0, abs_tol=1e-6)
    assert 0 < cam["iou"] < 1
    # symmetric: a turn about y costs nothing, and the box is the same
    assert mug["rot_deg"] < 1e-4 and mug["trans_cm"] == 0 and mug["size_err_cm"] == 0
    assert math.isclose(mug["iou"], 1.0)
    assert can["iou"] == 0 and math.isnan(can["rot_deg"])


def test_size_error_is_metric_when_the_srt_blocks_carry_scale():
    # the same camera with its scale moved into the sRT blocks: NOCS-style extents
    # (divided by the block's scale) must give the same errors
    record = {
        "gt_class_ids": np.array([3]),
        "gt_RTs": pose(0.4 * np.eye(3), [0.0, 0.0, 0.5])[None],
        "gt_scales": np.array([[0.10, 0.08, 0.07]]) / 0.4,
        "gt_handle_visibility": np.array([1]),
        "pred_class_ids": np.array([3]),
        "pred_RTs": pose(0.2 * rot_y(30), [0.02, 0.0, 0.5])[None],
        "pred_scales": np.array([[0.11, 0.08, 0.07]]) / 0.2,
        "pred_scores": np.array([0.9], np.float32),
    }
    (cam,) = object_errors(validate_record(record, "scaled.pkl"))
    assert math.isclose(cam["size_err_cm"], 1.0, abs_tol=1e-6)
    assert math.isclose(cam["rot_deg"], 30.0, abs_tol=1e-6)
    assert math.isclose(cam["iou"], object_errors(frame())[0]["iou"], abs_tol=1e-9)


def test_median_errors_leave_out_unmatched_objects():
    rows = object_errors(frame()) + object_errors(frame(pred_class=1))
    med = median_errors(rows)
    assert (med["can"]["n"], med["can"]["matched"]) == (2, 0)
    assert math.isnan(med["can"]["rot_deg"])
    assert med["camera"]["n"] == 2 and med["camera"]["matched"] == 1
    assert math.isclose(med["camera"]["rot_deg"], 30.0, abs_tol=1e-6)
    assert med["all"]["n"] == 6 and med["all"]["matched"] == 3  # camera once, mug twice
    assert math.isclose(med["all"]["rot_deg"], 0.0, abs_tol=1e-4)  # median of 30, 0, 0
    assert set(med) == {"camera", "can", "mug", "all"}
    table = median_errors_markdown(med)
    assert "| camera | 2 | 1 |" in table and "| **all** | 6 | 3 |" in table


def test_cli_prints_the_per_object_medians(tmp_path, capsys):
    from cass.cli import main

    write_synthetic_results(tmp_path, 4, seed=2)
    assert main(["evaluate", str(tmp_path), "--object-errors", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("\n## Per-object errors") and "| **all** |" in out
