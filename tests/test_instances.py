"""InstanceDataset: items, the ground-truth chain, augmentation, the index and the cache."""

import pickle
import shutil
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from cass.categories import by_name, is_symmetric
from cass.datasets import instance_cache
from cass.datasets.augment import AugmentConfig
from cass.datasets.crops import (
    border_proximity,
    crop_coords,
    square_box,
    tight_box,
    window_box,
)
from cass.datasets.generate import GenerateConfig, generate
from cass.datasets.instance_cache import InstanceCache, build_instance_cache
from cass.datasets.instances import InstanceDataset, collate_instances
from cass.datasets.item import RGB_MEAN, RGB_STD, InputSpec, make_item
from cass.datasets.reader import NocsDataset
from cass.datasets.window import window_from_record
from cass.errors import InputError
from cass.geometry.projection import REAL_INTRINSICS, Intrinsics, backproject, project

SMALL = Intrinsics(577.5 / 2, 577.5 / 2, 159.5, 119.5, 320, 240)
KW = dict(crop_size=64, n_points=200, n_model_points=300)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """Six noise-free 320x240 frames holding all six classes and a mug with a hidden handle;
    model clouds of 8000 points (dense enough to measure surface distances in mm)."""
    out = tmp_path_factory.mktemp("instances")
    cfg = GenerateConfig(
        out=str(out),
        split="train",
        frames=6,
        seed=1,
        noise=False,
        frames_per_scene=3,
        intrinsics=SMALL,
        instances=3,
        points=8000,
    )
    generate(cfg, progress=False)
    generate(
        GenerateConfig(
            out=str(out),
            split="val",
            frames=2,
            seed=2,
            noise=False,
            frames_per_scene=2,
            intrinsics=SMALL,
            categories="bowl",
        ),
        progress=False,
    )
    return out


@pytest.fixture(scope="module")
def records(root):
    return {r.name: r for r in NocsDataset(root, "train")}


@pytest.fixture(scope="module")
def ds(root):
    return InstanceDataset(root, "train", cache="off", **KW)


def _equal(a: dict, b: dict, keys=None) -> bool:
    for k in keys or a:
        if torch.is_tensor(a[k]):
            if not torch.equal(a[k], b[k]):
                return False
        elif a[k] != b[k]:
            return False
    return True


def test_item_shapes_and_dtypes(ds):
    assert len(ds) == 23 and ds.skipped_few_points == 0
    item = ds[0]
    expect = {
        "rgb": ((3, 64, 64), torch.float32),
        "choose": ((200,), torch.int64),
        "points": ((200, 3), torch.float32),
        "border": ((200, 4), torch.float32),
        "class_id": ((), torch.int64),
        "model_points": ((300, 3), torch.float32),
        "R": ((3, 3), torch.float32),
        "t": ((3,), torch.float32),
        "size": ((3,), torch.float32),
        "symmetric": ((), torch.bool),
        "instance_id": ((), torch.int64),
        "bbox": ((4,), torch.int64),
    }
    for k, (shape, dtype) in expect.items():
        assert item[k].shape == shape and item[k].dtype == dtype, k
    assert isinstance(item["frame"], str) and item["frame"].startswith("train/")
    assert set(item) == set(expect) | {"frame"}
    assert int(item["choose"].min()) >= 0 and int(item["choose"].max()) < 64 * 64
    assert 1 <= int(item["class_id"]) <= 6
    batch = collate_instances([ds[0], ds[1]])
    assert batch["rgb"].shape == (2, 3, 64, 64) and len(batch["frame"]) == 2


