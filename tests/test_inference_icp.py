"""Robust ICP refinement (cass.inference.icp): accuracy from partial views, outliers,
scale, guard rails, and the small solvers it is built from."""

from __future__ import annotations

import numpy as np
import pytest

from cass.errors import InputError
from cass.geometry.alignment import umeyama
from cass.geometry.rotations import axis_angle_to_matrix, rotation_angle
from cass.inference.icp import (
    IcpModel,
    IcpResult,
    _smallest_eigenvector,
    estimate_normals,
    refine_pose,
    weighted_umeyama,
)

SEMI_AXES = np.array([0.09, 0.065, 0.05])  # metres: an 18 x 13 x 10 cm object


def lumpy(n: int, rng: np.random.Generator, seed: int) -> np.ndarray:
    """``(n, 3)`` random points on a non-symmetric closed surface: an ellipsoid with eight
    bumps whose placement depends on ``seed`` only (so two calls sample one surface)."""
    g = np.random.default_rng(seed)
    centres = g.normal(size=(8, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    amps = g.uniform(0.2, 0.45, 8)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = 1 + (amps * np.exp(-((d[:, None, :] - centres) ** 2).sum(-1) / 0.15)).sum(1)
    return d * r[:, None] * SEMI_AXES


def scene(seed, *, size=1.0, outliers=0.0, noise=0.001, n_obs=500, deg=8.0, cm=2.0):
    """A 500-point reconstruction, a perturbed pose and a partial view (object-frame x > 0)
    of the true surface, scaled by ``size``, with noise and uniform background outliers.

    Returns:
        recon (500, 3), true R, true t, observed (n_obs, 3), initial R, initial t.
    """
    rng = np.random.default_rng(seed)
    recon = lumpy(500, rng, seed)
    dense = lumpy(20000, rng, seed)  # the true surface, sampled independently of recon
    visible = dense[dense[:, 0] > 0]
    n_out = int(round(outliers * n_obs))
    obs_obj = size * visible[rng.choice(len(visible), n_obs - n_out, replace=False)]
    R_true = axis_angle_to_matrix(rng.normal(size=3))
    t_true = np.array([0.05, -0.02, 0.8])
    obs = obs_obj @ R_true.T + t_true + rng.normal(scale=noise, size=obs_obj.shape)
    obs = np.vstack([obs, t_true + rng.uniform(-0.2, 0.2, size=(n_out, 3))])
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    R0 = axis_angle_to_matrix(np.deg2rad(deg) * axis) @ R_true
    shift = rng.normal(size=3)
    t0 = t_true + cm / 100 * shift / np.linalg.norm(shift)
    return recon, R_true, t_true, obs, R0, t0


def errors(res: IcpResult, R_true, t_true) -> tuple[float, float]:
    """Rotation error (degrees) and translation error (mm)."""
    return float(np.rad2deg(rotation_angle(res.R, R_true))), 1000 * float(
        np.linalg.norm(res.t - t_true)
    )


@pytest.mark.parametrize("seed", range(5))
def test_recovers_small_perturbation_from_partial_view(seed):
    recon, R_true, t_true, obs, R0, t0 = scene(seed)
    res = refine_pose(recon, R0, t0, obs)
    rot, trans = errors(res, R_true, t_true)
    assert res.changed and res.scale == 1.0
    assert rot < 1.0 and trans < 2.0, (rot, trans)
    assert res.rmse_after < res.rmse_before
    assert res.inlier_fraction > 0.85
    assert 1 <= res.iterations < 30  # converged before the cap


@pytest.mark.parametrize("seed", range(5))
def test_recovers_with_twenty_percent_outliers(seed):
    recon, R_true, t_true, obs, R0, t0 = scene(seed, outliers=0.2)
    res = refine_pose(recon, R0, t0, obs)
    rot, trans = errors(res, R_true, t_true)
    assert res.changed
    # measured: at most 0.92 degrees / 0.8 mm over these seeds (clean views: 0.66 / 0.7)
    assert rot < 1.25 and trans < 2.0, (rot, trans)
    assert 0.7 < res.inlier_fraction < 0.9  # about the 80 % true points


@pytest.mark.parametrize("seed", range(3))
def test_scale_true_recovers_scale(seed):
    recon, R_true, t_true, obs, R0, t0 = scene(seed, size=1.15)
    res = refine_pose(recon, R0, t0, obs, scale=True)
    rot, trans = errors(res, R_true, t_true)
    assert res.changed
    assert abs(res.scale - 1.15) < 0.015, res.scale
    assert rot < 1.0 and trans < 2.0, (rot, trans)
    # the pose property carries the scale
    np.testing.assert_allclose(res.pose[:3, :3], res.scale * res.R)


def test_scale_is_clamped():
    recon, _, _, obs, R0, t0 = scene(0, size=1.7)
    res = refine_pose(recon, R0, t0, obs, scale=True, scale_range=(0.7, 1.4))
    assert res.scale <= 1.4


@pytest.mark.parametrize("method", ["plane", "point"])
def test_scale_false_never_changes_scale(method):
    recon, _, _, obs, R0, t0 = scene(1, size=1.15)
    res = refine_pose(recon, R0, t0, obs, scale=False, method=method)
    assert res.scale == 1.0
    assert abs(np.linalg.det(res.R) - 1) < 1e-9


def test_hopeless_far_away_keeps_input():
    recon, _, _, obs, R0, t0 = scene(2)
    res = refine_pose(recon, R0, t0, obs + np.array([0.0, 0.0, 1.0]))
    assert not res.changed
    np.testing.assert_array_equal(res.R, R0)
    np.testing.assert_array_equal(res.t, t0)
    assert res.scale == 1.0 and res.iterations == 0


def test_too_few_points_keeps_input():
    recon, _, _, obs, R0, t0 = scene(3)
    res = refine_pose(recon, R0, t0, obs[:10], scale=True)
    assert not res.changed and res.iterations == 0
    np.testing.assert_array_equal(res.R, R0)
    np.testing.assert_array_equal(res.t, t0)
    assert np.isnan(res.rmse_before)


def test_background_only_keeps_input():
    """Points of a far wall, none on the object: nothing to align to."""
    recon, _, _, _, R0, t0 = scene(4)
    rng = np.random.default_rng(0)
    wall = np.column_stack([rng.uniform(-1, 1, 400), rng.uniform(-1, 1, 400), np.full(400, 2.5)])
    res = refine_pose(recon, R0, t0, wall)
    assert not res.changed
    np.testing.assert_array_equal(res.R, R0)


def test_input_never_worse_when_already_aligned():
    recon, R_true, t_true, obs, _, _ = scene(0)
    res = refine_pose(recon, R_true, t_true, obs)
    rot, trans = errors(res, R_true, t_true)
    assert rot < 1.0 and trans < 2.0
    assert res.rmse_after <= res.rmse_before


def test_symmetric_object_keeps_axis_and_centre():
    """A cylinder (symmetric about y): its axis and centre are recovered, the spin is free."""
    rng = np.random.default_rng(7)

    def cylinder(n):
        a = rng.uniform(0, 2 * np.pi, n)
        side = np.column_stack([0.04 * np.cos(a), rng.uniform(-0.06, 0.06, n), 0.04 * np.sin(a)])
        r = 0.04 * np.sqrt(rng.uniform(0, 1, n // 4))
        b = rng.uniform(0, 2 * np.pi, n // 4)
        cap = np.column_stack([r * np.cos(b), np.full(n // 4, 0.06), r * np.sin(b)])
        return np.vstack([side, cap])

    recon, dense = cylinder(400), cylinder(20000)
    visible = dense[dense[:, 2] > 0]  # the half facing the camera (-z of the camera)
    R_true = axis_angle_to_matrix(np.array([np.pi - 0.5, 0.0, 0.0]))  # seen from above
    t_true = np.array([0.0, 0.05, 0.7])
    obs = visible[rng.choice(len(visible), 500, replace=False)] @ R_true.T + t_true
    obs += rng.normal(scale=0.001, size=obs.shape)
    R0 = axis_angle_to_matrix(np.deg2rad(6) * np.array([0.6, 0.0, 0.8])) @ R_true
    res = refine_pose(recon, R0, t_true + np.array([0.01, -0.01, 0.01]), obs)
    axis_err = np.rad2deg(np.arccos(np.clip((res.R[:, 1] * R_true[:, 1]).sum(), -1, 1)))
    assert res.changed
    assert axis_err < 1.0
    assert np.linalg.norm(res.t - t_true) < 0.002


def test_point_method_is_weaker_but_improves():
    recon, R_true, t_true, obs, R0, t0 = scene(0, deg=12, cm=3)
    point = refine_pose(recon, R0, t0, obs, method="point", iterations=60)
    plane = refine_pose(recon, R0, t0, obs, method="plane")
    assert point.changed and point.rmse_after < point.rmse_before
    assert errors(point, R_true, t_true)[1] < 30.0  # from 30 mm
    assert errors(plane, R_true, t_true)[0] < errors(point, R_true, t_true)[0]


def test_weighted_umeyama_hand_case():
    """Unit points turned 90 degrees about z, doubled, shifted; a zero-weight outlier."""
    src = np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0], [5, 5, 5]])
    Rz = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    dst = 2 * src @ Rz.T + np.array([1.0, 2, 3])
    dst[4] = [-40, 7, 0]  # outlier
    w = np.array([1.0, 1, 1, 1, 0])
    s, R, t = weighted_umeyama(src, dst, w, scale=True)
    assert s == pytest.approx(2.0)
    np.testing.assert_allclose(R, Rz, atol=1e-12)
    np.testing.assert_allclose(t, [1, 2, 3], atol=1e-12)
    # rigid: the rotation is the same, t = weighted mean of dst - R @ weighted mean of src
    s1, R1, t1 = weighted_umeyama(src, dst, w, scale=False)
    assert s1 == 1.0
    np.testing.assert_allclose(R1, Rz, atol=1e-12)
    mu_s, mu_d = src[:4].mean(0), dst[:4].mean(0)
    np.testing.assert_allclose(t1, mu_d - Rz @ mu_s, atol=1e-12)
    # clamped scale: translation solved for the clamped value
    s2, _, t2 = weighted_umeyama(src, dst, w, scale=True, scale_range=(0.5, 1.5))
    assert s2 == 1.5
    np.testing.assert_allclose(t2, mu_d - 1.5 * Rz @ mu_s, atol=1e-12)


def test_weighted_umeyama_matches_library_umeyama():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(50, 3))
    dst = 1.3 * src @ axis_angle_to_matrix(rng.normal(size=3)).T + rng.normal(size=3)
    dst += rng.normal(scale=0.05, size=dst.shape)
    w = rng.uniform(0, 1, 50)
    s, R, t = weighted_umeyama(src, dst, w, scale=True)
    s_ref, R_ref, t_ref = umeyama(src, dst, w)
    assert s == pytest.approx(float(s_ref), rel=1e-10)
    np.testing.assert_allclose(R, R_ref, atol=1e-10)
    np.testing.assert_allclose(t, t_ref, atol=1e-10)


def test_normals_of_a_plane_and_closed_form_eigenvectors():
    rng = np.random.default_rng(4)
    uv = rng.uniform(-0.1, 0.1, size=(300, 2))
    n_true = np.array([1.0, 2.0, 2.0]) / 3
    e1 = np.cross(n_true, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n_true, e1)
    pts = uv[:, :1] * e1 + uv[:, 1:] * e2 + rng.normal(scale=1e-4, size=(300, 1)) * n_true
    normals = estimate_normals(pts)
    assert np.abs(normals @ n_true).min() > 0.98
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)

    A = rng.normal(size=(200, 3, 3))
    A = A @ np.swapaxes(A, 1, 2)
    A[0] = np.eye(3)  # degenerate: any unit vector will do
    A[1] = np.diag([3.0, 2.0, 1.0])
    v = _smallest_eigenvector(
        A[:, 0, 0], A[:, 1, 1], A[:, 2, 2], A[:, 0, 1], A[:, 0, 2], A[:, 1, 2]
    )
    _, vecs = np.linalg.eigh(A[2:])
    np.testing.assert_allclose(np.abs((v[2:] * vecs[:, :, 0]).sum(1)), 1.0, atol=1e-8)
    np.testing.assert_allclose(np.abs(v[1]), [0, 0, 1], atol=1e-12)
    assert np.linalg.norm(v[0]) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(recon=np.zeros((5, 2))), "recon"),
        (dict(R=np.eye(4)), "R"),
        (dict(t=np.zeros(2)), "t"),
        (dict(observed=np.full((40, 3), np.nan)), "observed"),
        (dict(method="nearest"), "method"),
        (dict(scale_range=(1.2, 1.5)), "scale_range"),
        (dict(iterations=-1), "iterations"),
        (dict(max_distance=0.0), "max_distance"),
        (dict(lock_weak=1.0), "lock_weak"),
    ],
)
def test_bad_arguments_name_the_argument(kwargs, name):
    recon, _, _, obs, R0, t0 = scene(0)
    args = dict(recon=recon, R=R0, t=t0, observed=obs)
    args.update(kwargs)
    with pytest.raises(InputError, match=name):
        refine_pose(args.pop("recon"), args.pop("R"), args.pop("t"), args.pop("observed"), **args)


