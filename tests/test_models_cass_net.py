"""The assembled CassNet: stages, gradients, ablations, prediction, a short training run."""

import pytest
import torch

from cass.errors import InputError
from cass.models import (
    KEYS_PREDICT,
    PRESETS,
    CassNet,
    ModelConfig,
    check_batch,
    count_parameters,
    example_batch,
    pool_votes,
)

ABLATIONS = [{}, {"no_cass": True}, {"no_dm": True}, {"no_vae": True}, {"no_bm": True}]
IDS = ["full", "no_cass", "no_dm", "no_vae", "no_bm"]
# gradients must also flow through F_geo's other poolings
VARIANTS = [
    *ABLATIONS,
    {"geo_pool": "max"},
    {"geo_pool": "mean+max", "no_cass": True},
    {"pose_head": "dense"},
    {"pose_head": "dense", "no_dm": True, "geo_pool": "max"},
    {"pose_head": "dense", "dense_pixels": True},
    {"pose_head": "dense", "dense_pixels": True, "border_inputs": True},
    {"rgbd_pool": "mean+max"},
]
VARIANT_IDS = [
    *IDS,
    "geo_max",
    "geo_mean+max_no_cass",
    "dense",
    "dense_no_dm_max",
    "dense_pixels",
    "dense_border",
    "rgbd_mean+max",
]


pytestmark = pytest.mark.usefixtures("seed_one_thread")


def tiny(**overrides):
    return CassNet(ModelConfig.tiny(**overrides))


def batch_for(net, B=3, B3=2, S=32, seed=0):
    return example_batch(net.cfg, B, B3, S, seed=seed)


def _frozen_and_trainable(net, stage):
    trainable = {id(p) for m in net.stage_modules(stage) for p in m.parameters()}
    params = dict(net.named_parameters())
    return (
        {n: p for n, p in params.items() if id(p) in trainable},
        {n: p for n, p in params.items() if id(p) not in trainable},
    )


@pytest.mark.parametrize("overrides", VARIANTS, ids=VARIANT_IDS)
@pytest.mark.parametrize("stage", [1, 2, 3])
def test_every_trainable_parameter_gets_a_gradient_frozen_ones_none(overrides, stage):
    net = tiny(**overrides)
    net.set_stage(stage)
    net.train()
    out = net(batch_for(net), stage)
    assert out["loss"].requires_grad and torch.isfinite(out["loss"])
    for k, v in out.items():
        assert v.ndim == 0 and torch.isfinite(v), k
        if k != "loss":
            assert not v.requires_grad, k
    out["loss"].backward()
    trainable, frozen = _frozen_and_trainable(net, stage)
    assert trainable
    for name, p in trainable.items():
        assert p.requires_grad, name
        assert p.grad is not None, f"{name} got no gradient in stage {stage}"
        assert torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, f"{name} got an all-zero gradient in stage {stage}"
    for name, p in frozen.items():
        assert not p.requires_grad and p.grad is None, name
    if stage == 3:
        assert not frozen


def test_stage_losses_and_keys():
    net = tiny(box_weight=0.5)
    b = batch_for(net)
    out1 = net(b, 1)
    assert {"loss", "cass", "cd_3d", "cd_rgbd", "kl", "box"} <= set(out1) and "pose" not in out1
    beta = net.cfg.kl_weight
    torch.testing.assert_close(
        out1["loss"].detach(),
        out1["cd_3d"] + out1["cd_rgbd"] + beta * out1["kl"] + 0.5 * out1["box"],
    )
    assert out1["box"] > 0
    out2 = net(b, 2)
    assert {"loss", "pose", "rot_err", "trans_err"} <= set(out2) and "cass" not in out2
    torch.testing.assert_close(out2["loss"].detach(), out2["pose"])
    net.eval()  # deterministic, so the stage-3 sum can be checked against stages 1 and 2
    o1, o2, o3 = net(b, 1), net(b, 2), net(b, 3)
    torch.testing.assert_close(o3["cass"], o1["cass"])
    torch.testing.assert_close(o3["pose"], o2["pose"])
    torch.testing.assert_close(o3["loss"], o1["loss"] + net.cfg.pose_weight * o2["loss"])


