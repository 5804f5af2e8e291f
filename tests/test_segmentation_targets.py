"""Segmenter targets, post-processing on perfect heads, the network's shapes, the config."""

import numpy as np
import pytest
import torch

from cass.errors import InputError
from cass.segmentation.config import load_segmenter_config
from cass.segmentation.inputs import InputConfig, input_size_for, normalize_input, resize_frame
from cass.segmentation.model import NetConfig, SegNet, fuse_batchnorm
from cass.segmentation.postprocess import (
    SOFT_FLOOR,
    Instances,
    PostConfig,
    bilinear_matrix,
    full_size_masks,
    group_instances,
)
from cass.segmentation.targets import frame_targets, instance_centers, instance_labels

torch.set_num_threads(1)


def test_instance_labels_majority_and_distractors():
    mask = np.zeros((8, 8), np.int32)
    mask[0:2, 0:2] = 5  # a whole 2x2 block of instance 5
    mask[2:4, 2:5] = 9  # block (1, 1) fully, block (1, 2) half: a tie goes to background
    mask[6:8, 6:8] = 7  # a distractor (not annotated)
    mask[4, 0] = 5  # a quarter of block (2, 0)
    labels = instance_labels(mask, np.array([5, 9]), (4, 4))
    want = np.zeros((4, 4), np.uint8)
    want[0, 0] = 1
    want[1, 1] = 2
    np.testing.assert_array_equal(labels, want)


def test_targets_of_a_hand_built_instance():
    labels = np.zeros((6, 8), np.uint8)
    labels[1:4, 2:6] = 1  # centre of mass (2, 3.5), rounded to (2, 4)
    labels[5, 0] = 2  # one-pixel instance
    t = frame_targets(labels, np.array([3, 6]), sigma=1.0)
    assert instance_centers(labels) == {1: (2, 4), 2: (5, 0)}
    assert t["semantic"][2, 3] == 3 and t["semantic"][5, 0] == 6 and t["semantic"][0, 0] == 0
    assert t["center"][2, 4] == 1.0 and t["center"][5, 0] == 1.0
    assert t["center"][2, 3] == pytest.approx(np.exp(-0.5))
    assert t["center"][2, 6] == pytest.approx(np.exp(-2.0))
    np.testing.assert_array_equal(t["offset"][:, 1, 2], [1.0, 2.0])
    np.testing.assert_array_equal(t["offset"][:, 3, 5], [-1.0, -1.0])
    np.testing.assert_array_equal(t["offset"][:, 5, 0], [0.0, 0.0])
    assert not t["offset"][:, ~t["foreground"]].any()
    assert t["foreground"].sum() == 13


def _perfect_heads(labels, classes, n_classes=6):
    t = frame_targets(labels, classes, sigma=1.0)
    logits = np.full((1 + n_classes, *labels.shape), -10.0, np.float32)
    np.put_along_axis(logits, t["semantic"][None], 10.0, axis=0)
    return (
        torch.from_numpy(logits),
        torch.from_numpy(t["center"]),
        torch.from_numpy(t["offset"]),
    )


def test_postprocess_recovers_perfect_instances():
    labels = np.zeros((12, 16), np.uint8)
    labels[1:5, 1:6] = 1
    labels[1:5, 6:9] = 2  # touches instance 1
    labels[7:11, 9:15] = 3
    classes = np.array([2, 5, 2])
    inst = group_instances(*_perfect_heads(labels, classes), PostConfig(nms_kernel=3))
    assert len(inst.keep) == 3
    found = {}
    for k, c, s in zip(inst.keep, inst.class_ids, inst.scores, strict=True):
        pixels = (inst.assignment == k) & (inst.foreground >= 0.5)
        (label,) = np.unique(labels[pixels])
        np.testing.assert_array_equal(pixels, labels == label)
        found[int(label)] = int(c)
        assert s == pytest.approx(1.0, abs=1e-3)
    assert found == {1: 2, 2: 5, 3: 2}
    masks = full_size_masks(inst, labels.shape)
    for m, k in zip(masks, inst.keep, strict=True):
        label = labels[inst.assignment == k][labels[inst.assignment == k] > 0][0]
        np.testing.assert_array_equal(m, labels == label)
        up = full_size_masks(inst, (24, 32))[list(inst.keep).index(k)]
        np.testing.assert_array_equal(up, np.kron(labels == label, np.ones((2, 2), bool)))


