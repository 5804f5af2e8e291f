"""The table plane: RANSAC against known planes, the smallest turns, rest-pose snapping,
the end-over-end choice for lying objects."""

import numpy as np
import pytest

from cass.datasets.generate import GenerateConfig, generate
from cass.datasets.reader import NocsDataset
from cass.geometry.projection import Intrinsics
from cass.geometry.rest_pose import tilt_from_table
from cass.geometry.rotations import axis_angle_to_matrix, random_rotations, rotation_angle
from cass.inference.table import (
    END_FIT_CAP_M,
    FREE_SPACE_CAP_M,
    TablePlane,
    _turn,
    choose_end,
    choose_mug_end,
    end_fit,
    fit_table_plane,
    free_space,
    lay_on_end,
    ransac_plane,
    rest_on_table,
    touches,
)

SMALL = Intrinsics(577.5 / 2, 577.5 / 2, 159.5, 119.5, 320, 240)


def _about_x(deg):
    a = np.radians(deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def _angle(u, v):
    return np.degrees(np.arccos(np.clip(u @ v / np.linalg.norm(u) / np.linalg.norm(v), -1, 1)))


def test_ransac_plane_recovers_a_known_plane_among_outliers():
    rng = np.random.default_rng(0)
    normal = np.array([0.0, -np.cos(0.6), -np.sin(0.6)])  # faces a camera above the table
    offset = 0.7
    u = np.cross(normal, [1.0, 0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    on = (
        -offset * normal
        + rng.uniform(-0.5, 0.5, (700, 1)) * u
        + rng.uniform(-0.5, 0.5, (700, 1)) * v
    )
    on += rng.normal(0, 0.002, on.shape) * normal  # 2 mm depth noise
    off = rng.uniform(-1, 1, (300, 3)) + [0, 0, 1.5]
    n, d, inliers = ransac_plane(np.concatenate([on, off]))
    assert _angle(n, normal) < 0.5 and abs(d - offset) < 0.002
    assert inliers[:700].mean() > 0.99 and inliers[700:].mean() < 0.1
    flipped, _, _ = ransac_plane(np.concatenate([on, off]), seed=3)
    assert flipped @ normal > 0  # always the side facing the camera
    with pytest.raises(ValueError, match="N >= 3"):
        ransac_plane(np.zeros((2, 3)))


def test_ransac_plane_scoring_on_a_subset_picks_what_scoring_on_all_points_picks():
    """A table holding 55% of 4,000 points against a wall holding 35%: scoring each triple
    on 500 points and re-scoring the 8 best on all (the default) finds the plane that
    scoring every triple on every point finds."""
    rng = np.random.default_rng(1)
    table = np.c_[rng.uniform(-0.5, 0.5, 2200), np.full(2200, 0.3), rng.uniform(0.6, 1.4, 2200)]
    wall = np.c_[rng.uniform(-0.5, 0.5, 1400), rng.uniform(-0.4, 0.3, 1400), np.full(1400, 1.5)]
    clutter = rng.uniform([-0.5, -0.4, 0.6], [0.5, 0.3, 1.4], (400, 3))
    points = np.concatenate([table, wall, clutter])
    points += rng.normal(0, 0.002, points.shape)
    for seed in range(5):
        n_all, d_all, in_all = ransac_plane(points, seed=seed, score_points=len(points))
        n, d, inliers = ransac_plane(points, seed=seed)
        assert _angle(n, [0, -1.0, 0]) < 0.5 and abs(d - 0.3) < 0.002
        assert _angle(n, n_all) < 0.05 and abs(d - d_all) < 5e-4
        assert inliers[:2200].mean() > 0.99 and inliers[2200:3600].mean() < 0.05


def test_smallest_turn_hand_cases():
    for a, b in [
        ([1.0, 0, 0], [0, 1.0, 0]),
        ([0, 0, 1.0], [0, 0.6, 0.8]),
        ([1.0, 0, 0], [1.0, 0, 0]),
    ]:
        a, b = np.array(a), np.array(b)
        Q = _turn(a, b)
        np.testing.assert_allclose(Q @ a, b, atol=1e-12)
        np.testing.assert_allclose(Q @ Q.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(Q) == pytest.approx(1)
        assert np.degrees(rotation_angle(Q, np.eye(3))) == pytest.approx(
            _angle(a, b), abs=1e-6
        )  # the least turn
    a = np.array([0.0, 1, 0])
    Q = _turn(a, -a)  # opposite: some half turn
    np.testing.assert_allclose(Q @ a, -a, atol=1e-12)
    assert np.linalg.det(Q) == pytest.approx(1)


def test_rest_on_table_stands_lays_and_keeps_the_yaw():
    table = TablePlane(np.array([0.0, -np.cos(0.7), -np.sin(0.7)]), 0.8, 1.0)
    # a rotation whose y axis is the normal, then yawed and tilted
    base = _turn(np.array([0.0, 1, 0]), table.normal)
    for tilt, expect in (
        (12.0, "standing"),
        (-40.0, "standing"),
        (70.0, "lying"),
        (172.0, "standing"),
    ):
        R = (
            base
            @ _about_x(tilt)
            @ np.array([[np.cos(1.1), 0, np.sin(1.1)], [0, 1, 0], [-np.sin(1.1), 0, np.cos(1.1)]])
        )
        R2, how = rest_on_table(R, table)
        assert how == expect, tilt
        np.testing.assert_allclose(R2 @ R2.T, np.eye(3), atol=1e-9)
        cos = R2[:, 1] @ table.normal
        if how == "standing":
            assert abs(cos) == pytest.approx(1, abs=1e-9)
        else:
            assert cos == pytest.approx(0, abs=1e-9)
        # the least turn: exactly the y axis's distance to its rest pose
        target = 0.0 if how == "standing" else 90.0
        line = np.degrees(np.arccos(abs(R[:, 1] @ table.normal)))  # y's tilt, sign ignored
        moved = abs(line - target)
        assert np.degrees(rotation_angle(R2, R)) == pytest.approx(moved, abs=1e-6), tilt


def test_touches_reads_the_lowest_observed_points():
    table = TablePlane(np.array([0.0, 0, -1.0]), 1.0, 1.0)  # z = 1 m, facing the camera
    rng = np.random.default_rng(0)
    cloud = rng.uniform(-0.05, 0.05, (200, 3))
    cloud[:, 2] = rng.uniform(0.85, 0.99, 200)  # 1 to 15 cm above it
    assert touches(table, cloud)
    assert not touches(table, cloud - [0, 0, 0.1])  # held 10 cm higher
    assert not touches(table, np.zeros((0, 3)))


def _plane_depth(intr, normal, offset):
    """Depth of the plane ``normal . x + offset = 0`` at every pixel (0 where behind)."""
    u, v = np.meshgrid(np.arange(intr.width), np.arange(intr.height))
    rays = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u, float)], -1)
    z = -offset / (rays @ normal)
    return np.where(z > 0, z, 0).astype(np.float32)


def test_fit_table_plane_finds_the_table_around_the_masks_or_nothing():
    normal = np.array([0.0, -np.cos(0.8), -np.sin(0.8)])
    depth = _plane_depth(SMALL, normal, 0.6)
    mask = np.zeros(depth.shape, bool)
    mask[100:140, 140:180] = True
    depth[mask] -= 0.05  # an object standing out of the table
    plane = fit_table_plane(depth, SMALL.K, [mask])
    assert plane is not None and _angle(plane.normal, normal) < 0.1
    assert plane.offset == pytest.approx(0.6, abs=1e-3) and plane.inliers > 0.95
    noise = np.random.default_rng(0).uniform(0.5, 2.0, depth.shape).astype(np.float32)
    assert fit_table_plane(noise, SMALL.K, [mask]) is None  # no plane holds half the ring
    assert fit_table_plane(depth, SMALL.K, []) is None
    holes = depth.copy()
    holes[::3, ::3] = np.nan  # non-finite depth around the masks is left out, not fitted
    plane = fit_table_plane(holes, SMALL.K, [mask])
    assert plane is not None and _angle(plane.normal, normal) < 0.1


def test_rendered_frames_table_normal_is_the_objects_up_axis(tmp_path):
    generate(
        GenerateConfig(out=str(tmp_path), split="test", frames=2, seed=5, intrinsics=SMALL),
        progress=False,
    )
    for record in NocsDataset(tmp_path, "test"):
        masks = [record.instance_mask(i) for i in range(len(record.instance_ids))]
        plane = fit_table_plane(record.depth, record.intrinsics.K, masks)
        assert plane is not None
        R = record.T_cam_obj[:, :3, :3]
        standing = tilt_from_table(R) < 45
        assert standing.any()  # or the next loop checks nothing
        for Ri in R[standing]:  # noisy depth, yet within a degree of the true table normal
            assert min(_angle(Ri[:, 1], plane.normal), _angle(-Ri[:, 1], plane.normal)) < 1.0
        # a ground-truth pose is left where it is, up to that degree
        for Ri in R:
            R2, _ = rest_on_table(Ri, plane)
            assert np.degrees(rotation_angle(R2, Ri)) < 1.0


def test_random_rotations_end_in_a_rest_pose():
    table = TablePlane(np.array([0.0, -0.6, -0.8]), 0.9, 1.0)
    for R in random_rotations(50, np.random.default_rng(1)):
        R2, how = rest_on_table(R, table)
        cos = abs(R2[:, 1] @ table.normal)
        assert cos == pytest.approx(1.0 if how == "standing" else 0.0, abs=1e-9)


def test_end_fit_hand_case():
    recon = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    R, t = np.eye(3), np.array([0.0, 0, 1.0])
    observed = np.array([[0.0, 0, 1.01], [1.0, 0.003, 1.0], [0.5, 0.5, 1.0]])  # 1 cm, 3 mm, far
    want = np.sqrt((0.01**2 + 0.003**2 + END_FIT_CAP_M**2) / 3)
    assert end_fit(recon, R, t, observed) == pytest.approx(want, rel=1e-9)


def _bottle(n=3000, seed=0):
    """``(N, 3)`` points and outward normals of a bottle centred on its box: a body 8 cm
    wide from y = -10 to 4 cm, a neck 3 cm wide from 4 to 10 cm, a closed bottom."""
    rng = np.random.default_rng(seed)
    y = rng.uniform(-0.10, 0.10, n)
    r = np.where(y < 0.04, 0.04, 0.015)
    a = rng.uniform(0, 2 * np.pi, n)
    points = np.stack([r * np.cos(a), y, r * np.sin(a)], 1)
    normals = np.stack([np.cos(a), 0 * a, np.sin(a)], 1)
    k = n // 6  # the bottom disc and the shoulder ring
    rr = np.sqrt(rng.uniform(0, 1, k)) * 0.04
    bottom = np.stack([rr * np.cos(a[:k]), np.full(k, -0.10), rr * np.sin(a[:k])], 1)
    rs = rng.uniform(0.015, 0.04, k)
    shoulder = np.stack([rs * np.cos(a[:k]), np.full(k, 0.04), rs * np.sin(a[:k])], 1)
    points = np.concatenate([points, bottom, shoulder])
    normals = np.concatenate([normals, np.tile([0, -1.0, 0], (k, 1)), np.tile([0, 1.0, 0], (k, 1))])
    return points, normals


def test_choose_end_turns_a_lying_bottle_onto_the_end_its_depth_shows():
    # camera looks along +z, the table is y = 0.3 m below it (its normal faces the camera)
    plane = TablePlane(np.array([0.0, -1.0, 0.0]), 0.3, 1.0)
    # object y along camera x (lying), object z up; the bottle's radius lifts its axis
    R_true = np.stack([np.cross([1.0, 0, 0], [0, -1.0, 0]), [1.0, 0, 0], [0, -1.0, 0]], 1)
    t_true = np.array([0.02, 0.26, 0.8])
    model, normals = _bottle()
    cam = model @ R_true.T + t_true
    seen = (normals @ R_true.T * -cam).sum(1) > 0  # faces the camera
    visible = cam[seen][::4]
    observed = visible + np.random.default_rng(1).normal(0, 0.001, visible.shape)  # depth noise
    recon = _bottle(500, seed=2)[0]  # another sample of the same shape, as a decoder gives
    wrong = axis_angle_to_matrix(plane.normal * np.pi) @ R_true  # the neck on the other side
    for start, turned in ((R_true, False), (wrong, True)):
        R, t, flipped = choose_end(recon, start, t_true + [0.005, 0, 0.004], observed, plane)
        assert flipped is turned
        assert _angle(R[:, 1], R_true[:, 1]) < 3.0  # the neck where the depth shows it
        assert _angle(R[:, 1], plane.normal) == pytest.approx(90.0, abs=1e-6)  # still lying
        assert np.linalg.norm(t - t_true) < 0.01


def test_lay_on_end_keeps_or_turns_the_end_it_is_told_and_refines_it():
    """What the estimator does with the end network's answer: the end it is given (or the
    other, a half turn about the table normal), refined by ICP and still lying."""
    plane = TablePlane(np.array([0.0, -1.0, 0.0]), 0.3, 1.0)
    R_true = np.stack([np.cross([1.0, 0, 0], [0, -1.0, 0]), [1.0, 0, 0], [0, -1.0, 0]], 1)
    t_true = np.array([0.02, 0.26, 0.8])
    model, normals = _bottle()
    cam = model @ R_true.T + t_true
    observed = cam[(normals @ R_true.T * -cam).sum(1) > 0][::4]
    recon = _bottle(500, seed=2)[0]
    wrong = axis_angle_to_matrix(plane.normal * np.pi) @ R_true
    start_t = t_true + [0.005, 0, 0.004]
    for start, turned, expected in ((R_true, False, R_true), (wrong, True, R_true)):
        R, t = lay_on_end(recon, start, start_t, observed, plane, turned)
        assert _angle(R[:, 1], expected[:, 1]) < 3.0
        assert _angle(R[:, 1], plane.normal) == pytest.approx(90.0, abs=1e-6)
        assert np.linalg.norm(t - t_true) < np.linalg.norm(start_t - t_true)  # ICP moved it
    # told the wrong end, it lies on the wrong end: the answer is obeyed, not second-guessed
    R, _ = lay_on_end(recon, R_true, start_t, observed, plane, True)
    assert _angle(R[:, 1], R_true[:, 1]) > 150.0


def _mug_body(n=3000, seed=0):
    """``(N, 3)`` points and outward normals of a handleless mug centred on its box: a
    cylinder 8 cm wide from y = -5 to 5 cm, open at the top, closed at the bottom."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 2 * np.pi, n)
    k = n // 4  # the bottom disc
    y = np.r_[rng.uniform(-0.05, 0.05, n - k), np.full(k, -0.05)]
    r = np.r_[np.full(n - k, 0.04), np.sqrt(rng.uniform(0, 1, k)) * 0.04]
    points = np.stack([r * np.cos(a), y, r * np.sin(a)], 1)
    normals = np.r_[
        np.stack([np.cos(a), 0 * a, np.sin(a)], 1)[: n - k], np.tile([0, -1.0, 0], (k, 1))
    ]
    return points, normals


def test_free_space_hand_case():
    K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    depth = np.full((80, 100), 1.0)
    depth[40, 60] = 0.0  # a pixel without depth
    recon = np.array(
        [
            [0.0, 0, -0.03],  # pixel (50, 40), 3 cm in front of the depth
            [0.0, 0, 0.02],  # behind it: 0
            [0.1, 0, -0.9],  # at z = 0.1: pixel (150, 40), outside the image, left out
            [0.0, 0.2, -0.5],  # pixel (50, 80), one row below the image, left out
            [0.0, 0.1, -0.5],  # pixel (50, 60), 50 cm in front: capped
            [0.05, 0, -0.5],  # pixel (60, 40), no depth there, left out
            [0.0, 0, -2.0],  # behind the camera, left out
        ]
    )
    t = np.array([0.0, 0, 1.0])
    assert free_space(recon, np.eye(3), t, depth, K) == pytest.approx(
        (0.03 + 0.0 + FREE_SPACE_CAP_M) / 3, rel=1e-9
    )
    # turning the points changes which pixel each lands on: the naive loop agrees
    R = axis_angle_to_matrix(np.array([0.0, 0.0, 0.3]))
    q = recon @ R.T + t
    want = []
    for x, y, z in q:
        u, v = round(100 * x / z + 50) if z > 0 else -1, round(100 * y / z + 40) if z > 0 else -1
        if z > 0 and 0 <= u < 100 and 0 <= v < 80 and depth[v, u] > 0:
            want.append(min(max(depth[v, u] - z, 0.0), FREE_SPACE_CAP_M))
    assert free_space(recon, R, t, depth, K) == pytest.approx(np.mean(want), rel=1e-9)
    assert free_space(recon[[2, 3]], np.eye(3), t, depth, K) == 0.0  # nothing projects


def _zbuffer(points: np.ndarray, K: np.ndarray, H: int, W: int) -> np.ndarray:
    """``(H, W)`` depth of the nearest of ``points`` (camera frame) per pixel, 0 elsewhere."""
    u = np.round(K[0, 0] * points[:, 0] / points[:, 2] + K[0, 2]).astype(int)
    v = np.round(K[1, 1] * points[:, 1] / points[:, 2] + K[1, 2]).astype(int)
    keep = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    depth = np.full(H * W, np.inf)
    np.minimum.at(depth, v[keep] * W + u[keep], points[keep, 2])
    depth[np.isinf(depth)] = 0.0
    return depth.reshape(H, W)


def _lying_mug_scene(axis):
    """A lying handleless mug whose axis is ``axis`` (camera frame, in the table plane's
    x-z), its depth image (a table 0.3 m below the camera behind it) and observed points."""
    z = np.array([0.0, -1.0, 0.0])  # up
    R_true = np.stack([np.cross(axis, z), axis, z], 1)
    t_true = np.array([0.02, 0.26, 0.8])
    K = SMALL.K
    dense = _mug_body(200_000, seed=3)[0] @ R_true.T + t_true
    table = np.stack(np.meshgrid(np.linspace(-0.4, 0.4, 400), 0.3, np.linspace(0.5, 1.5, 500)), -1)
    depth = _zbuffer(np.concatenate([dense, table.reshape(-1, 3)]), K, SMALL.height, SMALL.width)
    mug_pixels = _zbuffer(dense, K, SMALL.height, SMALL.width)
    mask = (mug_pixels > 0) & (np.abs(depth - mug_pixels) < 1e-9)
    v, u = np.nonzero(mask)
    z_obs = depth[v, u]
    observed = np.stack(
        [(u - K[0, 2]) * z_obs / K[0, 0], (v - K[1, 2]) * z_obs / K[1, 1], z_obs], 1
    )
    return R_true, t_true, depth, K, observed[::3]


@pytest.mark.parametrize("seen", ["bottom", "opening"])
def test_choose_mug_end_finds_the_end_the_depth_shows_and_keeps_the_handle_side(seen):
    # lying, its axis pointing right and away from the camera (the closed bottom is seen)
    # or towards it (the camera looks into the opening)
    axis = np.array([0.8, 0.0, 0.6]) * (1 if seen == "bottom" else -1)
    R_true, t_true, depth, K, observed = _lying_mug_scene(axis)
    recon = _mug_body(500, seed=2)[0]
    wrong = R_true @ np.diag([1.0, -1.0, -1.0])  # the open end where the bottom is
    for start, turned in ((R_true, False), (wrong, True)):
        R, flipped = choose_mug_end(recon, start, t_true, observed, depth, K)
        assert flipped is turned
        np.testing.assert_allclose(R, R_true, atol=1e-12)
        np.testing.assert_allclose(R[:, 0], start[:, 0], atol=1e-12)  # the handle's side kept
    if seen == "opening":  # the case free_space is for: the observed points alone fit
        # the bottom drawn where the camera looks into the mug a little better
        assert end_fit(recon, wrong, t_true, observed) < end_fit(recon, R_true, t_true, observed)
        assert free_space(recon, wrong, t_true, depth, K) > 0.005  # the bottom in the opening
        assert free_space(recon, R_true, t_true, depth, K) < 0.0005