def test_no_bm_losses():
    net = tiny(no_bm=True, box_weight=0.5)
    out = net(batch_for(net), 1)
    assert "code_l2" in out and out["code_l2"] > 0 and out["box"] > 0
    cfg = net.cfg
    expected = (
        out["cd_3d"]
        + out["cd_rgbd"]  # the RGB-D reconstruction stays; the paper adds L2 to it
        + cfg.kl_weight * out["kl"]
        + 0.5 * out["box"]
        + cfg.code_weight * out["code_l2"]
    )
    torch.testing.assert_close(out["loss"].detach(), expected)
    assert net.rgbd_encoder.head.logvar is None  # a regression, no sampling


def test_ablation_structure():
    assert tiny(no_cass=True).pose_head.in_dim == 2 * 32
    assert tiny().pose_head.in_dim == 3 * 32
    shared = tiny()
    assert shared.geo_encoder is None and shared.geometry_encoder is shared.vae.encoder
    sep = tiny(no_dm=True)
    assert sep.geometry_encoder is sep.geo_encoder and sep.geo_encoder is not sep.vae.encoder
    ae = tiny(no_vae=True)
    assert ae.vae.head.logvar is None and ae.rgbd_encoder.head.logvar is None
    assert ae(batch_for(ae), 1)["kl"].item() == 0.0


@pytest.mark.parametrize("no_dm", [False, True])
def test_geo_pool_max_pools_f_geo_only(no_dm):
    net = tiny(geo_pool="max", no_dm=no_dm).eval()
    mean_net = tiny(no_dm=no_dm).eval()
    mean_net.load_state_dict(net.state_dict())
    batch = batch_for(net)
    seen = []
    net.pose_head.register_forward_hook(lambda m, args, out: seen.append(args[0]))
    pred = net.predict(batch)
    points = batch["points"]
    expected = net.geometry_encoder(points - points.mean(1, keepdim=True), "max")
    torch.testing.assert_close(seen[0][:, -net.cfg.latent_dim :], expected)
    # the shape code (and so the reconstruction) still pools by the mean
    torch.testing.assert_close(pred["recon"], mean_net.predict(batch)["recon"])
    assert not torch.allclose(pred["R"], mean_net.predict(batch)["R"])


def test_geo_pool_mean_plus_max_widens_f_geo():
    net = tiny(geo_pool="mean+max").eval()
    N = net.cfg.latent_dim
    assert net.cfg.feature_dims == net.pose_head.in_dim == 4 * N
    assert ModelConfig.tiny(geo_pool="mean+max", no_cass=True).feature_dims == 3 * N
    batch = batch_for(net)
    seen = []
    net.pose_head.register_forward_hook(lambda m, args, out: seen.append(args[0]))
    net.predict(batch)
    points = batch["points"]
    local = points - points.mean(1, keepdim=True)
    enc = net.geometry_encoder
    torch.testing.assert_close(seen[0][:, -2 * N : -N], enc(local, "mean"))
    torch.testing.assert_close(seen[0][:, -N:], enc(local, "max"))
    with pytest.raises(InputError, match="'pool'.*got 'mean\\+max'"):
        ModelConfig.tiny(pool="mean+max")  # the VAE's and RGB-D encoder's pool: one kind


def test_rgbd_pool_mean_plus_max_feeds_both_poolings_to_the_latent_heads():
    net = tiny(rgbd_pool="mean+max").eval()
    N = net.cfg.latent_dim
    enc = net.rgbd_encoder
    assert enc.head.mu.in_features == 2 * N and net.cfg.feature_dims == 3 * N
    seen = []
    enc.head.register_forward_hook(lambda m, args, out: seen.append(args[0]))
    fused = []
    enc.fusion.register_forward_hook(lambda m, args, out: fused.append(out))
    net.predict(batch_for(net))
    torch.testing.assert_close(seen[0][:, :N], fused[0].mean(dim=2))
    torch.testing.assert_close(seen[0][:, N:], fused[0].amax(dim=2))
    # the default follows `pool`, so configs written before rgbd_pool existed keep theirs
    assert ModelConfig.tiny(pool="max").rgbd_pooling == "max"
    assert ModelConfig.tiny(pool="max", rgbd_pool="mean").rgbd_pooling == "mean"
    assert tiny(pool="max").rgbd_encoder.pool == "max"
    with pytest.raises(InputError, match="'rgbd_pool'.*got 'sum'"):
        ModelConfig.tiny(rgbd_pool="sum")


