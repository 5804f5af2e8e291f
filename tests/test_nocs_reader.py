"""Writer and reader: our trees and fake copies of the real NOCS CAMERA / Real layouts."""

import pickle

import cv2
import numpy as np
import pytest
import trimesh

from cass.datasets.encoding import coord_to_png, encode_png
from cass.datasets.reader import NocsDataset
from cass.datasets.record import FrameRecord
from cass.datasets.writer import frame_is_complete, frame_paths, write_frame
from cass.errors import InputError
from cass.geometry.projection import CAMERA_INTRINSICS, REAL_INTRINSICS
from cass.geometry.rotations import rotation_about_y
from cass.render.renderer import Light, Renderer, RenderItem
from cass.shapes.mesh import Shape


def box_shape(size, name="box", category="can"):
    m = trimesh.creation.box(size)
    v = len(m.vertices)
    return Shape(
        category, name, m.vertices, m.faces, np.full((v, 3), 0.6), np.zeros(v), np.zeros(v)
    )


@pytest.fixture(scope="module")
def rendered():
    """Two posed boxes rendered with the camera intrinsics: a frame with exact ground truth."""
    K = CAMERA_INTRINSICS
    r = Renderer(K.K, K.width, K.height)
    shapes = [box_shape((0.08, 0.12, 0.06), "a"), box_shape((0.1, 0.05, 0.1), "b", "bowl")]
    poses = []
    for k, (x, yaw) in enumerate([(-0.08, 0.4), (0.09, -1.1)]):
        T = np.eye(4)
        T[:3, :3] = rotation_about_y(yaw) @ np.array(
            [[1, 0, 0], [0, np.cos(0.5), -np.sin(0.5)], [0, np.sin(0.5), np.cos(0.5)]]
        )
        T[:3, 3] = (x, 0.02 * k, 0.7)
        poses.append(T)
    items = [
        RenderItem(s, T, i + 1, nocs=True)
        for i, (s, T) in enumerate(zip(shapes, poses, strict=True))
    ]
    frame = r.render(items, [Light(np.zeros(3), np.ones(3))], np.full(3, 0.3))
    r.release()
    RTs, scales = [], []
    for s, T in zip(shapes, poses, strict=True):
        d = np.linalg.norm(s.size)
        RT = T.copy()
        RT[:3, :3] *= d
        RTs.append(RT)
        scales.append(s.size / d)
    return frame, np.array(RTs), np.array(scales)


def make_record(rendered, name="train/00000/0000"):
    frame, RTs, scales = rendered
    mask = frame.instance.astype(np.int32)
    bboxes = []
    for i in (1, 2):
        ys, xs = np.nonzero(mask == i)
        bboxes.append((ys.min(), xs.min(), ys.max() + 1, xs.max() + 1))
    return FrameRecord(
        name=name,
        color=frame.color,
        depth=frame.depth,
        mask=mask,
        coord=frame.nocs,
        intrinsics=CAMERA_INTRINSICS,
        instance_ids=np.array([1, 2]),
        class_ids=np.array([4, 2]),
        model_ids=["a", "b"],
        RTs=RTs,
        scales=scales,
        handle_visibility=np.ones(2, int),
        bboxes=np.array(bboxes),
    )


def write_cass_tree(root, record):
    (root / "cass_dataset.json").write_text(
        '{"format": "cass-nocs", "intrinsics": {"fx": 577.5, "fy": 577.5, "cx": 319.5, '
        '"cy": 239.5, "width": 640, "height": 480}}'
    )
    write_frame(root, "train", 0, 0, record)


def test_cass_tree_round_trip(tmp_path, rendered):
    rec = make_record(rendered)
    write_cass_tree(tmp_path, rec)
    assert frame_is_complete(tmp_path, "train", 0, 0)
    ds = NocsDataset(tmp_path, "train")
    assert len(ds) == 1 and ds.skipped == []
    got = ds[0]
    np.testing.assert_array_equal(got.color, rec.color)
    np.testing.assert_array_equal(got.mask, rec.mask)
    assert np.abs(got.depth - rec.depth).max() <= 0.0005 + 1e-6  # millimetre rounding
    on = rec.mask > 0
    assert np.abs(got.coord[on] - rec.coord[on]).max() <= 0.5 / 255 + 1e-6
    np.testing.assert_array_equal(got.instance_ids, [1, 2])
    np.testing.assert_array_equal(got.class_ids, [4, 2])
    np.testing.assert_allclose(got.RTs, rec.RTs)
    np.testing.assert_allclose(got.sizes, [[0.08, 0.12, 0.06], [0.1, 0.05, 0.1]], atol=1e-9)
    assert got.model_ids == ["a", "b"]


