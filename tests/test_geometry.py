"""Rotations, similarity transforms, projection and alignment against naive references."""

import numpy as np
import pytest

from cass.errors import InputError
from cass.geometry.alignment import ransac_umeyama, umeyama
from cass.geometry.projection import (
    CAMERA_INTRINSICS,
    REAL_INTRINSICS,
    Intrinsics,
    backproject,
    backproject_mask,
    project,
)
from cass.geometry.rest_pose import tilt_from_table
from cass.geometry.rotations import (
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    matrix_to_quaternion,
    quaternion_to_matrix,
    random_rotations,
    rotation_about_y,
    rotation_angle,
)
from cass.geometry.transforms import compose_srt, decompose_srt, invert_srt, transform_points


def naive_quat_to_matrix(q):
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rodrigues(v):
    theta = np.linalg.norm(v)
    k = v / theta
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * Kx + (1 - np.cos(theta)) * Kx @ Kx


def test_quaternion_matches_textbook_formula_and_round_trips():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(10, 4))
    R = quaternion_to_matrix(q)
    for qi, Ri in zip(q, R, strict=True):
        np.testing.assert_allclose(Ri, naive_quat_to_matrix(qi), atol=1e-12)
    q2 = matrix_to_quaternion(R)
    assert (q2[:, 0] >= 0).all()
    np.testing.assert_allclose(quaternion_to_matrix(q2), R, atol=1e-12)


def test_axis_angle_matches_rodrigues_and_batches():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(2, 3, 3))
    R = axis_angle_to_matrix(v)
    assert R.shape == (2, 3, 3, 3)
    np.testing.assert_allclose(R[1, 2], rodrigues(v[1, 2]), atol=1e-12)
    back = matrix_to_axis_angle(R)
    np.testing.assert_allclose(axis_angle_to_matrix(back), R, atol=1e-12)


def test_rotation_about_y_hand_computed():
    R = rotation_about_y(np.pi / 2)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 0, -1], atol=1e-15)
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 1, 0], atol=1e-15)


def test_rotation_angle_known_values_and_clipping():
    R = rotation_about_y(np.array([0.0, 0.3, np.pi]))
    np.testing.assert_allclose(rotation_angle(R, np.eye(3)), [0, 0.3, np.pi], atol=1e-7)
    # a slightly non-orthonormal identity would give cos > 1 without the clip
    assert rotation_angle(np.eye(3) * (1 + 1e-9), np.eye(3)) == 0.0


def test_random_rotations_are_proper():
    R = random_rotations(50, np.random.default_rng(2))
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.tile(np.eye(3), (50, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_srt_compose_decompose_invert():
    rng = np.random.default_rng(3)
    R = random_rotations(4, rng)
    s = rng.uniform(0.1, 2, 4)
    t = rng.normal(size=(4, 3))
    T = compose_srt(s, R, t)
    s2, R2, t2 = decompose_srt(T)
    np.testing.assert_allclose(s2, s)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t)
    np.testing.assert_allclose(invert_srt(T), np.linalg.inv(T), atol=1e-12)
    p = rng.normal(size=(4, 7, 3))
    naive = np.stack([(Ti @ np.c_[pi, np.ones(7)].T).T[:, :3] for Ti, pi in zip(T, p, strict=True)])
    np.testing.assert_allclose(transform_points(T, p), naive, atol=1e-12)


def test_project_backproject_round_trip_hand_case():
    K = CAMERA_INTRINSICS.K
    # the principal point sees the optical axis
    np.testing.assert_allclose(project(np.array([[0, 0, 2.0]]), K), [[319.5, 239.5]])
    np.testing.assert_allclose(
        project(np.array([[0.1, -0.2, 1.0]]), K), [[319.5 + 57.75, 239.5 - 115.5]]
    )
    depth = np.zeros((480, 640))
    depth[100, 200] = 1.5
    depth[300, 10] = 0.7
    pts, pix = backproject(depth, K)
    assert pix.tolist() == [[100, 200], [300, 10]]
    np.testing.assert_allclose(project(pts, K), pix[:, ::-1].astype(float), atol=1e-9)
    np.testing.assert_allclose(pts[:, 2], [1.5, 0.7])


def test_backproject_mask_is_backproject_of_the_mask():
    rng = np.random.default_rng(4)
    K = CAMERA_INTRINSICS.K
    depth = rng.uniform(0.3, 2.0, (480, 640))
    depth[rng.random((480, 640)) < 0.1] = 0.0
    depth[rng.random((480, 640)) < 0.05] = np.nan
    for _ in range(5):
        mask = np.zeros((480, 640), bool)
        y, x = rng.integers(0, 400), rng.integers(0, 560)
        mask[y : y + rng.integers(1, 80), x : x + rng.integers(1, 80)] = True
        mask &= rng.random(mask.shape) < 0.7
        want, want_pix = backproject(depth, K, mask)
        got, got_pix = backproject_mask(depth, K, mask)
        np.testing.assert_array_equal(got_pix, want_pix)
        np.testing.assert_array_equal(got, want)
    empty, empty_pix = backproject_mask(depth, K, np.zeros((480, 640), bool))
    assert empty.shape == (0, 3) and empty_pix.shape == (0, 2)


def test_intrinsics_parse():
    assert Intrinsics.parse("real") == REAL_INTRINSICS
    k = Intrinsics.parse("600,601,320.5,240", 800, 600)
    assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height) == (600, 601, 320.5, 240, 800, 600)
    with pytest.raises(InputError, match="fx,fy,cx,cy"):
        Intrinsics.parse("600,601")
    with pytest.raises(InputError, match="positive"):
        Intrinsics.parse("-1,1,1,1")