def test_rgbd_mean_plus_max_heads_start_on_the_mean_alone_and_learn_the_max():
    net = tiny(rgbd_pool="mean+max")
    N = net.cfg.latent_dim
    head = net.rgbd_encoder.head
    enc = net.rgbd_encoder.eval()
    batch = batch_for(net)
    args = (batch["rgb"], batch["choose"], batch["points"])
    mu = enc(*args).mu
    handle = head.register_forward_pre_hook(
        lambda m, a: (torch.cat([a[0][:, :N], 50 * torch.randn_like(a[0][:, N:])], 1),)
    )
    torch.testing.assert_close(enc(*args).mu, mu)  # the max half has no say at first
    handle.remove()
    enc.train()
    enc(*args).code.square().sum().backward()
    for linear in (head.mu, head.logvar):
        assert linear.weight.grad[:, N:].abs().sum() > 0  # but its weights are trained


def test_set_stage_freezes_batchnorm_statistics_and_survives_train():
    net = tiny()
    net.set_stage(2)
    net.train()
    assert not net.vae.training and not net.decoder.training and not net.rgbd_encoder.training
    assert net.pho_feature.training and net.pose_head.training
    frozen_bn = {k: v.clone() for k, v in net.vae.state_dict().items() if "running" in k}
    frozen_bn.update(
        {f"rgbd.{k}": v.clone() for k, v in net.rgbd_encoder.state_dict().items() if "running" in k}
    )
    live_before = net.pho_feature.cnn.stem[1].running_mean.clone()
    net(batch_for(net), 2)["loss"].backward()
    for k, v in net.vae.state_dict().items():
        if "running" in k:
            assert torch.equal(v, frozen_bn[k]), k
    for k, v in net.rgbd_encoder.state_dict().items():
        if "running" in k:
            assert torch.equal(v, frozen_bn[f"rgbd.{k}"]), k
    assert not torch.equal(net.pho_feature.cnn.stem[1].running_mean, live_before)
    net.eval()  # e.g. validation
    assert not any(m.training for m in net.modules())
    net.set_stage(2)  # back to training the stage, frozen modules still in eval mode
    assert net.pose_head.training and not net.vae.training
    net.set_stage(3)
    frozen = {id(m) for m in net.frozen_norms(3)}
    assert frozen and all(m.training == (id(m) not in frozen) for m in net.modules())


def test_stage_errors():
    net = tiny()
    net.set_stage(1)
    with pytest.raises(InputError, match=r"set_stage\(2\)"):
        net(batch_for(net), 2)
    with pytest.raises(InputError, match="1, 2 or 3"):
        net.set_stage(4)
    with pytest.raises(InputError, match="1, 2 or 3"):
        net.stage_modules(0)


def test_batch_errors_name_the_key():
    net = tiny()
    b = batch_for(net)
    missing = {k: v for k, v in b.items() if k != "model_points"}
    with pytest.raises(InputError, match="'model_points'"):
        net(missing, 1)
    bad = dict(b, shapes=b["shapes"][..., :2])
    with pytest.raises(InputError, match=r"batch\['shapes'\].*\(B3, M3, 3\)"):
        net(bad, 1)
    bad = dict(b, points=b["points"][:, :-1])
    with pytest.raises(InputError, match=r"batch\['points'\].*\(B, P, 3\)"):
        net(bad, 2)
    bad = dict(b, choose=b["choose"].float())
    with pytest.raises(InputError, match=r"batch\['choose'\].*long"):
        net(bad, 2)
    bad = dict(b, class_id=b["class_id"] + 6)
    with pytest.raises(InputError, match="class_id"):
        net(bad, 2)
    with pytest.raises(InputError, match="B >= 1"):
        check_batch({k: v[:0] for k, v in b.items()}, KEYS_PREDICT)


