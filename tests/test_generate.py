"""`cass generate` end to end: ground truth that round-trips, determinism, resume, shards."""

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from cass.cli import main
from cass.datasets.generate import GenerateConfig, generate
from cass.datasets.reader import NocsDataset
from cass.datasets.writer import frame_paths
from cass.errors import InputError
from cass.geometry.alignment import ransac_umeyama
from cass.geometry.projection import Intrinsics, backproject
from cass.geometry.rotations import rotation_angle

SMALL = Intrinsics(577.5 / 2, 577.5 / 2, 159.5, 119.5, 320, 240)


def tree_digest(root: Path) -> dict[str, str]:
    """sha1 of every file under ``root`` except the manifests (relative path -> digest)."""
    return {
        str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.suffix != ".json"
    }


@pytest.fixture(scope="module")
def clean_frames(tmp_path_factory):
    """Noise-free full-size frames of every category (test split: unseen instances)."""
    root = tmp_path_factory.mktemp("clean")
    cfg = GenerateConfig(
        out=str(root), split="test", frames=8, seed=3, noise=False, frames_per_scene=2
    )
    generate(cfg, progress=False)
    return root


def test_nocs_map_and_depth_recover_the_written_pose(clean_frames):
    """For each rendered instance, the RANSAC Umeyama fit of its NOCS map (read back from
    the 8-bit PNG) against the back-projected depth (uint16 mm) recovers the written pose
    within 1 mm and 0.5 degrees, and the scale within 0.5%."""
    ds = NocsDataset(clean_frames, "test")
    assert len(ds) == 8
    checked = 0
    for rec in ds:
        for i in range(len(rec.instance_ids)):
            m = rec.instance_mask(i) & (rec.depth > 0)
            pts, pix = backproject(rec.depth, rec.intrinsics.K, m)
            nocs = rec.coord[pix[:, 0], pix[:, 1]].astype(np.float64)
            fit = ransac_umeyama(nocs, pts, np.random.default_rng(0))
            s_true = np.cbrt(np.linalg.det(rec.RTs[i][:3, :3]))
            R_true = rec.RTs[i][:3, :3] / s_true
            dt = np.linalg.norm(fit.t - rec.RTs[i][:3, 3])
            dr = np.degrees(rotation_angle(fit.R, R_true))
            assert dt < 1e-3, (rec.name, i, dt)
            assert dr < 0.5, (rec.name, i, dr)
            assert fit.scale == pytest.approx(s_true, rel=5e-3)
            checked += 1
    assert checked >= 10


def test_frames_hold_realistic_content(clean_frames):
    ds = NocsDataset(clean_frames, "test")
    seen = set()
    for rec in ds:
        assert rec.color.shape == (480, 640, 3) and rec.depth.shape == (480, 640)
        assert (rec.depth > 0).mean() > 0.95  # noise off: the room is everywhere
        valid = rec.depth > 0
        assert 0.2 < np.median(rec.depth[valid]) < 6.0
        for i, cid in enumerate(rec.class_ids):
            seen.add(int(cid))
            dist = np.linalg.norm(rec.RTs[i][:3, 3])
            assert 0.15 < dist < 2.5  # cameras look at the table from 0.4 - 1.3 m
            y1, x1, y2, x2 = rec.bboxes[i]
            mask = rec.instance_mask(i)
            assert mask[y1:y2, x1:x2].sum() == mask.sum() >= 64
        # models of the instances are written, in metric canonical frame
    models = list((clean_frames / "obj_models" / "test").glob("*/*/points.npy"))
    assert models and all(np.load(p).shape == (500, 3) for p in models[:5])
    assert len(seen) >= 3


def test_same_arguments_same_bytes_whatever_the_workers(tmp_path):
    args = dict(split="val", frames=6, seed=1, frames_per_scene=2, intrinsics=SMALL)
    generate(GenerateConfig(out=str(tmp_path / "a"), **args), workers=1, progress=False)
    generate(GenerateConfig(out=str(tmp_path / "b"), **args), workers=2, progress=False)
    a, b = tree_digest(tmp_path / "a"), tree_digest(tmp_path / "b")
    assert a == b and len(a) > 6 * 6


def test_shards_partition_the_split(tmp_path):
    args = dict(split="train", frames=6, seed=2, frames_per_scene=2, intrinsics=SMALL)
    generate(GenerateConfig(out=str(tmp_path / "full"), **args), progress=False)
    for i in range(3):
        stats = generate(
            GenerateConfig(out=str(tmp_path / "sharded"), **args), shard=(i, 3), progress=False
        )
        assert stats["frames"] == 2
    assert tree_digest(tmp_path / "full") == tree_digest(tmp_path / "sharded")