def test_umeyama_recovers_similarity_exactly():
    rng = np.random.default_rng(4)
    src = rng.normal(size=(30, 3))
    R = random_rotations(1, rng)[0]
    dst = 0.37 * src @ R.T + [0.1, -0.2, 0.8]
    s, R2, t = umeyama(src, dst)
    assert s == pytest.approx(0.37)
    np.testing.assert_allclose(R2, R, atol=1e-10)
    np.testing.assert_allclose(t, [0.1, -0.2, 0.8], atol=1e-10)


def test_umeyama_never_returns_a_reflection():
    rng = np.random.default_rng(5)
    src = rng.normal(size=(20, 3))
    dst = src * [1, 1, -1]  # a mirror image: the best proper rotation, not the reflection
    _, R, _ = umeyama(src, dst)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_ransac_umeyama_ignores_outliers():
    rng = np.random.default_rng(6)
    src = rng.uniform(-0.5, 0.5, size=(400, 3))
    R = random_rotations(1, rng)[0]
    dst = 0.2 * src @ R.T + [0.0, 0.1, 0.9]
    outliers = rng.random(400) < 0.3
    away = rng.normal(size=(outliers.sum(), 3))
    dst[outliers] += (
        away
        / np.linalg.norm(away, axis=1, keepdims=True)
        * rng.uniform(0.1, 0.3, (outliers.sum(), 1))
    )  # all beyond the NOCS threshold (0.1 x diameter x scale = 3.5 cm)
    fit = ransac_umeyama(src, dst, np.random.default_rng(0))
    assert fit.scale == pytest.approx(0.2, rel=1e-9)
    np.testing.assert_allclose(fit.R, R, atol=1e-9)
    np.testing.assert_array_equal(fit.inliers, ~outliers)


def _about_x(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def test_table_normal_from_categories_that_never_lie_or_from_agreeing_axes():
    table = _about_x(-40.0)
    upright = table @ rotation_about_y(0.8)
    lying = [table @ rotation_about_y(a) @ _about_x(90.0) for a in (0.3, 1.4, 2.9)]
    # one standing and one lying object: ambiguous by rotations alone (the first wins) ...
    np.testing.assert_allclose(tilt_from_table(np.stack([lying[0], upright])), [0, 90], atol=1e-6)
    # ... told apart by a category that never lies (a bowl): the old median gave 45 and 45
    both = np.stack([lying[0], upright])
    np.testing.assert_allclose(tilt_from_table(both, [6, 2]), [90, 0], atol=1e-6)
    # a frame where all lie: the normal is the cross product of two of their axes
    np.testing.assert_allclose(tilt_from_table(np.stack(lying)), [90, 90, 90], atol=1e-6)
    np.testing.assert_allclose(tilt_from_table(np.stack(lying[:2])), [90, 90], atol=1e-6)
    # half lying, half standing (mugs only): the standing pair agrees, with the lying pair
    R = np.stack([lying[0], upright, lying[1], table @ rotation_about_y(2.0)])
    np.testing.assert_allclose(tilt_from_table(R, [6, 6, 6, 6]), [90, 0, 90, 0], atol=1e-6)
    # a lying axis that happens to be perpendicular to the other lying one agrees with as
    # many axes as the standing one; the two standing ones, parallel, win the tie
    across = table @ rotation_about_y(0.3 + np.pi / 2) @ _about_x(90.0)
    R = np.stack([lying[0], across, upright, table @ rotation_about_y(2.0)])
    np.testing.assert_allclose(tilt_from_table(R), [90, 90, 0, 0], atol=1e-6)


def test_tilt_from_table_hand_case():
    table = _about_x(-40.0)  # a camera looking down at the table: normal (0, cos 40, -sin 40)
    upright = [table @ rotation_about_y(a) for a in (0.3, 1.7, 4.0)]
    tilted = table @ _about_x(30.0)
    lying = table @ _about_x(90.0) @ rotation_about_y(0.5)
    upside_down = 0.25 * table @ _about_x(180.0)  # a NOCS sR: the scale must not matter
    R = np.stack([*upright, tilted, lying, upside_down])
    np.testing.assert_allclose(tilt_from_table(R), [0, 0, 0, 30, 90, 0], atol=1e-6)
    assert tilt_from_table(np.zeros((0, 3, 3))).shape == (0,)
    with pytest.raises(ValueError, match=r"\(N, 3, 3\)"):
        tilt_from_table(np.eye(3))