@pytest.mark.parametrize("rotation", ["quaternion", "6d"])
@pytest.mark.parametrize("B", [1, 3])
@pytest.mark.parametrize("S", [32, 40])
def test_predict_deterministic_proper_rotation_and_size(B, S, rotation):
    net = tiny(rotation=rotation)
    b = batch_for(net, B=B, S=S)
    net(b, 3)  # move the BatchNorm statistics off their initial values
    net.eval()
    inputs = {k: b[k] for k in KEYS_PREDICT}  # the 3D branch and ground truth are not needed
    p1, p2 = net.predict(inputs), net.predict(inputs)
    M, N = net.cfg.n_points, net.cfg.latent_dim
    shapes = {"R": (B, 3, 3), "t": (B, 3), "recon": (B, M, 3)}
    shapes.update({"size": (B, 3), "code": (B, N), "confidence": (B,)})
    for k, shape in shapes.items():
        assert p1[k].shape == shape, k
        assert torch.equal(p1[k], p2[k]), k
        assert not p1[k].requires_grad
    R = p1["R"]
    torch.testing.assert_close(
        R @ R.transpose(1, 2), torch.eye(3).expand(B, 3, 3), atol=1e-5, rtol=0
    )
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(B), atol=1e-5, rtol=0)
    torch.testing.assert_close(p1["size"], p1["recon"].amax(1) - p1["recon"].amin(1))
    assert torch.equal(p1["confidence"], torch.ones(B))  # the global head has no confidence
    # the translation is an offset from the observed patch's centroid
    shift = torch.tensor([0.1, -0.05, 0.3])
    p3 = net.predict(dict(inputs, points=inputs["points"] + shift))
    torch.testing.assert_close(p3["t"], p1["t"] + shift, atol=1e-5, rtol=0)
    torch.testing.assert_close(p3["R"], p1["R"], atol=1e-5, rtol=0)


RGBD_KEYS = ("rgb", "choose", "points", "class_id", "model_points", "R", "t", "size", "symmetric")


@pytest.mark.parametrize("overrides", [{}, {"no_bm": True}], ids=["full", "no_bm"])
def test_either_half_of_the_batch_may_be_absent(overrides):
    net = tiny(**overrides)
    b = batch_for(net, B=2, B3=2)
    no_shapes = {k: v for k, v in b.items() if k not in ("shapes", "shape_class_id")}
    empty_shapes = dict(b, shapes=b["shapes"][:0], shape_class_id=b["shape_class_id"][:0])
    for batch in (no_shapes, empty_shapes):
        for stage in (1, 2, 3):
            out = net(batch, stage)
            assert torch.isfinite(out["loss"])
            if stage != 2:
                assert out["cd_3d"].item() == 0.0 and out["cd_rgbd"] > 0
            out["loss"].backward()
    shapes_only = {k: v for k, v in b.items() if k not in RGBD_KEYS}
    net.zero_grad(set_to_none=True)
    out = net(shapes_only, 1)
    assert out["cd_rgbd"].item() == 0.0 and out["cd_3d"] > 0
    out["loss"].backward()
    assert all(p.grad is None for p in net.rgbd_encoder.parameters())
    assert all(p.grad is not None for p in net.vae.parameters())
    with pytest.raises(InputError, match="'rgb'"):
        net(shapes_only, 2)
    with pytest.raises(InputError, match="RGB-D half"):
        net({}, 1)


