"""benchmarks/end_oracle.py: lying objects set on the end nearer their ground truth."""

import numpy as np
from benchmark_scripts import load_benchmark

from cass.categories import by_name
from cass.evaluation import pose_errors
from cass.evaluation.io import FrameResult
from cass.geometry.rotations import axis_angle_to_matrix


def srt(R, t, scale=1.0):
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = scale * R, t
    return out


def test_oracle_turns_only_the_lying_objects_on_the_wrong_end():
    oracle_ends = load_benchmark("end_oracle").oracle_ends
    upright = np.eye(3)  # the bowl stands: the table normal is camera y
    lying = axis_angle_to_matrix(np.array([0.0, 0.0, np.pi / 2]))  # object y -> camera -x
    half_turn = axis_angle_to_matrix(np.array([0.0, np.pi, 0.0]))  # about the normal
    names = ["bowl", "can", "can", "mug", "bottle"]
    pred_R = [
        upright,
        half_turn @ lying,  # on its other end
        lying @ axis_angle_to_matrix(np.array([0.0, 0.05, 0.0])),  # right end, 3 degrees off
        lying @ np.diag([1.0, -1.0, -1.0]),  # a mug on its other end, handle kept
        half_turn @ lying,
    ]
    # apart in depth: the legacy IoU's max over x, y and z per corner hardly sees x
    t = [np.array([0.0, 0.0, 1.0 + 0.5 * k]) for k in range(len(names))]
    ids = np.array([by_name(n).id for n in names])
    gt_RTs = np.stack([srt(R, x, 0.2) for R, x in zip([upright] + [lying] * 4, t, strict=True)])
    frame = FrameResult(
        source="hand-made",
        gt_class_ids=ids,
        gt_RTs=gt_RTs,
        gt_scales=np.full((5, 3), 0.5),
        gt_handle_visible=np.ones(5, bool),
        pred_class_ids=ids,
        pred_RTs=np.stack([srt(R, x, 0.2) for R, x in zip(pred_R, t, strict=True)]),
        pred_scales=np.full((5, 3), 0.5),
        pred_scores=np.ones(5),
    )
    turned, counts = oracle_ends(frame, 45.0)
    assert counts == {"bottle": [1, 1], "can": [1, 2], "mug": [1, 1]}
    symmetric = np.array([True, True, True, False, True])
    before = pose_errors(frame.pred_RTs, gt_RTs, symmetric)[:, 0]
    after = pose_errors(turned.pred_RTs, gt_RTs, symmetric)[:, 0]
    np.testing.assert_allclose(before[[1, 3, 4]], 180.0, atol=1e-3)
    np.testing.assert_allclose(after[[1, 3, 4]], 0.0, atol=1e-3)
    # the standing bowl and the can already on its end keep their predictions, and every
    # prediction its translation and scale; the input frame is left as it was
    np.testing.assert_array_equal(turned.pred_RTs[[0, 2]], frame.pred_RTs[[0, 2]])
    np.testing.assert_array_equal(turned.pred_RTs[:, :3, 3], frame.pred_RTs[:, :3, 3])
    np.testing.assert_allclose(np.linalg.det(turned.pred_RTs[:, :3, :3]), 0.2**3)
    assert not np.array_equal(turned.pred_RTs, frame.pred_RTs)