def _hinge(n, rng):
    """``(n, 3)`` points on two 30 cm wide planes meeting along the x axis (a laptop's base,
    y = 0, z in [0, 0.2], and its lid, leaning back at 110 degrees): nothing but their far
    edges says where the pair sits along x."""
    x = rng.uniform(-0.15, 0.15, n)
    u = rng.uniform(0.0, 0.2, n)
    lid = rng.random(n) < 0.5
    a = np.radians(110.0)
    y = np.where(lid, u * np.sin(a), 0.0)
    z = np.where(lid, u * np.cos(a), u)
    return np.stack([x, y, z], 1)


def test_lock_weak_keeps_the_translation_along_a_hinge_and_still_turns():
    rng = np.random.default_rng(0)
    recon = _hinge(500, rng)
    R_true = axis_angle_to_matrix(np.array([0.3, -0.5, 0.2]))
    t_true = np.array([0.0, 0.05, 0.9])
    observed = _hinge(3000, rng)[::3] @ R_true.T + t_true
    observed += rng.normal(0, 0.001, observed.shape)
    hinge = R_true[:, 0]
    R0 = axis_angle_to_matrix(np.radians(4.0) * np.array([0.0, 0.6, 0.8])) @ R_true
    t0 = t_true + 0.01 * np.array([0.3, -0.2, 0.5]) + 0.02 * hinge
    locked = refine_pose(recon, R0, t0, observed, lock_weak=0.25)
    assert locked.changed
    assert np.degrees(rotation_angle(locked.R, R_true)) < 1.0  # the turn is corrected
    assert abs((locked.t - t0) @ hinge) < 2e-3  # ... but not the slide along the hinge
    off = locked.t - t_true
    assert np.linalg.norm(off - (off @ hinge) * hinge) < 3e-3  # across it, t is corrected


