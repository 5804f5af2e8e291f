"""The network's inference shortcuts against the plain computation they replace.

The dense pose head computes its global features' term once per object and only the
rows of each object's class; the photometric CNNs run their finest level on the chosen
pixels alone in eval mode. Each is held here, in float32, to a naive reference with the
same weights (the code they replaced): values within 1e-5, and gradients (in float64,
within 1e-10) where the shortcut also trains. On the bundled model (its weights and its
architecture with random ones) and on the tiny preset.
"""

from contextlib import contextmanager
from unittest import mock

import pytest
import torch
import torch.nn.functional as F

from cass.errors import InputError
from cass.models import (
    CassNet,
    DensePoseHead,
    ModelConfig,
    PhotometricCNN,
    example_batch,
    gather_pixels,
)
from cass.models.pose_head import DenseOutput, _to_matrix
from cass.pretrained import model_path
from cass.training.checkpoint import load_checkpoint

ATOL = 1e-5
TINY = [
    {"pose_head": "dense"},
    {"pose_head": "dense", "dense_pixels": True},
    {"pose_head": "dense", "dense_pixels": True, "border_inputs": True},
    {"pose_head": "dense", "no_dm": True, "geo_pool": "max", "rgbd_pool": "mean+max"},
    {},  # the global head: only the CNN shortcut applies
]
TINY_IDS = ["dense", "dense_pixels", "dense_border", "dense_no_dm_max", "global"]


pytestmark = pytest.mark.usefixtures("seed_one_thread")


@pytest.fixture(scope="module")
def bundled() -> CassNet:
    ckpt = load_checkpoint(model_path())
    net = CassNet(ModelConfig.from_dict(ckpt["model_config"]))
    net.load_state_dict(ckpt["model"])
    return net.eval()


def naive_dense_head(
    head: DensePoseHead, features, point_features, class_id, pixel_features=None, border=None
) -> DenseOutput:
    """The dense head computed plainly: every branch on ``[point, global, pixel, border]``
    concatenated at each of the S points, every class's rows, the row's class kept."""
    B, S = point_features.shape[0], point_features.shape[2]
    parts = [point_features, features.unsqueeze(2).expand(-1, -1, S)]
    parts += [x for x in (pixel_features, border) if x is not None]
    x = torch.cat(parts, dim=1)
    rows, k = torch.arange(B), class_id - 1

    def per_class(branch):  # (B, S, width)
        return branch(x).view(B, head.num_classes, -1, S)[rows, k].transpose(1, 2)

    R = _to_matrix(per_class(head.rotation), head.representation)
    confidence = torch.sigmoid(per_class(head.confidence).squeeze(2))
    return DenseOutput(R, per_class(head.translation), confidence)


def naive_cnn(cnn: PhotometricCNN, rgb):
    """The CNN at every pixel: ``(B, 3, H, W)`` -> ``(B, C, H, W)``."""
    skips = [cnn.stem(rgb)]
    for block in cnn.down:
        skips.append(block(skips[-1]))
    y = skips.pop()
    for block in cnn.up:
        skip = skips.pop()
        y = F.interpolate(y, size=skip.shape[-2:], mode="bilinear", align_corners=False)
        y = block(torch.cat([y, skip], dim=1))
    return cnn.head(y)


def naive_at_pixels(cnn: PhotometricCNN, rgb, choose):
    return gather_pixels(naive_cnn(cnn, rgb), choose)


@contextmanager
def _naive():
    """Every network computing as before the shortcuts, within the ``with`` block."""
    with (
        mock.patch.object(DensePoseHead, "forward", naive_dense_head),
        mock.patch.object(PhotometricCNN, "at_pixels", naive_at_pixels),
    ):
        yield


def _close(new, old, what, atol=ATOL):
    torch.testing.assert_close(new, old, atol=atol, rtol=0, msg=lambda m: f"{what}: {m}")


def _close_grad(new, old, what):
    # in float64: a gradient sums B * S products, and float32 rounding through the 6D
    # rotation's normalisation reached 1e-4 on entries of 15
    assert new.dtype == torch.float64
    _close(new, old, what, atol=1e-10)


def _check_predict(net: CassNet, B: int, crop: int, seed: int = 0):
    batch = example_batch(net.cfg, B, 0, crop, seed=seed)
    new = net.predict(batch)
    with _naive():
        old = net.predict(batch)
    assert new.keys() == old.keys()
    for key in new:
        _close(new[key], old[key], key)
    if isinstance(net.pose_head, DensePoseHead):  # the votes themselves, before pooling
        with torch.no_grad():
            rgbd = net.rgbd_encoder(batch["rgb"], batch["choose"], batch["points"])
            votes = net._pose(batch, rgbd).votes
            with _naive():
                naive = net._pose(batch, rgbd).votes
        for name, a, b in zip(DenseOutput._fields, votes, naive, strict=True):
            _close(a, b, f"vote {name}")


