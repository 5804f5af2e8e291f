"""The category network: inputs, the joining formula, training, resume, samples, inference."""

import numpy as np
import pytest
import torch

from cass.datasets.generate import GenerateConfig, generate
from cass.datasets.reader import NocsDataset
from cass.errors import InputError
from cass.geometry.projection import Intrinsics
from cass.segmentation import BuiltinSegmenter
from cass.segmentation.category_net import (
    CategoryNet,
    CategoryNetConfig,
    CategoryRescorer,
    category_input,
    table_channels,
    table_heights,
)
from cass.segmentation.category_samples import CategorySamples, collect_category_samples
from cass.segmentation.category_train import (
    CategoryConfig,
    batch_inputs,
    category_accuracy,
    train_category,
)
from cass.segmentation.model import NetConfig, SegNet
from cass.segmentation.postprocess import Instances

SMALL = Intrinsics(577.5 / 4, 577.5 / 4, 79.5, 59.5, 160, 120)


def test_input_keeps_metric_size_and_centres_on_the_median():
    rng = np.random.default_rng(0)
    points = rng.normal([0.1, -0.2, 0.8], [0.03, 0.05, 0.01], (300, 3))
    colors = rng.integers(0, 256, (300, 3), dtype=np.uint8)
    x = category_input(points, colors, 128, np.random.default_rng(1))
    assert x.shape == (128, 6) and x.dtype == np.float32
    np.testing.assert_allclose(np.median(x[:, :3], 0), 0.0, atol=0.01)
    np.testing.assert_allclose(x[:, :3].std(0), [0.03, 0.05, 0.01], rtol=0.25)  # metres kept
    assert -0.5 <= x[:, 3:].min() and x[:, 3:].max() <= 0.5
    assert category_input(points[:5], colors[:5], 16, np.random.default_rng(1)).shape == (16, 6)


def test_table_channels_hold_the_clipped_height_and_the_plane_flag():
    rng = np.random.default_rng(0)
    points = rng.normal([0.0, 0.0, 0.8], 0.02, (50, 3))
    colors = rng.integers(0, 256, (50, 3), dtype=np.uint8)
    heights = np.linspace(-0.1, 0.5, 50)  # past both ends of HEIGHT_RANGE_M
    x = category_input(points, colors, 50, np.random.default_rng(1), heights, table=True)
    y = category_input(points, colors, 50, np.random.default_rng(1))
    assert x.shape == (50, 8)
    np.testing.assert_array_equal(x[:, :6], y)  # the same draw, two more channels
    h = x[:, 6] / 4.0  # HEIGHT_SCALE
    assert h.min() == pytest.approx(-0.05) and h.max() == pytest.approx(0.35)
    assert (x[:, 7] == 1).all()
    # a drawn point keeps its own height: the channel matches the height of its xyz
    pick = np.random.default_rng(1).choice(50, 50, replace=False)
    np.testing.assert_allclose(h, np.clip(heights[pick], -0.05, 0.35), rtol=1e-6)
    no_table = category_input(points, colors, 50, np.random.default_rng(1), None, table=True)
    np.testing.assert_array_equal(no_table[:, 6:], 0.0)
    np.testing.assert_array_equal(table_channels(None, 3), np.zeros((3, 2)))


def _table_frame(K, H=120, W=160, plane_depth=1.0, tilt_deg=30.0):
    """Depth of a tilted plane (the table) with a box standing 0.1 m above it in the middle;
    returns depth, the box mask and the plane's (normal, offset) facing the camera."""
    t = np.deg2rad(tilt_deg)
    normal = np.array([0.0, -np.cos(t), -np.sin(t)])  # up, towards the camera
    offset = -normal @ np.array([0.0, 0.0, plane_depth])
    v, u = np.mgrid[0:H, 0:W]
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
    depth = -offset / (rays @ normal)
    box = np.zeros((H, W), bool)
    box[50:70, 70:90] = True
    lifted = -(offset - 0.1) / (rays @ normal)  # a plane 0.1 m above the table
    depth = np.where(box, lifted, depth)
    return depth, box, normal, offset


def test_table_heights_measure_points_above_the_fitted_plane():
    K = SMALL.K
    depth, box, normal, offset = _table_frame(K)
    from cass.geometry.projection import backproject_mask

    points, _ = backproject_mask(depth, K, box)
    (heights,) = table_heights(depth, K, box[None], [points])
    np.testing.assert_allclose(heights, 0.1, atol=2e-3)
    # no table around the mask (all depth missing but the box): no heights
    bare = np.where(box, depth, 0.0)
    assert table_heights(bare, K, box[None], [points]) == [None]


@pytest.mark.parametrize("table", [False, True])
def test_network_shapes_and_gradients(table):
    net = CategoryNet(CategoryNetConfig(width=8, points=32, num_classes=6, table=table))
    x = torch.randn(4, 32, 8 if table else 6, requires_grad=True)
    out = net(x)
    assert out.shape == (4, 7)
    out.sum().backward()
    assert all(p.grad is not None for p in net.parameters())
    with pytest.raises(InputError, match="category width"):
        CategoryNetConfig(width=0)


