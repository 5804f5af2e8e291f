"""Losses against naive references: Chamfer, box, KL, pose (ADD / ADD-S), rotation outputs."""

import math

import numpy as np
import pytest
import torch

from cass.errors import InputError
from cass.geometry.rotations import quaternion_to_matrix as np_quaternion_to_matrix
from cass.losses import (
    box_extent_loss,
    chamfer_distance,
    kl_divergence,
    pose_loss,
    quaternion_to_matrix,
    rotation_6d_to_matrix,
    rotation_loss,
    squared_distances,
    view_canonical_flip,
)


def naive_chamfer(x, y):
    """Double loop over the points of one pair of clouds (N, 3), (M, 3) -> scalar."""
    a = torch.stack([torch.stack([((xi - yj) ** 2).sum() for yj in y]).min() for xi in x])
    b = torch.stack([torch.stack([((xi - yj) ** 2).sum() for xi in x]).min() for yj in y])
    return a.mean() + b.mean()


def rot_y(theta, dtype=torch.float64):
    c, s = math.cos(theta), math.sin(theta)
    return torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=dtype)


def random_rotations(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    return quaternion_to_matrix(torch.randn(n, 4, generator=g, dtype=torch.float64))


def cylinder(radius=0.05, height=0.1, rings=5, per_ring=24):
    """Points on rings of a cylinder about y, evenly spaced: invariant to turns of 2pi/per_ring."""
    pts = []
    for h in torch.linspace(-height / 2, height / 2, rings, dtype=torch.float64):
        for k in range(per_ring):
            a = 2 * math.pi * k / per_ring
            pts.append([radius * math.cos(a), float(h), radius * math.sin(a)])
    return torch.tensor(pts, dtype=torch.float64)


# ------------------------------------------------------------------ Chamfer


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_chamfer_matches_naive_values_and_gradients(dtype):
    g = torch.Generator().manual_seed(0)
    x = (0.1 * torch.randn(3, 7, 3, generator=g)).to(dtype).requires_grad_()
    y = (0.1 * torch.randn(3, 5, 3, generator=g)).to(dtype).requires_grad_()
    fast = chamfer_distance(x, y)
    assert fast.shape == (3,) and fast.dtype == dtype
    slow = torch.stack([naive_chamfer(x[b], y[b]) for b in range(3)])
    tol = 1e-6 if dtype == torch.float32 else 1e-12
    torch.testing.assert_close(fast, slow, atol=tol, rtol=1e-5)
    gx_fast, gy_fast = torch.autograd.grad(fast.sum(), (x, y))
    gx_slow, gy_slow = torch.autograd.grad(slow.sum(), (x, y))
    torch.testing.assert_close(gx_fast, gx_slow, atol=1e-5 if tol > 1e-9 else 1e-10, rtol=1e-4)
    torch.testing.assert_close(gy_fast, gy_slow, atol=1e-5 if tol > 1e-9 else 1e-10, rtol=1e-4)


def test_chamfer_gradcheck_float64():
    g = torch.Generator().manual_seed(1)
    x = torch.randn(2, 4, 3, generator=g, dtype=torch.float64, requires_grad=True)
    y = torch.randn(2, 6, 3, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(chamfer_distance, (x, y))


def test_chamfer_zero_for_identical_clouds_and_finite_gradient():
    x = (0.1 * torch.randn(2, 50, 3)).requires_grad_()
    d = chamfer_distance(x, x.detach().clone())
    torch.testing.assert_close(d, torch.zeros(2), atol=1e-7, rtol=0)
    (g,) = torch.autograd.grad(d.sum(), x)
    assert torch.isfinite(g).all()


def test_chamfer_hand_computed_and_asymmetric_sizes():
    x = torch.tensor([[[0.0, 0, 0], [1.0, 0, 0]]])
    y = torch.tensor([[[0.0, 0, 0]]])
    # x->y: (0 + 1) / 2; y->x: 0
    torch.testing.assert_close(chamfer_distance(x, y), torch.tensor([0.5]))


def test_squared_distances_never_negative():
    x = 100.0 + 1e-3 * torch.randn(1, 64, 3)  # large coordinates: cancellation in |x|^2+|y|^2-2xy
    d2 = squared_distances(x, x)
    assert (d2 >= 0).all()


def test_chamfer_rejects_bad_shapes_with_the_shapes_in_the_message():
    with pytest.raises(InputError, match=r"\(2, 5, 2\)"):
        chamfer_distance(torch.zeros(2, 5, 2), torch.zeros(2, 5, 3))
    with pytest.raises(InputError, match="same B"):
        chamfer_distance(torch.zeros(2, 5, 3), torch.zeros(3, 5, 3))


def test_chamfer_computes_in_float32_under_autocast():
    x, y = torch.randn(2, 10, 3), torch.randn(2, 12, 3)
    ref = chamfer_distance(x, y)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = chamfer_distance(x.bfloat16(), y.bfloat16())
    assert out.dtype == torch.float32
    torch.testing.assert_close(out, ref, atol=0.05, rtol=0.02)


# ------------------------------------------------------------------ KL


def test_kl_hand_computed():
    mu = torch.tensor([[1.0, 0.0], [0.0, 0.0]])
    logvar = torch.tensor([[0.0, math.log(2.0)], [0.0, 0.0]])
    # row 0: 0.5 * ((1 + 1 - 1 - 0) + (0 + 2 - 1 - log 2)); row 1: 0; mean over the batch
    expected = 0.5 * (1.0 + 1.0 - math.log(2.0)) / 2
    torch.testing.assert_close(kl_divergence(mu, logvar), torch.tensor(expected))


def test_kl_zero_at_prior_and_shape_check():
    assert kl_divergence(torch.zeros(3, 8), torch.zeros(3, 8)).item() == 0.0
    with pytest.raises(InputError, match="same shape"):
        kl_divergence(torch.zeros(3, 8), torch.zeros(3, 7))


# ------------------------------------------------------------------ pose loss


def test_pose_loss_zero_at_ground_truth_with_finite_gradients():
    pts = 0.05 * torch.randn(4, 30, 3, dtype=torch.float64)
    R = random_rotations(4)
    t = torch.tensor([[0.0, 0.0, 0.6]], dtype=torch.float64).repeat(4, 1)
    R_pred = R.clone().requires_grad_()
    t_pred = t.clone().requires_grad_()
    sym = torch.tensor([False, True, False, True])
    loss = pose_loss(pts, R_pred, t_pred, R, t, sym)
    assert loss.shape == (4,)
    torch.testing.assert_close(loss, torch.zeros(4, dtype=torch.float64), atol=1e-9, rtol=0)
    gR, gt = torch.autograd.grad(loss.sum(), (R_pred, t_pred))
    assert torch.isfinite(gR).all() and torch.isfinite(gt).all()


def test_pose_loss_pure_translation_offset():
    pts = 0.05 * torch.randn(2, 40, 3, dtype=torch.float64)
    R = random_rotations(2, seed=3)
    t = torch.tensor([[0.1, -0.1, 0.7], [0.0, 0.0, 0.5]], dtype=torch.float64)
    d = torch.tensor([[0.03, 0.0, -0.04], [0.0, 0.02, 0.0]], dtype=torch.float64)
    loss = pose_loss(pts, R, t + d, R, t, torch.tensor([False, False]))
    torch.testing.assert_close(loss, d.norm(dim=1))


def test_pose_loss_symmetric_hand_computed():
    # two points on the x axis; shifting the prediction by 0.75 along x:
    # ADD = 0.75; ADD-S: 0.75 -> nearest 1 (0.25), 1.75 -> nearest 1 (0.75): mean 0.5
    pts = torch.tensor([[[0.0, 0, 0], [1.0, 0, 0]]], dtype=torch.float64)
    eye, zero = torch.eye(3, dtype=torch.float64)[None], torch.zeros(1, 3, dtype=torch.float64)
    shift = torch.tensor([[0.75, 0.0, 0.0]], dtype=torch.float64)
    add = pose_loss(pts, eye, shift, eye, zero, torch.tensor([False]))
    adds = pose_loss(pts, eye, shift, eye, zero, torch.tensor([True]))
    torch.testing.assert_close(add, torch.tensor([0.75], dtype=torch.float64))
    torch.testing.assert_close(adds, torch.tensor([0.5], dtype=torch.float64))


def test_symmetric_pose_loss_invariant_to_turns_about_y_non_symmetric_not():
    r, per_ring = 0.05, 24
    cyl = cylinder(radius=r, per_ring=per_ring)[None]
    R_gt = random_rotations(1, seed=7)
    t_gt = torch.tensor([[0.05, 0.02, 0.8]], dtype=torch.float64)
    sym, nonsym = torch.tensor([True]), torch.tensor([False])
    for k in (1, 5, 12):
        theta = 2 * math.pi * k / per_ring
        R_pred = R_gt @ rot_y(theta)[None]
        s = pose_loss(cyl, R_pred, t_gt, R_gt, t_gt, sym)
        n = pose_loss(cyl, R_pred, t_gt, R_gt, t_gt, nonsym)
        torch.testing.assert_close(s, torch.zeros(1, dtype=torch.float64), atol=1e-9, rtol=0)
        # every point moves along a chord of its ring: 2 r sin(theta / 2)
        chord = 2 * r * math.sin(theta / 2)
        torch.testing.assert_close(n, torch.tensor([chord], dtype=torch.float64))
    # a turn between lattice angles: ADD-S is bounded by the lattice spacing, ADD is not
    theta = 2 * math.pi * 5.5 / per_ring
    R_pred = R_gt @ rot_y(theta)[None]
    s = pose_loss(cyl, R_pred, t_gt, R_gt, t_gt, sym).item()
    n = pose_loss(cyl, R_pred, t_gt, R_gt, t_gt, nonsym).item()
    assert s <= 2 * r * math.sin(math.pi / (2 * per_ring)) + 1e-12
    assert n > 5 * s
    # a turn about another axis is penalised even for symmetric rows
    tilt = quaternion_to_matrix(torch.tensor([[math.cos(0.5), math.sin(0.5), 0, 0]]))
    s_tilt = pose_loss(cyl, R_gt @ tilt.double(), t_gt, R_gt, t_gt, sym).item()
    assert s_tilt > 0.01  # 1 cm for a 1 rad tilt of a 10 cm x 5 cm cylinder


def test_symmetric_pose_loss_gradient_matches_numerical():
    g = torch.Generator().manual_seed(5)
    pts = 0.05 * torch.randn(1, 12, 3, generator=g, dtype=torch.float64)
    R = random_rotations(1, seed=5)
    t = torch.tensor([[0.0, 0.0, 0.5]], dtype=torch.float64)
    t_pred = (t + 0.003 * torch.randn(1, 3, generator=g, dtype=torch.float64)).requires_grad_()
    R_pred = (R @ rot_y(0.1)[None]).requires_grad_()

    def f(Rp, tp):
        return pose_loss(pts, Rp, tp, R, t, torch.tensor([True]))

    assert torch.autograd.gradcheck(f, (R_pred, t_pred))


def test_pose_loss_shape_errors():
    pts = torch.zeros(2, 5, 3)
    eye = torch.eye(3).expand(2, 3, 3)
    with pytest.raises(InputError, match="t_pred"):
        pose_loss(pts, eye, torch.zeros(2, 4), eye, torch.zeros(2, 3), torch.zeros(2).bool())
    with pytest.raises(InputError, match="symmetric"):
        pose_loss(pts, eye, torch.zeros(2, 3), eye, torch.zeros(2, 3), torch.zeros(3).bool())


# ------------------------------------------------------------------ quaternions


def test_quaternion_to_matrix_matches_scipy_and_is_proper():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(2, 5, 4))  # non-unit on purpose
    R = quaternion_to_matrix(torch.from_numpy(q))
    assert R.shape == (2, 5, 3, 3)
    np.testing.assert_allclose(R.numpy(), np_quaternion_to_matrix(q), atol=1e-12)
    eye = torch.eye(3, dtype=torch.float64).expand(2, 5, 3, 3)
    torch.testing.assert_close(R @ R.transpose(-1, -2), eye)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(2, 5, dtype=torch.float64))


