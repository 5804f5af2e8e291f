"""The onnx backend: parity with torch on real frames, the export's records, bad input."""

import builtins
import json
import shutil

import numpy as np
import pytest
import torch

pytest.importorskip("onnxruntime")

from cass.cli import main  # noqa: E402
from cass.datasets.generate import GenerateConfig, generate  # noqa: E402
from cass.datasets.reader import NocsDataset  # noqa: E402
from cass.errors import InputError  # noqa: E402
from cass.inference.estimator import Estimator  # noqa: E402
from cass.inference.pipeline import Pipeline  # noqa: E402
from cass.onnx import export_onnx, use_onnx  # noqa: E402
from cass.pretrained import segmenter_path  # noqa: E402
from cass.segmentation import BuiltinSegmenter  # noqa: E402

TOL = 1e-4
# the pipeline without its two iterative fits (ICP on laptops, the shape fit), whose
# steps would amplify float rounding: everything else, the end network included
NO_FITS = Pipeline(refine="none", shape="network")


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    root = tmp_path_factory.mktemp("onnx_data")
    generate(GenerateConfig(out=str(root), split="test", frames=3, seed=11), progress=False)
    ds = NocsDataset(root, "test")
    return [ds.load(ref) for ref in ds.frames]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    torch.set_num_threads(1)
    folder = tmp_path_factory.mktemp("onnx")
    est = Estimator.from_checkpoint(device="cpu")
    seg = BuiltinSegmenter.from_checkpoint(segmenter_path())
    records = export_onnx(folder, estimator=est, segmenter=seg)
    return folder, records


@pytest.fixture(scope="module")
def pair(exported):
    """The bundled estimator and segmenter, with torch and with onnxruntime."""
    folder, _ = exported
    torch_est = Estimator.from_checkpoint(device="cpu")
    onnx_est = Estimator.from_checkpoint(device="cpu", backend="onnx", onnx_dir=folder)
    torch_seg = BuiltinSegmenter.from_checkpoint(segmenter_path())
    onnx_seg = BuiltinSegmenter.from_checkpoint(segmenter_path(), backend="onnx", onnx_dir=folder)
    return torch_est, onnx_est, torch_seg, onnx_seg


def test_export_writes_every_network_with_its_record(exported):
    folder, records = exported
    assert [r["kind"] for r in records] == ["pose", "ends", "segmenter", "category"]
    for r in records:
        saved = json.loads((folder / f"{r['kind']}.json").read_text())
        assert saved["weights_sha256"] == r["weights_sha256"] and len(r["weights_sha256"]) == 64
        assert (folder / saved["file"]).is_file()
        assert saved["checked_max_abs_diff"] <= 1e-3
    assert records[0]["source"].endswith("cass_cpu.pt")
    assert records[0]["votes"] == Estimator.from_checkpoint(end_network=False).votes


def test_segmenter_parity_on_real_frames(pair, frames):
    _, _, torch_seg, onnx_seg = pair
    assert onnx_seg.backend == "onnx"
    found = 0
    for rec in frames:
        a = torch_seg(rec.color, rec.depth, K=rec.intrinsics.K)
        b = onnx_seg(rec.color, rec.depth, K=rec.intrinsics.K)
        assert [d.class_id for d in a] == [d.class_id for d in b]
        for da, db in zip(a, b, strict=True):
            assert abs(da.score - db.score) <= TOL
            np.testing.assert_allclose(da.class_scores, db.class_scores, atol=TOL)
            assert (da.mask != db.mask).sum() <= 0.001 * da.mask.sum()
        found += len(a)
    assert found >= 3  # parity on something


def test_segmenter_graph_runs_at_another_frame_size(pair, frames):
    _, _, torch_seg, onnx_seg = pair
    rec = frames[0]
    rgb, depth = rec.color[::2, ::2].copy(), rec.depth[::2, ::2].copy()  # 320 x 240
    a, b = torch_seg.heads(rgb, depth), onnx_seg.heads(rgb, depth)
    for k in a:
        assert a[k].shape == b[k].shape
        np.testing.assert_allclose(a[k].numpy(), b[k].numpy(), atol=1e-3)


def test_estimator_parity_on_real_frames(pair, frames):
    torch_est, onnx_est, torch_seg, _ = pair
    assert onnx_est.backend == "onnx" and torch_est.backend == "torch"
    compared = 0
    for rec in frames:
        dets = torch_seg(rec.color, rec.depth, K=rec.intrinsics.K)
        args = (rec.color, rec.depth, rec.intrinsics)
        a = torch_est.predict(*args, detections=dets, pipeline=NO_FITS)
        b = onnx_est.predict(*args, detections=dets, pipeline=NO_FITS)
        assert len(a) == len(b)
        for oa, ob in zip(a, b, strict=True):
            np.testing.assert_allclose(oa.R, ob.R, atol=TOL)
            np.testing.assert_allclose(oa.t, ob.t, atol=TOL)
            np.testing.assert_allclose(oa.size, ob.size, atol=TOL)
            np.testing.assert_allclose(oa.recon, ob.recon, atol=TOL)
            assert abs(oa.score - ob.score) <= TOL and oa.flipped == ob.flipped
        compared += len(a)
    assert compared >= 3


