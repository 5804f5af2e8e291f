"""The tracker on tiny synthetic depth: known motions recovered, ids kept, ends and resets."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from cass.errors import InputError
from cass.geometry.rotations import axis_angle_to_matrix
from cass.inference.icp import IcpModel
from cass.inference.records import Detection, ObjectEstimate
from cass.segmentation.metrics import mask_ious
from cass.tracking import TrackedObject, Tracker, TrackerConfig
from cass.tracking.associate import assign
from cass.tracking.observe import model_mask, observe

K = np.array([[200.0, 0, 79.5], [0, 200.0, 59.5], [0, 0, 1]])
H, W = 120, 160
SIZE = np.array([0.12, 0.08, 0.05])


def _box_surface(size, n, rng):
    """``(n, 3)`` points on the surface of a box of extents ``size``, centred."""
    pts = rng.uniform(-0.5, 0.5, (n, 3)) * size
    face = rng.integers(0, 3, n)
    pts[np.arange(n), face] = np.sign(rng.uniform(-1, 1, n)) * size[face] / 2
    return pts


DENSE = _box_surface(SIZE, 40000, np.random.default_rng(0))
RECON = _box_surface(SIZE, 500, np.random.default_rng(1))


def _planes(rng, n=30000):
    """A back wall and a floor below the objects, in the first camera frame."""
    wall = np.stack([rng.uniform(-0.7, 0.7, n), rng.uniform(-0.5, 0.15, n), np.full(n, 1.0)], -1)
    floor = np.stack([rng.uniform(-0.7, 0.7, n), np.full(n, 0.12), rng.uniform(0.3, 1.0, n)], -1)
    return np.concatenate([wall, floor])


BACKGROUND = _planes(np.random.default_rng(2))


def _zbuffer(points):
    p = points[points[:, 2] > 0.05]
    u = np.round(p[:, 0] / p[:, 2] * K[0, 0] + K[0, 2]).astype(int)
    v = np.round(p[:, 1] / p[:, 2] * K[1, 1] + K[1, 2]).astype(int)
    ok = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    z = np.full((H, W), np.inf)
    np.minimum.at(z, (v[ok], u[ok]), p[ok, 2])
    return z


def _render(poses, camera=None):
    """Depth ``(H, W)`` of boxes at ``poses`` (list of (4, 4)) and of the background moved by
    the camera motion ``camera`` ((4, 4), default: the background stays), and each box's
    mask."""
    C = np.eye(4) if camera is None else camera
    bg = _zbuffer(BACKGROUND @ C[:3, :3].T + C[:3, 3])
    boxes = [_zbuffer(DENSE @ T[:3, :3].T + T[:3, 3]) for T in poses]
    depth = np.minimum.reduce([bg, *boxes])
    masks = [np.isfinite(b) & (b <= depth) for b in boxes]
    return np.where(np.isfinite(depth), depth, 0.0), masks


# seen obliquely, so that three faces constrain the fit
BASE = axis_angle_to_matrix(np.array([1.0, 1.0, 0.0]) / np.sqrt(2) * np.deg2rad(40))


def _pose(angle_deg=0.0, axis=(0, 1, 0), t=(0.0, 0.0, 0.6)):
    """``(4, 4)``: the oblique box turned by ``angle_deg`` about ``axis``, at ``t``."""
    T = np.eye(4)
    a = np.asarray(axis, float)
    T[:3, :3] = axis_angle_to_matrix(a / np.linalg.norm(a) * np.deg2rad(angle_deg)) @ BASE
    T[:3, 3] = t
    return T


class FakeEstimator:
    """Estimates each detection at the pose the test gives it (the box reconstruction)."""

    def __init__(self):
        self.poses = {}
        self.calls = 0

    def resolve(self, pipeline):
        return pipeline  # no model whose "auto" steps need resolving

    def predict(self, rgb, depth, K, detections, pipeline=None):
        self.calls += 1
        out = []
        for det in detections:
            T = self.poses[det.instance_id]
            out.append(
                ObjectEstimate(
                    class_id=det.class_id,
                    score=det.score,
                    R=T[:3, :3].copy(),
                    t=T[:3, 3].copy(),
                    size=SIZE.copy(),
                    recon=RECON.astype(np.float32),
                    mask=det.mask,
                    n_points=int(det.mask.sum()),
                )
            )
        return out


class FakeSegmenter:
    def __init__(self):
        self.masks = []
        self.calls = 0

    def __call__(self, rgb, depth):
        self.calls += 1
        return [Detection(3, 0.9, m, i + 1) for i, m in enumerate(self.masks) if m.sum() > 20]


def _run(motions, *, start_error=None, config=None, cameras=None):
    """Track boxes at ``motions`` (per frame, a list of poses per object), the background
    moved by ``cameras`` (per frame, or still)."""
    est, seg = FakeEstimator(), FakeSegmenter()
    tracker = Tracker(est, seg, config=config or TrackerConfig())
    rgb = np.zeros((H, W, 3), np.uint8)
    out = []
    for k, poses in enumerate(motions):
        depth, masks = _render(poses, None if cameras is None else cameras[k])
        seg.masks = masks
        for i, T in enumerate(poses):
            est.poses[i + 1] = T if (k or start_error is None) else start_error @ T
        out.append(tracker.update(rgb, depth, K))
    return tracker, est, seg, out


def _err(obj: TrackedObject, T):
    R = obj.R @ T[:3, :3].T
    deg = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
    return deg, np.linalg.norm(obj.t - T[:3, 3])


def _camera(k):
    """The scene's motion in the camera frame after ``k`` frames of a camera that turns
    1.5 deg and moves 5 mm per frame."""
    C = np.eye(4)
    C[:3, :3] = axis_angle_to_matrix(np.array([0.3, 1, 0.1]) / 1.05 * np.deg2rad(1.5 * k))
    centre = np.array([0.0, 0.0, 0.6])
    C[:3, 3] = centre - C[:3, :3] @ centre + (0.005 * k, 0.0, 0.0)
    return C


def test_a_known_camera_motion_is_followed_with_one_id():
    T0 = _pose(0.0)
    cameras = [_camera(k) for k in range(12)]
    frames = [[C @ T0] for C in cameras]
    tracker, est, seg, out = _run(frames, cameras=cameras)
    assert all(len(o) == 1 for o in out)
    assert {o[0].track_id for o in out} == {1}
    for objs, (T,) in zip(out, frames, strict=True):
        deg, m = _err(objs[0], T)
        assert deg < 1.5 and m < 0.004
    assert est.calls == 3  # the birth, and the refreshes at the detection rounds of frames 5, 10
    assert seg.calls == 3
    assert out[0][0].status == "new" and out[1][0].status == "tracked"


def test_the_start_error_of_a_track_is_not_amplified_and_refresh_fixes_it():
    cameras = [_camera(k) for k in range(12)]
    frames = [[C @ _pose(0.0, t=(0.0, 0.0, 0.55))] for C in cameras]
    shift = np.eye(4)
    shift[0, 3] = 0.004
    _, _, _, out = _run(frames, start_error=shift, cameras=cameras)
    errs = [_err(o[0], T)[1] for o, (T,) in zip(out, frames, strict=True)]
    assert errs[0] == pytest.approx(0.004, abs=1e-6)
    assert max(errs[1:]) < 0.006  # ICP pulls it to the depth, never away
    assert errs[-1] < 0.003


def test_two_objects_keep_their_ids_and_a_vanished_one_ends():
    cfg = TrackerConfig(max_lost=4, detect_every=3)
    cameras = [_camera(k) for k in range(10)]
    left = [C @ _pose(0.0, t=(-0.1, 0.0, 0.6)) for C in cameras]
    right = [C @ _pose(30.0, t=(0.1, 0.0, 0.65)) for C in cameras]
    frames = [[a, b] if k < 5 else [a] for k, (a, b) in enumerate(zip(left, right, strict=True))]
    tracker, _, _, out = _run(frames, config=cfg, cameras=cameras)
    ids = [sorted(o.track_id for o in objs) for objs in out]
    assert ids[:5] == [[1, 2]] * 5
    by_id = {o.track_id: o for o in out[4]}
    assert _err(by_id[1], left[4])[1] < 0.004 and _err(by_id[2], right[4])[1] < 0.004
    assert all(1 in i for i in ids)
    assert [t.id for t in tracker.tracks] == [1]  # the vanished box's track ended
    tracker.reset()
    assert tracker.tracks == [] and tracker.frame == -1


def test_model_mask_and_association():
    T = _pose(10.0)
    depth, (mask,) = _render([T])
    cloud = RECON @ T[:3, :3].T + T[:3, 3]
    mm = model_mask(cloud, depth, K)
    iou = mask_ious(mask[None], mm[None])[0, 0]
    assert iou > 0.7
    model = IcpModel(RECON)  # the track's tree, in the object frame, gives the same mask

    def distances(points, bound):
        return model.tree.query((points - T[:3, 3]) @ T[:3, :3], distance_upper_bound=bound)[0]

    np.testing.assert_array_equal(model_mask(cloud, depth, K, distances=distances), mm)
    empty = np.zeros_like(mask)
    np.testing.assert_allclose(mask_ious(np.array([mask, empty]), mm[None])[:, 0], [iou, 0.0])
    assert assign(np.array([[0.9, 0.2], [0.8, 0.1]]), 0.3) == [(0, 0)]
    assert assign(np.array([[0.5, 0.6], [0.7, 0.1]]), 0.3) == [(0, 1), (1, 0)]


def test_observe_keeps_the_depth_near_the_model_and_sees_an_object_at_the_edge():
    T = _pose(10.0)
    depth, (mask,) = _render([T])
    cloud = RECON @ T[:3, :3].T + T[:3, 3]
    o = observe(cloud, depth, K, gate=0.01, n=10**6)
    assert o.in_view and len(o.points) > 0.9 * mask.sum()  # the box's pixels, not the wall's
    assert np.all(cKDTree(cloud).query(o.points)[0] <= 0.01)
    np.testing.assert_array_equal(depth[o.pixels[:, 0], o.pixels[:, 1]], o.points[:, 2])
    assert len(observe(cloud, depth, K, gate=0.01, n=50).points) == 50
    # the centre beyond the left edge (the box is about 40 pixels wide): in view while at
    # least 30% of the model is inside
    z = T[2, 3]
    for u_centre, seen in ((-3.0, True), (-14.0, False)):
        shifted = cloud + [(u_centre - K[0, 2]) * z / K[0, 0] - T[0, 3], 0.0, 0.0]
        u = shifted[:, 0] / shifted[:, 2] * K[0, 0] + K[0, 2]
        assert abs(np.mean(u >= 0) - 0.3) > 0.1  # clearly one side of it
        assert (np.mean(u >= 0) >= 0.3) == seen
        assert observe(shifted, depth, K, gate=0.01).in_view == seen


def test_bad_frames_give_one_clear_error():
    tracker = Tracker(FakeEstimator(), FakeSegmenter())
    with pytest.raises(InputError, match="rgb"):
        tracker.update(np.zeros((H, W), np.uint8), np.ones((H, W)), K)
    with pytest.raises(InputError, match="intrinsics"):
        tracker.update(np.zeros((H, W, 3), np.uint8), np.ones((H, W)), np.eye(2))
