"""The shape fit: a code and pose moved until the posed decoded cloud covers the depth."""

import numpy as np
import pytest
import torch
from torch import nn

from cass.geometry.rotations import axis_angle_to_matrix
from cass.inference.shape_fit import fit_shape
from cass.models.folding import FoldingDecoder, template_points


class AxisScaleDecoder(nn.Module):
    """A shape space one can solve by hand: code (B, 3) stretches a 0.1 m sphere per axis,
    ``extent_i = 0.2 * exp(code_i)``."""

    def __init__(self, n: int = 400) -> None:
        super().__init__()
        self.register_buffer("template", template_points("sphere", n))
        self.unused = nn.Linear(1, 1)  # a weight, to check that it is left alone

    def forward(self, code, template=None):
        template = self.template if template is None else template
        return 0.1 * template.unsqueeze(0) * torch.exp(code).unsqueeze(1)


def _scene(code_true, R, t, offset, s=1.0, n_obs=300, seed=0):
    """Observed points: the visible half (towards the camera at the origin) of the true
    shape, posed at (R, t)."""
    dec = AxisScaleDecoder(2000)
    with torch.no_grad():
        cloud = s * dec(torch.tensor(code_true, dtype=torch.float32)[None])[0].double().numpy()
    cam = (cloud - offset) @ R.T + t
    visible = cam[(cam - t) @ -t > 0]  # facing the camera
    pick = np.random.default_rng(seed).choice(len(visible), n_obs, replace=False)
    return visible[pick]


def test_the_fit_recovers_a_stretched_shape_the_encoder_got_wrong():
    R = axis_angle_to_matrix(np.array([0.3, -0.5, 0.2]))
    t = np.array([0.05, -0.02, 0.8])
    offset = np.array([0.01, 0.0, -0.02])
    code_true = np.array([0.3, -0.2, 0.1])
    observed = _scene(code_true, R, t, offset)
    dec = AxisScaleDecoder(2000)
    fit = fit_shape(
        dec, np.zeros(3), (1.0, offset), R, t, observed, steps=60, pose=False, template_points=2000
    )
    assert fit.after < 0.3 * fit.before
    # the visible half fixes all three extents: each within 5 % of the truth
    true_extent = 0.2 * np.exp(code_true)
    assert np.allclose(fit.recon.max(0) - fit.recon.min(0), true_extent, rtol=0.05)
    assert np.allclose(fit.code, code_true, atol=0.05)
    np.testing.assert_array_equal(fit.R, R)  # pose=False keeps the pose exactly
    np.testing.assert_array_equal(fit.t, t)
    # the default decodes a subset while fitting: the same code within its coarser reach
    coarse = fit_shape(
        AxisScaleDecoder(400), np.zeros(3), (1.0, offset), R, t, observed, steps=60, pose=False
    )
    assert coarse.recon.shape == (400, 3)  # the whole template, not the fit's subset
    assert np.allclose(coarse.code, code_true, atol=0.05)


def test_the_fit_also_corrects_a_small_pose_error():
    code_true = np.array([0.4, -0.3, 0.0])  # an ellipsoid: its rotation is observable
    R_true = axis_angle_to_matrix(np.array([0.0, 0.4, 0.1]))
    t_true = np.array([0.0, 0.03, 0.7])
    observed = _scene(code_true, R_true, t_true, np.zeros(3))
    R0 = axis_angle_to_matrix(np.array([0.06, 0.0, 0.0])) @ R_true  # 3.4 degrees off
    t0 = t_true + np.array([0.01, -0.008, 0.0])
    fit = fit_shape(
        AxisScaleDecoder(2000),
        code_true,
        (1.0, np.zeros(3)),
        R0,
        t0,
        observed,
        steps=80,
        template_points=2000,
    )

    def angle(A, B):
        return np.degrees(np.arccos(np.clip((np.trace(A.T @ B) - 1) / 2, -1, 1)))

    assert fit.after < fit.before
    assert angle(fit.R, R_true) < 0.5 * angle(R0, R_true)
    assert np.linalg.norm(fit.t - t_true) < 0.5 * np.linalg.norm(t0 - t_true)
    assert np.allclose(fit.R.T @ fit.R, np.eye(3), atol=1e-5)


def test_the_scale_and_offset_place_the_cloud_as_the_estimator_does():
    """recon = s * decoder(code) - offset, so the true code is already the optimum."""
    R, t, offset, s = np.eye(3), np.array([0.0, 0.0, 0.6]), np.array([0.0, 0.02, 0.0]), 1.3
    code = np.array([0.1, 0.2, -0.1])
    observed = _scene(code, R, t, offset, s=s)
    dec = AxisScaleDecoder(2000)
    fit = fit_shape(dec, code, (s, offset), R, t, observed, steps=0, template_points=2000)
    with torch.no_grad():
        expect = s * dec(torch.tensor(code, dtype=torch.float32)[None])[0].double().numpy()
    np.testing.assert_allclose(fit.recon, expect - offset, atol=1e-6)
    assert fit.after == fit.before < 2e-3  # the observed points lie on the posed cloud
    wrong = fit_shape(dec, code, (s, -offset), R, t, observed, steps=0, template_points=2000)
    assert wrong.before > 10 * fit.before


def test_the_decoder_is_left_as_it_was():
    torch.manual_seed(0)
    dec = FoldingDecoder(8, 64, hidden=16)
    dec.fold2.out.weight.requires_grad_(False)
    before = {k: v.clone() for k, v in dec.state_dict().items()}
    flags = [p.requires_grad for p in dec.parameters()]
    observed = np.random.default_rng(1).normal(0, 0.05, (50, 3)) + [0, 0, 0.5]
    fit = fit_shape(
        dec, np.zeros(8), (1.0, np.zeros(3)), np.eye(3), np.array([0, 0, 0.5]), observed, steps=3
    )
    assert fit.code.shape == (8,) and fit.recon.shape == (64, 3) and fit.after <= fit.before
    for k, v in dec.state_dict().items():
        assert torch.equal(v, before[k]), k
    assert [p.requires_grad for p in dec.parameters()] == flags
    assert all(p.grad is None for p in dec.parameters())


def test_folding_decoder_folds_each_template_point_on_its_own():
    torch.manual_seed(0)
    dec = FoldingDecoder(8, 100, hidden=32)
    code = torch.randn(2, 8)
    rows = torch.tensor([3, 50, 99, 0])
    full = dec(code)
    torch.testing.assert_close(dec(code, dec.template[rows]), full[:, rows])
    with pytest.raises(Exception, match="code of shape"):
        dec(torch.randn(2, 7), dec.template[rows])