def test_joining_formula_by_hand():
    net = CategoryNet(CategoryNetConfig(width=8, points=16, num_classes=2))
    p = np.array([[0.2, 0.5, 0.3]])  # not an object, class 1, class 2
    q = np.array([[0.5, 0.5]])
    probs, score = CategoryRescorer(net, prob_weight=1.0).combine(p, q, np.array([0.5]))
    np.testing.assert_allclose(probs, [[0.625, 0.375]])
    np.testing.assert_allclose(score, [0.8 * 0.625])
    q2 = np.array([[0.1, 0.9]])  # the 2D network disagrees: 0.05 against 0.27
    probs, score = CategoryRescorer(net, 1.0, peak_weight=1.0).combine(p, q2, np.array([0.5]))
    np.testing.assert_allclose(probs, [[0.05 / 0.32, 0.27 / 0.32]])
    np.testing.assert_allclose(score, [0.8 * 0.27 / 0.32 * 0.5])
    alone, _ = CategoryRescorer(net, prob_weight=0.0).combine(p, q2, np.array([1.0]))
    np.testing.assert_allclose(alone, [[0.625, 0.375]])  # the category network alone


def _shapes(n: int, points: int = 64, seed: int = 0) -> CategorySamples:
    """Separable by size alone: 0 a flat 40 cm patch, 1 a 3 cm ball, 2 a 10 cm ball."""
    rng = np.random.default_rng(seed)
    label = rng.integers(0, 3, n)
    d = rng.normal(size=(n, points, 3))
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    radius = np.array([0.0, 0.03, 0.10])[label][:, None, None]
    flat = rng.uniform(-0.2, 0.2, (n, points, 3)) * [1.0, 1.0, 0.0]
    xyz = np.where(label[:, None, None] == 0, flat, d * radius) + [0.0, 0.0, 0.8]
    return CategorySamples(
        points=xyz.astype(np.float32),
        colors=rng.integers(0, 256, (n, points, 3), dtype=np.uint8),
        height=np.full((n, points), np.nan, np.float32),
        label=label.astype(np.int64),
        class_probs=np.full((n, 2), 0.5, np.float32),
        peak=np.ones(n, np.float32),
        frame=np.arange(n),
    )


TINY = dict(width=8, points=32, sample_points=64, batch_size=16, lr=3e-3, decay_at=0)


def test_training_learns_sizes_and_lowers_the_loss():
    torch.set_num_threads(1)
    cfg = CategoryConfig(iterations=150, log_every=10, **TINY)
    losses = []
    net = train_category(_shapes(256), cfg, 0, "cpu", log=lambda i, v: losses.append(v))
    assert losses[-1]["category/loss"] < 0.5 * losses[0]["category/loss"]
    r = category_accuracy(CategoryRescorer(net, prob_weight=0.0), _shapes(120, seed=1))
    assert r["right"] > 0.9 and r["right_2d"] == pytest.approx(0.5, abs=0.15)
    assert r["rejected"] > 0.9


def test_resume_ends_with_the_weights_of_an_uninterrupted_run():
    torch.set_num_threads(1)
    samples = _shapes(64)
    cfg = CategoryConfig(iterations=8, checkpoint_every=4, **TINY)
    whole = train_category(samples, cfg, 3, "cpu")
    states = []
    train_category(
        samples,
        CategoryConfig(iterations=4, checkpoint_every=4, **TINY),
        3,
        "cpu",
        save=states.append,
    )
    resumed = train_category(samples, cfg, 3, "cpu", checkpoint=states[-1])
    for k, v in whole.state_dict().items():
        assert torch.equal(v, resumed.state_dict()[k]), k


def test_batches_draw_distinct_points_of_each_sample():
    samples = _shapes(4, points=64)
    x, y = batch_inputs(samples, np.arange(4), 32, np.random.default_rng(0))
    assert x.shape == (4, 32, 6) and y.tolist() == samples.label.tolist()
    for i in range(4):  # a subset without repeats of the stored points
        assert len(np.unique(x[i, :, :3].numpy(), axis=0)) == 32


def test_batches_carry_each_drawn_points_height():
    samples = _shapes(3, points=64)
    # each point's height is its own z minus 0.7 m, so a drawn point's channel can be checked
    samples.height[:2] = samples.points[:2, :, 2] - 0.7
    x, _ = batch_inputs(samples, np.arange(3), 32, np.random.default_rng(0), table=True)
    plain, _ = batch_inputs(samples, np.arange(3), 32, np.random.default_rng(0))
    assert x.shape == (3, 32, 8)
    np.testing.assert_array_equal(x[..., :6], plain)
    z = x[:2, :, 2].numpy() + np.median(samples.points[:2, :, 2], axis=1, keepdims=True)
    np.testing.assert_allclose(x[:2, :, 6] / 4.0, np.clip(z - 0.7, -0.05, 0.35), atol=1e-5)
    assert (x[:2, :, 7] == 1).all()
    np.testing.assert_array_equal(x[2, :, 6:], 0.0)  # NaN: no table found


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    root = tmp_path_factory.mktemp("cat_data")
    cfg = GenerateConfig(
        out=str(root),
        split="val",
        frames=2,
        seed=5,
        frames_per_scene=2,
        intrinsics=SMALL,
        noise=False,
    )
    generate(cfg, progress=False)
    return NocsDataset(root, "val")