def test_points_are_the_masked_depth_and_choose_their_crop_pixels(ds, records):
    """Re-project every point with K: it lands on a pixel of the instance's mask whose
    back-projected depth is exactly the point, and ``choose`` is that pixel's crop index."""
    for i in range(len(ds)):
        item = ds[i]
        rec = records[item["frame"]]
        K = rec.intrinsics.K
        pts = item["points"].numpy().astype(np.float64)
        uv = project(pts, K)
        cols, rows = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
        assert np.abs(uv - np.stack([cols, rows], 1)).max() < 1e-3  # pixel centres
        assert np.all(rec.mask[rows, cols] == int(item["instance_id"]))
        assert np.all(rec.depth[rows, cols] > 0)
        ref, pix = backproject(rec.depth, K, rec.mask == int(item["instance_id"]))
        lookup = {(r, c): p for (r, c), p in zip(pix.tolist(), ref, strict=True)}
        expect = np.array([lookup[(r, c)] for r, c in zip(rows, cols, strict=True)])
        np.testing.assert_array_equal(pts, expect.astype(np.float32).astype(np.float64))
        distinct = len({(r, c) for r, c in zip(rows, cols, strict=True)})
        assert distinct == min(len(ref), 200)  # without replacement when enough, else padded
        v, u = crop_coords(rows, cols, item["bbox"].numpy(), 64)
        np.testing.assert_array_equal(item["choose"].numpy(), v * 64 + u)
        tight = tight_box(rec.mask == int(item["instance_id"]))
        near = border_proximity(rows, cols, rec.depth.shape, tight)
        np.testing.assert_array_equal(item["border"].numpy(), near)


def test_border_proximity_by_hand():
    # a 10 x 20 image; an object whose longer box side is 8 px, so the ramp is 2 px long
    tight = np.array([2, 3, 6, 11])
    rows = np.array([0, 1, 2, 5, 9, 4])
    cols = np.array([10, 0, 19, 18, 10, 5])
    near = border_proximity(rows, cols, (10, 20), tight)
    expect = [
        [1.0, 0.0, 0.0, 0.0],  # on the top row
        [0.5, 1.0, 0.0, 0.0],  # 1 px below the top edge, on the left column
        [0.0, 0.0, 0.0, 1.0],  # on the right column
        [0.0, 0.0, 0.0, 0.5],  # 1 px from the right edge
        [0.0, 0.0, 1.0, 0.0],  # on the bottom row
        [0.0, 0.0, 0.0, 0.0],  # inside
    ]
    np.testing.assert_array_equal(near, np.array(expect, np.float32))
    assert near.dtype == np.float32
    # a wider reach sees farther: 2 px from the left edge at reach 0.5 (4 px) is 0.5
    np.testing.assert_allclose(
        border_proximity([5], [2], (10, 20), tight, reach=0.5), [[0, 0.5, 0, 0]]
    )


def test_choose_picks_the_colour_of_each_point(root, records):
    """Map ``choose`` back into the crop: its colour is the frame colour of the point's
    pixel, and better so than at crop pixels a couple of pixels off (alignment)."""
    S = 256  # larger than every box at 320x240: bilinear, no averaging of texture
    ds = InstanceDataset(root, "train", cache="off", crop_size=S, n_points=200)
    err = {0: [], 1: []}
    for i in range(len(ds)):
        item = ds[i]
        rec = records[item["frame"]]
        uv = np.rint(project(item["points"].numpy().astype(np.float64), rec.intrinsics.K))
        cols, rows = uv[:, 0].astype(int), uv[:, 1].astype(int)
        rgb = (item["rgb"].numpy().transpose(1, 2, 0) * RGB_STD + RGB_MEAN) * 255
        v, u = np.divmod(item["choose"].numpy(), S)
        for shift in (0, 1):
            off = 3 * shift  # crop pixels (about 1-2 frame pixels)
            got = rgb[np.clip(v + off, 0, S - 1), np.clip(u + off, 0, S - 1)]
            err[shift].append(np.abs(got - rec.color[rows, cols]).mean())
    assert np.median(err[0]) < 3.0 and max(err[0]) < 8.0, err[0]
    assert np.mean(err[0]) < 0.7 * np.mean(err[1])


def test_ground_truth_matches_the_record(ds, records):
    for i in range(len(ds)):
        item = ds[i]
        rec = records[item["frame"]]
        row = list(rec.instance_ids).index(int(item["instance_id"]))
        T = rec.T_cam_obj[row]
        np.testing.assert_allclose(item["R"].numpy(), T[:3, :3], atol=1e-6)
        np.testing.assert_allclose(item["t"].numpy(), T[:3, 3], atol=1e-6)
        np.testing.assert_allclose(item["size"].numpy(), rec.sizes[row], rtol=1e-6)
        assert int(item["class_id"]) == rec.class_ids[row]


