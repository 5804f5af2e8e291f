"""``cass track`` end to end on a tiny generated video, and its bad inputs."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from cass.cli import main
from cass.datasets.generate import GenerateConfig, generate
from cass.geometry.projection import Intrinsics

SMALL = Intrinsics(288.75, 288.75, 159.5, 119.5, 320, 240)


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    root = tmp_path_factory.mktemp("video")
    cfg = GenerateConfig(
        out=str(root),
        split="test",
        frames=4,
        seed=1,
        frames_per_scene=4,
        intrinsics=SMALL,
        video=True,
    )
    generate(cfg, progress=False)
    return root


@pytest.mark.parametrize("init", ["estimator", "gt-noise"])
def test_track_a_split_then_evaluate(video, tmp_path, capsys, init):
    out = tmp_path / "res"
    argv = [
        "track",
        str(video),
        "--segmenter",
        "gt",
        "--init",
        init,
        "--out",
        str(out),
        "--overlays",
        "1",
        "--detect-every",
        "2",
        "--votes",
        "64",
        "--quiet",
    ]
    assert main(argv) == 0
    report = json.loads((out / "tracking.json").read_text())
    assert report["settings"]["votes"] == 64 and report["settings"]["backend"] == "torch"
    m = report["metrics"]
    for key in ("5deg5cm", "iou25"):
        assert 0.0 <= m[key] <= 100.0, key
    assert m["rot_deg"] >= 0.0 and m["trans_cm"] >= 0.0 and m["id_switches"] >= 0
    assert m["object_frames"] > 0 and m["frames_per_second"] > 0
    assert list(report["sequences"]) == ["00000"]
    assert report["settings"]["init"] == init
    assert len(list((out / "results").glob("results_test_00000_*.pkl"))) == 4
    assert (out / "tracking.md").read_text().startswith("# Tracking")
    assert (out / "overlays" / "00000_0000.png").is_file()
    assert "sequences, 4 frames" in capsys.readouterr().out
    assert main(["evaluate", str(out / "results")]) == 0
    assert "5°5cm" in capsys.readouterr().out
    assert main(["track", "--metrics-of", str(out / "results"), "--out", str(tmp_path / "s")]) == 0
    again = json.loads((tmp_path / "s" / "tracking.json").read_text())["metrics"]
    assert again["5deg5cm"] == m["5deg5cm"] and again["id_switches"] == m["id_switches"]

    # a finished sequence is read back, not tracked again; other settings are refused
    stamps = {p: p.stat().st_mtime_ns for p in (out / "results").glob("*.pkl")}
    assert main(argv) == 0
    assert {p: p.stat().st_mtime_ns for p in (out / "results").glob("*.pkl")} == stamps
    assert json.loads((out / "tracking.json").read_text())["metrics"] == m
    capsys.readouterr()
    other = [a if a != "2" else "3" for a in argv]  # --detect-every 3
    assert main(other) == 2
    err = capsys.readouterr().err.strip()
    assert "holds 4 results" in err and "tracker" in err and len(err.splitlines()) == 1


def _own_frames(scene, depth: str, out) -> list[str]:
    """``cass track`` on a scene's colour frames, its depth frames ``depth`` (a glob)."""
    rgb = str(scene / "*_color.png")
    intrinsics = "288.75,288.75,159.5,119.5"
    return ["track", "--rgb", rgb, "--depth", str(scene / depth), "--intrinsics", intrinsics,
            "--out", str(out), "--quiet"]  # fmt: skip


def test_track_own_frames_writes_json_overlays_and_a_gif(video, tmp_path, capsys):
    out = tmp_path / "own"
    assert main([*_own_frames(video / "test" / "00000", "*_depth.png", out), "--gif", "--mp4"]) == 0
    frames = sorted((out / "frames").glob("*.json"))
    assert len(frames) == 4
    first = json.loads(frames[0].read_text())
    assert first["objects"] and all("track_id" in o for o in first["objects"])
    assert len(list((out / "overlays").glob("*.png"))) == 4
    assert (out / "overlays.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    video = cv2.VideoCapture(str(out / "overlays.mp4"))
    frames_read = []
    while (frame := video.read())[0]:
        frames_read.append(frame[1])
    assert len(frames_read) == 4 and frames_read[0].shape == (240, 320, 3)
    first_png = cv2.imread(str(out / "overlays" / "00000.png"))  # the same picture, compressed
    assert np.abs(frames_read[0].astype(int) - first_png).mean() < 12
    assert not list(out.glob(".*partial*"))
    assert "4 frames" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--rgb", "nothing/*.png", "--depth", "x", "--intrinsics", "camera"], "--rgb"),
        (["--rgb", "a.png"], "--rgb needs --depth and --intrinsics"),
        ([], "give DATA_DIR"),
        (["DATA", "--detect-every", "0"], "--detect-every 0"),
        (["DATA", "--init-noise", "five"], "--init-noise 'five'"),
        (["/nonexistent/data"], "/nonexistent/data"),
    ],
)
def test_bad_arguments_give_one_clear_line(tmp_path, capsys, argv, message):
    assert main(["track", *argv, "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_mismatched_frame_lists(video, tmp_path, capsys):
    assert main(_own_frames(video / "test" / "00000", "0000_depth.png", tmp_path / "o")) == 2
    assert "one depth image per colour image" in capsys.readouterr().err


def test_the_cli_defaults_are_the_trackers():
    import argparse

    from cass.commands import track
    from cass.tracking import TrackerConfig

    sub = argparse.ArgumentParser().add_subparsers()
    track.add_parser(sub)
    args = sub.choices["track"].parse_args(["data", "--out", "o"])
    assert args.detect_every == TrackerConfig().detect_every
    assert (not args.no_refresh_shape) == TrackerConfig().refresh_shape
