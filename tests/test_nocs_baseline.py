"""The NOCS-map baseline: targets, loss, shapes, gradients, Umeyama recovery, a tiny run."""

import numpy as np
import pytest
import torch

from cass.errors import InputError
from cass.geometry.alignment import ransac_umeyama, umeyama
from cass.geometry.rotations import random_rotations
from cass.losses import nocs_map_loss, nocs_targets
from cass.models import ModelConfig, NocsNet, build_net, example_batch
from cass.models.nocs_net import fit_nocs_pose

pytestmark = pytest.mark.usefixtures("seed_one_thread")


def cfg(**kw):
    return ModelConfig.tiny(method="nocs", **kw)


def test_build_net_picks_the_method_and_refuses_a_cass_config():
    assert isinstance(build_net(cfg()), NocsNet)
    assert type(build_net(ModelConfig.tiny())).__name__ == "CassNet"
    with pytest.raises(InputError, match="method"):
        NocsNet(ModelConfig.tiny())
    with pytest.raises(InputError, match="method"):
        ModelConfig.tiny(method="spd")


def test_targets_are_the_points_in_the_object_frame_over_the_box_diagonal():
    b = example_batch(cfg(), 3, 0, 32, seed=1)
    x = nocs_targets(b["points"], b["R"], b["t"], b["size"])
    diag = b["size"].norm(dim=1)
    back = (x * diag[:, None, None]) @ b["R"].transpose(1, 2) + b["t"][:, None]
    torch.testing.assert_close(back, b["points"])
    assert x.abs().max() <= 0.5 + 0.01  # inside the normalised box (up to the noise)


def test_loss_is_zero_at_the_target_and_symmetric_rows_forgive_turns_about_y():
    g = torch.Generator().manual_seed(2)
    target = torch.rand(2, 50, 3, generator=g, dtype=torch.float64) - 0.5
    sym = torch.tensor([True, False])
    assert torch.allclose(nocs_map_loss(target, target, sym), torch.zeros(2, dtype=torch.float64))
    a = 2 * np.pi / 6 * 2  # a third of a turn: one of the 6 steps
    Ry = torch.tensor(
        [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]], dtype=torch.float64
    )
    turned = target @ Ry.T
    loss = nocs_map_loss(turned, target, sym)
    assert loss[0] < 1e-12 and loss[1] > 1e-3
    pred = (turned + 0.01).requires_grad_()
    nocs_map_loss(pred, target, sym).sum().backward()
    assert (pred.grad.abs().sum(dim=(1, 2)) > 0).all()  # both rows get a gradient
    with pytest.raises(InputError, match="steps"):
        nocs_map_loss(target, target, sym, steps=0)


def test_umeyama_recovers_a_known_similarity_with_and_without_outliers():
    rng = np.random.default_rng(3)
    x = rng.uniform(-0.5, 0.5, (300, 3))
    R = random_rotations(1, rng)[0]
    s, t = 0.23, np.array([0.05, -0.02, 0.7])
    p = s * x @ R.T + t
    s1, R1, t1 = umeyama(x, p)
    np.testing.assert_allclose([s1], [s], atol=1e-9)
    np.testing.assert_allclose(R1, R, atol=1e-9)
    np.testing.assert_allclose(t1, t, atol=1e-9)
    clean = ransac_umeyama(x, p, np.random.default_rng(0))
    assert abs(clean.scale - s) < 1e-9 and np.abs(clean.R - R).max() < 1e-9 and clean.inliers.all()
    bad = p.copy()
    out = rng.choice(300, 90, replace=False)  # 30% outliers
    away = rng.normal(size=(90, 3))  # 10 to 30 cm off, beyond NOCS's ~4 cm threshold here
    bad[out] += away / np.linalg.norm(away, axis=1, keepdims=True) * rng.uniform(0.1, 0.3, (90, 1))
    fit = ransac_umeyama(x, bad, np.random.default_rng(0))
    assert abs(fit.scale - s) < 1e-6 and np.abs(fit.R - R).max() < 1e-6
    assert np.abs(fit.t - t).max() < 1e-6
    assert not fit.inliers[out].any()
    # the pose and size as NOCS reads them from the coordinates
    Rp, tp, size, recon, share = fit_nocs_pose(x, bad, np.random.default_rng(0))
    np.testing.assert_allclose(Rp, R, atol=1e-6)
    np.testing.assert_allclose(size, 2 * s * np.abs(x[fit.inliers]).max(0), atol=1e-6)
    assert recon.shape == (300, 3) and 0.65 < share < 0.75


@pytest.mark.parametrize("B", [1, 3])
def test_shapes_gradients_and_prediction(B):
    net = NocsNet(cfg())
    net.set_stage(2)
    b = example_batch(net.cfg, B, 0, 32, seed=4)
    b = {k: (v.float() if v.is_floating_point() else v) for k, v in b.items()}
    assert net.coordinates(b).shape == (B, net.cfg.n_obs_points, 3)
    out = net(b, 2)
    assert set(out) == {"loss", "nocs"} and torch.isfinite(out["loss"])
    out["loss"].backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    assert [m for m in net.stage_modules(1)] == [net.cnn, net.head]
    net.eval()
    pred = net.predict(b)
    P = net.cfg.n_obs_points
    assert pred["R"].shape == (B, 3, 3) and pred["t"].shape == (B, 3)
    assert pred["size"].shape == (B, 3) and pred["recon"].shape == (B, P, 3)
    assert pred["confidence"].shape == (B,) and pred["box_centred"].all()
    torch.testing.assert_close(pred["R"], net.predict(b)["R"])  # deterministic


def test_a_tiny_run_lowers_the_loss():
    net = NocsNet(cfg())
    net.set_stage(1)
    b = example_batch(net.cfg, 4, 0, 32, seed=5)
    b = {k: (v.float() if v.is_floating_point() else v) for k, v in b.items()}
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    first = None
    for _ in range(80):
        loss = net(b, 1)["loss"]
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.5 * first


def test_coordinates_that_fix_no_pose_give_the_observed_points_about_their_mean():
    points = np.random.default_rng(6).normal(size=(40, 3)) * 0.03 + [0, 0, 0.6]
    R, t, size, recon, share = fit_nocs_pose(np.zeros((40, 3)), points, np.random.default_rng(0))
    np.testing.assert_allclose(R, np.eye(3))
    np.testing.assert_allclose(t, points.mean(0))
    np.testing.assert_allclose(recon + t, points)
    assert share == 0.0 and (size > 0).all()