def test_quaternion_scalar_first_convention():
    # (w, x, y, z) = (cos 45deg, 0, sin 45deg, 0): a quarter turn about +y maps x to -z
    h = math.sqrt(0.5)
    R = quaternion_to_matrix(torch.tensor([h, 0.0, h, 0.0], dtype=torch.float64))
    torch.testing.assert_close(
        R @ torch.tensor([1.0, 0, 0], dtype=torch.float64),
        torch.tensor([0.0, 0, -1], dtype=torch.float64),
    )
    torch.testing.assert_close(quaternion_to_matrix(torch.tensor([1.0, 0, 0, 0])), torch.eye(3))
    with pytest.raises(InputError, match=r"\(\.\.\., 4\)"):
        quaternion_to_matrix(torch.zeros(3))


def _rot(axis: str, theta: float) -> torch.Tensor:
    c, s = math.cos(theta), math.sin(theta)
    m = {
        "x": [[1, 0, 0], [0, c, -s], [0, s, c]],
        "y": [[c, 0, s], [0, 1, 0], [-s, 0, c]],
        "z": [[c, -s, 0], [s, c, 0], [0, 0, 1]],
    }[axis]
    return torch.tensor(m, dtype=torch.float64)


def test_rotation_loss_hand_computed():
    theta = 0.7
    eye = torch.eye(3, dtype=torch.float64).expand(4, 3, 3)
    R = torch.stack([_rot("z", theta), _rot("y", theta), _rot("x", theta), _rot("y", theta)])
    sym = torch.tensor([False, False, True, True])
    got = rotation_loss(R, eye, sym)
    full = 4 * (1 - math.cos(theta))  # |R - I|_F^2 = 2 tr(I - R) = 4 (1 - cos)
    axis = 2 * (1 - math.cos(theta))  # the y axis turned by theta about x
    torch.testing.assert_close(got, torch.tensor([full, full, axis, 0.0], dtype=torch.float64))


