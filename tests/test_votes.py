"""Pooling the dense head's votes (cass.models.votes) against hand-computed cases."""

from __future__ import annotations

import math

import pytest
import torch
from scipy.spatial.transform import Rotation

from cass.errors import InputError
from cass.models.votes import nearest_rotation, pool_votes


def _rz(angles) -> torch.Tensor:
    """``(S, 3, 3)`` rotations about z by ``angles`` (radians)."""
    return torch.as_tensor(Rotation.from_rotvec([[0, 0, a] for a in angles]).as_matrix())


def test_nearest_rotation_of_a_rotation_is_itself_and_of_any_matrix_is_proper():
    R = torch.as_tensor(Rotation.random(5, random_state=0).as_matrix())
    assert torch.allclose(nearest_rotation(R), R, atol=1e-12)
    M = torch.randn(50, 3, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    Q = nearest_rotation(M)
    eye = torch.eye(3, dtype=torch.float64).expand(50, 3, 3)
    assert torch.allclose(Q @ Q.transpose(1, 2), eye, atol=1e-10)
    assert torch.allclose(torch.det(Q), torch.ones(50, dtype=torch.float64), atol=1e-10)


def test_radius_zero_is_the_most_confident_vote():
    R = _rz([0.1, 0.2, 0.3]).unsqueeze(0)
    t = torch.tensor([[[0.0, 0, 1], [0.1, 0, 1], [0.2, 0, 1]]], dtype=torch.float64)
    c = torch.tensor([[0.2, 0.7, 0.1]], dtype=torch.float64)
    R1, t1 = pool_votes(R, t, c, radius=0.0)
    assert torch.equal(R1[0], R[0, 1]) and torch.equal(t1[0], t[0, 1])


def test_rotations_about_one_axis_average_to_the_weighted_circular_mean():
    # the chordal mean of rotations about z by a_i with weights w_i is the rotation by
    # atan2(sum w sin a, sum w cos a): a hand-computable reference
    angles, w = [0.05, 0.2, -0.1, 0.4], [0.1, 0.4, 0.3, 0.2]
    R = _rz(angles).unsqueeze(0)
    t = torch.zeros(1, 4, 3, dtype=torch.float64)
    t[0, :, 0] = torch.tensor([0.001, -0.002, 0.003, 0.0])
    c = torch.tensor([w], dtype=torch.float64)
    R1, t1 = pool_votes(R, t, c, radius=0.03)
    pairs = list(zip(w, angles, strict=True))
    mean = math.atan2(
        sum(wi * math.sin(a) for wi, a in pairs), sum(wi * math.cos(a) for wi, a in pairs)
    )
    assert torch.allclose(R1[0], _rz([mean])[0], atol=1e-12)
    expect_x = sum(wi * x for wi, x in zip(w, t[0, :, 0].tolist(), strict=True)) / sum(w)
    assert torch.allclose(t1[0], torch.tensor([expect_x, 0, 0], dtype=torch.float64))


def test_votes_far_from_the_median_are_left_out_even_the_most_confident():
    R = _rz([0.0, 0.0, 0.0, 1.5]).unsqueeze(0)
    t = torch.tensor([[[0.0, 0, 1], [0.01, 0, 1], [0.02, 0, 1], [0.3, 0, 1]]])
    c = torch.tensor([[0.2, 0.2, 0.2, 0.9]])
    R1, t1 = pool_votes(R.float(), t, c, radius=0.03)
    assert torch.allclose(t1[0], torch.tensor([0.01, 0, 1]))
    assert torch.allclose(R1[0], torch.eye(3), atol=1e-6)


def test_a_row_with_no_vote_near_the_median_keeps_its_most_confident_vote():
    # three votes spread out: their per-axis median (0, 0, 1) is 0.2 m or more from each
    R = _rz([0.1, 0.7, 0.4]).unsqueeze(0)
    t = torch.tensor([[[0.2, 0, 1], [0, 0.2, 1], [-0.2, -0.2, 1]]], dtype=torch.float64)
    c = torch.tensor([[0.1, 0.6, 0.2]], dtype=torch.float64)
    R1, t1 = pool_votes(R, t, c, radius=0.05)
    assert torch.equal(R1[0], R[0, 1]) and torch.equal(t1[0], t[0, 1])


def test_one_row_falls_back_while_the_next_pools():
    # row 0: spread out, no vote near its median; row 1: two close votes, pooled
    t = torch.tensor(
        [[[0.2, 0, 1], [0, 0.2, 1], [-0.2, -0.2, 1]], [[0, 0, 1], [0.01, 0, 1], [0.5, 0, 1]]],
        dtype=torch.float64,
    )
    R = torch.stack([_rz([0.1, 0.7, 0.4]), _rz([0.0, 0.2, 1.0])])
    c = torch.tensor([[0.1, 0.6, 0.2], [0.5, 0.5, 0.9]], dtype=torch.float64)
    R1, t1 = pool_votes(R, t, c, radius=0.05)
    assert torch.equal(R1[0], R[0, 1]) and torch.equal(t1[0], t[0, 1])
    assert torch.allclose(t1[1], torch.tensor([0.005, 0, 1], dtype=torch.float64))
    assert torch.allclose(R1[1], _rz([0.1])[0], atol=1e-12)


def test_half_precision_votes_pool_in_float32_and_keep_their_dtype():
    R = _rz([0.0, 0.2]).unsqueeze(0).half()
    t = torch.tensor([[[0.0, 0, 1], [0.01, 0, 1]]]).half()
    c = torch.tensor([[0.0, 0.0]]).half()  # underflowed confidences: equal weights, no NaN
    R1, t1 = pool_votes(R, t, c, radius=0.03)
    assert R1.dtype == t1.dtype == torch.float16
    assert torch.allclose(R1[0].float(), _rz([0.1])[0].float(), atol=2e-3)
    assert torch.allclose(t1[0].float(), torch.tensor([0.005, 0, 1]), atol=2e-3)


def test_rows_are_pooled_independently_and_the_shapes_hold():
    B, S = 3, 7
    R = torch.as_tensor(Rotation.random(B * S, random_state=1).as_matrix()).view(B, S, 3, 3)
    t = torch.rand(B, S, 3, dtype=torch.float64) * 0.01
    c = torch.rand(B, S, dtype=torch.float64) + 0.1
    R1, t1 = pool_votes(R, t, c, radius=0.03)
    assert R1.shape == (B, 3, 3) and t1.shape == (B, 3)
    for b in range(B):
        Rb, tb = pool_votes(R[b : b + 1], t[b : b + 1], c[b : b + 1], radius=0.03)
        assert torch.allclose(Rb[0], R1[b]) and torch.allclose(tb[0], t1[b])


def test_a_negative_radius_is_refused():
    R = torch.eye(3).expand(1, 2, 3, 3)
    with pytest.raises(InputError, match="radius"):
        pool_votes(R, torch.zeros(1, 2, 3), torch.ones(1, 2), radius=-0.01)