def test_posed_model_points_lie_on_the_observed_surface(root):
    """The whole chain (model file, pose, size, back-projection): observed points lie on the
    ground-truth cloud moved by (R, t) as closely as the cloud's own point spacing allows
    (a few mm; a pose 5 mm off is clearly worse), and the cloud fits inside ``size``."""
    ds = InstanceDataset(root, "train", cache="off", crop_size=32, n_model_points=8000)
    good, shifted = [], []
    for i in range(len(ds)):
        item = ds[i]
        model = item["model_points"].numpy().astype(np.float64)
        posed = model @ item["R"].numpy().T.astype(np.float64) + item["t"].numpy()
        obs = item["points"].numpy().astype(np.float64)
        tree = cKDTree(posed)
        spacing = tree.query(posed, k=2)[0][:, 1].mean()
        d = tree.query(obs)[0].mean()
        assert d < 1.15 * spacing + 3e-4 and d < 0.004, (item["frame"], int(item["class_id"]))
        good.append(d)
        shifted.append(tree.query(obs + [0.005, 0.0, 0.0])[0].mean())
        extent = model.max(0) - model.min(0)
        assert np.all(extent <= item["size"].numpy() + 1e-4)
        assert np.all(extent >= 0.95 * item["size"].numpy())
    assert np.mean(shifted) > 1.3 * np.mean(good)


def test_symmetric_flags(ds, records):
    seen_hidden = 0
    for i in range(len(ds)):
        item = ds[i]
        rec = records[item["frame"]]
        row = list(rec.instance_ids).index(int(item["instance_id"]))
        cid, handle = int(item["class_id"]), bool(rec.handle_visibility[row])
        assert bool(item["symmetric"]) == is_symmetric(cid, handle)
        assert bool(item["symmetric"]) == (cid in (1, 2, 4) or (cid == 6 and not handle))
        seen_hidden += cid == 6 and not handle
    assert seen_hidden == 1  # the fixture holds one mug whose handle is hidden
    mugs = [i for i in range(len(ds)) if int(ds.class_ids[i]) == 6]
    assert {bool(ds[i]["symmetric"]) for i in mugs} == {True, False}


# --- augmentation ------------------------------------------------------------------------


def test_augmentation_off_is_identity_and_items_are_deterministic(root, ds):
    off = InstanceDataset(root, "train", cache="off", augment=AugmentConfig.off(), **KW)
    on = InstanceDataset(root, "train", cache="off", augment=True, **KW)
    for i in (0, 5, 11):
        assert _equal(ds[i], off[i])
        assert _equal(ds[(i, 3)], off[(i, 3)])
        assert _equal(on[(i, 3)], on[(i, 3)])  # same key, same item
        assert not _equal(on[(i, 3)], on[(i, 4)], ["rgb"])  # another epoch seed
        assert not _equal(ds[(i, 3)], ds[(i, 4)], ["points"])  # points re-drawn each epoch
    other_seed = InstanceDataset(root, "train", cache="off", augment=True, seed=9, **KW)
    assert not _equal(on[(0, 3)], other_seed[(0, 3)], ["rgb"])


GT = ["R", "t", "size", "model_points", "class_id", "symmetric", "instance_id"]


@pytest.mark.parametrize(
    "name, changed, same",
    [
        ("color", ["rgb"], ["points", "choose", "bbox"]),
        ("depth_noise", ["points"], ["rgb", "choose", "bbox"]),
        ("mask", ["points", "choose"], ["rgb", "bbox"]),
        ("crop", ["rgb", "bbox"], []),
    ],
)
def test_each_transform_changes_only_what_it_should(root, ds, name, changed, same):
    only = AugmentConfig(
        **{k: k == name for k in ("color", "depth_noise", "mask", "crop")}, mask_probability=1.0
    )
    aug = InstanceDataset(root, "train", cache="off", augment=only, **KW)
    n_changed = {k: 0 for k in changed}
    for i in range(len(ds)):
        a, b = ds[(i, 1)], aug[(i, 1)]
        assert _equal(a, b, GT + same), (name, i)
        for k in changed:
            n_changed[k] += not torch.equal(a[k], b[k])
        if name == "depth_noise":  # along the rays: same pixel, z changed by ~ mm
            ra = a["points"] / a["points"][:, 2:]
            rb = b["points"] / b["points"][:, 2:]
            assert torch.allclose(ra, rb, atol=1e-5)
            dz = (a["points"][:, 2] - b["points"][:, 2]).abs()
            assert 2e-4 < float(dz.mean()) < 5e-3
    assert all(v >= len(ds) * 0.8 for v in n_changed.values()), n_changed


