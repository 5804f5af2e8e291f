"""The real NOCS data, read exactly as its own code reads it (fixture: ``nocs_release.py``).

Each check compares what cass reads with what the fixture wrote in the layouts of the NOCS
release and of SPD: folder spellings, CAMERA's depths, ``gts/`` and ``_label.pkl`` poses,
class ids, handle visibility, intrinsics, model clouds in the NOCS frame, Mask R-CNN
result folders, and the protocol's ranking.
"""

import json
import pickle
import shutil

import numpy as np
import pytest
import torch
from nocs_release import CAMERA_K, REAL_K, write_release

from cass.datasets.model_points import ModelPointSource
from cass.datasets.reader import NocsDataset
from cass.errors import InputError
from cass.inference.pipeline import ProtocolWarning
from cass.inference.segmenters import PrecomputedSegmenter
from cass.models import CassNet, ModelConfig
from cass.training.checkpoint import save_checkpoint

SPLITS = ("real_test", "real_train", "camera_val", "camera_train")


@pytest.fixture(scope="module")
def release(tmp_path_factory):
    """The fixture in the NOCS release's spelling, not to be modified by tests."""
    return write_release(tmp_path_factory.mktemp("nocs_release"), "nocs")


def truth_of(rel, split):
    fr = rel.frame(split)
    ins = fr.annotated
    return fr, {
        "name": f"{split}/{fr.scene}/{fr.frame}",
        "instance_ids": [i.inst_id for i in ins],
        "class_ids": [i.model.class_id for i in ins],
        "model_ids": [i.model.name for i in ins],
        "RTs": np.array([i.sRT for i in ins]),
        "scales": np.array([i.model.extents for i in ins]),
        "handles": [i.handle for i in ins],
    }


def assert_frame_matches(record, rel, split):
    fr, want = truth_of(rel, split)
    assert record.name == want["name"]
    assert record.instance_ids.tolist() == want["instance_ids"]
    assert record.class_ids.tolist() == want["class_ids"]
    assert record.model_ids == want["model_ids"]
    assert record.handle_visibility.tolist() == want["handles"]
    np.testing.assert_allclose(record.RTs, want["RTs"], atol=1e-6, rtol=0)
    np.testing.assert_allclose(record.scales, want["scales"], atol=1e-6, rtol=0)
    K = CAMERA_K if split.startswith("camera") else REAL_K
    i = record.intrinsics
    assert (i.fx, i.fy, i.cx, i.cy, i.width, i.height) == (*K, 640, 480)


@pytest.mark.parametrize("spelling", ["nocs", "spd"])
def test_both_folder_spellings_give_the_poses_classes_handles_and_intrinsics_written(
    tmp_path, spelling
):
    rel = write_release(tmp_path, spelling)
    top = {"nocs": ("camera", "real"), "spd": ("CAMERA", "Real")}[spelling]
    assert sorted(
        p.name for p in tmp_path.iterdir() if p.name in ("camera", "real", "CAMERA", "Real")
    ) == sorted(top)
    for split in SPLITS:
        ds = NocsDataset(tmp_path, split)
        assert len(ds) == 1 and ds.skipped == []
        assert_frame_matches(ds[0], rel, split)
    # REAL275 test from gts/: NOCS's own key handle_visibility hides the mug's handle
    record = NocsDataset(tmp_path, "real_test")[0]
    assert record.class_ids.tolist() == [1, 3, 4, 4, 6]
    assert record.handle_visibility.tolist() == [1, 1, 1, 1, 0]
    # CAMERA: the composed depth (real background) by default, the synthetic one on request
    fr = rel.frame("camera_val")
    y1, x1, y2, x2 = fr.instances[0].rect
    composed = NocsDataset(tmp_path, "camera_val")[0].depth
    synthetic = NocsDataset(tmp_path, "camera_val", camera_depth="synthetic")[0].depth
    assert composed[y1, x1] == synthetic[y1, x1] == pytest.approx(0.65)
    assert composed[0, 0] == pytest.approx(1.5) and synthetic[0, 0] == 0  # 32001: no depth
    mask = NocsDataset(tmp_path, "camera_val")[0].mask
    assert sorted(np.unique(mask).tolist()) == [0, 1, 2, 3]  # 2: the distractor, not annotated