def test_float64_and_state_dict_round_trip():
    net = tiny().double()
    b = example_batch(net.cfg, 2, 2, 32, dtype=torch.float64)
    out = net(b, 3)
    assert out["loss"].dtype == torch.float64
    net.eval()
    other = tiny().double()
    other.load_state_dict(net.state_dict())
    other.eval()
    for k, v in net.predict(b).items():
        torch.testing.assert_close(other.predict(b)[k], v)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_forward_backward_and_predict():
    net = tiny().cuda()
    b = example_batch(net.cfg, 3, 2, 32, device="cuda")
    for stage in (1, 2, 3):
        net.set_stage(stage)
        net(b, stage)["loss"].backward()
    net.eval()
    assert net.predict(b)["R"].device.type == "cuda"


@pytest.mark.parametrize("radius", [0.0, 1.0], ids=["best_vote", "pooled"])
@pytest.mark.parametrize("pixels", [False, True], ids=["geometry", "with_pixels"])
def test_dense_head_pools_the_votes_of_every_point(pixels, radius):
    net = tiny(pose_head="dense", dense_points=5, dense_pixels=pixels, vote_radius=radius)
    b = batch_for(net, B=3, S=32)
    net(b, 3)
    net.eval()
    P = b["points"].shape[1]
    pose = net._pose(b, net.rgbd_encoder(b["rgb"], b["choose"], b["points"]))
    votes = pose.votes
    assert votes.R.shape == (3, P, 3, 3) and votes.confidence.shape == (3, P)  # all points
    best = votes.confidence.argmax(1)
    R, t = pool_votes(votes.R, votes.offset, votes.confidence, radius)
    torch.testing.assert_close(pose.R, R)
    torch.testing.assert_close(pose.t, t)
    for row in range(3):
        same = torch.equal(pose.t[row], votes.offset[row, best[row]])
        assert same == (radius == 0)  # pooled: a mean, not the best vote (DenseFusion's)
    pred = net.predict(b)
    torch.testing.assert_close(pred["R"], pose.R)
    torch.testing.assert_close(pred["confidence"], votes.confidence[torch.arange(3), best])
    assert ((pred["confidence"] > 0) & (pred["confidence"] < 1)).all()
    # the translation votes are offsets from their own points
    raw = net.pose_head(*_dense_inputs(net, b))
    torch.testing.assert_close(votes.offset, b["points"] + raw.offset)
    net.set_stage(2)  # training: a random subset of dense_points votes per instance
    rgbd = net.rgbd_encoder(b["rgb"], b["choose"], b["points"])
    torch.manual_seed(7)
    pose = net._pose(b, rgbd)
    assert pose.votes.confidence.shape == (3, 5)
    # the subset's points, per-point features and pixels are the same points
    torch.manual_seed(7)
    pick = torch.randperm(P)[:5]
    feats, per_point, cls, pix = _dense_inputs(net, b)
    raw = net.pose_head(feats, per_point[:, :, pick], cls, None if pix is None else pix[:, :, pick])
    torch.testing.assert_close(pose.votes.offset, b["points"][:, pick] + raw.offset)
    torch.testing.assert_close(pose.votes.confidence, raw.confidence)


def _dense_inputs(net, b):
    from cass.models.photometric import gather_pixels
    from cass.models.pointnet import pool_points

    centred = b["points"] - b["points"].mean(1, keepdim=True)
    per_point = net.geometry_encoder.point_features(centred)
    feats = [
        net.rgbd_encoder(b["rgb"], b["choose"], b["points"]).mu,
        net.pho_feature(b["rgb"], b["choose"]),
        pool_points(per_point, net.cfg.geo_pool),
    ]
    # dense_pixels: the pose CNN's own features at each point's pixel
    pixels = gather_pixels(net.pho_feature.cnn(b["rgb"]), b["choose"])
    return torch.cat(feats, 1), per_point, b["class_id"], pixels if net.cfg.dense_pixels else None


