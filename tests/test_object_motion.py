"""An object pushed across the table in a video sequence: on the table, smooth, within its
documented ranges, away from the others; ``generate --video --moved`` writes its motion into
the ground truth, deterministically."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from cass.datasets.generate import GenerateConfig, generate
from cass.datasets.object_motion import DISTANCE_M, TURN_DEG, push_path
from cass.datasets.reader import NocsDataset
from cass.datasets.scene import PlacedObject, Scene
from cass.datasets.writer import frame_paths
from cass.errors import InputError
from cass.geometry.projection import Intrinsics
from cass.geometry.rotations import axis_angle_to_matrix

SMALL = Intrinsics(150.0, 150.0, 79.5, 59.5, 160, 120)


def _placed(x, z, class_id=1, tilt=0.0):
    T = np.eye(4)
    T[:3, :3] = axis_angle_to_matrix(np.array([0.0, 0.0, tilt]))  # e.g. lying on its side
    T[:3, 3] = (x, 0.04, z)
    return PlacedObject(None, class_id, T, 1)


def _scene(objects) -> Scene:
    return Scene(objects, [], [], np.zeros(3), (0.5, 0.5), np.zeros(3))


@pytest.mark.parametrize("seed", range(5))
def test_a_push_stays_on_the_table_smooth_and_away_from_the_others(seed):
    scene = _scene([_placed(0.0, 0.0, tilt=np.pi / 2), _placed(0.12, 0.0, class_id=0)])
    k, poses = push_path(scene, np.random.default_rng(seed), 60)
    assert k == 0 and poses.shape == (60, 4, 4)  # the distractor is never pushed
    T0 = scene.objects[0].T_world_obj
    moving = [f for f in range(60) if not np.allclose(poses[f], T0)]
    assert moving and 15 <= moving[0] <= 30  # starts between a quarter and a half
    np.testing.assert_allclose(poses[:, 1, 3], T0[1, 3])  # stays at its height
    np.testing.assert_allclose(poses[:, 1, :3], np.broadcast_to(T0[1, :3], (60, 3)), atol=1e-12)
    shift = poses[-1, :3, 3] - T0[:3, 3]
    assert np.linalg.norm(shift) <= DISTANCE_M[1] + 1e-9
    turn = np.degrees(
        np.arccos(np.clip((np.trace(poses[-1, :3, :3] @ T0[:3, :3].T) - 1) / 2, -1, 1))
    )
    assert turn <= TURN_DEG + 1e-6
    assert shift[0] < 0  # away from the other object, at x = 0.12
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    assert steps.max() < 0.012  # metres per frame at 30 Hz: a push, not a jump
    k2, again = push_path(scene, np.random.default_rng(seed), 60)
    assert k2 == k
    np.testing.assert_array_equal(poses, again)


def test_nothing_to_push():
    assert push_path(_scene([_placed(0.0, 0.0, class_id=0)]), np.random.default_rng(0), 60) is None
    assert push_path(_scene([_placed(0.0, 0.0)]), np.random.default_rng(0), 2) is None


def _relative_poses(root, frame):
    with open(frame_paths(root, "test", 0, frame)["gt"], "rb") as fh:
        gt = pickle.load(fh)
    Ts = {}
    for i, sRT in zip(gt["gt_instance_ids"], gt["gt_RTs"], strict=True):
        T = np.array(sRT, np.float64)
        T[:3, :3] /= np.cbrt(np.linalg.det(T[:3, :3]))
        Ts[int(i)] = T
    return {(a, b): np.linalg.inv(Ts[a]) @ Ts[b] for a in Ts for b in Ts if a < b}


def test_generate_moved_writes_the_push_into_the_ground_truth(tmp_path):
    cfg = GenerateConfig(
        out=str(tmp_path),
        split="test",
        frames=40,
        seed=4,
        frames_per_scene=40,
        intrinsics=SMALL,
        video=True,
        moved=1.0,
    )
    generate(cfg, progress=False)
    manifest = json.loads((tmp_path / "test" / "generation.json").read_text())
    assert manifest["moved"] == 1.0
    first, last = _relative_poses(tmp_path, 0), _relative_poses(tmp_path, 39)
    pairs = sorted(set(first) & set(last))
    assert pairs, "the test scene needs two annotated objects in view"
    changed = {p for p in pairs if not np.allclose(first[p], last[p], atol=1e-4)}
    assert changed  # one object moved relative to the others ...
    movers = set.intersection(*(set(p) for p in changed))
    assert len(movers) == 1  # ... and only one, which the ground truth names as moved
    data = NocsDataset(tmp_path, "test")
    for k in (0, 39):
        record = data[k]
        assert record.moved.tolist() == [int(i in movers) for i in record.instance_ids]
        assert record.gt_dict()["gt_moved"].tolist() == record.moved.tolist()
    # deterministic: a frame made again is the same
    gt = frame_paths(tmp_path, "test", 0, 30)["gt"]
    before = gt.read_bytes()
    gt.unlink()
    assert generate(cfg, progress=False)["written"] == 1
    assert gt.read_bytes() == before


def test_moved_needs_video(tmp_path):
    with pytest.raises(InputError, match="--moved 0.5: objects are moved only in --video"):
        generate(
            GenerateConfig(out=str(tmp_path), split="test", frames=1, moved=0.5), progress=False
        )
    with pytest.raises(InputError, match="--moved 2"):
        generate(
            GenerateConfig(out=str(tmp_path), split="test", frames=1, video=True, moved=2),
            progress=False,
        )
