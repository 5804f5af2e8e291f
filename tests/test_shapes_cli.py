"""``cass shapes``: exported files, the index, the contact sheet and error messages."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from cass.commands import shapes as shapes_cmd
from cass.errors import InputError
from cass.shapes import instance_seeds, make_shape, sample_points


def run(argv):
    parser = argparse.ArgumentParser(prog="cass")
    shapes_cmd.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["shapes", *argv])
    return args.func(args)


def test_export_meshes_clouds_and_index(tmp_path):
    out = tmp_path / "out"
    assert (
        run(
            [
                "--category",
                "mug,distractor",
                "--split",
                "test",
                "--n",
                "2",
                "--mesh",
                "ply",
                "--cloud",
                "npy",
                "--points",
                "64",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    index = json.loads((out / "index.json").read_text())
    assert [e["key"] for e in index["shapes"]] == [
        "mug/seed2000000",
        "mug/seed2000001",
        "distractor/seed2000000",
        "distractor/seed2000001",
    ]
    seed = int(instance_seeds("test", 1)[0])
    entry = index["shapes"][0]
    assert entry["split"] == "test" and entry["seed"] == seed
    cloud = np.load(out / entry["files"]["cloud"])
    np.testing.assert_array_equal(cloud, sample_points(make_shape("mug", seed), 64, seed=seed))
    assert (
        (out / entry["files"]["mesh"]).read_bytes().startswith(b"ply\nformat binary_little_endian")
    )
    assert not list(out.rglob("*.tmp")) and not list(out.rglob(".*"))  # atomic: no leftovers


def test_rerun_gives_identical_bytes_and_sheet(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        run(
            [
                "--category",
                "can",
                "--seeds",
                "3,9",
                "--cloud",
                "ply",
                "--points",
                "32",
                "--out",
                str(out),
            ]
        )
    for name in (
        "can/seed00003.obj",
        "can/seed00009.obj",
        "can/seed00003_points.ply",
        "index.json",
    ):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    sheet = tmp_path / "sheet.png"
    run(
        [
            "--category",
            "laptop",
            "--n",
            "1",
            "--mesh",
            "none",
            "--sheet",
            str(sheet),
            "--out",
            str(a),
        ]
    )
    assert sheet.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_export_from_model_directory(tmp_path):
    models = tmp_path / "models" / "bowl"
    models.mkdir(parents=True)
    make_shape("bowl", 1).to_trimesh().export(models / "b1.ply")
    out = tmp_path / "out"
    run(
        [
            "--models",
            str(tmp_path / "models"),
            "--category",
            "bowl",
            "--split",
            "all",
            "--size",
            "0.2",
            "--n",
            "5",
            "--out",
            str(out),
        ]
    )
    index = json.loads((out / "index.json").read_text())
    assert index["source"].endswith("models")
    assert [e["instance"] for e in index["shapes"]] == ["b1"]
    assert np.isclose(max(index["shapes"][0]["size_m"]), 0.2)
    with pytest.raises(InputError, match=r"--split all applies to --models"):
        run(["--split", "all", "--out", str(out)])
    with pytest.raises(InputError, match=r"--size 'huge': expected metres"):
        run(["--models", str(tmp_path / "models"), "--size", "huge", "--out", str(out)])


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--category", "spoon"], r"unknown category 'spoon'"),
        (["--n", "0"], r"--n must be a positive integer, got 0"),
        (["--start", "-4"], r"--start must be a non-negative integer, got -4"),
        (["--points", "0", "--cloud", "npy"], r"--points must be a positive integer, got 0"),
        (["--seeds", "4,x"], r"--seeds: 'x' is not an integer"),
        (["--seeds", "-1"], r"--seeds: seed -1 is negative"),
        (["--mesh", "none"], r"nothing to do"),
    ],
)
def test_errors(tmp_path, argv, match):
    with pytest.raises(InputError, match=match):
        run([*argv, "--out", str(tmp_path / "o")])


def test_cli_main_reports_errors(tmp_path, capsys):
    cli = pytest.importorskip("cass.cli")
    try:
        cli.build_parser()
    except ImportError:
        pytest.skip("other subcommands are not importable yet")
    assert cli.main(["shapes", "--category", "cup", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "cass shapes: error: unknown category 'cup'" in err and "Traceback" not in err