def test_rotation_loss_has_no_flipped_minimum():
    # ADD-like losses can prefer a flip; this one grows monotonically with the angle
    angles = torch.linspace(0, math.pi, 9)
    R = torch.stack([_rot("x", float(a)) for a in angles])
    got = rotation_loss(
        R, torch.eye(3, dtype=torch.float64).expand(9, 3, 3), torch.zeros(9, dtype=bool)
    )
    assert bool((got[1:] > got[:-1]).all())
    with pytest.raises(InputError, match="rotation_loss"):
        rotation_loss(R[:, :2], R, torch.zeros(9, dtype=bool))


# ------------------------------------------------------------------ box extent


def test_box_extent_loss_hand_computed_and_reaches_only_extreme_points():
    y = torch.tensor([[[0.0, 0.0, 0.0], [0.1, 0.2, 0.3]]], dtype=torch.float64)
    # x's box is y's with max x 0.02 too far out and min z 0.01 too far in
    x = torch.tensor(
        [[[0.0, 0.0, 0.01], [0.12, 0.2, 0.3], [0.05, 0.1, 0.1]]], dtype=torch.float64
    ).requires_grad_()
    loss = box_extent_loss(x, y)
    torch.testing.assert_close(loss, torch.tensor([0.02**2 + 0.01**2], dtype=torch.float64))
    loss.sum().backward()
    assert x.grad[0, 2].abs().sum() == 0  # the inner point gets no gradient
    torch.testing.assert_close(x.grad[0, 1, 0], torch.tensor(2 * 0.02, dtype=torch.float64))
    torch.testing.assert_close(x.grad[0, 0, 2], torch.tensor(2 * 0.01, dtype=torch.float64))
    assert box_extent_loss(y, y).item() == 0.0
    with pytest.raises(InputError, match="box_extent_loss"):
        box_extent_loss(x.detach(), torch.zeros(2, 2, 3))