def test_end_network_parity(pair):
    torch_est, onnx_est, _, _ = pair
    rng = np.random.default_rng(0)
    points = rng.normal([0, 0, 0.7], 0.03, (300, 3))
    colors = rng.integers(0, 255, (300, 3)).astype(np.uint8)
    for category in ("bottle", "can", "mug"):
        args = (category, points, colors, np.eye(3), np.array([0, 0, 0.7]), np.full(3, 0.08))
        a = torch_est.end_network.turn_logit(*args)
        b = onnx_est.end_network.turn_logit(*args)
        assert abs(a - b) <= TOL


def test_graph_of_other_weights_is_refused(exported):
    folder, _ = exported
    est = Estimator.from_checkpoint(device="cpu", end_network=False)
    with torch.no_grad():
        next(est.net.parameters()).add_(1e-3)
    with pytest.raises(InputError, match="other weights"):
        use_onnx(estimator=est, folder=folder)
    assert est.backend == "torch"


def test_graph_of_other_votes_is_refused(exported):
    folder, records = exported
    votes = records[0]["votes"] + 7
    with pytest.raises(InputError, match="votes"):
        Estimator.from_checkpoint(
            device="cpu", end_network=False, votes=votes, backend="onnx", onnx_dir=folder
        )


def test_damaged_or_missing_graph_is_refused(exported, tmp_path):
    folder, _ = exported
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    with open(copy / "pose.onnx", "r+b") as f:
        f.seek(100)
        f.write(b"\0\0\0\0")
    est = Estimator.from_checkpoint(device="cpu", end_network=False)
    with pytest.raises(InputError, match="pose.onnx.*SHA-256"):
        use_onnx(estimator=est, folder=copy)
    (copy / "pose.json").unlink()
    with pytest.raises(InputError, match="pose.json: not found"):
        use_onnx(estimator=est, folder=copy)


def test_cache_is_filled_on_first_use_and_reused(monkeypatch, tmp_path):
    monkeypatch.setenv("CASS_CACHE", str(tmp_path))
    est = Estimator.from_checkpoint(device="cpu", end_network=False, backend="onnx")
    (folder,) = list((tmp_path / "onnx").iterdir())
    assert folder.name.startswith("pose-") and (folder / "pose.onnx").is_file()
    stamp = (folder / "pose.onnx").stat().st_mtime_ns
    again = Estimator.from_checkpoint(device="cpu", end_network=False, backend="onnx")
    assert (folder / "pose.onnx").stat().st_mtime_ns == stamp  # reused, not re-exported
    assert est.backend == again.backend == "onnx"


def test_missing_onnxruntime_names_the_pip_command(monkeypatch):
    real_import = builtins.__import__

    def no_onnxruntime(name, *args, **kwargs):
        if name == "onnxruntime":
            raise ImportError("No module named 'onnxruntime'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_onnxruntime)
    with pytest.raises(InputError, match=r"pip install 'cass\[onnx\]'"):
        Estimator.from_checkpoint(device="cpu", end_network=False, backend="onnx")


def test_cli_export_and_bad_inputs(tmp_path, capsys):
    bad = tmp_path / "notes.pt"
    bad.write_text("not a checkpoint")
    assert main(["export", "--out", str(tmp_path / "x"), "--checkpoint", str(bad)]) == 2
    assert "notes.pt" in capsys.readouterr().err
    segmenter = str(segmenter_path())
    assert main(["export", "--out", str(tmp_path / "x"), "--checkpoint", segmenter]) == 2
    assert "segmenter.pt: not a cass checkpoint" in capsys.readouterr().err
    args = ["export", "--out", str(tmp_path / "y"), "--segmenter", "none", "--no-ends"]
    assert main(args) == 0
    assert sorted(p.name for p in (tmp_path / "y").iterdir()) == ["pose.json", "pose.onnx"]
    frame = ["--rgb", "a.png", "--depth", "b.png", "--intrinsics", "camera"]
    assert main(["predict", *frame, "--out", str(tmp_path / "p"), "--onnx", "y"]) == 2
    err = capsys.readouterr().err
    assert "--onnx y" in err and "--backend onnx" in err


def test_demo_runs_with_the_onnx_backend(exported, tmp_path, capsys):
    folder, _ = exported
    out = tmp_path / "demo"
    args = ["demo", "--out", str(out), "--frames", "1", "--segmenters", "builtin"]
    assert main([*args, "--backend", "onnx", "--onnx", str(folder)]) == 0
    printed = capsys.readouterr().out
    assert "IoU50" in printed
    settings = json.loads((out / "builtin" / "settings.json").read_text())
    assert settings["backend"] == "onnx"