def test_spd_labels_alone_give_the_same_frames(tmp_path):
    """Without gts/: SPD's _label.pkl, class ids 1 to 6 as stored, mugs moved back from
    SPD's body-centred frame, handle visibility from the test labels."""
    rel = write_release(tmp_path, "spd")
    shutil.rmtree(tmp_path / "gts")
    for split in SPLITS:
        assert_frame_matches(NocsDataset(tmp_path, split)[0], rel, split)
    # without the box files the test labels' "size" gives the extents (the mug's undone)
    for p in [*(tmp_path / "obj_models").rglob("*.txt")]:
        p.unlink()
    for split in ("real_test", "camera_val"):
        assert_frame_matches(NocsDataset(tmp_path, split)[0], rel, split)
    # train labels have no "size": the visible NOCS map, with one warning naming the file
    with pytest.warns(UserWarning, match=r"0000_label.pkl: no key 'size'.*mug_daniel_norm.txt"):
        record = NocsDataset(tmp_path, "real_train")[0]
    _, want = truth_of(rel, "real_train")
    assert record.class_ids.tolist() == [6, 2]
    np.testing.assert_allclose(record.RTs, want["RTs"], atol=1e-6, rtol=0)
    assert np.all(record.scales <= want["scales"] + 2 / 255)


def _edit_pickle(path, **changes):
    with open(path, "rb") as f:
        data = pickle.load(f)
    for key, value in changes.items():
        if value is None:
            data.pop(key)
        else:
            data[key] = value
    with open(path, "wb") as f:
        pickle.dump(data, f)
    return data


def test_files_that_are_not_what_their_names_say_get_one_line_naming_them(tmp_path):
    write_release(tmp_path, "nocs")
    gts = tmp_path / "gts/real_test/results_real_test_scene_1_0000.pkl"
    label = tmp_path / "real/test/scene_1/0000_label.pkl"
    original = gts.read_bytes()
    data = _edit_pickle(gts)
    _edit_pickle(gts, gt_handle_visibility=np.ones(5))  # both keys, different values
    with pytest.raises(InputError, match=r"results_real_test_scene_1_0000.pkl: keys .*disagree"):
        NocsDataset(tmp_path, "real_test")[0]
    _edit_pickle(gts, gt_handle_visibility=None, gt_RTs=data["gt_RTs"][:4])
    with pytest.raises(InputError, match=r"4 ground-truth poses \(gt_RTs\) but 5 annotated"):
        NocsDataset(tmp_path, "real_test")[0]
    _edit_pickle(gts, gt_RTs=data["gt_RTs"], gt_class_ids=data["gt_class_ids"] - 1)
    with pytest.raises(InputError, match=r"key 'gt_class_ids' holds \[0, 2, 3, 3, 5\]"):
        NocsDataset(tmp_path, "real_test")[0]
    _edit_pickle(gts, gt_class_ids=np.array([1, 4, 3, 4, 6]))
    with pytest.raises(InputError, match=r"gives instances \[1, 2, 3, 4, 5\] the classes"):
        NocsDataset(tmp_path, "real_test")[0]
    gts.unlink()
    lab = _edit_pickle(label)
    _edit_pickle(label, class_ids=np.array(lab["class_ids"]) - 1)  # a 0-based writer
    with pytest.raises(InputError, match=r"0000_label.pkl: key 'class_ids' holds \[0, 2"):
        NocsDataset(tmp_path, "real_test")[0]
    _edit_pickle(label, class_ids=np.array([2, 4, 5, 5, 6]))  # what cass once made of them
    with pytest.raises(InputError, match=r"the classes \[2, 4, 5, 5, 6\], but the frame's _meta"):
        NocsDataset(tmp_path, "real_test")[0]
    camera_label = tmp_path / "camera/val/00000/0000_label.pkl"
    (tmp_path / "gts/val/results_val_00000_0000.pkl").unlink()
    _edit_pickle(camera_label, class_ids=np.array([2, 5]))  # 0-based: camera, mug
    with pytest.raises(InputError, match="they are the meta's minus 1; NOCS and SPD store"):
        NocsDataset(tmp_path, "camera_val")[0]
    _edit_pickle(label, class_ids=lab["class_ids"], rotations=None)
    with pytest.raises(InputError, match=r"0000_label.pkl: missing key\(s\) \['rotations'\]"):
        NocsDataset(tmp_path, "real_test")[0]
    _edit_pickle(label, rotations=lab["rotations"])
    (tmp_path / "obj_models/mug_meta.pkl").unlink()
    with pytest.raises(InputError, match=r"mug 'mug_white_green_norm' .*mug_meta.pkl"):
        NocsDataset(tmp_path, "real_test")[0]
    label.write_bytes(b"not a pickle")
    with pytest.raises(InputError, match="0000_label.pkl: not a readable pickle"):
        NocsDataset(tmp_path, "real_test")[0]
    gts.write_bytes(original)
    depth = tmp_path / "real/test/scene_1/0000_depth.png"
    shutil.copy(tmp_path / "real/test/scene_1/0000_color.png", depth)  # a colour image
    with pytest.raises(InputError, match=r"0000_depth.png: an 8-bit 3-channel image .* colour"):
        NocsDataset(tmp_path, "real_test")[0]


