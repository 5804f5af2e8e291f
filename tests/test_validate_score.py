"""Validation scoring: instance predictions -> NOCS report + per-class median errors."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cass.training.validate import score


def _box_cloud(size, n=200, seed=0):
    """Points on the surface of a box of extents ``size`` centred on the origin."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-0.5, 0.5, (n, 3))
    axis = rng.integers(0, 3, n)
    p[np.arange(n), axis] = np.sign(p[np.arange(n), axis]) * 0.5
    return p * np.asarray(size)


def _item(frame, class_id, t, size):
    return {
        "frame": frame,
        "class_id": class_id,
        "R": np.eye(3),
        "t": np.asarray(t, float),
        "size": np.asarray(size, float),
        "symmetric": False,
        "model_points": _box_cloud(size),
    }


def test_score_gives_the_report_and_per_class_median_rotation_errors():
    laptop, camera = (0.3, 0.02, 0.25), (0.12, 0.08, 0.06)
    items = [
        _item("f0", 5, (0.0, 0.0, 0.8), laptop),
        _item("f1", 5, (0.1, 0.0, 0.9), laptop),
        _item("f1", 3, (-0.2, 0.0, 0.7), camera),
    ]
    # the laptops are turned 4 and 8 degrees about y, the camera is exact
    turns = (4.0, 8.0, 0.0)
    preds = []
    for it, deg in zip(items, turns, strict=True):
        R = Rotation.from_euler("y", deg, degrees=True).as_matrix()
        preds.append({"R": R, "t": it["t"], "recon": it["model_points"]})
    report, medians = score(items, preds)
    assert medians["laptop"]["rot_deg"] == pytest.approx(6.0, abs=1e-6)
    assert medians["camera"]["rot_deg"] == pytest.approx(0.0, abs=1e-4)
    assert medians["all"]["rot_deg"] == pytest.approx(4.0, abs=1e-6)
    assert medians["laptop"]["n"] == 2 and medians["camera"]["n"] == 1
    m = report.metrics
    assert m["camera"]["5deg2cm"] == pytest.approx(100.0)
    assert 0.0 < m["laptop"]["5deg2cm"] < 100.0  # one of the two within 5 degrees
    assert m["laptop"]["10deg2cm"] == pytest.approx(100.0)
    assert m["laptop"]["IoU25"] == pytest.approx(100.0)


def test_objects_are_ranked_by_the_pose_confidence():
    laptop = (0.3, 0.02, 0.25)
    items = [_item("f0", 5, (0.0, 0.0, 0.8), laptop), _item("f1", 5, (0.1, 0.0, 0.9), laptop)]

    def ap_5deg(confidences):
        preds = []
        for it, deg, c in zip(items, (4.0, 8.0), confidences, strict=True):
            R = Rotation.from_euler("y", deg, degrees=True).as_matrix()
            preds.append({"R": R, "t": it["t"], "recon": it["model_points"], "confidence": c})
        return score(items, preds)[0].metrics["laptop"]["5deg2cm"]

    # the 4-degree laptop first: precision 1 at recall 1/2; last: precision 1/2
    assert ap_5deg((0.9, 0.1)) == pytest.approx(50.0)
    assert ap_5deg((0.1, 0.9)) == pytest.approx(25.0)
