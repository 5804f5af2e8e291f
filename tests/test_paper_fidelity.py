"""The paper's recipe where the code departed from it: no_bm's target and losses, the
shared PointNet's BatchNorm in stage 3, no_dm's schedule, the paper's F_pho."""

import pytest
import torch
from torch import nn

from cass.errors import InputError
from cass.models import CassNet, ModelConfig, example_batch

pytestmark = pytest.mark.usefixtures("seed_one_thread")


def _running(module: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in module.state_dict().items() if "running" in k}


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_no_bm_target_is_the_eval_mode_code_and_leaves_the_vae_statistics():
    net = CassNet(ModelConfig.tiny(no_bm=True))
    net.set_stage(1)
    b = example_batch(net.cfg, 3, 0, 32, seed=1)  # the RGB-D half only: no VAE shapes
    net.vae.eval()
    with torch.no_grad():
        target = net.vae(b["model_points"]).mu
    net.set_stage(1)
    before = _running(net.vae)
    out = net(b, 1)
    assert _same(_running(net.vae), before)  # the target moved no running statistic
    assert net.vae.training  # and the mode is restored
    with torch.no_grad():
        mu = net.rgbd_encoder(b["rgb"], b["choose"], b["points"]).mu
    # the encoder's BatchNorm is in train mode, so recompute with the same batch: equal
    torch.testing.assert_close(out["code_l2"], (mu - target).square().sum(1).mean())


def test_no_bm_loss_trains_the_rgbd_encoder_by_its_reconstruction_too():
    net = CassNet(ModelConfig.tiny(no_bm=True, code_weight=0.0))
    net.set_stage(1)
    b = example_batch(net.cfg, 3, 0, 32, seed=2)
    out = net(b, 1)
    assert out["cd_rgbd"] > 0
    torch.testing.assert_close(
        out["loss"].detach(), out["cd_rgbd"] + net.cfg.box_weight * out["box"]
    )
    out["loss"].backward()
    grads = [p.grad for p in net.rgbd_encoder.parameters() if p.requires_grad]
    assert any(g is not None and g.abs().sum() > 0 for g in grads)
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in net.decoder.parameters())


@pytest.mark.parametrize("no_dm", [False, True])
def test_stage3_keeps_the_shared_pointnets_batchnorm_statistics(no_dm):
    net = CassNet(ModelConfig.tiny(no_dm=no_dm))
    net.set_stage(3)
    b = example_batch(net.cfg, 3, 2, 32, seed=3)
    shared, rgbd = _running(net.vae.encoder), _running(net.rgbd_encoder)
    geo = _running(net.geo_encoder) if no_dm else None
    params = [p for p in net.parameters() if p.requires_grad]
    opt = torch.optim.SGD(params, lr=0.01)
    net(b, 3)["loss"].backward()
    opt.step()
    # shared: normalised by stage 1's statistics on both paths, and not moved; separate
    # (no_dm): it sees one input, so it trains as usual
    assert _same(_running(net.vae.encoder), shared) != no_dm
    assert not _same(_running(net.rgbd_encoder), rgbd)
    if no_dm:
        assert not _same(_running(net.geo_encoder), geo)
    if not no_dm:  # the frozen norms' affine weights still train
        assert all(m.weight.grad is not None for m in net.frozen_norms(3))
    net.eval()
    net.set_stage(3)  # after validation, frozen again
    assert all(not m.training for m in net.frozen_norms(3))


def test_no_dm_schedule_matches_the_full_model_but_for_the_separate_pointnet():
    full, ablated = CassNet(ModelConfig.tiny()), CassNet(ModelConfig.tiny(no_dm=True))
    for stage in (1, 2, 3):
        names_full = {n for n, _ in full.named_children() if _ in full.stage_modules(stage)}
        names_abl = {n for n, _ in ablated.named_children() if _ in ablated.stage_modules(stage)}
        extra = {2: {"geo_encoder"}, 3: {"geo_encoder"}}.get(stage, set())
        assert names_abl == names_full | extra, stage
    # in stage 1 the separate PointNet gets no gradient (it has no loss there)
    ablated.set_stage(1)
    assert not any(p.requires_grad for p in ablated.geo_encoder.parameters())


def test_paper_photometric_feature_is_the_plain_average_of_n_channel_pixels():
    cfg = ModelConfig.tiny(pose_pho_channels=32, pho_project=False)
    net = CassNet(cfg).eval()
    assert isinstance(net.pho_feature.proj, nn.Identity)
    b = example_batch(cfg, 2, 0, 32, seed=4)
    f, pixels = net.pho_feature.with_pixels(b["rgb"], b["choose"])
    assert f.shape == (2, cfg.latent_dim)
    torch.testing.assert_close(f, pixels.mean(dim=2))
    with pytest.raises(InputError, match="pose_pho_channels must equal latent_dim"):
        ModelConfig.tiny(pho_project=False)  # 8 channels, latent 32
