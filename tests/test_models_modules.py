"""Shapes and behaviour of each CASS module on the tiny preset (batch sizes 1 and 3)."""

import pytest
import torch

from cass.errors import InputError
from cass.losses import quaternion_to_matrix, rotation_6d_to_matrix
from cass.models import (
    DensePoseHead,
    FoldingDecoder,
    LatentHead,
    ModelConfig,
    PhotometricCNN,
    PhotometricFeature,
    PointNetEncoder,
    PoseHead,
    RGBDEncoder,
    ShapeVAE,
    gather_pixels,
    template_points,
)

CFG = ModelConfig.tiny()
N, M, P = CFG.latent_dim, CFG.n_points, CFG.n_obs_points


pytestmark = pytest.mark.usefixtures("seed_one_thread")


def _modes(module):
    """Run the checks in training and in eval mode."""
    for mode in (True, False):
        module.train(mode)
        yield mode


@pytest.mark.parametrize("B", [1, 3])
@pytest.mark.parametrize("pool", ["mean", "max"])
def test_pointnet_shapes(B, pool):
    enc = PointNetEncoder(CFG.pointnet_dims, 24, pool=pool)
    for _ in _modes(enc):
        out = enc(0.1 * torch.randn(B, P, 3))
        assert out.shape == (B, 24)
        assert (out >= 0).all()  # BatchNorm + ReLU on the last layer too


def test_pointnet_mean_pool_is_order_invariant_and_rejects_bad_input():
    enc = PointNetEncoder(CFG.pointnet_dims, 8).eval()
    x = torch.randn(2, P, 3)
    perm = torch.randperm(P)
    torch.testing.assert_close(enc(x), enc(x[:, perm]))
    with pytest.raises(InputError, match=r"\(B, P, 3\)"):
        enc(torch.randn(2, 3, P))
    with pytest.raises(InputError, match="'mean' or 'max'"):
        PointNetEncoder(CFG.pointnet_dims, 8, pool="sum")


def test_pointnet_pool_argument_overrides_the_encoders_own():
    enc = PointNetEncoder(CFG.pointnet_dims, 8, pool="mean").eval()
    x = torch.randn(2, P, 3)
    per_point = enc.mlp(x.transpose(1, 2))  # (B, C, P)
    torch.testing.assert_close(enc(x), per_point.mean(2))
    torch.testing.assert_close(enc(x, "max"), per_point.amax(2))
    both = enc(x, "mean+max")
    assert both.shape == (2, 16)
    torch.testing.assert_close(both, torch.cat([per_point.mean(2), per_point.amax(2)], 1))
    with pytest.raises(InputError, match="'mean', 'max' or 'mean\\+max'"):
        enc(x, "sum")


@pytest.mark.parametrize("B", [1, 3])
@pytest.mark.parametrize("template", ["ellipsoid", "sphere"])
def test_folding_decoder_shapes(B, template):
    dec = FoldingDecoder(N, M, CFG.decoder_hidden, template=template)
    out = dec(torch.randn(B, N))
    assert out.shape == (B, M, 3)
    assert "template" in dec.state_dict()
    with pytest.raises(InputError, match=rf"\(B, {N}\)"):
        dec(torch.randn(B, N + 1))


def test_templates_are_deterministic_surfaces():
    a = template_points("ellipsoid", 200, (1.0, 0.75, 0.5))
    torch.testing.assert_close(a, template_points("ellipsoid", 200, (1.0, 0.75, 0.5)))
    # on the ellipsoid surface: (x/a)^2 + (y/b)^2 + (z/c)^2 = 1
    q = (a / torch.tensor([1.0, 0.75, 0.5])).square().sum(1)
    torch.testing.assert_close(q, torch.ones(200))
    s = template_points("sphere", 100)
    torch.testing.assert_close(s.norm(dim=1), torch.ones(100))
    # near-uniform: the centroid of a Fibonacci lattice is close to the origin
    assert s.mean(0).abs().max() < 0.02
    with pytest.raises(InputError, match="template"):
        template_points("cube", 10)


def test_folding_decoder_follows_dtype_and_matches_concatenated_form():
    dec = FoldingDecoder(N, M, 16).double()
    code = torch.randn(2, N, dtype=torch.float64)
    out = dec(code)
    assert out.dtype == torch.float64
    # the split first layer equals a Linear on the concatenation [code, point]
    f = dec.fold1
    w = torch.cat([f.code_in.weight, f.point_in.weight], dim=1)
    cat = torch.cat([code[:, None].expand(2, M, N), dec.template.expand(2, M, 3)], dim=2)
    h = torch.relu(cat @ w.T + f.code_in.bias)
    first = f.out(torch.relu(f.hidden(h)))
    torch.testing.assert_close(dec.fold2(code, first), out)