def test_any_nocs_reader_recipe_reads_our_files(tmp_path, rendered):
    """Read our files the way the NOCS/SPD code does (cv2.imread and their arithmetic)."""
    rec = make_record(rendered)
    write_cass_tree(tmp_path, rec)
    p = frame_paths(tmp_path, "train", 0, 0)
    depth = cv2.imread(str(p["depth"]), -1)
    assert depth.dtype == np.uint16 and depth.ndim == 2
    mask = cv2.imread(str(p["mask"]))[:, :, 2]
    assert set(np.unique(mask)) == {1, 2, 255}
    coord = cv2.imread(str(p["coord"]))[:, :, (2, 1, 0)] / 255.0
    coord[:, :, 2] = 1 - coord[:, :, 2]
    coord -= 0.5
    on = mask == 1
    assert np.abs(coord[on] - rec.coord[on]).max() <= 0.5 / 255 + 1e-6
    lines = [ln.split() for ln in p["meta"].read_text().splitlines()]
    assert [(int(a), int(b)) for a, b, _, _ in lines] == [(1, 4), (2, 2)]
    with open(p["gt"], "rb") as f:
        gt = pickle.load(f)
    for key in ("gt_class_ids", "gt_bboxes", "gt_RTs", "gt_scales", "gt_handle_visibility"):
        assert key in gt


def test_partial_frame_is_skipped_not_read(tmp_path, rendered):
    write_cass_tree(tmp_path, make_record(rendered))
    frame_paths(tmp_path, "train", 0, 0)["gt"].unlink()  # interrupted before the last file
    assert not frame_is_complete(tmp_path, "train", 0, 0)
    ds = NocsDataset(tmp_path, "train")
    assert len(ds) == 0 and len(ds.skipped) == 1


def _write_nocs_frame(folder, stem, rec, camera_depth=True, bg=255, meta_cols=4):
    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / f"{stem}_color.png"), rec.color[..., ::-1])
    mm = np.rint(rec.depth * 1000).astype(np.uint16)
    if camera_depth:  # CAMERA's 3-channel encoding, 32001 = no depth
        mm = np.where(mm == 0, 32001, mm)
        img = np.zeros((*mm.shape, 3), np.uint8)
        img[..., 1], img[..., 2] = mm // 256, mm % 256
        cv2.imwrite(str(folder / f"{stem}_depth.png"), img)
    else:
        cv2.imwrite(str(folder / f"{stem}_depth.png"), mm)
    m = np.where(rec.mask > 0, rec.mask, bg).astype(np.uint8)
    cv2.imwrite(str(folder / f"{stem}_mask.png"), np.stack([m, m, m], -1))
    cv2.imwrite(str(folder / f"{stem}_coord.png"), coord_to_png(rec.coord, rec.mask > 0))
    rows = (
        ["1 4 02946921 a", "2 2 02880940 b", "3 0 03211117 clutter"]
        if meta_cols == 4
        else ["1 4 can_a_norm", "2 2 bowl_b_norm"]
    )
    (folder / f"{stem}_meta.txt").write_text("\n".join(rows) + "\n")


