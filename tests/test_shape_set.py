"""ShapeCloudDataset: the canonical shape set of the mixed batches."""

import numpy as np
import pytest
import torch

from cass.datasets.shape_set import ShapeCloudDataset, collate_shapes
from cass.errors import InputError
from cass.shapes import canonical_clouds


@pytest.fixture(scope="module")
def shapes():
    return ShapeCloudDataset(["mug", "can"], n_per_category=3, m=64)


def test_items_are_the_canonical_clouds(shapes):
    assert len(shapes) == 6 and shapes.categories == ("mug", "can")
    item = shapes[0]
    assert set(item) == {"shapes", "shape_class_id"}
    assert item["shapes"].shape == (64, 3) and item["shapes"].dtype == torch.float32
    assert item["shape_class_id"].shape == () and item["shape_class_id"].dtype == torch.int64
    mugs = canonical_clouds("mug", "train", 3, 64)
    cans = canonical_clouds("can", "train", 3, 64)
    for i in range(3):
        np.testing.assert_array_equal(shapes[i]["shapes"].numpy(), mugs[i])
        np.testing.assert_array_equal(shapes[3 + i]["shapes"].numpy(), cans[i])
    assert [int(shapes[i]["shape_class_id"]) for i in range(6)] == [6, 6, 6, 4, 4, 4]
    assert torch.equal(shapes[(1, 5)]["shapes"], shapes[1]["shapes"])  # fixed without resample
    batch = collate_shapes([shapes[0], shapes[4]])
    assert batch["shapes"].shape == (2, 64, 3) and batch["shape_class_id"].tolist() == [6, 4]


def test_the_shape_set_covers_the_instances_in_train_frames():
    """Train frames draw their instances from the first ``DEFAULT_POOL`` train seeds, and
    the shape set is the clouds of the first ``n_per_category`` train seeds."""
    from cass.datasets.generate import DEFAULT_POOL
    from cass.shapes import instance_seeds, make_shape, sample_points

    ds = ShapeCloudDataset("bowl", n_per_category=2, m=16)
    seeds = instance_seeds("train", DEFAULT_POOL["train"])[:2]
    for i, s in enumerate(seeds):
        expect = sample_points(make_shape("bowl", int(s)), 16, seed=int(s))
        np.testing.assert_array_equal(ds[i]["shapes"].numpy(), expect)
    assert ds.class_ids.tolist() == [2, 2]


def test_resampled_points_per_epoch_seed():
    ds = ShapeCloudDataset("can", n_per_category=2, m=50, resample=True, pool=4)
    assert ds.clouds.shape == (2, 200, 3)
    a, b, c = ds[(0, 1)]["shapes"], ds[(0, 1)]["shapes"], ds[(0, 2)]["shapes"]
    assert a.shape == (50, 3) and torch.equal(a, b) and not torch.equal(a, c)
    pool = {tuple(p) for p in ds.clouds[0].tolist()}
    assert all(tuple(p) in pool for p in a.tolist())
    assert len({tuple(p) for p in a.tolist()}) == 50  # without replacement


def test_from_arrays_and_bad_input():
    clouds = np.random.default_rng(0).normal(size=(4, 100, 3)).astype(np.float32)
    ds = ShapeCloudDataset.from_arrays(clouds, [1, 1, 5, 5], m=30)
    assert len(ds) == 4 and ds.categories == ("bottle", "laptop")
    assert ds[2]["shapes"].shape == (30, 3) and int(ds[2]["shape_class_id"]) == 5
    whole = ShapeCloudDataset.from_arrays(clouds, [1, 1, 5, 5])
    np.testing.assert_array_equal(whole[3]["shapes"].numpy(), clouds[3])
    with pytest.raises(InputError, match="expected \\(N, K, 3\\)"):
        ShapeCloudDataset.from_arrays(clouds[:, :, :2], [1, 1, 5, 5])
    with pytest.raises(InputError, match="unknown category"):
        ShapeCloudDataset("teapot", n_per_category=1)
    with pytest.raises(InputError, match="n_per_category"):
        ShapeCloudDataset("mug", n_per_category=0)
    with pytest.raises(IndexError):
        ds[4]