def inside(points, boxes, tol=1e-6):
    """Which points lie in the union of the boxes."""
    ok = np.zeros(len(points), bool)
    for lo, hi in boxes:
        ok |= np.all((points >= lo - tol) & (points <= hi + tol), axis=1)
    return ok


def test_model_clouds_are_in_the_nocs_frame_of_the_poses(tmp_path):
    rel = write_release(tmp_path, "nocs")
    for split in ("camera_val", "real_test"):
        record = NocsDataset(tmp_path, split)[0]
        source = ModelPointSource(tmp_path, split, "nocs")
        for row, ins in enumerate(rel.frame(split).annotated):
            unit = source.metric_points(record, row) / ins.s  # NOCS units
            boxes = ins.model.boxes
            # CAMERA's model.obj is mirrored in z: read back, the cloud is the shape itself
            assert inside(unit, boxes).all(), (split, ins.model.name)
            if ins.model.class_id != 6:  # the other shapes are not symmetric in z
                assert not inside(unit * [1, 1, -1], boxes).all()
            np.testing.assert_allclose(unit.max(0) + unit.min(0), 0, atol=1e-6)  # box centred
            np.testing.assert_allclose(unit.max(0) - unit.min(0), ins.model.extents, atol=1e-6)
    # no meshes: SPD's model pickles, whose mugs are re-centred on the body, moved back
    for p in [*(tmp_path / "obj_models").rglob("*.obj")]:
        p.unlink()
    for split in ("camera_val", "real_test"):
        record = NocsDataset(tmp_path, split)[0]
        source = ModelPointSource(tmp_path, split, "nocs")
        for row, ins in enumerate(rel.frame(split).annotated):
            metric = source.metric_points(record, row)
            centre = (metric.max(0) + metric.min(0)) / 2
            np.testing.assert_allclose(centre, 0, atol=1e-6)  # the mug's centre unmoved
            extent = metric.max(0) - metric.min(0)
            np.testing.assert_allclose(extent, ins.model.extents * ins.s, atol=1e-6)
            assert inside(metric / ins.s, ins.model.boxes, 1e-6).all()
    # SPD's mug points taken as they are would sit off centre, and too narrow
    mug = rel.frame("real_test").annotated[4]
    with open(tmp_path / "obj_models/real_test.pkl", "rb") as f:
        raw = pickle.load(f)[mug.model.name] * mug.s
    assert (raw.max(0) + raw.min(0))[0] / 2 > 0.005
    assert raw.max(0)[0] - raw.min(0)[0] < mug.model.extents[0] * mug.s - 0.002
    (tmp_path / "obj_models/mug_meta.pkl").unlink()
    record = NocsDataset(tmp_path, "real_test")[0]  # gts/: no mug_meta needed for the poses
    with pytest.raises(InputError, match=r"real_test.pkl: mug 'mug_white_green_norm'.*mug_meta"):
        ModelPointSource(tmp_path, "real_test", "nocs").metric_points(record, 4)


