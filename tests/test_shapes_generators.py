"""Procedural generators: closed parts, realistic sizes, canonical frames, determinism."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cass.shapes import PART_BODY, PART_HANDLE, make_shape
from cass.shapes.sizes import CHECKS

CATEGORIES = ("bottle", "bowl", "camera", "can", "laptop", "mug", "distractor")
SEEDS = (0, 1, 2, 3, 5, 8, 13, 1_000_001, 2_000_003)


def component(shape, name):
    comp = next(c for c in shape.meta["components"] if c["name"] == name)
    a, b = comp["faces"]
    va, vb = comp["vertices"]
    return shape.faces[a:b], np.arange(va, vb)


@pytest.fixture(scope="module")
def shapes():
    return {(c, s): make_shape(c, s) for c in CATEGORIES for s in SEEDS}


@pytest.mark.parametrize("category", CATEGORIES)
def test_record_types_and_ranges(shapes, category):
    for seed in SEEDS:
        s = shapes[category, seed]
        assert s.category == category and s.instance == f"seed{seed:05d}"
        assert s.vertices.dtype == np.float32 and s.faces.dtype == np.int32
        assert s.colors.shape == (len(s.vertices), 3)
        assert 0.0 <= s.colors.min() and s.colors.max() <= 1.0
        assert 0.0 <= s.specular.min() and s.specular.max() <= 1.0
        assert s.faces.min() >= 0 and s.faces.max() < len(s.vertices)
        assert np.isfinite(s.vertices).all()
        # every vertex is used by a face
        assert len(np.unique(s.faces)) == len(s.vertices)
        lo = 250 if category == "distractor" else 1000
        assert lo <= len(s.faces) <= 8000, (s.key, len(s.faces))


@pytest.mark.parametrize("category", CATEGORIES)
def test_every_part_is_closed(shapes, category):
    for seed in SEEDS:
        s = shapes[category, seed]
        covered = 0
        for comp in s.meta["components"]:
            a, b = comp["faces"]
            covered += b - a
            m = trimesh.Trimesh(s.vertices, s.faces[a:b], process=False)
            assert m.is_watertight, (s.key, comp["name"])
            assert m.is_winding_consistent, (s.key, comp["name"])
            assert m.volume > 0, (s.key, comp["name"], "inside out")
        assert covered == len(s.faces)


@pytest.mark.parametrize("category", CATEGORIES)
def test_centred_on_tight_box(shapes, category):
    for seed in SEEDS:
        v = shapes[category, seed].vertices.astype(np.float64)
        np.testing.assert_allclose(v.min(0) + v.max(0), 0.0, atol=1e-6)


@pytest.mark.parametrize("category", sorted(CHECKS))
def test_realistic_metric_sizes(shapes, category):
    for seed in SEEDS:
        size = shapes[category, seed].size
        for axis, lo, hi in CHECKS[category]:
            value = max(size[0], size[2]) if axis == "xz" else size[axis]
            assert lo <= value <= hi, (category, seed, axis, value)


@pytest.mark.parametrize("category", sorted(CHECKS))
def test_sizes_over_many_seeds(category):
    for seed in range(100, 160):
        s = make_shape(category, seed)
        for axis, lo, hi in CHECKS[category]:
            value = max(s.size[0], s.size[2]) if axis == "xz" else s.size[axis]
            assert lo <= value <= hi, (category, seed, axis, value)
        assert 1000 <= len(s.faces) <= 8000, (s.key, len(s.faces))


def test_size_spot_checks(shapes):
    for seed in SEEDS:
        assert shapes["bottle", seed].size[1] > shapes["bottle", seed].size[0]  # tall
        bowl = shapes["bowl", seed].size
        assert bowl[1] < bowl[0] and abs(bowl[0] - bowl[2]) < 1e-4  # wide, round
        assert shapes["distractor", seed].size.max() <= 0.31


@pytest.mark.parametrize("category", CATEGORIES)
def test_same_seed_same_bytes_different_seed_differs(category):
    a, b, c = make_shape(category, 7), make_shape(category, 7), make_shape(category, 8)
    for name in ("vertices", "faces", "colors", "parts", "specular"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
    assert a.meta == b.meta
    assert a.vertices.shape != c.vertices.shape or not np.array_equal(a.vertices, c.vertices)


def test_categories_do_not_share_random_streams():
    # the same seed in two categories must not give correlated parameters
    assert make_shape("mug", 3).meta["height"] != make_shape("mug", 4).meta["height"]


def test_variety_within_category():
    kinds = {
        c: {make_shape(c, s).meta["kind"] for s in range(30)}
        for c in ("bottle", "bowl", "camera", "can", "mug")
    }
    assert kinds["bottle"] >= {"wine", "soda", "sauce", "jar"}
    assert len(kinds["bowl"]) >= 4 and len(kinds["camera"]) >= 3
    assert "tuna" in kinds["can"] and len(kinds["mug"]) >= 4
    sizes = np.array([make_shape("mug", s).size for s in range(30)])
    assert np.ptp(sizes[:, 1]) > 0.03 and np.ptp(sizes[:, 0]) > 0.03


def test_mug_handle_on_plus_x_and_labelled(shapes):
    for seed in SEEDS:
        s = shapes["mug", seed]
        handle = s.parts == PART_HANDLE
        assert handle.any() and (s.parts[~handle] == PART_BODY).all()
        faces, vids = component(s, "handle")
        assert handle[vids].all() and handle.sum() == len(vids)
        hv, bv = s.vertices[handle], s.vertices[~handle]
        axis_x = (bv[:, 0].min() + bv[:, 0].max()) / 2  # body is round: box centre = axis
        assert hv[:, 0].min() > axis_x  # entirely on the +x side of the axis
        assert np.isclose(hv[:, 0].max(), s.vertices[:, 0].max())  # the handle sticks out on +x
        assert np.abs(hv[:, 2]).max() < 0.012  # in the x-y plane
        assert hv[:, 1].min() > bv[:, 1].min() and hv[:, 1].max() < bv[:, 1].max()


def test_mug_is_open_with_inner_wall(shapes):
    for seed in SEEDS:
        s = shapes["mug", seed]
        _, vids = component(s, "body")
        v = s.vertices[vids].astype(np.float64)
        axis = (v.min(0) + v.max(0)) / 2
        r = np.hypot(v[:, 0] - axis[0], v[:, 2] - axis[2])
        top, bottom = v[:, 1].max(), v[:, 1].min()
        # a cut half way up meets an outer and an inner wall, with empty space inside
        mid = np.abs(v[:, 1] - (top + bottom) / 2) < 0.01
        radii = np.sort(r[mid])
        assert radii.max() - radii[radii > 0.005].min() > 0.002
        assert not np.any(r[mid] < radii.max() * 0.6)  # no surface near the axis mid-height
        # the floor is inside, well above the bottom, so the top is open
        near_axis = r < 0.004
        assert np.any(v[near_axis, 1] > bottom + 0.005)
        m = trimesh.Trimesh(s.vertices, component(s, "body")[0], process=False)
        assert m.volume < np.pi * (radii.max() ** 2) * (top - bottom) * 0.5  # hollow


def test_laptop_open_angle_and_frame(shapes):
    for seed in SEEDS:
        s = shapes["laptop", seed]
        meta_angle = s.meta["open_angle_deg"]
        assert 70.0 <= meta_angle <= 150.0
        _, lid = component(s, "lid")
        _, base = component(s, "base")
        lv = s.vertices[lid].astype(np.float64)
        bv = s.vertices[base].astype(np.float64)
        # base: flat at the bottom, wider than thick
        assert np.isclose(bv[:, 1].min(), s.vertices[:, 1].min(), atol=1e-6)
        assert np.ptp(bv[:, 1]) < 0.03
        # lid direction from its principal axis in the y-z plane
        yz = lv[:, 1:] - lv[:, 1:].mean(0)
        d = np.linalg.svd(yz, full_matrices=False)[2][0]
        d = d if d[0] > 0 else -d  # pointing up
        angle = np.degrees(np.arctan2(d[0], d[1]))
        assert abs(angle - meta_angle) < 1.5, (seed, angle, meta_angle)
        assert 70.0 <= angle <= 150.0
        # hinge along x at the back (-z), the lid rises from there
        lowest = lv[np.argsort(lv[:, 1])[:20]]
        assert lowest[:, 2].mean() < bv[:, 2].min() + 0.3 * np.ptp(bv[:, 2])
        assert np.ptp(lv[:, 0]) > 0.9 * np.ptp(bv[:, 0])
        # keyboard keys sit on the base's top
        _, keys = component(s, "keys")
        assert len(keys) >= 8 * 70 and s.vertices[keys, 1].min() > bv[:, 1].max() - 0.001


def test_camera_lens_points_along_plus_z(shapes):
    for seed in SEEDS:
        s = shapes["camera", seed]
        _, lens = component(s, "lens")
        _, body = component(s, "body")
        lv, bv = s.vertices[lens], s.vertices[body]
        assert np.isclose(lv[:, 2].max(), s.vertices[:, 2].max())  # front-most part
        assert lv[:, 2].max() > bv[:, 2].max() + 0.005
        assert np.isclose(bv[:, 1].min(), s.vertices[:, 1].min(), atol=1e-6)  # bottom on -y
        # the barrel is round about an axis parallel to z
        assert abs(np.ptp(lv[:, 0]) - np.ptp(lv[:, 1])) < 0.004


def test_bottle_cap_on_top_and_axis_y(shapes):
    for seed in SEEDS:
        s = shapes["bottle", seed]
        v = s.vertices.astype(np.float64)
        r = np.hypot(v[:, 0], v[:, 2])
        top = v[:, 1] > v[:, 1].max() - 0.002
        assert r[top].max() < 0.95 * r.max()  # neck / cap narrower than the body (jars: wide lids)
        assert abs(np.ptp(v[:, 0]) - np.ptp(v[:, 2])) < 1e-4


def test_distractor_kinds():
    kinds = {make_shape("distractor", s).meta["kind"] for s in range(40)}
    assert kinds >= {"box", "book", "ball", "tube", "toy", "blob"}
    assert all(make_shape("distractor", s).category == "distractor" for s in range(3))


def test_labels_baked_into_colours():
    # printed wraps / labels give many distinct colours on cans and labelled bottles
    can = make_shape("can", 2)
    assert len(np.unique(np.round(can.colors, 2), axis=0)) >= 4
    laptop = make_shape("laptop", 0)
    _, lid = component(laptop, "lid")
    assert len(np.unique(np.round(laptop.colors[lid], 2), axis=0)) >= 2  # bezel + screen


def winding_number(points, triangles):
    """Generalised winding number of ``points (N, 3)`` w.r.t. closed ``triangles (T, 3, 3)``."""
    a, b, c = (triangles[None, :, k] - points[:, None] for k in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
    det = np.einsum("ptk,ptk->pt", a, np.cross(b, c))
    dot = lambda x, y: np.einsum("ptk,ptk->pt", x, y)  # noqa: E731
    den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb
    return np.arctan2(det, den).sum(1) / (2 * np.pi)


@pytest.mark.parametrize("category, seed", [("camera", 1), ("laptop", 2), ("mug", 0)])
def test_covered_faces_are_flagged_and_not_sampled(category, seed):
    from cass.shapes import sample_points
    from cass.shapes.sampling import sample_surface

    s = make_shape(category, seed)
    assert s.interior is not None and s.interior.shape == (len(s.faces),)
    flagged = np.nonzero(s.interior)[0]
    assert len(flagged) > 0
    v = s.vertices.astype(np.float64)
    owner = np.zeros(len(s.faces), dtype=int)
    for i, comp in enumerate(s.meta["components"]):
        owner[comp["faces"][0] : comp["faces"][1]] = i
    # every flagged face lies inside some other closed part
    pick = flagged[:: max(1, len(flagged) // 60)]
    centroids = v[s.faces[pick]].mean(1)
    inside = np.zeros(len(pick), dtype=bool)
    for i, comp in enumerate(s.meta["components"]):
        a, b = comp["faces"]
        test = owner[pick] != i
        if test.any():
            w = winding_number(centroids[test], v[s.faces[a:b]])
            inside[np.nonzero(test)[0][w > 0.5]] = True
    assert inside.all()
    # sampling skips them
    smp = sample_surface(s.vertices, s.faces, 4000, seed=0, skip=s.interior)
    assert not s.interior[smp.face_index].any()
    assert sample_points(s, 100).shape == (100, 3)
