"""Surface sampling: uniform by area, farthest-point spreading, canonical cloud sets."""

from __future__ import annotations

import numpy as np
import pytest

from cass.errors import InputError
from cass.shapes import (
    Shape,
    canonical_clouds,
    farthest_point_sampling,
    instance_seeds,
    make_shape,
    sample_points,
    sample_surface,
)
from cass.shapes.primitives import axis_coords, lattice_box


def box_mesh(extents, uneven=True):
    """A box surface triangulated very unevenly (many small triangles on one side)."""
    half = np.asarray(extents, float) / 2
    coords = []
    for h in half:
        c = np.array([-h, h])
        if uneven:  # crowd grid lines towards the negative end: tiny and huge triangles
            c = np.unique(np.concatenate([c, -h + 2 * h * np.linspace(0, 0.2, 12) ** 2]))
        coords.append(c)
    return lattice_box(*coords)


def min_pairwise(points):
    d = np.linalg.norm(points[:, None] - points[None], axis=2)
    d[np.diag_indices(len(points))] = np.inf
    return d.min()


def test_uniform_by_area_on_a_box():
    extents = np.array([1.0, 2.0, 3.0])
    v, f = box_mesh(extents)
    n = 30000
    pts = sample_surface(v, f, n, seed=3).points
    half = extents / 2
    on = np.abs(np.abs(pts) - half) < 1e-9  # (n, 3): on which pair of sides
    assert on.any(1).all()
    areas = np.array([extents[1] * extents[2], extents[0] * extents[2], extents[0] * extents[1]])
    expected = areas / areas.sum()
    counted = on.sum(0) / on.sum()
    np.testing.assert_allclose(counted, expected, atol=0.012)
    # within the big side (x = +-0.5), points are uniform despite the uneven triangles
    side = pts[on[:, 0]]
    for axis in (1, 2):
        u = (side[:, axis] + half[axis]) / extents[axis]
        hist = np.histogram(u, bins=5, range=(0, 1))[0] / len(u)
        np.testing.assert_allclose(hist, 0.2, atol=0.02)


def test_unit_cube_faces_equal_shares():
    v, f = box_mesh([1.0, 1.0, 1.0])
    pts = sample_surface(v, f, 24000, seed=0).points
    face = np.argmax(np.abs(pts), axis=1) * 2 + (
        pts[np.arange(len(pts)), np.argmax(np.abs(pts), 1)] > 0
    )
    share = np.bincount(face, minlength=6) / len(pts)
    np.testing.assert_allclose(share, 1 / 6, atol=0.012)


def test_points_lie_on_their_faces():
    s = make_shape("mug", 4)
    smp = sample_surface(s.vertices, s.faces, 2000, seed=1)
    tri = s.vertices.astype(np.float64)[s.faces[smp.face_index]]
    np.testing.assert_allclose(np.einsum("nk,nkc->nc", smp.barycentric, tri), smp.points)
    assert (smp.barycentric >= 0).all() and np.allclose(smp.barycentric.sum(1), 1)


def test_sampling_is_deterministic_and_seeded():
    s = make_shape("bottle", 2)
    a = sample_points(s, 500, seed=11)
    b = sample_points(s, 500, seed=11)
    c = sample_points(s, 500, seed=12)
    assert a.shape == (500, 3) and a.dtype == np.float32
    assert a.tobytes() == b.tobytes() and not np.array_equal(a, c)
    rng = np.random.default_rng(5)
    assert sample_points(s, 10, seed=rng).shape == (10, 3)


def test_fps_spreads_points():
    s = make_shape("laptop", 1)
    uniform = sample_points(s, 300, seed=0)
    spread = sample_points(s, 300, seed=0, fps=True)
    assert min_pairwise(spread) > 2.0 * min_pairwise(uniform)
    # FPS picks stay on the surface and cover the box like the uniform ones
    np.testing.assert_allclose(spread.min(0), uniform.min(0), atol=0.03)
    np.testing.assert_allclose(spread.max(0), uniform.max(0), atol=0.03)


