"""Scene synthesis: physical placement, camera ranges, and the mug handle-visibility flag."""

import numpy as np
import pytest

from cass.categories import CATEGORIES
from cass.datasets.scene import (
    PlacedObject,
    Scene,
    SceneConfig,
    look_at,
    make_scene,
    sample_camera,
)
from cass.datasets.synthesis import render_frame
from cass.errors import InputError
from cass.geometry.projection import CAMERA_INTRINSICS
from cass.geometry.transforms import transform_points
from cass.render.renderer import Renderer
from cass.shapes import instance_seeds, make_shape


def pick(category, rng):
    return make_shape(category, int(instance_seeds("train", 30)[int(rng.integers(30))]))


@pytest.fixture(scope="module")
def scenes():
    return [make_scene(np.random.default_rng(s), CATEGORIES, pick, key=f"s{s}") for s in range(15)]


def test_objects_rest_on_the_table_without_interpenetrating(scenes):
    for scene in scenes:
        assert 1 <= sum(o.class_id > 0 for o in scene.objects) <= 6
        hulls = []
        for obj in scene.objects:
            v = transform_points(obj.T_world_obj, obj.shape.vertices)
            assert v[:, 1].min() == pytest.approx(0.0, abs=1e-6)  # touches the table top
            hx, hz = scene.table_half
            assert np.abs(v[:, 0]).max() < hx + 0.2 and np.abs(v[:, 2]).max() < hz + 0.2
            hulls.append(v)
        # footprints are disjoint discs, so no two objects can share a point
        for i in range(len(hulls)):
            for j in range(i + 1, len(hulls)):
                ci, cj = (scene.objects[k].T_world_obj[[0, 2], 3] for k in (i, j))
                ri = np.linalg.norm(hulls[i][:, [0, 2]] - ci, axis=1).max()
                rj = np.linalg.norm(hulls[j][:, [0, 2]] - cj, axis=1).max()
                assert np.linalg.norm(ci - cj) >= ri + rj


def test_rest_poses_by_category(scenes):
    """Laptops and bowls stand upright (y up); mugs, bottles, cans sometimes lie down."""
    lying = 0
    for scene in scenes:
        for obj in scene.objects:
            up = obj.T_world_obj[:3, 1]  # the object's y axis in the world
            if obj.shape.category in ("laptop", "bowl", "camera"):
                np.testing.assert_allclose(up, [0, 1, 0], atol=1e-9)
            elif obj.shape.category in ("mug", "bottle", "can"):
                assert abs(up[1]) == pytest.approx(1.0) or abs(up[1]) < 1e-9
                lying += abs(up[1]) < 1e-9
    assert lying > 0


def test_cameras_look_at_the_objects_from_realistic_distances(scenes):
    cfg = SceneConfig()
    rng = np.random.default_rng(0)
    for scene in scenes:
        for _ in range(5):
            T = sample_camera(scene, rng, cfg)
            eye, forward = T[:3, 3], T[:3, 2]
            to_focus = scene.focus - eye
            dist = np.linalg.norm(to_focus)
            assert 0.35 < dist < 1.4
            assert eye[1] > 0.1  # above the table
            assert np.dot(forward, to_focus / dist) > 0.96  # at the objects (aim jitter ~4 cm)
            np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
            assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)


def test_look_at_axes_follow_opencv():
    T = look_at(np.array([0.0, 0.5, 1.0]), np.array([0.0, 0.5, 0.0]))
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-12)  # z: forward
    np.testing.assert_allclose(T[:3, 1], [0, -1, 0], atol=1e-12)  # y: down
    np.testing.assert_allclose(T[:3, 0], [1, 0, 0], atol=1e-12)  # x: right


def test_mug_handle_visibility_flag():
    """Seen from the handle's side the flag is 1; from the opposite side, low, it is 0."""
    mug = make_shape("mug", 7)
    T = np.eye(4)
    T[1, 3] = -mug.vertices[:, 1].min()
    scene = Scene(
        [PlacedObject(mug, 6, T, 1)],
        [],
        [(np.array([0.0, 2, 0]), np.ones(3)), (np.zeros(3), np.zeros(3))],
        np.full(3, 0.4),
        (0.5, 0.5),
        np.array([0.0, 0.05, 0.0]),
    )
    K = CAMERA_INTRINSICS
    r = Renderer(K.K, K.width, K.height)
    flags = {}
    for side in (+1, -1):  # the handle is on +x
        cam = look_at(np.array([side * 0.5, 0.06, 0.0]), scene.focus)
        rec = render_frame(r, scene, cam, K, np.random.default_rng(0), "mug", noise=None)
        flags[side] = int(rec.handle_visibility[0])
    r.release()
    assert flags == {1: 1, -1: 0}


def test_impossible_ranges_are_rejected():
    from cass.datasets.generate import GenerateConfig, generate

    bad = SceneConfig(camera_distance=(1.0, 0.5))
    with pytest.raises(InputError, match="camera_distance"):
        generate(GenerateConfig(out="/nonexistent/never", scene=bad), progress=False)