def test_mask_rcnn_results_are_found_from_their_parent_folder(release):
    root = release.root
    for split, name in (
        ("camera_val", "val/results_val_00000_0000.pkl"),
        ("real_test", "real_test/results_test_scene_1_0000.pkl"),
    ):
        record = NocsDataset(root, split)[0]
        seg = PrecomputedSegmenter(root / "mrcnn_results")
        assert seg.path_for(record.name) == root / "mrcnn_results" / name
        dets = seg(record)
        ins = release.frame(split).annotated
        assert [d.class_id for d in dets] == [i.model.class_id for i in ins]
        assert [d.score for d in dets] == pytest.approx([i.score for i in ins])
        np.testing.assert_array_equal(dets[0].mask, record.instance_mask(0))
    record = NocsDataset(root, "real_test")[0]
    dpn = PrecomputedSegmenter(root / "segmentation_results")  # DualPoseNet's REAL275/
    assert dpn.path_for(record.name).parent.name == "REAL275"
    assert [d.class_id for d in dpn(record)] == [1, 3, 4, 4, 6]


def test_mask_rcnn_class_ids_out_of_range_are_refused(tmp_path):
    write_release(tmp_path, "spd")
    path = tmp_path / "mrcnn_results/real_test/results_test_scene_1_0000.pkl"
    data = _edit_pickle(path)
    _edit_pickle(path, class_ids=data["class_ids"] - 1)
    record = NocsDataset(tmp_path, "real_test")[0]
    with pytest.raises(InputError, match=r"results_test_scene_1_0000.pkl: key 'class_ids' holds"):
        PrecomputedSegmenter(tmp_path / "mrcnn_results")(record)


def tiny_checkpoint(path):
    torch.manual_seed(0)
    cfg = ModelConfig.preset("tiny")
    save_checkpoint(
        path,
        {
            "model": CassNet(cfg).state_dict(),
            "model_config": cfg.to_dict(),
            "categories": ["bottle", "bowl", "camera", "can", "laptop", "mug"],
            "config": {"data": {"crop_size": 32}},
        },
    )
    return path


def test_infer_ranks_precomputed_detections_by_the_detectors_score(release, tmp_path, capsys):
    from cass.cli import main

    ckpt = tiny_checkpoint(tmp_path / "model.pt")
    quick = ["--refine", "none", "--shape", "network", "--table", "none", "--box", "recon"]
    args = [
        "infer",
        str(release.root),
        "--split",
        "real_test",
        "--segmenter",
        f"precomputed:{release.root / 'mrcnn_results'}",
        "--checkpoint",
        str(ckpt),
        "--device",
        "cpu",
        "--ends",
        "depth",
        "--overlays",
        "0",
        *quick,
    ]
    assert main([*args, "--out", str(tmp_path / "protocol")]) == 0
    settings = json.loads((tmp_path / "protocol/settings.json").read_text())
    assert settings["score"] == "detection" and settings["segmenter"] == "precomputed"
    with open(tmp_path / "protocol/results/results_real_test_scene_1_0000.pkl", "rb") as f:
        result = pickle.load(f)
    ins = release.frame("real_test").annotated
    assert result["pred_scores"].tolist() == pytest.approx([i.score for i in ins])
    assert result["gt_handle_visibility"].tolist() == [1, 1, 1, 1, 0]
    assert len(result["gt_clouds"]) == 5
    # asked for, the joint score re-ranks them, and says so
    with pytest.warns(ProtocolWarning, match="not by the detector's score"):
        assert main([*args, "--out", str(tmp_path / "joint"), "--score", "joint"]) == 0
    assert json.loads((tmp_path / "joint/settings.json").read_text())["score"] == "joint"
    # a protocol folder is never resumed with the other ranking
    capsys.readouterr()
    with pytest.warns(ProtocolWarning):
        assert main([*args, "--out", str(tmp_path / "protocol"), "--score", "joint"]) == 2
    assert "score 'detection', this run has 'joint'" in capsys.readouterr().err