def test_mask_and_crop_augmentation_keep_points_valid(root, records):
    aug = InstanceDataset(root, "train", cache="off", augment=AugmentConfig(), **KW)
    for i in range(len(aug)):
        item = aug[(i, 2)]
        rec = records[item["frame"]]
        uv = np.rint(project(item["points"].numpy().astype(np.float64), rec.intrinsics.K))
        cols, rows = uv[:, 0].astype(int), uv[:, 1].astype(int)
        y1, x1, y2, x2 = item["bbox"].tolist()
        assert np.all((rows >= y1) & (rows < y2) & (cols >= x1) & (cols < x2))
        # dilation may add a rim of neighbouring pixels, never far ones
        m = (rec.mask == int(item["instance_id"])).astype(np.uint8)
        near = cv2.dilate(m, np.ones((7, 7), np.uint8)).astype(bool)
        assert np.all(near[rows, cols])


def test_window_and_item_for_a_hidden_handle_mug(records):
    rec = next(r for r in records.values() if np.any(r.class_ids == 6))
    row = int(np.nonzero(rec.class_ids == 6)[0][0])
    w = window_from_record(rec, row, np.zeros((10, 3), np.float32), 0.1, 1.25)
    spec = InputSpec(crop_size=32, n_points=50, n_model_points=10)
    w.handle_visible = True
    assert not bool(make_item(w, spec, None, (0, 0, 0))["symmetric"])
    w.handle_visible = False
    assert bool(make_item(w, spec, None, (0, 0, 0))["symmetric"])
    base = square_box(w.tight, w.image_size, 0.1)
    box = w.box
    assert np.all(box[:2] <= base[:2]) and np.all(box[2:] >= base[2:])
    assert np.array_equal(window_box(w.tight, w.image_size, 0.1, 1.25), box)


# --- index, selection, bad input ---------------------------------------------------------


def test_index_is_cached_and_invalidated_when_the_split_changes(tmp_path, root, monkeypatch):
    copy = tmp_path / "copy"
    shutil.copytree(root, copy, ignore=shutil.ignore_patterns("cache"))
    first = InstanceDataset(copy, "train", cache="off", **KW)
    assert (copy / "cache" / "train" / "index.npz").is_file()

    def no_decoding(*a, **k):
        raise AssertionError("the index should come from index.npz")

    monkeypatch.setattr(NocsDataset, "load", no_decoding)
    again = InstanceDataset(copy, "train", cache="off", **KW)
    assert len(again) == len(first)
    monkeypatch.undo()
    # a frame removed: the split changed, the index is rebuilt
    for p in (copy / "train" / "00001").glob("0002_*"):
        p.unlink()
    changed = InstanceDataset(copy, "train", cache="off", **KW)
    assert changed.stale() is False and len(changed) < len(first)


def test_categories_and_min_points(root, ds):
    mugs = InstanceDataset(root, "train", cache="off", categories="mug", **KW)
    assert set(mugs.class_ids.tolist()) == {6} and len(mugs) == int((ds.class_ids == 6).sum())
    two = InstanceDataset(root, "train", cache="off", categories=["bowl", 6], **KW)
    assert set(two.class_ids.tolist()) == {2, 6}
    n_valid = np.sort(ds.index.n_valid)
    threshold = int(n_valid[5])
    few = InstanceDataset(root, "train", cache="off", min_points=threshold, **KW)
    assert few.skipped_few_points == int((ds.index.n_valid < threshold).sum()) >= 5
    assert len(few) + few.skipped_few_points == len(ds)


def test_bad_input_is_named(root, tmp_path):
    with pytest.raises(InputError, match=r"no instances of \['laptop'\].*holds \['bowl'\]"):
        InstanceDataset(root, "val", categories="laptop", **KW)
    with pytest.raises(InputError, match="unknown category"):
        InstanceDataset(root, "val", categories="teapot", **KW)
    (root / "empty").mkdir(exist_ok=True)
    with pytest.raises(InputError, match="empty.*no complete frames"):
        InstanceDataset(root, "empty", **KW)
    with pytest.raises(InputError, match="does not exist"):
        InstanceDataset(root, "nosuchsplit", **KW)
    with pytest.raises(InputError, match="min_points"):
        InstanceDataset(root, "val", min_points=10**9, **KW)
    with pytest.raises(InputError, match="cache="):
        InstanceDataset(root, "val", cache="sometimes", **KW)
    copy = tmp_path / "copy"
    shutil.copytree(root, copy, ignore=shutil.ignore_patterns("cache"))
    victim = next((copy / "obj_models" / "val").rglob("points.npy"))
    victim.unlink()
    with pytest.raises(InputError, match=str(victim)):
        InstanceDataset(copy, "val", **KW)


