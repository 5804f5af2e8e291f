"""The video camera path: smooth, within its documented ranges, looking at the objects,
deterministic; ``generate --video`` resumable and its frames in one continuous sequence."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from cass.datasets.camera_path import PathConfig, camera_path, path_speeds
from cass.datasets.generate import GenerateConfig, generate
from cass.datasets.scene import Scene
from cass.datasets.writer import frame_paths
from cass.geometry.projection import Intrinsics, project

SMALL = Intrinsics(150.0, 150.0, 79.5, 59.5, 160, 120)


def _scene(focus=(0.1, 0.03, -0.05)) -> Scene:
    return Scene([], [], [], np.zeros(3), (0.5, 0.5), np.array(focus))


def test_same_seed_same_path_other_seed_other_path():
    a = camera_path(_scene(), np.random.default_rng(7), 60)
    b = camera_path(_scene(), np.random.default_rng(7), 60)
    c = camera_path(_scene(), np.random.default_rng(8), 60)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    # a longer sequence starts with a different draw of the tremor
    assert not np.allclose(camera_path(_scene(), np.random.default_rng(7), 90)[:60], a)


def test_paths_are_smooth_and_within_the_documented_ranges():
    speeds, turns, accels = [], [], []
    cfg = PathConfig()
    for seed in range(40):
        P = camera_path(_scene(), np.random.default_rng(seed), 60, cfg)
        R = P[:, :3, :3]
        assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-9)
        assert np.allclose(np.linalg.det(R), 1.0)
        v, w = path_speeds(P, cfg.fps)
        speeds.append(v)
        turns.append(w)
        accels.append(np.linalg.norm(np.diff(P[:, :3, 3], 2, axis=0), axis=1) * cfg.fps**2)
    speeds, turns, accels = map(np.concatenate, (speeds, turns, accels))
    assert 0.03 < np.median(speeds) < 0.3 and speeds.max() < 0.45  # m/s
    assert 5 < np.median(turns) < 45 and turns.max() < 60  # deg/s
    assert np.percentile(accels, 99) < 2.0  # m/s^2: no jumps between frames


def test_the_camera_keeps_looking_at_the_objects():
    focus = np.array([0.1, 0.03, -0.05])
    K = Intrinsics(577.5, 577.5, 319.5, 239.5).K
    for seed in range(20):
        P = camera_path(_scene(focus), np.random.default_rng(seed), 60)
        for T in P:
            p = T[:3, :3].T @ (focus - T[:3, 3])  # the focus in the camera frame
            assert p[2] > 0.3
            u, v = project(p[None], K)[0]
            assert abs(u - 319.5) < 80 and abs(v - 239.5) < 80


def _digest(root, split):
    return {
        str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest()
        for p in sorted((root / split).rglob("*"))
        if p.is_file() and p.suffix != ".json"
    }


def test_generate_video_is_resumable_and_continuous(tmp_path):
    cfg = GenerateConfig(
        out=str(tmp_path),
        split="test",
        frames=6,
        seed=2,
        frames_per_scene=6,
        intrinsics=SMALL,
        video=True,
    )
    generate(cfg, progress=False)
    before = _digest(tmp_path, "test")
    frame_paths(tmp_path, "test", 0, 3)["gt"].unlink()
    assert generate(cfg, progress=False)["written"] == 1
    assert _digest(tmp_path, "test") == before
    manifest = json.loads((tmp_path / "test" / "generation.json").read_text())
    assert manifest["video"] is True
    # consecutive frames: the objects move a little in the image, never jump
    import pickle

    centres = []
    for f in range(6):
        with open(frame_paths(tmp_path, "test", 0, f)["gt"], "rb") as fh:
            gt = pickle.load(fh)
        if f == 0:
            first = int(gt["gt_instance_ids"][0])
        i = list(gt["gt_instance_ids"]).index(first)
        centres.append(gt["gt_RTs"][i][:3, 3])
    steps = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    assert 0 < steps.max() < 0.03  # metres per frame at 30 Hz


def test_still_splits_keep_their_manifest(tmp_path):
    cfg = GenerateConfig(out=str(tmp_path), split="test", frames=1, intrinsics=SMALL)
    generate(cfg, progress=False)
    assert "video" not in json.loads((tmp_path / "test" / "generation.json").read_text())


@pytest.mark.parametrize("video, expected", [(False, 5), (True, 60)])
def test_cli_frames_per_scene_default(tmp_path, video, expected):
    from cass.cli import main

    argv = [
        "generate",
        "--out",
        str(tmp_path),
        "--split",
        "test",
        "--frames",
        "1",
        "--size",
        "160x120",
        "--quiet",
    ] + (["--video"] if video else [])
    assert main(argv) == 0
    info = json.loads((tmp_path / "test" / "generation.json").read_text())
    assert info["frames_per_scene"] == expected
