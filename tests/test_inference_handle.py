"""A mug's turn about its axis from the handle in its depth points: circle fit and turn."""

import numpy as np
import pytest

from cass.geometry.rotations import axis_angle_to_matrix
from cass.inference.handle import HANDLE_MAX_TURN_DEG, _circumcircles, face_handle, fit_circle

AXIS_X = -0.015  # the body's axis in the object frame: the box reaches further on the +x side
RADIUS = 0.04


def _angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(A.T @ B) - 1) / 2, -1, 1))))


def _mug(n_body: int = 1500, n_handle: int = 300, seed: int = 0):
    """Object-frame points and outward normals of a mug: a cylinder about ``x = AXIS_X``
    and a handle arc on +x. Returns ``(points, normals, is_handle)``."""
    rng = np.random.default_rng(seed)
    th = rng.uniform(0, 2 * np.pi, n_body)
    y = rng.uniform(-0.05, 0.05, n_body)
    body = np.c_[AXIS_X + RADIUS * np.cos(th), y, RADIUS * np.sin(th)]
    body_n = np.c_[np.cos(th), np.zeros(n_body), np.sin(th)]
    a = rng.uniform(-np.pi / 2, np.pi / 2, n_handle)  # a C-shaped handle in the x-y plane
    handle = np.c_[
        AXIS_X + RADIUS + 0.025 * np.cos(a), 0.03 * np.sin(a), rng.normal(0, 0.002, n_handle)
    ]
    handle_n = np.c_[np.cos(a), np.sin(a), np.zeros(n_handle)]
    points = np.r_[body, handle]
    return points, np.r_[body_n, handle_n], np.r_[np.zeros(n_body, bool), np.ones(n_handle, bool)]


def _scene(handle_yaw_deg: float):
    """A mug standing in front of the camera with its handle turned ``handle_yaw_deg``
    from the camera's right towards the camera. Returns ``(recon, R, t, observed,
    observed_without_handle)``."""
    up = np.array([0.0, -1.0, 0.0])  # camera y points down
    a = np.radians(handle_yaw_deg)
    x = np.array([np.cos(a), 0.0, -np.sin(a)])
    R = np.c_[x, up, np.cross(x, up)]
    t = np.array([0.02, 0.05, 0.6])
    recon, normals, is_handle = _mug()
    cam = recon @ R.T + t
    seen = np.einsum("ij,ij->i", normals @ R.T, -cam) > 0  # faces the camera at the origin
    return recon, R, t, cam[seen], cam[seen & ~is_handle]


def test_circumcircles_hand_cases():
    triples = np.array(
        [[[1, 0], [0, 1], [-1, 0]], [[2, 3], [4, 3], [2, 5]], [[0, 0], [1, 1], [2, 2]]]
    )
    centres, radii = _circumcircles(triples.astype(float))
    np.testing.assert_allclose(centres[:2], [[0, 0], [3, 4]], atol=1e-12)
    np.testing.assert_allclose(radii[:2], [1, np.sqrt(2)], atol=1e-12)
    assert not np.isfinite(radii[2])  # collinear: no circle


def test_fit_circle_is_exact_on_an_arc_and_ignores_points_off_it():
    th = np.linspace(0, np.pi, 200)  # half a circle, as a camera sees a cylinder
    centre, r = np.array([0.3, -0.2]), 0.04
    arc = centre + r * np.c_[np.cos(th), np.sin(th)]
    c, radius = fit_circle(arc)
    np.testing.assert_allclose(c, centre, atol=1e-9)
    assert radius == pytest.approx(r, abs=1e-9)
    stray = centre + np.array([0.07, 0.0]) + np.random.default_rng(1).normal(0, 0.004, (40, 2))
    c, radius = fit_circle(np.r_[arc, stray])
    np.testing.assert_allclose(c, centre, atol=1e-6)
    assert radius == pytest.approx(r, abs=1e-6)


@pytest.mark.parametrize("lying", [False, True])
@pytest.mark.parametrize("yaw_off", [-30.0, -8.0, 12.0, 35.0])
def test_face_handle_turns_a_mug_onto_the_handle_about_its_own_axis(yaw_off, lying):
    recon, R_true, t_true, observed, _ = _scene(handle_yaw_deg=40.0)
    if lying:  # the same view turned a quarter about the optical axis: the mug on its side
        quarter = axis_angle_to_matrix(np.array([0.0, 0.0, np.pi / 2]))
        R_true, t_true, observed = quarter @ R_true, quarter @ t_true, observed @ quarter.T
    up = R_true[:, 1]
    R_net = axis_angle_to_matrix(up * np.radians(yaw_off)) @ R_true
    R, t, turned = face_handle(recon, R_net, t_true, observed)
    assert turned
    assert _angle_deg(R, R_true) < 2.0
    np.testing.assert_allclose(R[:, 1], up, atol=1e-12)  # the axis kept
    axis = np.array([AXIS_X, 0.0, 0.0])
    # the body's axis stays where the network put it
    np.testing.assert_allclose(R @ axis + t, R_net @ axis + t_true, atol=1e-3)


def test_face_handle_leaves_a_mug_alone_without_a_believable_handle():
    recon, R_true, t_true, observed, no_handle = _scene(handle_yaw_deg=40.0)
    up = R_true[:, 1]
    R_net = axis_angle_to_matrix(up * np.radians(20.0)) @ R_true
    # the handle hidden (only the body's points)
    R, t, turned = face_handle(recon, R_net, t_true, no_handle)
    assert not turned and np.array_equal(R, R_net) and np.array_equal(t, t_true)
    # a handle further from the network's yaw than the turn allowed: more likely not one
    far = axis_angle_to_matrix(up * np.radians(HANDLE_MAX_TURN_DEG + 20.0)) @ R_true
    R, t, turned = face_handle(recon, far, t_true, observed)
    assert not turned and np.array_equal(R, far)
    # a mask that leaks onto the table beside the mug: points beyond the circle, but low
    rng = np.random.default_rng(2)
    side = np.c_[rng.uniform(0.06, 0.08, 60), np.full(60, -0.05), rng.uniform(-0.01, 0.01, 60)]
    leak = side @ R_net.T + t_true
    R, t, turned = face_handle(recon, R_net, t_true, np.r_[no_handle, leak])
    assert not turned
    # too few points to tell
    R, t, turned = face_handle(recon, R_net, t_true, observed[:10])
    assert not turned