def test_border_inputs_give_each_vote_its_own_and_the_objects_nearest_edges():
    from cass.models.cass_net import _border_features

    net = tiny(pose_head="dense", border_inputs=True)
    b = batch_for(net, B=2, S=32)
    P = b["points"].shape[1]
    b["border"] = torch.zeros(2, P, 4)
    b["border"][0, 3] = torch.tensor([0.0, 0.5, 0.0, 0.0])  # one point near the left edge
    b["border"][0, 7] = torch.tensor([0.0, 0.25, 0.0, 1.0])  # one on the right edge
    feats = _border_features(b)
    assert feats.shape == (2, 8, P)
    torch.testing.assert_close(feats[:, :4], b["border"].transpose(1, 2))
    # every vote of row 0 sees the object's maximum per edge; row 1 is far from every edge
    torch.testing.assert_close(
        feats[0, 4:], torch.tensor([0.0, 0.5, 0.0, 1.0])[:, None].expand(4, P)
    )
    assert not feats[1].any()
    net.eval()
    before = net.predict(b)
    b["border"][1, 0, 2] = 1.0  # only row 1 changes
    after = net.predict(b)
    torch.testing.assert_close(after["R"][0], before["R"][0])
    assert not torch.allclose(after["t"][1], before["t"][1])
    del b["border"]
    with pytest.raises(InputError, match="missing key 'border'.*border_inputs"):
        net.predict(b)


def test_dense_loss_is_the_confidence_weighted_vote_loss():
    from cass.losses import pose_loss, rotation_loss
    from cass.models.cass_net import _Pose
    from cass.models.pose_head import DenseOutput

    net = tiny(pose_head="dense", confidence_weight=0.1, rot_weight=0.5)
    b = batch_for(net, B=2, S=32)
    assert b["model_points"].shape[1] <= 100  # no subsampling of the model points
    torch.manual_seed(3)
    R = torch.linalg.qr(torch.randn(2, 3, 3, 3)).Q
    R = R * torch.linalg.det(R)[..., None, None]  # proper rotations
    t = torch.randn(2, 3, 3) * 0.1
    c = torch.tensor([[0.2, 0.5, 0.9], [0.4, 0.4, 0.7]])
    pose = _Pose(R[:, 0], t[:, 0], DenseOutput(R, t, c))
    loss, lrot = net._pose_loss(pose, b)
    expected, rots = 0.0, []
    for row in range(2):
        for s in range(3):
            args = (b["model_points"][row : row + 1], R[row, s : s + 1], t[row, s : s + 1])
            gt = (b["R"][row : row + 1], b["t"][row : row + 1], b["symmetric"][row : row + 1])
            add = pose_loss(*args, *gt)[0]
            rot = rotation_loss(R[row, s : s + 1], gt[0], gt[2])[0]
            rots.append(rot)
            expected += (add + 0.5 * rot) * c[row, s] - 0.1 * torch.log(c[row, s])
    torch.testing.assert_close(loss, expected / 6)
    torch.testing.assert_close(lrot, torch.stack(rots).mean())


@pytest.mark.parametrize("head", ["global", "dense"])
def test_flip_canonical_turns_the_targets_of_the_flipping_categories_only(head):
    from cass.losses import view_canonical_flip
    from cass.models.cass_net import _Pose
    from cass.models.pose_head import DenseOutput

    plain = tiny(pose_head=head)
    net = tiny(pose_head=head, flip_canonical=True)
    b = batch_for(net, B=6, S=32)
    b["class_id"] = torch.arange(1, 7)  # bottle, bowl, camera, can, laptop, mug
    X = torch.diag(torch.tensor([1.0, -1.0, -1.0]))
    b["R"] = b["R"] @ X  # half of them face away from the camera after this
    away = (b["R"][:, :, 1] * b["t"]).sum(1) > 0
    assert 0 < int(away.sum()) < 6
    flips = torch.tensor([True, False, False, True, False, True])
    assert bool((flips & away).any())  # some targets do turn, or the comparison is idle
    R, t = b["R"] @ X, b["t"]  # every prediction is the end-over-end turn of the truth
    votes = DenseOutput(R.unsqueeze(1), t.unsqueeze(1), torch.ones(6, 1))
    pose = _Pose(R, t, votes if head == "dense" else None)
    canonical = dict(b, R=view_canonical_flip(b["R"], b["t"], flips))
    torch.testing.assert_close(net._pose_loss(pose, b), plain._pose_loss(pose, canonical))
    # the targets that changed are exactly the flipping categories' rows facing away
    changed = (canonical["R"] - b["R"]).abs().amax(dim=(1, 2)) > 0
    assert torch.equal(changed, flips & away)
    # the logged rot_err measures against the same target: a prediction of the turned
    # target is no error, where the untouched target counts the half turn (pi) per row
    from cass.models.cass_net import _pose_errors

    hit = _Pose(canonical["R"], t, None)
    err = _pose_errors(hit, b, net._rotation_target(b))["rot_err"]
    torch.testing.assert_close(err, torch.tensor(0.0), atol=2e-3, rtol=0)
    torch.testing.assert_close(
        _pose_errors(hit, b, plain._rotation_target(b))["rot_err"],
        torch.tensor(torch.pi * int(changed.sum()) / 6),
        atol=2e-3,
        rtol=0,
    )