def test_box_extent_loss_is_one_stray_point_not_its_share_of_the_chamfer():
    g = torch.Generator().manual_seed(0)
    y = 0.05 * torch.rand(1, 500, 3, generator=g, dtype=torch.float64)
    x = y.clone()
    x[0, 0, 1] = y[0, :, 1].max() + 0.025  # one point 2.5 cm above the shape
    expected = torch.tensor([0.025**2], dtype=torch.float64)
    torch.testing.assert_close(box_extent_loss(x, y), expected)
    assert chamfer_distance(x, y).item() < 0.01 * box_extent_loss(x, y).item()


# ------------------------------------------------------------------ 6D rotations


def test_rotation_6d_of_a_matrix_columns_gives_the_matrix_back():
    R = random_rotations(8, seed=3)
    d6 = torch.cat([R[:, :, 1], R[:, :, 0]], dim=1)
    torch.testing.assert_close(rotation_6d_to_matrix(d6), R)
    # scaling and skewing the x input within the x-y plane changes nothing
    skewed = torch.cat([3 * R[:, :, 1], 0.5 * R[:, :, 0] + 2 * R[:, :, 1]], dim=1)
    torch.testing.assert_close(rotation_6d_to_matrix(skewed), R)


def test_rotation_6d_is_proper_and_keeps_the_y_direction():
    g = torch.Generator().manual_seed(1)
    d6 = torch.randn(100, 6, generator=g, dtype=torch.float64)
    R = rotation_6d_to_matrix(d6)
    eye = torch.eye(3, dtype=torch.float64).expand(100, 3, 3)
    torch.testing.assert_close(R.transpose(1, 2) @ R, eye)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(100, dtype=torch.float64))
    torch.testing.assert_close(R[:, :, 1], d6[:, :3] / d6[:, :3].norm(dim=1, keepdim=True))
    with pytest.raises(InputError, match=r"\(\.\.\., 6\)"):
        rotation_6d_to_matrix(torch.zeros(2, 4))