def test_a_colour_image_given_as_depth_says_what_it_got(release, tmp_path, capsys):
    from cass.cli import main

    color = release.folder("real_test") / "scene_1/0000_color.png"
    args = ["predict", "--rgb", str(color), "--depth", str(color), "--intrinsics", "real"]
    assert main([*args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"--depth {color}: an 8-bit 3-channel image" in err
    assert "(a colour image?); expected one channel of uint16 millimetres" in err


def test_cass_show_takes_the_nocs_release_folder_names(release, tmp_path, capsys):
    from cass.cli import main

    assert main(["show", str(release.root), "--split", "real_test", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "real_test_scene_1_0000.png").is_file()
    assert main(["show", str(release.root / "gts"), "--split", "camera_val", "--out", "x"]) == 2
    assert "camera/val (the NOCS release's spelling)" in capsys.readouterr().err


def test_a_union_of_splits_trains_on_camera_and_real_together(tmp_path):
    from cass.datasets.instances import InstanceDataset

    rel = write_release(tmp_path, "nocs")
    ds = NocsDataset(tmp_path, "camera_train+real_train")
    assert len(ds) == 2 and [r.split for r in ds.frames] == ["camera_train", "real_train"]
    for record, split in zip(ds, ("camera_train", "real_train"), strict=True):
        assert_frame_matches(record, rel, split)
    items = InstanceDataset(tmp_path, "camera_train+real_train", crop_size=32, n_points=64)
    assert len(items) == 3
    frames = [items[i]["frame"] for i in range(3)]
    assert frames == [
        "camera_train/00000/0000",
        "real_train/scene_2/0000",
        "real_train/scene_2/0000",
    ]
    mug = items[1]  # real_train's mug, its cloud from obj_models/real_train/, in the NOCS frame
    ins = rel.frame("real_train").annotated[0]
    cloud = mug["model_points"].numpy().astype(np.float64)
    assert inside(cloud / ins.s, ins.model.boxes, 1e-5).all()
    with pytest.raises(InputError, match=r"'\+' joins different NOCS splits"):
        NocsDataset(tmp_path, "camera_train+train")


def test_training_validates_on_a_nocs_split_and_says_when_there_is_none(tmp_path):
    from pathlib import Path

    from cass.training.config import load_config
    from cass.training.validate import make_validator

    write_release(tmp_path, "nocs")
    configs = Path(__file__).resolve().parents[1] / "configs"
    model_config = ModelConfig.preset("tiny").to_dict()

    def validator(split):
        cfg = load_config(
            configs / "tiny.yaml", [f"data.root={tmp_path}", f"data.val_split={split}"]
        )
        return make_validator(cfg, model_config, torch.device("cpu"))

    torch.manual_seed(0)
    validate = validator("real_test")
    assert validate is not None
    scores = validate(CassNet(ModelConfig.preset("tiny")).eval(), 0)
    assert "IoU25" in scores and 0.0 <= scores["IoU25"] <= 100.0
    with pytest.warns(UserWarning, match=r"validation skipped: .*'val'.*data\.val_split"):
        assert validator("val") is None  # "val" names no split of the NOCS data