def test_resume_redoes_exactly_the_incomplete_frames(tmp_path):
    cfg = GenerateConfig(
        out=str(tmp_path), split="train", frames=4, seed=5, frames_per_scene=2, intrinsics=SMALL
    )
    generate(cfg, progress=False)
    before = tree_digest(tmp_path)
    # an interrupted job: one frame lost its last file, another has a half-written temp file
    frame_paths(tmp_path, "train", 1, 0)["gt"].unlink()
    frame_paths(tmp_path, "train", 0, 1)["color"].unlink()
    (tmp_path / "train" / "00000" / ".0001_depth.png.x.tmp").write_bytes(b"partial")
    stats = generate(cfg, progress=False)
    assert stats == {"frames": 4, "written": 2, "skipped": 2}
    after = tree_digest(tmp_path)
    assert {k: v for k, v in after.items() if not k.endswith(".tmp")} == before
    assert generate(cfg, progress=False)["written"] == 0


def test_changed_arguments_refuse_to_mix_into_an_existing_split(tmp_path):
    cfg = GenerateConfig(
        out=str(tmp_path), split="train", frames=2, frames_per_scene=2, intrinsics=SMALL
    )
    generate(cfg, progress=False)
    with pytest.raises(InputError, match=r"generation.json.*differ: \['seed'\]"):
        generate(
            GenerateConfig(
                out=str(tmp_path),
                split="train",
                frames=2,
                seed=9,
                frames_per_scene=2,
                intrinsics=SMALL,
            ),
            progress=False,
        )
    info = json.loads((tmp_path / "train" / "generation.json").read_text())
    assert info["seed"] == 0  # nothing already written was touched


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--frames", "0"], "--frames 0: must be >= 1"),
        (["--categories", "mugg"], "unknown category 'mugg'"),
        (["--shard", "3/2"], "--shard 3/2"),
        (["--shard", "x"], "expected i/n"),
        (["--intrinsics", "1,2"], "fx,fy,cx,cy"),
        (["--workers", "0"], "--workers 0"),
        (["--size", "640"], "--size '640'"),
    ],
)
def test_cli_bad_arguments_give_one_clear_line(tmp_path, capsys, argv, message):
    code = main(["generate", "--out", str(tmp_path / "d"), "--quiet", *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err


def test_cli_unwritable_or_foreign_output(tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    assert main(["generate", "--out", str(tmp_path / "file"), "--quiet"]) == 2
    assert "not a directory" in capsys.readouterr().err
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    assert main(["generate", "--out", str(tmp_path / "other"), "--quiet"]) == 2
    assert "not empty and not a cass dataset" in capsys.readouterr().err
    assert (tmp_path / "other" / "notes.txt").read_text() == "mine"


def test_cli_generate_then_show(tmp_path, capsys):
    out = tmp_path / "d"
    assert (
        main(
            [
                "generate",
                "--out",
                str(out),
                "--split",
                "test",
                "--frames",
                "2",
                "--size",
                "320x240",
                "--intrinsics",
                "288.75,288.75,159.5,119.5",
                "--quiet",
            ]
        )
        == 0
    )
    assert "2 frames" in capsys.readouterr().out
    assert (
        main(
            [
                "show",
                str(out),
                "--split",
                "test",
                "--frames",
                "0-1",
                "--out",
                str(tmp_path / "pics"),
            ]
        )
        == 0
    )
    pics = sorted((tmp_path / "pics").glob("*.png"))
    assert len(pics) == 2
    import cv2

    assert cv2.imread(str(pics[0])).shape == (480, 960, 3)
    assert (
        main(
            ["show", str(out), "--split", "test", "--frames", "5", "--out", str(tmp_path / "pics")]
        )
        == 2
    )
    assert "out of range" in capsys.readouterr().err
    shutil.rmtree(out)


def test_user_models_replace_procedural_shapes(tmp_path):
    """A folder of the user's meshes feeds the scenes: its instances appear in the meta,
    the ground truth and obj_models, normalised to the canonical frame."""
    import trimesh

    for name, (r, h) in {"tall": (0.035, 0.15), "squat": (0.05, 0.08)}.items():
        mesh = trimesh.creation.cylinder(radius=r, height=h, sections=32)
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
        folder = tmp_path / "models" / "can" / "test"
        folder.mkdir(parents=True, exist_ok=True)
        mesh.export(folder / f"{name}.obj")
    out = tmp_path / "data"
    cfg = GenerateConfig(
        out=str(out),
        split="test",
        frames=3,
        categories="can",
        models=str(tmp_path / "models"),
        intrinsics=SMALL,
    )
    generate(cfg, progress=False)
    expected = {"tall": [0.07, 0.15, 0.07], "squat": [0.1, 0.08, 0.1]}  # metres, y up
    seen = set()
    for rec in NocsDataset(out, "test"):
        seen.update(rec.model_ids)
        for model, size in zip(rec.model_ids, rec.sizes, strict=True):
            np.testing.assert_allclose(size, expected[model], atol=2e-3)  # 32-gon vs circle
    assert seen and seen <= {"tall", "squat"}
    clouds = list((out / "obj_models" / "test").glob("*/*/points.npy"))
    assert {p.parent.name for p in clouds} == seen


def test_models_folder_without_meshes_is_an_error(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="empty"):
        generate(
            GenerateConfig(out=str(tmp_path / "d"), frames=1, models=str(tmp_path / "empty")),
            progress=False,
        )