@pytest.mark.parametrize("size", [(48, 64), (50, 70), (13, 17)])
def test_box_resize_equals_whole_map_resize(size):
    rng = np.random.default_rng(0)
    h, w = 12, 16
    x = rng.random((h, w)).astype(np.float32)
    ref = torch.nn.functional.interpolate(
        torch.from_numpy(x)[None, None], size=size, mode="bilinear", align_corners=False
    )[0, 0].numpy()
    A, B = bilinear_matrix(size[0], h), bilinear_matrix(size[1], w)
    np.testing.assert_allclose(A @ x @ B.T, ref, atol=1e-5)
    # masks: the reference resizes every instance's soft mask over the whole frame
    assignment = rng.integers(0, 4, (h, w))
    fg = np.where(rng.random((h, w)) < 0.4, 0.0, rng.random((h, w))).astype(np.float32)
    keep = np.array([2, 0, 3])
    inst = Instances(assignment, fg, np.zeros((4, 2), np.int64), keep, *[None] * 4)
    soft = np.stack([(assignment == k) * np.where(fg >= SOFT_FLOOR, fg, 0) for k in inst.keep])
    up = torch.nn.functional.interpolate(
        torch.from_numpy(soft.astype(np.float32))[None], size=size, mode="bilinear"
    )[0].numpy()
    want = (up.max(0) >= 0.5) & (up.argmax(0) == np.arange(3)[:, None, None])
    np.testing.assert_array_equal(full_size_masks(inst, size), want)


def test_postprocess_drops_small_and_handles_no_centres():
    labels = np.zeros((10, 10), np.uint8)
    labels[2:6, 2:6] = 1
    labels[8, 8] = 2
    heads = _perfect_heads(labels, np.array([1, 4]))
    inst = group_instances(*heads, PostConfig(nms_kernel=3, min_pixels=2))
    assert inst.class_ids.tolist() == [1]
    np.testing.assert_allclose(inst.class_probs.sum(1), 1.0)  # every category's score
    assert inst.class_probs.shape[0] == 1 and inst.class_probs[0].argmax() == 0
    empty = group_instances(heads[0], torch.zeros(10, 10), heads[2], PostConfig())
    assert len(empty.keep) == 0 and full_size_masks(empty, (20, 20)).shape == (0, 20, 20)
    assert empty.class_probs.shape == (0, inst.class_probs.shape[1])


@pytest.mark.parametrize("stride,size", [(4, (60, 80)), (2, (33, 45))])
def test_model_output_shapes(stride, size):
    cfg = NetConfig(widths=(4, 8, 8, 8, 8), decoder=(8, 8, 8, 8), head=8, out_stride=stride)
    net = SegNet(cfg)
    x = torch.randn(2, 5, *size)
    out = net(x)
    h, w = -(-size[0] // stride), -(-size[1] // stride)
    assert out["semantic"].shape == (2, 7, h, w)
    assert out["center"].shape == (2, 1, h, w)
    assert out["offset"].shape == (2, 2, h, w)
    sum(v.sum() for v in out.values()).backward()
    assert all(p.grad is not None for p in net.parameters())
    with pytest.raises(InputError, match="expected"):
        net(torch.zeros(1, 3, 32, 32))
    for _ in range(3):  # running statistics away from their initial values
        net(torch.randn(2, 5, *size) * 3 + 1)
    net.eval()
    with torch.no_grad():
        want = net(x)
        got = fuse_batchnorm(net)(x)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())
    for k in want:
        torch.testing.assert_close(got[k], want[k], atol=1e-4, rtol=1e-4)


def test_inputs_resize_and_normalise():
    cfg = InputConfig(width=160, height=120)
    assert input_size_for(480, 640, cfg) == (120, 160)
    assert input_size_for(720, 1280, cfg)[0] * 16 == pytest.approx(
        input_size_for(720, 1280, cfg)[1] * 9, rel=0.05
    )
    rgb = np.full((240, 320, 3), 128, np.uint8)
    depth = np.ones((240, 320), np.float32)
    depth[:, :160] = 0  # missing on the left half
    depth[:2, 160:162] = 3.0
    small_rgb, small_depth = resize_frame(rgb, depth, (120, 160))
    assert small_rgb.shape == (120, 160, 3) and small_depth[:, :80].max() == 0
    assert small_depth[0, 80] == pytest.approx(3.0) and small_depth[5, 100] == pytest.approx(1.0)
    x = normalize_input(small_rgb, small_depth, cfg)
    assert x.shape == (5, 120, 160) and x[4, 0, 0] == 0 and x[4, 0, 100] == 1
    assert x[3, 0, 80] == pytest.approx(np.log(3.0) / cfg.depth_log_std)


def test_config_overrides():
    cfg = load_segmenter_config(
        None, ["optim.lr=3e-4", "model.widths=[8,8,16,16,32]", "input.width=160"]
    )
    assert cfg.optim.lr == 3e-4 and cfg.model.widths == (8, 8, 16, 16, 32)
    assert cfg.input.width == 160
    with pytest.raises(InputError, match="optim.lrr"):
        load_segmenter_config(None, ["optim.lrr=1"])
    with pytest.raises(InputError, match="list of integers"):
        load_segmenter_config(None, ["model.widths=wide"])
    with pytest.raises(InputError, match="expected an integer"):
        load_segmenter_config(None, ["schedule.iterations=many"])