# --- the instance cache ------------------------------------------------------------------


def test_cache_items_equal_direct_items(root, tmp_path, ds):
    summary = build_instance_cache(
        root, "train", cache_root=tmp_path, frames_per_shard=2, progress=False
    )
    assert summary["shards"] == 3 and summary["instances"] == len(ds)
    cached = InstanceDataset(root, "train", cache_root=tmp_path, **KW)
    assert cached.uses_cache and not ds.uses_cache
    for i in range(len(ds)):
        assert _equal(ds[(i, 7)], cached[(i, 7)]), i
    aug = AugmentConfig(mask_probability=1.0)
    direct_aug = InstanceDataset(root, "train", cache="off", augment=aug, **KW)
    cached_aug = InstanceDataset(root, "train", cache_root=tmp_path, augment=aug, **KW)
    for i in range(0, len(ds), 3):
        assert _equal(direct_aug[(i, 7)], cached_aug[(i, 7)]), i
    # another cut (margin) does not match the cache: the direct path is used, with a warning
    with pytest.warns(UserWarning, match="stale"):
        other = InstanceDataset(root, "train", cache_root=tmp_path, margin=0.2, **KW)
    assert not other.uses_cache


def test_cache_build_resumes_after_an_interruption(root, tmp_path, monkeypatch):
    real = instance_cache._write_shard
    calls = []

    def flaky(task):
        if len(calls) == 2:
            raise KeyboardInterrupt("killed")
        calls.append(task[3])
        return real(task)

    monkeypatch.setattr(instance_cache, "_write_shard", flaky)
    with pytest.raises(KeyboardInterrupt):
        build_instance_cache(root, "train", cache_root=tmp_path, frames_per_shard=1, progress=False)
    folder = tmp_path / "train"
    assert sorted(p.name for p in folder.glob("shard_*.npz")) == [
        "shard_00000.npz",
        "shard_00001.npz",
    ]
    assert not list(folder.glob(".*tmp"))  # no half-written shard left behind
    with pytest.warns(UserWarning, match="incomplete"):
        partial = InstanceDataset(root, "train", cache_root=tmp_path, **KW)
    assert not partial.uses_cache
    monkeypatch.setattr(instance_cache, "_write_shard", real)
    summary = build_instance_cache(
        root, "train", cache_root=tmp_path, frames_per_shard=1, progress=False
    )
    assert summary["written"] == 4 and summary["skipped"] == 2
    done = InstanceDataset(root, "train", cache_root=tmp_path, **KW)
    direct = InstanceDataset(root, "train", cache="off", **KW)
    assert done.uses_cache
    assert all(_equal(done[i], direct[i]) for i in range(len(done)))


def test_open_shards_are_reused_and_the_least_recent_closed(root, tmp_path, monkeypatch):
    build_instance_cache(root, "train", cache_root=tmp_path, frames_per_shard=1, progress=False)
    opened = []
    real_load = instance_cache.np.load

    def counting_load(path, *args, **kwargs):
        opened.append(Path(path).name)
        return real_load(path, *args, **kwargs)

    monkeypatch.setattr(instance_cache.np, "load", counting_load)
    ds = InstanceDataset(root, "train", cache_root=tmp_path, **KW)
    for _ in range(2):
        for i in range(len(ds)):
            ds[i]
    n_shards = len(list((tmp_path / "train").glob("shard_*.npz")))
    shards = [name for name in opened if name.startswith("shard_")]
    assert len(shards) == len(set(shards)) == n_shards  # each opened once, then reused
    monkeypatch.setattr(InstanceCache, "MAX_OPEN", 2)
    ds = InstanceDataset(root, "train", cache_root=tmp_path, **KW)
    for i in range(len(ds)):
        ds[i]
    held = list(ds.cache._open.values())
    assert list(ds.cache._open) == [n_shards - 2, n_shards - 1]
    assert all(z.fid is not None for z in held)


