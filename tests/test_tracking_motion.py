"""The constant-velocity motion model's rigid-motion helpers against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from cass.geometry.rotations import axis_angle_to_matrix, random_rotations
from cass.tracking.motion import apply_own, blend, own_motion, pose


def test_blend_is_slerp_and_linear_translation():
    rng = np.random.default_rng(3)
    for R0, R1 in random_rotations(20, rng).reshape(10, 2, 3, 3):
        A, B = pose(R0, rng.normal(size=3)), pose(R1, rng.normal(size=3))
        for w in (0.0, 0.3, 1.0):
            ref = Slerp([0.0, 1.0], Rotation.from_matrix([R0, R1]))([w]).as_matrix()[0]
            M = blend(A, B, w)
            np.testing.assert_allclose(M[:3, :3], ref, atol=1e-9)
            np.testing.assert_allclose(M[:3, 3], (1 - w) * A[:3, 3] + w * B[:3, 3])
            np.testing.assert_array_equal(M[3], [0, 0, 0, 1])


def test_blend_halfway_about_one_axis():
    quarter = pose(axis_angle_to_matrix(np.array([0.0, 0.0, np.pi / 2])), np.zeros(3))
    half = blend(np.eye(4), quarter, 0.5)
    c = np.cos(np.pi / 4)
    np.testing.assert_allclose(half[:3, :3], [[c, -c, 0], [c, c, 0], [0, 0, 1]], atol=1e-12)


def test_own_motion_turns_about_the_centre():
    T_old = pose(np.eye(3), np.array([0.1, 0.0, 0.5]))
    R = axis_angle_to_matrix(np.array([0.0, 0.3, 0.0]))
    T_new = pose(R, np.array([0.12, 0.0, 0.5]))
    V = own_motion(T_new, T_old)
    np.testing.assert_allclose(V[:3, 3], [0.02, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(apply_own(V, T_old), T_new, atol=1e-12)
    assert apply_own(np.eye(4), T_old) == pytest.approx(T_old)