@pytest.mark.parametrize("head", ["global", "dense"])
def test_short_training_run_lowers_each_loss(head):
    torch.manual_seed(0)
    net = tiny(pose_head=head)
    b = batch_for(net, B=4, B3=4, S=32, seed=1)

    def run(stage, steps, lr):
        net.set_stage(stage)
        net.train()
        opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=lr)
        hist = []
        for _ in range(steps):
            out = net(b, stage)
            opt.zero_grad()
            out["loss"].backward()
            opt.step()
            hist.append({k: v.item() for k, v in out.items()})
        return hist

    def start_end(hist, key):
        first = sum(h[key] for h in hist[:3]) / 3
        last = sum(h[key] for h in hist[-3:]) / 3
        return first, last

    h1 = run(1, 40, 3e-3)
    for key in ("cd_3d", "cd_rgbd", "cass"):
        first, last = start_end(h1, key)
        assert last < 0.6 * first, (key, first, last)
    h2 = run(2, 40, 3e-3)
    first, last = start_end(h2, "pose")
    assert last < 0.5 * first, ("pose", first, last)
    h3 = run(3, 20, 1e-3)
    first, last = start_end(h3, "loss")
    assert last < first, ("stage-3 loss", first, last)


def test_count_parameters_per_preset():
    totals = {}
    for name in sorted(PRESETS):
        net = CassNet(ModelConfig.preset(name))
        counts = count_parameters(net)
        print(name, counts)
        assert set(counts) == {
            "vae",
            "decoder",
            "rgbd_encoder",
            "pho_feature",
            "pose_head",
            "total",
        }
        # the shared PointNet lives under vae only, so the children add up to the total
        assert counts["total"] == sum(v for k, v in counts.items() if k != "total")
        assert counts["total"] == sum(p.numel() for p in net.parameters())
        totals[name] = counts["total"]
    assert totals["tiny"] < totals["cpu"] < totals["paper"]
    sep = count_parameters(tiny(no_dm=True))
    assert sep["geo_encoder"] == sum(p.numel() for p in tiny().vae.encoder.parameters())


def test_flip_categories_choose_which_categories_turn():
    from cass.losses import view_canonical_flip
    from cass.models.cass_net import _Pose

    net = tiny(flip_canonical=True, flip_categories="can")
    plain = tiny()
    assert tiny(flip_canonical=True).cfg.flip_category_names == ["bottle", "can", "mug"]
    b = batch_for(net, B=6, S=32)
    b["class_id"] = torch.arange(1, 7)
    X = torch.diag(torch.tensor([1.0, -1.0, -1.0]))
    away = (b["R"][:, :, 1] * b["t"]).sum(1) > 0
    b["R"] = torch.where(away[:, None, None], b["R"], b["R"] @ X)  # every y axis faces away
    pose = _Pose(b["R"] @ X, b["t"])
    only_can = torch.tensor([False, False, False, True, False, False])
    canonical = dict(b, R=view_canonical_flip(b["R"], b["t"], only_can))
    torch.testing.assert_close(net._pose_loss(pose, b), plain._pose_loss(pose, canonical))
    with pytest.raises(InputError, match="flip_categories.*'cup'"):
        tiny(flip_canonical=True, flip_categories="can,cup")
