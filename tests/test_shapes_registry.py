"""Instance ids, disjoint split seed ranges and input errors of the shape registry."""

from __future__ import annotations

import numpy as np
import pytest

from cass.errors import InputError
from cass.shapes import SEEDS_PER_SPLIT, SHAPE_CATEGORIES, SPLITS, instance_seeds, make_shape
from cass.shapes.library import ProceduralSource
from cass.shapes.registry import instance_name, make_shapes, seed_of, split_of_seed


def test_split_ranges_are_disjoint_and_ordered():
    sets = {s: set(instance_seeds(s, 5000).tolist()) for s in SPLITS}
    assert not sets["train"] & sets["val"] and not sets["train"] & sets["test"]
    assert not sets["val"] & sets["test"]
    # whole ranges, not just these samples: the end of train is below the start of val
    last_train = instance_seeds("train", 1, SEEDS_PER_SPLIT - 1)[0]
    assert last_train < instance_seeds("val", 1)[0] < instance_seeds("test", 1)[0]
    for split in SPLITS:
        assert {split_of_seed(int(s)) for s in instance_seeds(split, 10, 777)} == {split}


def test_instance_seeds_values():
    np.testing.assert_array_equal(instance_seeds("train", 3), [0, 1, 2])
    np.testing.assert_array_equal(
        instance_seeds("test", 2, start=5), [2 * SEEDS_PER_SPLIT + 5, 2 * SEEDS_PER_SPLIT + 6]
    )
    assert instance_seeds("val", 4).dtype == np.int64


def test_instance_names_round_trip():
    assert instance_name(42) == "seed00042"
    assert seed_of("seed00042") == 42
    assert seed_of(instance_name(2_000_123)) == 2_000_123
    shape = make_shape("can", 2_000_123)
    assert shape.instance == "seed2000123" and shape.meta["split"] == "test"


def test_make_shapes_matches_make_shape():
    shapes = make_shapes("bowl", "val", 2, start=3)
    assert [s.instance for s in shapes] == [
        instance_name(SEEDS_PER_SPLIT + 3),
        instance_name(SEEDS_PER_SPLIT + 4),
    ]
    assert np.array_equal(shapes[0].vertices, make_shape("bowl", SEEDS_PER_SPLIT + 3).vertices)


def test_procedural_source():
    src = ProceduralSource()
    assert "distractor" in src.categories()
    names = src.instances("mug", "test", n=3)
    assert names[0] == instance_name(2 * SEEDS_PER_SPLIT)
    assert src.load("mug", names[1]).instance == names[1]
    rng = np.random.default_rng(0)
    drawn = src.draw("laptop", rng, split="val")
    assert drawn.meta["split"] == "val"


def test_category_names_are_case_insensitive():
    assert make_shape(" Mug ", 1).category == "mug"
    assert set(SHAPE_CATEGORIES) == {
        "bottle",
        "bowl",
        "camera",
        "can",
        "laptop",
        "mug",
        "distractor",
    }


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: make_shape("cup", 1), r"unknown category 'cup'; expected one of bottle"),
        (lambda: make_shape(3, 1), r"unknown category 3"),
        (lambda: make_shape("mug", -1), r"seed must be a non-negative integer, got -1"),
        (lambda: make_shape("mug", 1.5), r"seed must be a non-negative integer, got 1.5"),
        (lambda: make_shape("mug", True), r"seed must be a non-negative integer"),
        (
            lambda: instance_seeds("train", 0),
            r"n \(number of instances\) must be a positive integer, got 0",
        ),
        (lambda: instance_seeds("train", -3), r"must be a positive integer, got -3"),
        (
            lambda: instance_seeds("train", 2, start=-1),
            r"start must be a non-negative integer, got -1",
        ),
        (
            lambda: instance_seeds("testing", 2),
            r"unknown split 'testing'; expected one of train, val, test",
        ),
        (
            lambda: instance_seeds("val", 10, start=SEEDS_PER_SPLIT - 5),
            r"exceed the 1000000 seeds of split 'val'",
        ),
        (lambda: seed_of("mug_01"), r"instance 'mug_01' is not a procedural id"),
    ],
)
def test_errors(call, match):
    with pytest.raises(InputError, match=match):
        call()