@pytest.mark.parametrize("B", [1, 3])
@pytest.mark.parametrize("hw", [(32, 32), (40, 40), (27, 36)])
def test_photometric_cnn_shapes(B, hw):
    cnn = PhotometricCNN(5, CFG.cnn_dims)
    for _ in _modes(cnn):
        out = cnn(torch.randn(B, 3, *hw))
        assert out.shape == (B, 5, *hw)
    with pytest.raises(InputError, match=r"\(B, 3, H, W\)"):
        cnn(torch.randn(B, 4, *hw))


def test_gather_pixels_matches_indexing_and_checks_range():
    feats = torch.randn(2, 4, 5, 6)
    choose = torch.tensor([[0, 7, 29, 7], [5, 6, 12, 13]])
    out = gather_pixels(feats, choose)
    assert out.shape == (2, 4, 4)
    for b in range(2):
        for j, idx in enumerate(choose[b].tolist()):
            torch.testing.assert_close(out[b, :, j], feats[b, :, idx // 6, idx % 6])
    with pytest.raises(InputError, match=r"\[0, 30\)"):
        gather_pixels(feats, torch.tensor([[0, 30], [1, 2]]))
    with pytest.raises(InputError, match="long"):
        gather_pixels(feats, choose.int())


@pytest.mark.parametrize("B", [1, 3])
@pytest.mark.parametrize("S", [32, 40])
def test_photometric_feature_shapes(B, S):
    pho = PhotometricFeature(N, CFG.pose_pho_channels, CFG.cnn_dims)
    choose = torch.randint(0, S * S, (B, P))
    for _ in _modes(pho):
        assert pho(torch.randn(B, 3, S, S), choose).shape == (B, N)


@pytest.mark.parametrize("B", [1, 3])
@pytest.mark.parametrize("S", [32, 40])
@pytest.mark.parametrize("variational", [True, False])
def test_rgbd_encoder_shapes(B, S, variational):
    enc = RGBDEncoder(N, CFG.pho_channels, CFG.cnn_dims, CFG.pointnet_dims, variational=variational)
    rgb, choose = torch.randn(B, 3, S, S), torch.randint(0, S * S, (B, P))
    points = 0.05 * torch.randn(B, P, 3) + torch.tensor([0.0, 0.0, 0.7])
    for training in _modes(enc):
        lat = enc(rgb, choose, points)
        assert lat.code.shape == lat.mu.shape == (B, N)
        if variational:
            assert lat.logvar.shape == (B, N)
            assert (training and not torch.equal(lat.code, lat.mu)) or (
                not training and torch.equal(lat.code, lat.mu)
            )
        else:
            assert lat.logvar is None and torch.equal(lat.code, lat.mu)


def test_rgbd_code_ignores_the_patch_translation():
    enc = RGBDEncoder(N, CFG.pho_channels, CFG.cnn_dims, CFG.pointnet_dims).eval()
    rgb, choose = torch.randn(2, 3, 32, 32), torch.randint(0, 32 * 32, (2, P))
    points = 0.05 * torch.randn(2, P, 3)
    a = enc(rgb, choose, points + torch.tensor([0.0, 0.0, 0.5])).mu
    b = enc(rgb, choose, points + torch.tensor([0.2, -0.1, 1.3])).mu
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)
    with pytest.raises(InputError, match="choose"):
        enc(rgb, choose[:, :-1], points)


@pytest.mark.parametrize("B", [1, 3])
def test_shape_vae_sampling_and_kl(B):
    vae = ShapeVAE(PointNetEncoder(CFG.pointnet_dims, N), N)
    x = 0.1 * torch.randn(B, M, 3)
    lat = vae.train()(x)
    assert lat.code.shape == lat.mu.shape == lat.logvar.shape == (B, N)
    assert not torch.equal(lat.code, lat.mu)
    assert lat.kl().ndim == 0 and lat.kl() > 0
    vae.eval()
    a, b = vae(x), vae(x)
    assert torch.equal(a.code, a.mu) and torch.equal(a.code, b.code)
    ae = ShapeVAE(PointNetEncoder(CFG.pointnet_dims, N), N, variational=False).train()
    lat = ae(x)
    assert lat.logvar is None and torch.equal(lat.code, lat.mu) and lat.kl().item() == 0.0
    assert ae.head.logvar is None


def test_latent_head_reparameterisation_statistics():
    head = LatentHead(4, 3).train()
    torch.nn.init.zeros_(head.mu.weight)
    torch.nn.init.constant_(head.mu.bias, 2.0)
    torch.nn.init.zeros_(head.logvar.weight)
    torch.nn.init.constant_(head.logvar.bias, 2 * torch.tensor(0.5).log().item())  # std 0.5
    code = head(torch.randn(20000, 4)).code
    torch.testing.assert_close(code.mean(0), torch.full((3,), 2.0), atol=0.02, rtol=0)
    torch.testing.assert_close(code.std(0), torch.full((3,), 0.5), atol=0.02, rtol=0)


@pytest.mark.parametrize("rotation, width", [("quaternion", 4), ("6d", 6)])
@pytest.mark.parametrize("B", [1, 3])
def test_pose_head_shapes_and_class_selection(B, rotation, width):
    head = PoseHead(3 * N, CFG.pose_hidden, CFG.num_classes, rotation).train()
    feats = torch.randn(B, 3 * N)
    cls = torch.arange(B) % CFG.num_classes + 1
    out = head(feats, cls)
    assert out.R.shape == (B, 3, 3) and out.offset.shape == (B, 3)
    raw_r = head.rotation(feats[:, :, None]).view(B, CFG.num_classes, width)
    raw_t = head.translation(feats[:, :, None]).view(B, CFG.num_classes, 3)
    to_matrix = quaternion_to_matrix if rotation == "quaternion" else rotation_6d_to_matrix
    for b in range(B):
        k = int(cls[b]) - 1
        torch.testing.assert_close(out.R[b], to_matrix(raw_r[b, k]))
        torch.testing.assert_close(out.offset[b], raw_t[b, k])
    other = head(feats, cls % CFG.num_classes + 1)
    assert not torch.allclose(other.offset, out.offset)


def test_pose_head_rejects_bad_class_ids_and_widths():
    with pytest.raises(InputError, match="rotation"):
        PoseHead(2 * N, CFG.pose_hidden, 6, "euler")
    head = PoseHead(2 * N, CFG.pose_hidden, 6)
    with pytest.raises(InputError, match=r"1\.\.6"):
        head(torch.randn(2, 2 * N), torch.tensor([0, 3]))
    with pytest.raises(InputError, match=r"1\.\.6"):
        head(torch.randn(2, 2 * N), torch.tensor([7, 3]))
    with pytest.raises(InputError, match=rf"\(B, {2 * N}\)"):
        head(torch.randn(2, 3 * N), torch.tensor([1, 3]))


@pytest.mark.parametrize("rotation, width", [("quaternion", 4), ("6d", 6)])
def test_dense_pose_head_votes_per_point_for_the_rows_class(rotation, width):
    B, S, C, K = 2, 5, 7, CFG.num_classes
    head = DensePoseHead(3 * N, C, CFG.pose_hidden, K, rotation)
    feats, per_point = torch.randn(B, 3 * N), torch.randn(B, C, S)
    cls = torch.tensor([2, 5])
    out = head(feats, per_point, cls)
    assert out.R.shape == (B, S, 3, 3) and out.offset.shape == (B, S, 3)
    assert out.confidence.shape == (B, S)
    assert bool(((out.confidence > 0) & (out.confidence < 1)).all())
    to_matrix = quaternion_to_matrix if rotation == "quaternion" else rotation_6d_to_matrix
    for b in range(B):
        for s in range(S):  # one point alone: its own feature next to the global one
            x = torch.cat([per_point[b, :, s], feats[b]])[None, :, None]
            k = int(cls[b]) - 1
            raw_r = head.rotation(x).view(K, width)[k]
            if rotation == "quaternion":
                raw_r = raw_r / raw_r.norm()
            torch.testing.assert_close(out.R[b, s], to_matrix(raw_r[None])[0])
            torch.testing.assert_close(out.offset[b, s], head.translation(x).view(K, 3)[k])
            conf = torch.sigmoid(head.confidence(x).view(K)[k])
            torch.testing.assert_close(out.confidence[b, s], conf)


def test_dense_pose_head_appends_pixel_features_last():
    B, S, C, D, K = 2, 4, 5, 3, CFG.num_classes
    head = DensePoseHead(3 * N, C, CFG.pose_hidden, K, "6d", pixel_dim=D)
    feats, per_point, pixels = torch.randn(B, 3 * N), torch.randn(B, C, S), torch.randn(B, D, S)
    cls = torch.tensor([1, 6])
    out = head(feats, per_point, cls, pixels)
    x = torch.cat([per_point[1, :, 2], feats[1], pixels[1, :, 2]])[None, :, None]
    torch.testing.assert_close(out.offset[1, 2], head.translation(x).view(K, 3)[5])
    with pytest.raises(InputError, match=r"pixel features of shape \(2, 3, 4\).*got None"):
        head(feats, per_point, cls)
    with pytest.raises(InputError, match=r"pixel features of shape \(2, 3, 4\)"):
        head(feats, per_point, cls, torch.randn(B, D + 1, S))
    plain = DensePoseHead(3 * N, C, CFG.pose_hidden, K)
    with pytest.raises(InputError, match=r"pixel_dim 0"):
        plain(feats, per_point, cls, pixels)


def test_dense_pose_head_rejects_bad_widths():
    head = DensePoseHead(2 * N, 4, CFG.pose_hidden, 6)
    with pytest.raises(InputError, match=r"point features of shape \(2, 4, S\)"):
        head(torch.randn(2, 2 * N), torch.randn(2, 5, 3), torch.tensor([1, 3]))
    with pytest.raises(InputError, match=rf"\(B, {2 * N}\)"):
        head(torch.randn(2, N), torch.randn(2, 4, 3), torch.tensor([1, 3]))
    with pytest.raises(InputError, match=r"1\.\.6"):
        head(torch.randn(2, 2 * N), torch.randn(2, 4, 3), torch.tensor([0, 3]))
