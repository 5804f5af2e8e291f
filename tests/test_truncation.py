"""Truncation augmentation: a synthetic image edge through the object (augment.truncate)."""

from dataclasses import replace

import numpy as np
import pytest
import torch
from benchmark_scripts import load_benchmark

from cass.datasets.augment import AugmentConfig, truncate_image
from cass.datasets.crops import border_proximity, tight_box
from cass.datasets.generate import GenerateConfig, generate
from cass.datasets.instances import InstanceDataset
from cass.datasets.item import _TRUNCATE, make_item, truncate_window
from cass.errors import InputError
from cass.geometry.projection import Intrinsics, project
from cass.training.config import load_config

SMALL = Intrinsics(577.5 / 2, 577.5 / 2, 159.5, 119.5, 320, 240)
KW = dict(crop_size=64, n_points=200, n_model_points=300)
CUT_ALWAYS = AugmentConfig(
    color=False, depth_noise=False, mask=False, crop=False, truncate=True, truncate_probability=1
)
GT = ["R", "t", "size", "model_points", "class_id", "symmetric", "instance_id"]


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    out = tmp_path_factory.mktemp("truncation")
    generate(
        GenerateConfig(
            out=str(out),
            split="train",
            frames=4,
            seed=3,
            noise=False,
            intrinsics=SMALL,
            instances=3,
            points=2000,
        ),
        progress=False,
    )
    return InstanceDataset(out, "train", cache="off", **KW)


def test_truncate_image_moves_one_edge_into_the_box():
    tight = np.array([40, 100, 120, 160])  # 80 px tall, 60 px wide
    cfg = AugmentConfig(truncate=True, truncate_probability=0.5, truncate_max=0.4)
    edges, cut = [], 0
    for seed in range(2000):
        image = truncate_image(tight, (240, 320), cfg, np.random.default_rng(seed))
        if image is None:
            continue
        cut += 1
        moved = np.nonzero(image != [0, 0, 240, 320])[0]
        assert len(moved) == 1
        edge = int(moved[0])
        edges.append(edge)
        extent = 80 if edge in (0, 2) else 60
        lost = abs(int(image[edge]) - int(tight[edge]))
        assert round(0.05 * extent) <= lost <= round(0.4 * extent)
    assert abs(cut / 2000 - 0.5) < 0.05
    assert np.bincount(edges).min() > 0.2 * cut  # all four edges, about equally
    never = AugmentConfig(truncate=True, truncate_probability=0.0)
    assert truncate_image(tight, (240, 320), never, np.random.default_rng(0)) is None
    # a box one pixel wide cannot lose a column and keep one: some draws are not made
    thin = np.array([40, 100, 120, 101])
    always = AugmentConfig(truncate=True, truncate_probability=1.0)
    drawn = [truncate_image(thin, (240, 320), always, np.random.default_rng(s)) for s in range(40)]
    assert any(d is None for d in drawn) and any(d is not None for d in drawn)


def _cut(ds, i, seed, aug=CUT_ALWAYS):
    """The window and the smaller image's box make_item will use, or None if no cut is made."""
    window = ds.window(i)
    truncated = truncate_window(window, ds.spec, aug, np.random.default_rng([*seed, _TRUNCATE]))
    return window, None if truncated is None else truncated[0]


def _inside(item, window, image):
    """Whether the item's points project into ``image (4,)`` and its crop box lies in it."""
    uv = np.rint(project(item["points"].numpy().astype(np.float64), window.K)).astype(int)
    cols, rows = uv[:, 0], uv[:, 1]
    y1, x1, y2, x2 = image.tolist()
    b = item["bbox"].numpy()
    in_box = np.all(b[:2] >= image[:2]) and np.all(b[2:] <= image[2:])
    return bool(np.all((rows >= y1) & (rows < y2) & (cols >= x1) & (cols < x2)) and in_box)