def test_real_nocs_camera_layout(tmp_path, rendered):
    rec = make_record(rendered)
    _write_nocs_frame(tmp_path / "CAMERA" / "val" / "00000", "0000", rec)
    # composed depth (real background) is preferred: make it differ visibly
    comp = np.rint(rec.depth * 1000).astype(np.uint16) + 7
    (tmp_path / "camera_full_depths" / "val" / "00000").mkdir(parents=True)
    cv2.imwrite(str(tmp_path / "camera_full_depths/val/00000/0000_composed.png"), comp)
    # a frame with a missing file: skipped and counted
    (tmp_path / "CAMERA/val/00000/0001_color.png").write_bytes(encode_png(rec.color))
    gts = tmp_path / "gts" / "val"
    gts.mkdir(parents=True)
    with open(gts / "results_val_00000_0000.pkl", "wb") as f:
        pickle.dump(
            {
                "gt_class_ids": np.array([4, 2]),
                "gt_RTs": rec.RTs,
                "gt_scales": rec.scales,
                "gt_handle_visibility": np.ones(2),
            },
            f,
        )
    ds = NocsDataset(tmp_path, "camera_val")
    assert len(ds) == 1 and len(ds.skipped) == 1
    got = ds[0]
    assert got.intrinsics.fx == CAMERA_INTRINSICS.fx
    np.testing.assert_allclose(got.depth, comp / 1000.0, atol=1e-6)
    synthetic = NocsDataset(tmp_path, "camera_val", camera_depth="synthetic")[0]
    np.testing.assert_allclose(synthetic.depth, np.rint(rec.depth * 1000) / 1000, atol=1e-6)
    np.testing.assert_array_equal(got.instance_ids, [1, 2])
    np.testing.assert_allclose(got.RTs, rec.RTs)


def test_camera_train_without_annotations_fits_poses_from_the_nocs_map(tmp_path, rendered):
    """CAMERA's training frames have no pose files: NOCS labels them by a RANSAC Umeyama
    fit of the NOCS map against the depth, and so does the reader."""
    rec = make_record(rendered)
    _write_nocs_frame(tmp_path / "CAMERA" / "train" / "00000", "0000", rec)
    got = NocsDataset(tmp_path, "camera_train")[0]
    np.testing.assert_array_equal(got.instance_ids, [1, 2])
    for i in range(2):
        T_fit, T_true = got.T_cam_obj[i], rec.T_cam_obj[i]
        assert np.linalg.norm(T_fit[:3, 3] - T_true[:3, 3]) < 0.002
        cos = (np.trace(T_fit[:3, :3] @ T_true[:3, :3].T) - 1) / 2
        assert np.degrees(np.arccos(min(cos, 1.0))) < 1.0
        s = np.cbrt(np.linalg.det(got.RTs[i][:3, :3]))
        assert s == pytest.approx(np.linalg.norm(rec.sizes[i]), rel=0.01)


def test_real_layout_zero_background_three_column_meta(tmp_path, rendered):
    """Real-style files (uint16 depth, 3-column meta, background 0) and a NOCS gts pickle
    without instance ids: its rows follow the ascending instance ids."""
    rec = make_record(rendered)
    _write_nocs_frame(
        tmp_path / "Real" / "test" / "scene_1", "0000", rec, camera_depth=False, bg=0, meta_cols=3
    )
    gts = tmp_path / "gts" / "real_test"
    gts.mkdir(parents=True)
    with open(gts / "results_real_test_scene_1_0000.pkl", "wb") as f:
        pickle.dump(
            {
                "gt_class_ids": np.array([4, 2]),
                "gt_RTs": rec.RTs,
                "gt_scales": rec.scales,
                "gt_handle_visibility": np.array([1, 1]),
            },
            f,
        )
    got = NocsDataset(tmp_path, "real_test")[0]
    assert got.intrinsics.fx == REAL_INTRINSICS.fx
    assert got.model_ids == ["can_a_norm", "bowl_b_norm"]
    np.testing.assert_array_equal(got.mask, rec.mask)
    np.testing.assert_array_equal(got.depth, np.rint(rec.depth * 1000) / 1000)
    np.testing.assert_allclose(got.RTs, rec.RTs)


def test_mask_id_without_meta_line(tmp_path, rendered):
    rec = make_record(rendered)
    folder = tmp_path / "Real" / "test" / "scene_1"
    _write_nocs_frame(folder, "0000", rec, camera_depth=False, meta_cols=3)
    (folder / "0000_meta.txt").write_text("1 4 can_a_norm\n")
    with pytest.raises(InputError, match=r"0000_mask.png: instance id 2 has no line"):
        NocsDataset(tmp_path, "real_test")[0]


def test_bad_roots_and_splits(tmp_path):
    with pytest.raises(InputError, match="not a directory"):
        NocsDataset(tmp_path / "nope", "train")
    with pytest.raises(InputError, match="not a NOCS split"):
        NocsDataset(tmp_path, "train")
    with pytest.raises(InputError, match="does not exist"):
        NocsDataset(tmp_path, "real_test")
