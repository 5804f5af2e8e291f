"""The renderer against the pinhole model, and the depth-noise model's behaviour."""

import numpy as np
import pytest
import trimesh

from cass.geometry.projection import REAL_INTRINSICS, backproject, project
from cass.geometry.rotations import axis_angle_to_matrix
from cass.render.noise import DepthNoise, apply_depth_noise, gaussian_noise
from cass.render.renderer import Light, Renderer, RenderItem
from cass.shapes.mesh import PART_HANDLE, Shape


def make_shape(mesh, name, parts=None):
    v = len(mesh.vertices)
    return Shape(
        "mug",
        name,
        mesh.vertices,
        mesh.faces,
        np.full((v, 3), 0.5),
        np.zeros(v) if parts is None else parts,
        np.zeros(v),
    )


@pytest.fixture(scope="module")
def renderer():
    K = REAL_INTRINSICS  # non-square pixels, off-centre principal point
    r = Renderer(K.K, K.width, K.height)
    yield r
    r.release()


LIGHT = [Light(np.zeros(3), np.ones(3))]


def test_plane_depth_and_pixel_centres_are_exact(renderer):
    """A fronto-parallel square at z = 0.8: depth exact, edges where the pinhole model says."""
    square = trimesh.creation.box((0.2, 0.1, 1e-4))
    T = np.eye(4)
    T[:3, 3] = (0.03, -0.02, 0.8)
    f = renderer.render([RenderItem(make_shape(square, "sq"), T, 1)], LIGHT, np.full(3, 0.2))
    on = f.instance == 1
    np.testing.assert_allclose(f.depth[on], 0.8 - 5e-5, atol=1e-6)
    assert (f.depth[~on] == 0).all()
    # the box spans x in [-0.07, 0.13], y in [-0.07, 0.03] at z ~ 0.8
    K = renderer.K
    (u0, v0), (u1, v1) = project(np.array([[-0.07, -0.07, 0.79995], [0.13, 0.03, 0.79995]]), K)
    rows, cols = np.nonzero(on)
    # a pixel is covered exactly when its centre (integer coordinates) lies inside
    assert (cols.min(), cols.max()) == (np.ceil(u0), np.floor(u1))
    assert (rows.min(), rows.max()) == (np.ceil(v0), np.floor(v1))


def test_backprojected_depth_matches_nocs_map_exactly(renderer):
    """For every object pixel, back-projecting its depth gives the surface point whose
    canonical coordinates the NOCS map holds (the core promise of the renderer)."""
    shape = make_shape(trimesh.creation.icosphere(3, 0.07), "ball")
    T = np.eye(4)
    T[:3, :3] = axis_angle_to_matrix(np.array([0.3, -1.0, 0.5]))
    T[:3, 3] = (-0.05, 0.04, 0.6)
    f = renderer.render([RenderItem(shape, T, 3, nocs=True)], LIGHT, np.full(3, 0.2))
    on = f.instance == 3
    pts, pix = backproject(f.depth, renderer.K, on)
    diag = np.linalg.norm(shape.size)
    nocs = f.nocs[pix[:, 0], pix[:, 1]].astype(np.float64) * diag
    expected = (pts - T[:3, 3]) @ T[:3, :3]  # camera -> object frame
    assert np.abs(nocs - expected).max() < 2e-4  # half-float NOCS target: ~0.1 mm here
    assert f.nocs_valid[on].all() and not f.nocs_valid[~on].any()


def test_occlusion_ids_and_parts(renderer):
    """The nearer object hides the farther one; part labels survive per pixel."""
    far = make_shape(trimesh.creation.box((0.3, 0.3, 0.01)), "far")
    m = trimesh.creation.box((0.05, 0.05, 0.05))
    near = make_shape(m, "near", parts=np.full(len(m.vertices), PART_HANDLE))
    T_far, T_near = np.eye(4), np.eye(4)
    T_far[:3, 3] = (0, 0, 1.0)
    T_near[:3, 3] = (0, 0, 0.5)
    f = renderer.render(
        [RenderItem(far, T_far, 1), RenderItem(near, T_near, 2)], LIGHT, np.full(3, 0.2)
    )
    c = (int(round(renderer.K[1, 2])), int(round(renderer.K[0, 2])))
    assert f.instance[c] == 2 and f.part[c] == PART_HANDLE
    assert f.depth[c] == pytest.approx(0.475, abs=1e-6)
    assert (f.instance == 1).sum() > (f.instance == 2).sum() > 0
    assert (f.part[f.instance == 1] == 0).all()


def test_gaussian_noise_is_standard_and_reproducible():
    a = gaussian_noise((480, 640), np.random.default_rng(1))
    b = gaussian_noise((480, 640), np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)
    assert abs(a.mean()) < 0.01 and abs(a.std() - 1) < 0.01
    c = gaussian_noise((480, 640), np.random.default_rng(2))
    assert abs(np.corrcoef(a.ravel(), c.ravel())[0, 1]) < 0.01


def test_depth_noise_grows_with_distance_and_drops_edges_and_dark_pixels():
    rng = np.random.default_rng(0)
    h, w = 200, 200
    K = np.array([[500.0, 0, 100], [0, 500, 100], [0, 0, 1]])
    depth = np.full((h, w), 0.5, np.float32)
    depth[:, 100:] = 1.5  # a step: an edge at column 100
    color = np.full((h, w, 3), 180, np.uint8)
    color[:40, :40] = 0  # a black patch
    params = DepthNoise(lateral_px=0.0, random_drop=0.0)
    out = apply_depth_noise(depth, color, K, rng, params, incidence=np.ones((h, w), np.float32))
    near = out[60:, 50:90][out[60:, 50:90] > 0] - 0.5
    far = out[60:, 110:190][out[60:, 110:190] > 0] - 1.5
    assert abs(near.mean()) < 5e-4 and abs(far.mean()) < 5e-4  # unbiased
    expected = [params.sigma_base + params.sigma_quadratic * (z - 0.4) ** 2 for z in (0.5, 1.5)]
    assert near.std() == pytest.approx(expected[0], rel=0.1)
    assert far.std() == pytest.approx(expected[1], rel=0.1)
    edge = out[:, 98:102] == 0
    assert 0.3 < edge.mean() < 0.9  # edge band pixels are dropped with p = 0.6
    assert (out[:40, :40] == 0).mean() > 0.4  # black surface: few returns
    assert (out[60:, 50:90] == 0).mean() == 0.0  # bright, flat, away from edges: all kept


def test_depth_noise_drops_grazing_surfaces():
    rng = np.random.default_rng(0)
    depth = np.full((50, 50), 0.8, np.float32)
    inc = np.full((50, 50), np.cos(np.deg2rad(85)), np.float32)
    inc[:, :25] = 1.0
    out = apply_depth_noise(
        depth,
        np.full((50, 50, 3), 200, np.uint8),
        np.eye(3) * 100,
        rng,
        DepthNoise(lateral_px=0.0, random_drop=0.0, edge_drop=0.0),
        incidence=inc,
    )
    assert (out[:, 25:] == 0).all() and (out[5:-5, 5:20] > 0).all()