class GtCandidates:
    """A stand-in 2D network: the ground-truth masks, then a patch of the table."""

    def candidates(self, rgb, depth):
        rec = self.record
        masks = [rec.mask == i for i in rec.instance_ids]
        table = np.zeros(rec.mask.shape, bool)
        table[-12:, :30] = True
        masks.append(table & (rec.mask == 0))
        n = len(masks)
        probs = np.full((n, 6), 1 / 6)
        inst = Instances(None, None, None, np.arange(n), None, None, probs, np.ones(n))
        return inst, np.stack(masks)


def test_samples_are_labelled_by_the_ground_truth_they_overlap(frames):
    seg = GtCandidates()
    seg.record = frames[0]
    from cass.segmentation import category_samples

    rows = category_samples._frame_samples(seg, frames[0], 0, 32, np.random.default_rng(0))
    labels = [r[3] for r in rows]
    assert labels == [*frames[0].class_ids.tolist(), 0]  # the table patch is no object
    assert all(r[0].shape == (32, 3) and r[1].dtype == np.uint8 for r in rows)
    # heights above the table fitted around the candidates: the table patch lies on it,
    # every object reaches above it
    heights = [r[2] for r in rows]
    assert all(h.shape == (32,) and not np.isnan(h).any() for h in heights)
    assert np.abs(heights[-1]).max() < 0.01
    assert all(np.percentile(h, 90) > 0.03 for h in heights[:-1])

    # the whole split: every frame's candidates, with the 2D probabilities and frame index
    class PerFrame(GtCandidates):
        def candidates(self, rgb, depth):
            self.record = next(r for r in frames if np.array_equal(r.color, rgb))
            return super().candidates(rgb, depth)

    s = collect_category_samples(PerFrame(), frames, n_points=16)
    n = [len(r.class_ids) for r in frames]
    assert s.label.tolist() == [*frames[0].class_ids, 0, *frames[1].class_ids, 0]
    assert s.frame.tolist() == [0] * (n[0] + 1) + [1] * (n[1] + 1)
    assert s.points.shape == (sum(n) + 2, 16, 3) and s.class_probs.shape == (sum(n) + 2, 6)
    assert s.height.shape == (sum(n) + 2, 16)
    np.testing.assert_allclose(s.class_probs.sum(1), 1.0, rtol=1e-5)


def test_a_category_network_of_an_older_file_reads_no_table():
    old = CategoryNetConfig(width=8, points=16).to_dict()
    del old["table"]  # written before the table channels existed
    assert CategoryNetConfig.from_dict(old).table is False


@pytest.mark.parametrize("table", [False, True])
def test_segmenter_with_a_category_network_names_from_depth(frames, tmp_path, table):
    from cass.segmentation.export import export_segmenter
    from cass.segmentation.inputs import InputConfig
    from cass.segmentation.postprocess import PostConfig

    torch.manual_seed(0)
    net = SegNet(NetConfig(widths=(4, 8, 8, 8, 8), decoder=(8, 8, 8, 8), head=8))
    with torch.no_grad():  # a heatmap with peaks everywhere: plenty of candidates
        net.center[-1].bias.fill_(1.0)
    config = CategoryNetConfig(width=8, points=16, table=table)
    cat = CategoryRescorer(CategoryNet(config), 0.5, 0.0)
    payload = {
        "model": net.state_dict(),
        "net": net.cfg.to_dict(),
        "input": InputConfig(width=160, height=120).to_dict(),
        "post": PostConfig(center_threshold=0.0).to_dict(),
        "categories": ["bottle", "bowl", "camera", "can", "laptop", "mug"],
        "score_threshold": 0.0,
        "category": cat.to_dict(),
    }
    export_segmenter(tmp_path / "segmenter.pt", payload)
    seg = BuiltinSegmenter.from_checkpoint(tmp_path / "segmenter.pt")
    assert seg.category is not None and seg.category.prob_weight == 0.5
    assert seg.category.net.config.table is table
    rec = frames[0]
    with_depth = seg(rec.color, rec.depth, K=rec.intrinsics.K, score_threshold=0.0)
    without = seg(rec.color, rec.depth, score_threshold=0.0)  # no K: the 2D network's classes
    seg.category = None
    plain = seg(rec.color, rec.depth, K=rec.intrinsics.K, score_threshold=0.0)
    assert with_depth and without and [d.score for d in without] == [d.score for d in plain]
    assert [d.score for d in with_depth] != [d.score for d in without]  # rescored
    for d in with_depth + without:
        np.testing.assert_allclose(d.class_scores.sum(), 1.0, rtol=1e-5)
        assert d.class_id == int(np.argmax(d.class_scores)) + 1
    assert [d.score for d in with_depth] == sorted((d.score for d in with_depth), reverse=True)