def test_a_corrupt_shard_is_named(root, tmp_path):
    build_instance_cache(root, "train", cache_root=tmp_path, frames_per_shard=3, progress=False)
    shard = tmp_path / "train" / "shard_00001.npz"
    data = bytearray(shard.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 64] = bytes(64)  # zero a stretch inside a member
    shard.write_bytes(bytes(data))
    ds = InstanceDataset(root, "train", cache_root=tmp_path, **KW)
    with pytest.raises(InputError, match="shard_00001.npz: corrupt"):
        for i in range(len(ds)):
            ds[i]
    shard.write_bytes(b"not a zip")
    ds = InstanceDataset(root, "train", cache_root=tmp_path, **KW)
    with pytest.raises(InputError, match="shard_00001.npz: corrupt"):
        for i in range(len(ds)):
            ds[i]


def test_cache_build_mode(root, tmp_path):
    ds = InstanceDataset(root, "val", cache="build", cache_root=tmp_path, **KW)
    assert ds.uses_cache and (tmp_path / "val" / "cache.json").is_file()


# --- real NOCS layouts ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def nocs_root(tmp_path_factory):
    """Two cass frames rearranged as the NOCS Real/test layout (Real intrinsics, 640x480),
    without obj_models."""
    src = tmp_path_factory.mktemp("nocs_src")
    generate(
        GenerateConfig(
            out=str(src),
            split="test",
            frames=2,
            seed=4,
            noise=False,
            frames_per_scene=2,
            intrinsics=REAL_INTRINSICS,
            categories="mug",  # one category: procedural model ids repeat across categories
            instances=2,
        ),
        progress=False,
    )
    root = tmp_path_factory.mktemp("nocs")
    scene = root / "Real" / "test" / "scene_1"
    scene.mkdir(parents=True)
    for p in (src / "test" / "00000").glob("*_*"):
        shutil.copy(p, scene / p.name)
    gts = root / "gts" / "real_test"
    gts.mkdir(parents=True)
    for p in (src / "gts" / "test").glob("*.pkl"):
        frame = p.stem.split("_")[-1]
        gt = pickle.loads(p.read_bytes())
        (gts / f"results_real_test_scene_1_{frame}.pkl").write_bytes(pickle.dumps(gt))
    return root, src


def test_nocs_layout_falls_back_to_nocs_map_points_with_a_warning(nocs_root):
    root, _ = nocs_root
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ds = InstanceDataset(root, "real_test", **KW)
        items = [ds[i] for i in range(len(ds))]
    msgs = [str(w.message) for w in caught if "NOCS map" in str(w.message)]
    assert len(msgs) == 1 and "visible surface only" in msgs[0]
    for item in items:
        posed = item["model_points"].numpy() @ item["R"].numpy().T + item["t"].numpy()
        assert cKDTree(posed).query(item["points"].numpy())[0].mean() < 0.004


def test_nocs_layout_uses_model_meshes(nocs_root, tmp_path):
    src_root, src = nocs_root
    root = tmp_path / "nocs"
    shutil.copytree(src_root, root)
    models = root / "obj_models" / "real_test"
    models.mkdir(parents=True)
    for mesh in (src / "obj_models" / "test").rglob("model.obj"):
        shutil.copy(mesh, models / f"{mesh.parent.name}.obj")  # any scale: normalised
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = InstanceDataset(root, "real_test", crop_size=32, n_model_points=2000)
        items = [ds[i] for i in range(len(ds))]
    for item in items:
        model = item["model_points"].numpy()
        posed = model @ item["R"].numpy().T + item["t"].numpy()
        assert cKDTree(posed).query(item["points"].numpy())[0].mean() < 0.004
        np.testing.assert_allclose(model.max(0) - model.min(0), item["size"].numpy(), rtol=0.03)


def test_loading_paths_share_no_state_across_pickling(root, tmp_path):
    build_instance_cache(root, "train", cache_root=tmp_path, progress=False)
    ds = InstanceDataset(root, "train", cache_root=tmp_path, **KW)
    first = ds[0]
    clone = pickle.loads(pickle.dumps(ds))
    assert _equal(first, clone[0])
    assert Path(clone.cache.folder) == tmp_path / "train"