def test_truncated_items_look_cut_by_an_image_edge(ds):
    """Points only inside the smaller image, the crop a square inside it, ``border`` from its
    edges and the cut mask's box, the ground truth untouched."""
    made = 0
    for i in range(len(ds)):
        seed = (0, 0, i)
        window, image = _cut(ds, i, seed)
        plain = make_item(window, ds.spec, None, seed)
        item = make_item(window, ds.spec, CUT_ALWAYS, seed)
        assert all(torch.equal(plain[k], item[k]) for k in GT)
        if image is None:
            continue  # the cut was not made (e.g. the crop would leave the window)
        made += 1
        assert _inside(item, window, image)
        b = item["bbox"].numpy()
        assert b[2] - b[0] == b[3] - b[1]
        uv = np.rint(project(item["points"].numpy().astype(np.float64), window.K)).astype(int)
        cols, rows = uv[:, 0], uv[:, 1]
        y1, x1, y2, x2 = image.tolist()
        full = np.zeros(window.image_size, bool)
        oy, ox = window.origin
        h, w = window.mask.shape
        full[oy : oy + h, ox : ox + w] = window.mask
        kept = np.zeros_like(full)
        kept[y1:y2, x1:x2] = full[y1:y2, x1:x2]
        near = border_proximity(rows - y1, cols - x1, (y2 - y1, x2 - x1), tight_box(kept))
        np.testing.assert_allclose(item["border"].numpy(), near, atol=1e-6)
        edge = int(np.nonzero(image != [0, 0, *window.image_size])[0][0])
        assert item["border"][:, edge].max() > 0.8  # points reach the new edge
    assert made >= len(ds) // 3, (made, len(ds))


def test_with_every_transform_on_nothing_comes_from_beyond_the_edge(ds):
    """Crop jitter (also a large one) and mask dilation stay inside the smaller image."""
    made = 0
    for aug in (
        AugmentConfig(truncate=True, truncate_probability=1),
        AugmentConfig(truncate=True, truncate_probability=1, crop_scale=0.5, mask_pixels=4),
    ):
        for i in range(len(ds)):
            for epoch in range(3):
                seed = (0, epoch, i)
                window, image = _cut(ds, i, seed, aug)
                if image is None:
                    continue
                made += 1
                assert _inside(make_item(window, ds.spec, aug, seed), window, image)
    assert made >= len(ds), (made, len(ds))


def test_no_cut_drawn_or_made_changes_nothing(ds):
    never = AugmentConfig(
        color=False,
        depth_noise=False,
        mask=False,
        crop=False,
        truncate=True,
        truncate_probability=0.0,
    )
    greedy = replace(ds.spec, min_points=10**6)  # every cut leaves too few points
    for i in range(len(ds)):
        window, seed = ds.window(i), (0, 0, i)
        plain = make_item(window, ds.spec, None, seed)
        for spec, aug in ((ds.spec, never), (greedy, CUT_ALWAYS)):
            item = make_item(window, spec, aug, seed)
            assert all(torch.equal(plain[k], item[k]) for k in plain if k != "frame")


def test_truncation_settings_are_checked_and_reach_the_training_config():
    with pytest.raises(InputError, match=r"augment\.truncate_probability=1\.5"):
        AugmentConfig(truncate_probability=1.5)
    with pytest.raises(InputError, match=r"augment\.truncate_max=0\.95"):
        AugmentConfig(truncate_max=0.95)
    assert not AugmentConfig().truncate and not AugmentConfig.off().active
    assert CUT_ALWAYS.active  # truncation alone is an active augmentation
    cfg = load_config(None, ["augment.truncate=true", "augment.truncate_max=0.3"])
    assert cfg.augment.truncate and cfg.augment.truncate_max == 0.3


def test_the_truncation_rate_benchmark_counts_every_drawn_cut_once(ds):
    script = load_benchmark("truncation_rate")
    counts = script.made_and_drawn(ds, samples=10**6, seed=1)  # every instance once
    assert sum(d for _, d in counts.values()) == len(ds)
    assert all(0 <= m <= d for m, d in counts.values())
    assert 0 < sum(m for m, _ in counts.values()) < len(ds)  # some cuts made, some not
    assert counts == script.made_and_drawn(ds, samples=10**6, seed=1)  # seeded