def test_farthest_point_sampling_reference():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(400, 3))
    idx = farthest_point_sampling(pts, 50)
    assert len(np.unique(idx)) == 50
    assert idx[0] == np.argmax(((pts - pts.mean(0)) ** 2).sum(1))
    # slow reference: each pick maximises the distance to the chosen set
    chosen = [idx[0]]
    for _ in range(49):
        d = np.min(np.linalg.norm(pts[:, None] - pts[chosen][None], axis=2), axis=1)
        chosen.append(int(np.argmax(d)))
    np.testing.assert_array_equal(idx, chosen)
    np.testing.assert_array_equal(farthest_point_sampling(pts, 5, start=7)[:1], [7])


def test_colours_interpolated():
    s = make_shape("can", 0)
    pts, cols = sample_points(s, 200, seed=0, return_colors=True)
    assert cols.shape == (200, 3) and cols.min() >= 0 and cols.max() <= 1


def test_canonical_clouds_set():
    clouds = canonical_clouds("mug", "test", n=3, m=64)
    assert clouds.shape == (3, 64, 3) and clouds.dtype == np.float32
    seeds = instance_seeds("test", 3)
    np.testing.assert_array_equal(
        clouds[1], sample_points(make_shape("mug", int(seeds[1])), 64, seed=int(seeds[1]))
    )
    assert clouds.tobytes() == canonical_clouds("mug", "test", n=3, m=64).tobytes()
    train = canonical_clouds("mug", "train", n=3, m=64)
    assert not np.array_equal(train, clouds)
    # metric, canonical: each cloud lies within its instance's box
    for c, s in zip(clouds, seeds, strict=True):
        size = make_shape("mug", int(s)).size
        assert (np.abs(c) <= size / 2 + 1e-6).all()
    fps = canonical_clouds("bowl", "val", n=2, m=32, fps=True, start=4)
    assert fps.shape == (2, 32, 3)


def test_default_cloud_size_is_500():
    assert canonical_clouds("can", "train", n=1).shape == (1, 500, 3)


@pytest.mark.parametrize(
    "call, match",
    [
        (
            lambda s: sample_points(s, 0),
            r"m \(number of points\) must be a positive integer, got 0",
        ),
        (lambda s: sample_points(s, -5), r"got -5"),
        (lambda s: sample_points(s, 10, seed=-1), r"seed must be a non-negative integer"),
        (
            lambda s: sample_points(s, 10, fps=True, oversample=0),
            r"oversample must be a positive integer",
        ),
        (
            lambda s: canonical_clouds("mug", "train", n=0),
            r"n \(number of instances\) must be a positive",
        ),
        (
            lambda s: canonical_clouds("mug", "train", n=2, m=0),
            r"m \(points per cloud\) must be a positive",
        ),
        (lambda s: canonical_clouds("spoon", "train", n=2), r"unknown category 'spoon'"),
        (
            lambda s: farthest_point_sampling(np.zeros((4, 3)), 9),
            r"cannot pick m=9 points from N=4",
        ),
    ],
)
def test_errors(call, match):
    with pytest.raises(InputError, match=match):
        call(make_shape("can", 1))


def test_empty_and_degenerate_meshes_are_refused():
    empty = Shape(
        "mug",
        "empty",
        np.zeros((0, 3)),
        np.zeros((0, 3)),
        np.zeros((0, 3)),
        np.zeros(0),
        np.zeros(0),
    )
    with pytest.raises(InputError, match=r"mug/empty: cannot sample an empty mesh"):
        sample_points(empty, 10)
    flat = np.zeros((3, 3))
    with pytest.raises(InputError, match=r"zero or non-finite surface area"):
        sample_surface(flat, np.array([[0, 1, 2]]), 10)


def test_axis_coords_breaks():
    c = axis_coords(0.5, 0.1, band=2, divisions=2, breaks=(0.1,))
    assert c[0] == -0.5 and c[-1] == 0.5 and np.all(np.diff(c) > 0)
    assert np.any(np.isclose(c, 0.1 - 1e-4)) and np.any(np.isclose(c, 0.1 + 1e-4))