def test_config_sections_name_their_unknown_keys():
    from cass.segmentation.inputs import InputConfig
    from cass.segmentation.model import NetConfig
    from cass.segmentation.postprocess import PostConfig

    assert AugmentConfig.from_dict(AugmentConfig().to_dict()) == AugmentConfig()
    for cls, section in ((AugmentConfig, "augment"), (InputConfig, "input"), (PostConfig, "post")):
        with pytest.raises(InputError, match=rf"^{section}: unknown key\(s\) \['colour'\]"):
            cls.from_dict({"colour": True})
    with pytest.raises(InputError, match=r"^model: unknown key\(s\) \['depth'\]"):
        NetConfig.from_dict({"depth": 3})


def test_rotations_and_tilts_from_the_cache_and_the_frames_agree(root, tmp_path, ds):
    build_instance_cache(root, "train", cache_root=tmp_path, progress=False)
    cached = InstanceDataset(root, "train", cache_root=tmp_path, **KW)
    assert cached.uses_cache
    R = ds.rotations()
    np.testing.assert_array_equal(R, cached.rotations())
    for i in range(len(ds)):
        np.testing.assert_allclose(R[i], ds[i]["R"].numpy(), atol=1e-6)
    # noise-free scenes: upright objects stand exactly on the table, lying ones at 90 degrees
    tilts = ds.tilts()
    np.testing.assert_array_equal(tilts, cached.tilts())
    lying = tilts > 45
    assert lying.any() and (~lying).any()
    np.testing.assert_allclose(tilts[lying], 90, atol=1e-3)
    np.testing.assert_allclose(tilts[~lying], 0, atol=1e-3)
    # a selection of categories reads each frame's normal from all its instances: the
    # same tilts as for the full set. These cans all lie; read from the cans alone (as
    # before), every one of them stood
    cans = InstanceDataset(root, "train", cache="off", categories=["can"], **KW)
    keep = ds.class_ids == by_name("can").id
    assert 0 < len(cans) == keep.sum()
    np.testing.assert_array_equal(cans.tilts(), tilts[keep])
    assert (cans.tilts() > 45).all()


def test_unresized_crops_keep_the_frames_pixels_and_choose_them(root, records):
    """``resize=False`` (the paper's crops): the box's pixels at scale 1 in the corner of the
    canvas, the rest the mean colour; ``choose`` reads each point's own frame colour
    exactly; a box larger than the canvas is still resized (and still chosen right)."""
    for S in (160, 48):  # most boxes fit in 160 at 320x240, few in 48
        ds = InstanceDataset(root, "train", cache="off", crop_size=S, n_points=100, resize=False)
        pasted = 0
        for i in range(len(ds)):
            item = ds[i]
            rec = records[item["frame"]]
            y1, x1, y2, x2 = item["bbox"].numpy()
            rgb = (item["rgb"].numpy().transpose(1, 2, 0) * RGB_STD + RGB_MEAN) * 255
            if max(y2 - y1, x2 - x1) > S:
                assert item["choose"].max() < S * S
                continue
            pasted += 1
            np.testing.assert_allclose(
                rgb[: y2 - y1, : x2 - x1], rec.color[y1:y2, x1:x2], atol=1e-3
            )
            np.testing.assert_allclose(
                rgb[y2 - y1 :], 255 * RGB_MEAN * np.ones_like(rgb[y2 - y1 :]), atol=1e-3
            )
            uv = np.rint(project(item["points"].numpy().astype(np.float64), rec.intrinsics.K))
            v, u = np.divmod(item["choose"].numpy(), S)
            np.testing.assert_array_equal(v + y1, uv[:, 1].astype(int))
            np.testing.assert_array_equal(u + x1, uv[:, 0].astype(int))
        assert pasted > 0 if S == 160 else pasted < len(ds)


def test_colour_jitter_of_an_unresized_crop_leaves_its_padding_the_mean_colour(root, records):
    S = 160
    ds = InstanceDataset(
        root, "train", cache="off", crop_size=S, n_points=100, resize=False, augment=True
    )
    checked = 0
    for i in range(len(ds)):
        item = ds[i]
        y1, x1, y2, x2 = item["bbox"].numpy()
        if max(y2 - y1, x2 - x1) > S or not ds.augment.color:
            continue
        rgb = item["rgb"].numpy()  # normalised: the mean colour is 0
        np.testing.assert_allclose(rgb[:, y2 - y1 :], 0.0, atol=1e-5)
        np.testing.assert_allclose(rgb[:, :, x2 - x1 :], 0.0, atol=1e-5)
        checked += 1
    assert checked > 0
