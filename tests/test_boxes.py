"""Box corners and 3D IoU (cass.geometry.boxes): hand-computed cases and invariances."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cass.errors import InputError
from cass.evaluation.iou import symmetric_box_iou
from cass.geometry.boxes import box_corners, box_iou, grow_box_to_points, posed_box_corners


def pose(t=(0.0, 0.0, 0.0), rot=None, scale=1.0):
    m = np.eye(4)
    m[:3, :3] = scale * (np.eye(3) if rot is None else rot)
    m[:3, 3] = t
    return m


CUBE = np.array([0.1, 0.1, 0.1])


def test_corner_order_is_the_documented_one():
    c = box_corners([2.0, 4.0, 6.0])
    expected = [
        [1, 2, 3],
        [1, 2, -3],
        [-1, 2, 3],
        [-1, 2, -3],
        [1, -2, 3],
        [1, -2, -3],
        [-1, -2, 3],
        [-1, -2, -3],
    ]
    np.testing.assert_array_equal(c, expected)
    assert (c[:4, 1] > 0).all() and (c[4:, 1] < 0).all()  # top face first
    np.testing.assert_array_equal(c[:4, [0, 2]], c[4:, [0, 2]])  # corner i+4 below corner i


def test_corners_batch_shape_and_pose():
    sizes = np.ones((5, 2, 3))
    assert box_corners(sizes).shape == (5, 2, 8, 3)
    rot = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix()
    moved = posed_box_corners(pose((1, 2, 3), rot, scale=2.0), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(moved, 2.0 * box_corners([1.0, 2.0, 3.0]) @ rot.T + [1, 2, 3])


def test_exact_iou_two_cubes_2cm_apart_is_two_thirds():
    # 10 cm cubes shifted by 2 cm: intersection 8x10x10, union 2*1000 - 800.
    iou = box_iou(pose((0, 0, 1)), CUBE, pose((0.02, 0, 1)), CUBE, mode="exact")
    assert iou == pytest.approx(2 / 3, abs=1e-12)


def test_legacy_iou_two_cubes_2cm_apart_by_hand():
    # At z = 1 m every corner's largest coordinate is its z and its smallest is min(x, y),
    # so the reference's per-corner "ranges" are [1, .9, 1.1, 1, 1.1, 1, 1.1, 1] for the
    # first cube and [1, .9, 1.08, .98, 1.1, 1, 1.1, 1] for the shifted one, whose
    # per-corner "overlap" with the first is its own range: IoU = prod2 / prod1.
    iou = box_iou(pose((0, 0, 1)), CUBE, pose((0.02, 0, 1)), CUBE, mode="legacy")
    assert iou == pytest.approx(1.08 * 0.98 * 1.21 / 1.331, abs=1e-12)
    assert iou != pytest.approx(2 / 3, abs=0.1)


def test_legacy_iou_depends_on_position_exact_does_not():
    a = box_iou(pose((0, 0, 0)), CUBE, pose((0.02, 0, 0)), CUBE, mode="legacy")
    b = box_iou(pose((0, 0, 1)), CUBE, pose((0.02, 0, 1)), CUBE, mode="legacy")
    assert a == 0.0 and b > 0.9  # at the camera origin the quirk gives 0
    shifts = [(0, 0, 0), (0.3, -0.2, 0.8), (-5, 4, 10)]
    exact = [
        box_iou(pose(t), CUBE, pose(np.add(t, (0.02, 0, 0))), CUBE, mode="exact") for t in shifts
    ]
    np.testing.assert_allclose(exact, 2 / 3, atol=1e-9)


def test_a_half_turn_leaves_the_box_but_not_the_legacy_iou():
    # A box turned end over end (a half turn about its x axis) is the same box with its
    # corners in another order, which the legacy per-corner reduction sees. The symmetry
    # rule's turns about y do not undo it, so a flipped lying bottle scores low.
    lying = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    half = np.diag([1.0, -1.0, -1.0])
    size = np.array([0.07, 0.22, 0.07])
    gt = pose((0.05, 0.02, 0.7), lying)
    turned = pose((0.05, 0.02, 0.7), lying @ half)
    a, b = posed_box_corners(turned, size), posed_box_corners(gt, size)
    gap = np.linalg.norm(a[:, None] - b[None], axis=-1).min(axis=1)  # to the nearest corner
    assert gap.max() < 1e-12 and not np.allclose(a, b)
    assert box_iou(turned, size, gt, size, mode="exact") == pytest.approx(1.0, abs=1e-12)
    assert box_iou(turned, size, gt, size, mode="legacy") < 0.5
    sym = symmetric_box_iou(turned[None], size[None], gt[None], size[None], np.array([True]))
    assert sym[0] < 0.5


@pytest.mark.parametrize("mode", ["exact", "legacy"])
def test_identical_boxes_give_one(mode):
    p = pose((0.1, -0.05, 0.7), Rotation.from_euler("y", 30, degrees=True).as_matrix())
    size = np.array([0.08, 0.2, 0.05])
    assert box_iou(p, size, p, size, mode=mode) == pytest.approx(1.0, abs=1e-12)


def test_disjoint_boxes_exact_zero_legacy_not():
    p = pose((0.1, -0.05, 0.7), Rotation.from_euler("y", 30, degrees=True).as_matrix())
    size = np.array([0.08, 0.2, 0.05])
    far = pose((2.0, 0.0, 0.7))
    assert box_iou(p, size, far, size, mode="exact") == 0.0
    # The reference quirk compares per-corner max/min of coordinates, not per-axis bounds.
    assert box_iou(p, size, far, size, mode="legacy") > 0.0


def test_exact_contained_box_gives_one_half():
    iou = box_iou(pose(), [1.0, 1.0, 1.0], pose(), [1.0, 1.0, 2.0], mode="exact")
    assert iou == 0.5


def test_exact_iou_symmetric_in_its_arguments_and_scale_representation():
    rng = np.random.default_rng(0)
    for _ in range(20):
        r1, r2 = Rotation.random(2, random_state=rng).as_matrix()
        t1, t2 = rng.normal(scale=0.05, size=(2, 3)) + [0, 0, 0.8]
        s1, s2 = rng.uniform(0.05, 0.3, size=(2, 3))
        a = box_iou(pose(t1, r1), s1, pose(t2, r2), s2, mode="exact")
        b = box_iou(pose(t2, r2), s2, pose(t1, r1), s1, mode="exact")
        assert a == pytest.approx(b, abs=1e-12)
        # (s*R, extents/s) places the same box as (R, extents)
        k = float(np.linalg.norm(s1))
        c = box_iou(pose(t1, r1, scale=k), s1 / k, pose(t2, r2), s2, mode="exact")
        assert c == pytest.approx(a, abs=1e-9)
        assert 0.0 <= a <= 1.0


def test_batched_iou_broadcasts():
    rng = np.random.default_rng(1)
    poses = np.stack([pose(rng.normal(scale=0.02, size=3) + [0, 0, 1]) for _ in range(5)])
    out = box_iou(poses, CUBE, pose((0, 0, 1)), CUBE, mode="legacy")
    assert out.shape == (5,)
    one = [box_iou(poses[k], CUBE, pose((0, 0, 1)), CUBE, mode="legacy") for k in range(5)]
    np.testing.assert_array_equal(out, one)


def test_unknown_mode_is_an_input_error():
    with pytest.raises(InputError, match="iou mode 'true'"):
        box_iou(pose(), CUBE, pose(), CUBE, mode="true")


def test_grow_box_by_hand_extends_only_where_the_points_reach_out():
    # box 2 x 2 x 2 at the origin; the points reach x = 3 and z = -2, but stay inside in y
    points = np.array([[3.0, 0.0, 0.0], [0.0, 0.5, -2.0], [0.0, -0.5, 0.0]])
    t, size, shift = grow_box_to_points(np.eye(3), np.zeros(3), np.full(3, 2.0), points, 0)
    np.testing.assert_allclose(size, [4.0, 2.0, 3.0])  # x: [-1, 3], y: [-1, 1], z: [-2, 1]
    np.testing.assert_allclose(shift, [1.0, 0.0, -0.5])
    np.testing.assert_allclose(t, shift)


def test_grow_box_leaves_a_box_holding_every_point_alone():
    rng = np.random.default_rng(0)
    R = Rotation.random(random_state=1).as_matrix()
    t = np.array([0.1, -0.2, 0.8])
    inside = rng.uniform(-0.5, 0.5, (200, 3)) * [0.1, 0.2, 0.3]  # half the extents at most
    t_new, size, shift = grow_box_to_points(R, t, [0.1, 0.2, 0.3], inside @ R.T + t, 0)
    np.testing.assert_allclose(size, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(t_new, t)
    np.testing.assert_allclose(shift, 0, atol=1e-15)


def test_grow_box_matches_a_naive_per_axis_reference_under_any_pose():
    rng = np.random.default_rng(2)
    R = Rotation.random(random_state=3).as_matrix()
    t = np.array([0.0, 0.1, 0.6])
    size = np.array([0.05, 0.1, 0.08])
    local = rng.normal(0, 0.05, (500, 3))
    t_new, new_size, shift = grow_box_to_points(R, t, size, local @ R.T + t, 5.0)
    for axis in range(3):  # one sorted axis at a time
        lo = min(-size[axis] / 2, np.percentile(local[:, axis], 5))
        hi = max(size[axis] / 2, np.percentile(local[:, axis], 95))
        assert new_size[axis] == pytest.approx(hi - lo)
        assert shift[axis] == pytest.approx((lo + hi) / 2)
    np.testing.assert_allclose(t_new, t + R @ shift)


def test_grow_box_refuses_bad_points_and_percentiles():
    with pytest.raises(ValueError, match="points"):
        grow_box_to_points(np.eye(3), np.zeros(3), np.ones(3), np.zeros((0, 3)))
    with pytest.raises(ValueError, match="percentile"):
        grow_box_to_points(np.eye(3), np.zeros(3), np.ones(3), np.zeros((4, 3)), 50)