def test_lock_weak_changes_nothing_where_every_direction_is_constrained():
    recon, R_true, t_true, obs, R0, t0 = scene(1)
    free = refine_pose(recon, R0, t0, obs)
    locked = refine_pose(recon, R0, t0, obs, lock_weak=0.05)
    np.testing.assert_allclose(locked.R, free.R, atol=1e-12)
    np.testing.assert_allclose(locked.t, free.t, atol=1e-12)


@pytest.mark.parametrize("method", ["plane", "point"])
def test_a_model_built_once_gives_the_same_alignments(method):
    recon, _, _, obs, R0, t0 = scene(11)
    model = IcpModel(recon, method)
    for shift in (0.0, 0.01):  # two alignments on one model
        a = refine_pose(recon, R0, t0 + shift, obs, method=method)
        b = refine_pose(recon, R0, t0 + shift, obs, method=method, model=model)
        np.testing.assert_array_equal(a.R, b.R)
        np.testing.assert_array_equal(a.t, b.t)
    with pytest.raises(InputError, match="model"):
        refine_pose(recon[:-1], R0, t0, obs, method=method, model=model)
    other = "point" if method == "plane" else "plane"
    with pytest.raises(InputError, match="model"):
        refine_pose(recon, R0, t0, obs, method=other, model=model)