def test_view_canonical_flip_turns_only_the_rows_whose_y_faces_away():
    # camera at the origin looking along +z; the table's up is -y_cam tilted towards the camera
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    upright = torch.tensor([[1.0, 0, 0], [0, -c, s], [0, -s, -c]])  # y = (0, -c, -s): faces us
    lying_away = torch.tensor([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])  # y = (0, 0, 1): away
    lying_across = torch.tensor([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]])  # y = (1, 0, 0)
    R = torch.stack([upright, lying_away, lying_across, lying_away])
    t = torch.tensor([[0.0, 0.1, 0.8], [0.0, 0.1, 0.8], [0.3, 0.0, 0.8], [0.0, 0.1, 0.8]])
    rows = torch.tensor([True, True, True, False])
    out = view_canonical_flip(R, t, rows)
    X = torch.diag(torch.tensor([1.0, -1.0, -1.0]))
    torch.testing.assert_close(out[0], upright)  # (R e_y) . t = -0.1 c - 0.8 s < 0: kept
    torch.testing.assert_close(out[1], lying_away @ X)  # 0.8 > 0: turned end over end
    torch.testing.assert_close(out[2], lying_across @ X)  # 0.3 > 0: turned
    torch.testing.assert_close(out[3], lying_away)  # not a row that may turn
    assert torch.all((out[:, :, 1] * t).sum(1)[rows] <= 0)
    torch.testing.assert_close(torch.linalg.det(out), torch.ones(4))
    torch.testing.assert_close(out[:, :, 0], R[:, :, 0])  # the x axis (a mug's handle) stays