@pytest.mark.parametrize("B", [1, 5])
def test_bundled_model_predicts_as_the_plain_network(bundled, B):
    cfg = bundled.cfg
    assert cfg.pose_head == "dense" and cfg.dense_pixels and cfg.no_dm
    _check_predict(bundled, B, crop=96)


@pytest.mark.parametrize("B", [1, 5])
def test_bundled_architecture_with_random_weights_predicts_as_the_plain_network(bundled, B):
    net = CassNet(bundled.cfg).eval()
    _check_predict(net, B, crop=96, seed=1)


@pytest.mark.parametrize("overrides", TINY, ids=TINY_IDS)
@pytest.mark.parametrize("B", [1, 5])
def test_tiny_predicts_as_the_plain_network(overrides, B):
    net = CassNet(ModelConfig.tiny(**overrides)).eval()
    _check_predict(net, B, crop=32)


@pytest.mark.parametrize("pixels, border", [(0, 0), (4, 0), (4, 8)])
@pytest.mark.parametrize("B", [1, 5])
def test_dense_head_values_and_gradients_match_the_plain_head(pixels, border, B):
    # the head trains through the shortcut too: its gradients must be the plain head's
    F_dim, C, S, K = 24, 10, 17, 6
    head = DensePoseHead(F_dim, C, (12, 8), K, "6d", pixels, border).train()
    inputs = [
        torch.randn(B, F_dim),
        torch.randn(B, C, S),
        torch.randint(1, K + 1, (B,)),
        torch.randn(B, pixels, S) if pixels else None,
        torch.randn(B, border, S) if border else None,
    ]
    weights = [torch.randn(B, S, 3, 3), torch.randn(B, S, 3), torch.randn(B, S)]

    def run(forward, dtype):
        net = head.to(dtype)
        xs = [x.to(dtype) if x is not None and x.is_floating_point() else x for x in inputs]
        floats = [x.requires_grad_(True) for x in xs if x is not None and x.is_floating_point()]
        out = forward(net, *xs)
        loss = sum((w.to(dtype) * o).sum() for w, o in zip(weights, out, strict=True))
        return out, torch.autograd.grad(loss, [*net.parameters(), *floats])

    new, _ = run(DensePoseHead.forward, torch.float32)
    old, _ = run(naive_dense_head, torch.float32)
    for name, a, b in zip(DenseOutput._fields, new, old, strict=True):
        _close(a, b, name)
    _, new_grads = run(DensePoseHead.forward, torch.float64)
    _, old_grads = run(naive_dense_head, torch.float64)
    for i, (a, b) in enumerate(zip(new_grads, old_grads, strict=True)):
        _close_grad(a, b, f"gradient {i}")


@pytest.mark.parametrize("size", [(96, 96), (32, 32), (33, 47), (5, 7)])
@pytest.mark.parametrize("B", [1, 5])
def test_cnn_at_pixels_matches_gathering_the_full_map(size, B):
    cnn = PhotometricCNN(8, (4, 6, 8))
    with torch.no_grad():  # BatchNorm statistics other than the initial ones
        for m in cnn.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.5, 0.5)
                m.running_var.uniform_(0.5, 2.0)
                m.weight.uniform_(0.5, 1.5)
                m.bias.uniform_(-0.2, 0.2)
    H, W = size
    rgb = torch.randn(B, 3, H, W)
    # every corner and edge pixel, and random ones (some twice)
    corners = torch.tensor([0, W - 1, (H - 1) * W, H * W - 1, W, 2 * W - 1])
    choose = torch.cat([corners, torch.randint(0, H * W, (40,))]).expand(B, -1).clone()
    for training in (False, True):
        cnn.train(training)
        _close(cnn.at_pixels(rgb, choose), naive_at_pixels(cnn, rgb, choose), "features")
        net, x = cnn.double(), rgb.detach().double().requires_grad_(True)
        new, old = net.at_pixels(x, choose), naive_at_pixels(net, x, choose)
        w = torch.randn_like(new)
        g_new = torch.autograd.grad((w * new).sum(), [x, *net.parameters()])
        g_old = torch.autograd.grad((w * old).sum(), [x, *net.parameters()])
        for i, (a, b) in enumerate(zip(g_new, g_old, strict=True)):
            _close_grad(a, b, f"gradient {i} (training {training})")
        cnn.float()
    _close(cnn(rgb), naive_cnn(cnn, rgb), "forward")


def test_cnn_at_pixels_rejects_bad_inputs_in_eval_mode_too():
    cnn = PhotometricCNN(8, (4, 6)).eval()
    with pytest.raises(InputError, match=r"rgb of shape \(B, 3, H, W\)"):
        cnn.at_pixels(torch.randn(3, 16, 16), torch.zeros(1, 5, dtype=torch.long))
    with pytest.raises(InputError, match=r"pixel indices must lie in \[0, 256\)"):
        cnn.at_pixels(torch.randn(1, 3, 16, 16), torch.tensor([[0, 256]]))
