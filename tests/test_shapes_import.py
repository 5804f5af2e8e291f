"""Importing users' meshes, ShapeNet folders and NOCS real models into the canonical frame."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from cass.errors import InputError
from cass.shapes import (
    PART_HANDLE,
    ModelDirectory,
    load_mesh,
    load_shapenet,
    make_shape,
    shapenet_model_ids,
)
from cass.shapes.export import write_obj, write_ply
from cass.shapes.sizes import LONGEST


def to_trimesh(shape, scale=1.0, offset=(0.0, 0.0, 0.0), rotation=None, colors=True):
    v = shape.vertices.astype(np.float64)
    if rotation is not None:
        v = v @ np.asarray(rotation).T
    v = v * scale + np.asarray(offset)
    rgba = None
    if colors:
        rgba = np.concatenate([np.round(shape.colors * 255), np.full((len(v), 1), 255)], 1).astype(
            np.uint8
        )
    return trimesh.Trimesh(v, shape.faces, vertex_colors=rgba, process=False)


def sorted_ratios(size):
    size = np.asarray(size, float)
    return size / size.max()


@pytest.fixture(scope="module")
def bottle():
    return make_shape("bottle", 3)


@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "glb"])
def test_formats_end_in_canonical_frame_at_metric_size(tmp_path, bottle, ext):
    path = tmp_path / f"my_bottle.{ext}"
    # arbitrary file units and placement
    to_trimesh(bottle, scale=37.0, offset=(5.0, -2.0, 1.0)).export(path)
    shape = load_mesh(path, "bottle", size=0.25)
    assert shape.category == "bottle" and shape.instance == "my_bottle"
    np.testing.assert_allclose(shape.size.max(), 0.25, rtol=1e-5)
    np.testing.assert_allclose(shape.vertices.min(0) + shape.vertices.max(0), 0, atol=1e-6)
    np.testing.assert_allclose(sorted_ratios(shape.size), sorted_ratios(bottle.size), atol=1e-4)
    assert np.argmax(shape.size) == 1  # still y up
    assert shape.meta["scale_source"].startswith("size 0.25")
    if ext == "stl":  # no colours in STL: a plausible random bottle colour
        assert shape.meta["colors"] == "random"
        assert len(np.unique(shape.colors, axis=0)) == 1
    else:
        assert shape.meta["colors"] == "file"
        # same set of colours as the source (8-bit rounding)
        src = {tuple(c) for c in np.round(bottle.colors * 255).astype(int)}
        got = {tuple(c) for c in np.round(shape.colors * 255).astype(int)}
        assert len(got & src) >= 0.9 * len(got)


def test_up_axis_and_size_modes(tmp_path, bottle):
    z_up = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # +y (bottle axis) -> +z
    path = tmp_path / "zup.ply"
    to_trimesh(bottle, scale=1.0, rotation=z_up).export(path)
    assert np.argmax(load_mesh(path, "bottle").size) == 2  # read as is: lying along z
    s = load_mesh(path, "bottle", up="z", size=0.3, size_mode="height")
    assert np.argmax(s.size) == 1 and np.isclose(s.size[1], 0.3)
    d = load_mesh(path, "bottle", up="z", size=0.4, size_mode="diagonal")
    assert np.isclose(np.linalg.norm(d.size), 0.4)
    w = load_mesh(path, "bottle", up="z", size=0.07, size_mode="width")
    assert np.isclose(w.size[0], 0.07)
    e = load_mesh(path, "bottle", up="z", extents=bottle.size * 2)
    np.testing.assert_allclose(e.size, bottle.size * 2, rtol=1e-4)


def test_own_exports_round_trip(tmp_path):
    mug = make_shape("mug", 5)
    for writer, name in ((write_obj, "m.obj"), (write_ply, "m.ply")):
        path = writer(mug, tmp_path / name)
        back = load_mesh(path, "mug", instance="mug5")
        np.testing.assert_allclose(back.vertices, mug.vertices, atol=2e-6)
        np.testing.assert_array_equal(back.faces, mug.faces)
        np.testing.assert_allclose(back.colors, mug.colors, atol=0.6 / 255 + 1e-4)
        # the handle is found again and labelled, already on +x
        assert back.meta["handle_turns"] == 0
        handle = back.parts == PART_HANDLE
        assert handle.sum() > 0.5 * (mug.parts == PART_HANDLE).sum()
        assert np.all(mug.parts[handle] == PART_HANDLE)


@pytest.mark.parametrize("turn", [1, 2, 3])
def test_mug_handle_turned_onto_plus_x(tmp_path, turn):
    mug = make_shape("mug", 2)
    a = turn * np.pi / 2
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    path = tmp_path / "turned.obj"
    to_trimesh(mug, rotation=rot).export(path)
    back = load_mesh(path, "mug", size=float(mug.size.max()))
    np.testing.assert_allclose(back.size, mug.size, atol=1e-5)
    hv = back.vertices[back.parts == PART_HANDLE]
    assert len(hv) > 50 and hv[:, 0].min() > 0 and np.abs(hv[:, 2]).max() < 0.012


def test_nocs_real_model_extents(tmp_path):
    can = make_shape("can", 4)
    # NOCS real models: <name>_norm.obj beside <name>_norm.txt with the metric extents
    obj = tmp_path / "can_green_norm.obj"
    to_trimesh(can, scale=1.0 / np.linalg.norm(can.size)).export(obj)
    (tmp_path / "can_green_norm.txt").write_text(" ".join(f"{x:.6f}" for x in can.size) + "\n")
    shape = load_mesh(obj, "can")
    np.testing.assert_allclose(shape.size, can.size, rtol=1e-4)
    assert shape.meta["scale_source"] == "extents from can_green_norm.txt"


def test_texture_colours_sampled_to_vertices(tmp_path):
    from PIL import Image

    Image.fromarray(np.array([[[255, 0, 0], [0, 0, 255]]], dtype=np.uint8)).resize(
        (64, 8), Image.NEAREST
    ).save(tmp_path / "tex.png")
    (tmp_path / "quad.mtl").write_text("newmtl m\nKd 1 1 1\nmap_Kd tex.png\n")
    (tmp_path / "quad.obj").write_text(
        "mtllib quad.mtl\nv 0 0 0\nv 0.1 0 0\nv 0.1 0.1 0\nv 0 0.1 0\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nusemtl m\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n"
    )
    shape = load_mesh(tmp_path / "quad.obj", "distractor")
    assert shape.meta["colors"] == "file"
    assert len(shape.faces) > 2  # subdivided so the colours can follow the texture
    x = shape.vertices[:, 0]
    left, right = shape.colors[x < -0.03], shape.colors[x > 0.03]
    assert (left[:, 0] > 0.9).all() and (left[:, 2] < 0.1).all()
    assert (right[:, 2] > 0.9).all() and (right[:, 0] < 0.1).all()


def make_shapenet(root, category, synset, model_id, seed):
    shape = make_shape(category, seed)
    folder = root / synset / model_id / "models"
    folder.mkdir(parents=True)
    to_trimesh(shape, scale=1.0 / np.linalg.norm(shape.size)).export(
        folder / "model_normalized.obj"
    )
    return shape


def test_shapenet_folder(tmp_path):
    src = make_shapenet(tmp_path, "laptop", "03642806", "1a2b3c", 0)
    make_shapenet(tmp_path, "laptop", "03642806", "0ff1ce", 1)
    (tmp_path / "03642806" / "junk").mkdir()  # not a model
    assert shapenet_model_ids(tmp_path, "laptop") == ["0ff1ce", "1a2b3c"]
    assert shapenet_model_ids(tmp_path, "mug") == []
    s = load_shapenet(tmp_path, "laptop", "1a2b3c", size=0.33, size_mode="width")
    assert s.instance == "1a2b3c" and np.isclose(s.size[0], 0.33)
    np.testing.assert_allclose(sorted_ratios(s.size), sorted_ratios(src.size), atol=1e-4)
    r1 = load_shapenet(tmp_path, "laptop", "1a2b3c")  # random typical size, reproducible
    r2 = load_shapenet(tmp_path, "laptop", "1a2b3c")
    lo, hi = LONGEST["laptop"]
    assert lo <= r1.size.max() <= hi and np.array_equal(r1.vertices, r2.vertices)
    with pytest.raises(
        InputError, match=r"ShapeNet model 03642806/nope: no models/model_normalized.obj"
    ):
        load_shapenet(tmp_path, "laptop", "nope")


def test_model_directory_layouts_and_splits(tmp_path):
    make_shapenet(tmp_path / "ShapeNetCore", "mug", "03797390", "m1", 0)
    make_shapenet(tmp_path / "ShapeNetCore", "mug", "03797390", "m2", 1)
    bowl = make_shape("bowl", 2)
    (tmp_path / "bowl").mkdir()
    write_ply(bowl, tmp_path / "bowl" / "blue_bowl.ply")
    real = tmp_path / "obj_models" / "real_test"
    real.mkdir(parents=True)
    can = make_shape("can", 1)
    to_trimesh(can).export(real / "can_lotte_norm.obj")
    (real / "can_lotte_norm.txt").write_text(" ".join(map(str, can.size)))
    (tmp_path / "spoon").mkdir()  # a user category
    to_trimesh(make_shape("distractor", 7)).export(tmp_path / "spoon" / "s1.stl")
    (tmp_path / "notes.txt").write_text("not a mesh")
    (tmp_path / "sizes.json").write_text(json.dumps({"spoon/s1": 0.17}))

    lib = ModelDirectory(tmp_path)
    assert lib.categories() == ("bowl", "can", "mug", "spoon")
    assert lib.instances("mug") == ["m1", "m2"]
    assert (
        lib.instances("can", "test") == ["can_lotte_norm"] and lib.instances("can", "train") == []
    )
    assert np.allclose(lib.load("can", "can_lotte_norm").size, can.size, rtol=1e-4)
    assert np.isclose(lib.load("spoon", "s1").size.max(), 0.17)
    b = lib.load("bowl", "blue_bowl")
    np.testing.assert_allclose(b.size, bowl.size, atol=1e-6)  # already metric
    assert lib.load("bowl", "blue_bowl") is b  # cached
    lo, hi = LONGEST["mug"]
    assert lo <= lib.load("mug", "m1").size.max() <= hi
    split = {s for s in ("train", "val", "test") if "m1" in lib.instances("mug", s)}
    assert len(split) == 1
    drawn = lib.draw("mug", np.random.default_rng(0))
    assert drawn.category == "mug" and drawn.instance in ("m1", "m2")
    with pytest.raises(InputError, match=r"no 'laptop' models"):
        lib.draw("laptop", np.random.default_rng(0))
    with pytest.raises(InputError, match=r"no 'mug' instance 'zz'"):
        lib.load("mug", "zz")


def test_model_directory_errors(tmp_path):
    with pytest.raises(InputError, match=r"model directory .*missing.*: not a folder"):
        ModelDirectory(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"no meshes"):
        ModelDirectory(tmp_path / "empty")


def test_mesh_errors(tmp_path, bottle):
    with pytest.raises(InputError, match=r"nothere.obj: mesh file not found"):
        load_mesh(tmp_path / "nothere.obj", "mug")
    (tmp_path / "folder.obj").mkdir()
    with pytest.raises(InputError, match=r"folder.obj: is a folder; expected a mesh file"):
        load_mesh(tmp_path / "folder.obj", "mug")
    (tmp_path / "model.fbx").write_bytes(b"x")
    with pytest.raises(InputError, match=r"unsupported mesh format '.fbx'; expected one of .obj"):
        load_mesh(tmp_path / "model.fbx", "mug")
    (tmp_path / "bad.ply").write_bytes(
        b"ply\nformat binary_little_endian 1.0\nelement vertex 9\ngarbage"
    )
    with pytest.raises(
        InputError, match=r"bad.ply: cannot read the mesh .*expected a valid PLY file"
    ):
        load_mesh(tmp_path / "bad.ply", "mug")
    (tmp_path / "bad.glb").write_bytes(b"glTF\x02\x00\x00\x00garbage-bytes")
    with pytest.raises(InputError, match=r"bad.glb: cannot read the mesh"):
        load_mesh(tmp_path / "bad.glb", "mug")
    (tmp_path / "points.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(InputError, match=r"points.obj: the file holds no triangles"):
        load_mesh(tmp_path / "points.obj", "mug")
    (tmp_path / "empty.obj").write_text("")
    with pytest.raises(InputError, match=r"empty.obj: .*no triangles|empty.obj: cannot read"):
        load_mesh(tmp_path / "empty.obj", "mug")
    mm = tmp_path / "millimetres.stl"
    to_trimesh(bottle, scale=1000.0).export(mm)
    with pytest.raises(InputError, match=r"implausible as metres; give size="):
        load_mesh(mm, "bottle")
    assert np.isclose(load_mesh(mm, "bottle", size=0.2).size.max(), 0.2)
    for kwargs, match in [
        ({"size": -1.0}, r"size -1.0: expected a positive number of metres"),
        ({"size": "big"}, r"size 'big': expected a positive number of metres or 'random'"),
        ({"size": 0.2, "size_mode": "volume"}, r"size_mode 'volume': expected one of longest"),
        ({"extents": [0.1, 0.2]}, r"extents: expected 3 positive numbers"),
        ({"up": "w"}, r"up 'w': expected one of y, z"),
        ({"rotation": np.ones((3, 3))}, r"rotation: expected a \(3, 3\) rotation matrix"),
    ]:
        with pytest.raises(InputError, match=match):
            load_mesh(mm, "bottle", **kwargs)
    with pytest.raises(InputError, match=r"category 'My Mug!': expected a lower-case name"):
        load_mesh(mm, "My Mug!", size=0.1)
    obj = tmp_path / "x_norm.obj"
    to_trimesh(bottle).export(obj)
    (tmp_path / "x_norm.txt").write_text("0.1 abc\n")
    with pytest.raises(InputError, match=r"x_norm.txt: cannot read the model extents"):
        load_mesh(obj, "bottle")
