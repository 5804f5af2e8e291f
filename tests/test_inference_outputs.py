"""Inference output writers (cass.inference.outputs): overlay, scene PLY, detections JSON,
NOCS result records and instance-mask PNGs."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from cass.errors import InputError
from cass.evaluation.io import load_result_file, save_result
from cass.geometry.boxes import box_iou
from cass.geometry.projection import Intrinsics, project
from cass.geometry.rotations import axis_angle_to_matrix
from cass.inference.outputs import (
    category_color,
    detections_json,
    draw_overlay,
    instance_mask,
    nocs_result,
    scene_cloud,
    write_json,
    write_mask_png,
    write_scene_ply,
)
from cass.inference.records import ObjectEstimate

H, W = 240, 320
CAM = Intrinsics(300.0, 300.0, 159.5, 119.5, W, H)


def make_object(class_id=6, t=(0.0, 0.0, 0.6), size=(0.10, 0.08, 0.12), score=0.87, seed=0):
    """A hand-made estimate: a box-shaped cloud, and as mask the bounding rectangle of
    its projected corners (clipped to the image)."""
    rng = np.random.default_rng(seed)
    size = np.asarray(size, float)
    R = axis_angle_to_matrix(np.array([0.3, 0.5, -0.2]))
    recon = rng.uniform(-0.5, 0.5, size=(200, 3)) * size
    recon -= (recon.min(0) + recon.max(0)) / 2  # centred on its box, as the estimator gives
    obj = ObjectEstimate(
        class_id=class_id,
        score=score,
        R=R,
        t=np.asarray(t, float),
        size=size,
        recon=recon.astype(np.float32),
        mask=np.zeros((H, W), bool),
        n_points=321,
    )
    uv = project(obj.corners, CAM.K)
    (u0, v0), (u1, v1) = np.floor(uv.min(0)).astype(int), np.ceil(uv.max(0)).astype(int)
    obj.mask[max(v0, 0) : min(v1, H), max(u0, 0) : min(u1, W)] = True
    return obj


def frame(seed=0):
    """A grey gradient image and a slanted-plane depth with a hole."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(40, 90, size=(H, W, 3), dtype=np.uint8)
    rows = np.arange(H)[:, None]
    depth = np.broadcast_to(0.8 + 0.001 * rows, (H, W)).astype(np.float32).copy()
    depth[10:20, 30:50] = 0.0
    return rgb, depth


# -- overlay ---------------------------------------------------------------------------


def test_overlay_changes_pixels_inside_the_box_only():
    rgb, _ = frame()
    obj = make_object(t=(-0.08, 0.0, 0.6))  # left half of the image
    out = draw_overlay(rgb, CAM.K, [obj])
    assert out.shape == rgb.shape and out.dtype == np.uint8
    assert out is not rgb and np.array_equal(rgb, frame()[0])  # input untouched
    changed = np.any(out != rgb, axis=2)
    y1, x1, y2, x2 = obj.bbox
    assert changed[y1:y2, x1:x2].mean() > 0.9  # tinted mask + box lines
    far = np.ones((H, W), bool)
    far[max(y1 - 60, 0) : y2 + 60, max(x1 - 60, 0) : x2 + 60] = False  # beyond box and label
    assert far.sum() > 0.3 * H * W
    assert not changed[far].any()
    # the tint moves pixels towards the category colour
    inside = out[(y1 + y2) // 2, (x1 + x2) // 2].astype(int)
    before = rgb[(y1 + y2) // 2, (x1 + x2) // 2].astype(int)
    color = np.array(category_color(obj.class_id))
    assert np.abs(inside - color).sum() < np.abs(before - color).sum()


def test_overlay_without_masks_draws_box_and_axes():
    rgb, _ = frame()
    obj = make_object()
    out = draw_overlay(rgb, CAM, [obj], show_masks=False)
    changed = np.any(out != rgb, axis=2)
    y1, x1, y2, x2 = obj.bbox
    assert 0 < changed[y1:y2, x1:x2].mean() < 0.5  # lines, no tint
    color = np.array(category_color(obj.class_id), np.uint8)
    assert np.all(out == color, axis=2).any()  # box edges in the category colour


def test_overlay_distinct_colours_per_category():
    colors = {category_color(c) for c in range(1, 7)}
    assert len(colors) == 6
    assert category_color(42) == category_color(42)  # stable for user categories


def test_overlay_rejects_bad_inputs():
    rgb, _ = frame()
    with pytest.raises(InputError, match="rgb"):
        draw_overlay(rgb.astype(np.float32), CAM.K, [])
    with pytest.raises(InputError, match="K"):
        draw_overlay(rgb, np.eye(4), [])
    obj = make_object()
    obj.mask = np.zeros((10, 10), bool)
    with pytest.raises(InputError, match=r"objects\[0\]\.mask"):
        draw_overlay(rgb, CAM.K, [obj])


# -- PLY -------------------------------------------------------------------------------


def read_ply(path):
    """A tiny binary little-endian PLY reader: header lines and the vertex records."""
    raw = path.read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    header = raw[:end].decode("ascii").splitlines()
    assert header[0] == "ply" and header[1] == "format binary_little_endian 1.0"
    types = {"float": "<f4", "uchar": "u1"}
    props = [line.split() for line in header if line.startswith("property")]
    dtype = np.dtype([(name, types[kind]) for _, kind, name in props])
    count = int(next(line.split()[2] for line in header if line.startswith("element vertex")))
    data = np.frombuffer(raw[end:], dtype=dtype)
    assert len(data) == count  # nothing after the vertices
    return header, data


def test_scene_ply_round_trip(tmp_path):
    rgb, depth = frame()
    objs = [make_object(class_id=6), make_object(class_id=1, t=(0.1, 0.05, 0.7), seed=1)]
    path = write_scene_ply(tmp_path / "out" / "scene.ply", rgb, depth, CAM.K, objs, stride=2)
    assert path.is_file() and not list(path.parent.glob(".*tmp"))
    header, v = read_ply(path)
    n_scene = int((depth[::2, ::2] > 0).sum())
    assert len(v) == n_scene + 200 + 200
    xyz = np.column_stack([v["x"], v["y"], v["z"]])
    rgb_v = np.column_stack([v["red"], v["green"], v["blue"]])
    # first vertex: pixel (0, 0) back-projected, in its image colour
    z = depth[0, 0]
    np.testing.assert_allclose(xyz[0], [(0 - CAM.cx) * z / CAM.fx, -CAM.cy * z / CAM.fy, z], 1e-6)
    np.testing.assert_array_equal(rgb_v[0], rgb[0, 0])
    # the object clouds follow, placed in the camera frame, in category colours
    np.testing.assert_allclose(xyz[n_scene : n_scene + 200], objs[0].recon_camera, atol=1e-6)
    np.testing.assert_array_equal(rgb_v[n_scene + 200 :], np.tile(category_color(1), (200, 1)))
    # the scene part is what scene_cloud returns
    pts, cols = scene_cloud(rgb, depth, CAM, stride=2)
    np.testing.assert_allclose(xyz[:n_scene], pts, atol=1e-6)
    np.testing.assert_array_equal(rgb_v[:n_scene], cols)


def test_scene_ply_reads_in_trimesh(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    rgb, depth = frame()
    path = write_scene_ply(tmp_path / "s.ply", rgb, depth, CAM.K, [make_object()], stride=4)
    cloud = trimesh.load(path)
    assert len(cloud.vertices) == int((depth[::4, ::4] > 0).sum()) + 200


def test_scene_ply_rejects_bad_arguments(tmp_path):
    rgb, depth = frame()
    with pytest.raises(InputError, match="ply"):
        write_scene_ply(tmp_path / "s.obj", rgb, depth, CAM.K, [])
    with pytest.raises(InputError, match="depth"):
        write_scene_ply(tmp_path / "s.ply", rgb, depth[:10], CAM.K, [])
    with pytest.raises(InputError, match="stride"):
        write_scene_ply(tmp_path / "s.ply", rgb, depth, CAM.K, [], stride=0)


# -- JSON ------------------------------------------------------------------------------


def test_detections_json_is_serialisable_and_round_trips(tmp_path):
    objs = [make_object(), make_object(class_id=3, seed=2, score=np.float32(0.5))]
    extra = {"rgb": "frame.png", "seconds": np.float64(0.25), "ids": np.arange(2)}
    data = detections_json(objs, intrinsics=CAM, image_size=(H, W), extra=extra)
    text = json.dumps(data)  # plain json, no numpy left
    assert data["image_size"] == {"width": W, "height": H}
    assert data["intrinsics"]["fx"] == CAM.fx and data["ids"] == [0, 1]
    assert [o["category"] for o in data["objects"]] == ["mug", "camera"]
    assert data["objects"][0]["class_scores"] is None  # a segmenter without them (ground truth)
    objs[1].class_scores = np.array([0.1, 0.0, 0.6, 0.1, 0.1, 0.1], np.float32)
    data = detections_json(objs, intrinsics=CAM, image_size=(H, W), extra=extra)
    scores = data["objects"][1]["class_scores"]
    assert list(scores) == ["bottle", "bowl", "camera", "can", "laptop", "mug"]
    assert scores["camera"] == pytest.approx(0.6) and scores["bowl"] == 0.0
    text = json.dumps(data)
    path = write_json(tmp_path / "det.json", data)
    assert json.loads(path.read_text()) == json.loads(text)
    assert path.read_text().startswith('{\n  "image_size"')  # indent 2


def test_detections_json_rejects_reserved_keys_and_nan(tmp_path):
    with pytest.raises(InputError, match="extra"):
        detections_json([], intrinsics=CAM.K, image_size=(H, W), extra={"objects": 1})
    with pytest.raises(InputError, match="image_size"):
        detections_json([], intrinsics=CAM.K, image_size=(H,))
    with pytest.raises(InputError, match="det.json"):
        write_json(tmp_path / "det.json", {"x": float("nan")})
    assert not (tmp_path / "det.json").exists()


# -- NOCS result -----------------------------------------------------------------------


def gt_of(objs):
    """A FrameRecord.gt_dict()-like ground truth of ``objs`` in the NOCS sRT convention."""
    s = np.array([np.linalg.norm(o.size) for o in objs])
    RTs = np.array([o.pose for o in objs])
    RTs[:, :3, :3] *= s[:, None, None]
    return {
        "image_path": "ignored",
        "gt_class_ids": np.array([o.class_id for o in objs], np.int32),
        "gt_bboxes": np.array([o.bbox for o in objs], np.int32),
        "gt_RTs": RTs,
        "gt_scales": np.array([o.size for o in objs]) / s[:, None],
        "gt_handle_visibility": np.ones(len(objs), np.int32),
        "gt_instance_ids": np.arange(1, len(objs) + 1, dtype=np.int32),
        "gt_model_ids": [f"m{i}" for i in range(len(objs))],
    }


def test_nocs_result_round_trip(tmp_path):
    objs = [make_object(), make_object(class_id=2, t=(0.1, 0.0, 0.8), seed=3, score=0.4)]
    rec = nocs_result(objs, "test/00000/0000", gt=gt_of(objs))
    assert rec["pred_class_ids"].dtype == np.int32 and rec["pred_class_ids"].shape == (2,)
    assert rec["pred_bboxes"].dtype == np.int32 and rec["pred_bboxes"].shape == (2, 4)
    assert rec["pred_scores"].dtype == np.float32
    assert rec["pred_RTs"].dtype == np.float64 and rec["pred_RTs"].shape == (2, 4, 4)
    assert rec["image_path"] == "test/00000/0000" and rec["gt_model_ids"] == ["m0", "m1"]
    path = save_result(tmp_path / "results_test_00000_0000.pkl", rec)
    (frame_result,) = load_result_file(path)
    np.testing.assert_array_equal(frame_result.pred_class_ids, [6, 2])
    np.testing.assert_allclose(frame_result.pred_RTs, [o.pose for o in objs])
    np.testing.assert_allclose(frame_result.pred_scales, [o.size for o in objs])
    np.testing.assert_allclose(frame_result.pred_scores, [0.87, 0.4], rtol=1e-6)
    np.testing.assert_allclose(frame_result.pred_clouds[1], objs[1].recon, atol=1e-7)
    # a reconstruction off its box's centre (a grown box) is scored as the shape it is
    objs[1].recon += np.float32(0.01)
    moved = nocs_result(objs, "test/00000/0000")["pred_clouds"][1]
    np.testing.assert_allclose(moved.min(0) + moved.max(0), 0, atol=1e-7)
    np.testing.assert_allclose(moved, frame_result.pred_clouds[1], atol=1e-6)
    # a rigid pose with metric extents places the same box as the sRT ground truth
    iou = box_iou(frame_result.pred_RTs, frame_result.pred_scales, rec["gt_RTs"], rec["gt_scales"])
    np.testing.assert_allclose(iou, 1.0, atol=1e-9)


def test_nocs_result_empty_and_without_gt(tmp_path):
    rec = nocs_result([], "x", gt=gt_of([make_object()]))
    assert rec["pred_RTs"].shape == (0, 4, 4) and rec["pred_bboxes"].shape == (0, 4)
    (fr,) = load_result_file(save_result(tmp_path / "results_x.pkl", rec))
    assert len(fr.pred_class_ids) == 0 and len(fr.gt_class_ids) == 1
    # own-camera frames: no ground truth, empty gt_* arrays, still a valid record
    pred_only = nocs_result([make_object()], "x", clouds=False)
    assert "pred_clouds" not in pred_only and pred_only["gt_RTs"].shape == (0, 4, 4)
    (fr,) = load_result_file(save_result(tmp_path / "results_y.pkl", pred_only))
    assert len(fr.pred_class_ids) == 1 and len(fr.gt_class_ids) == 0 and fr.pred_clouds is None
    with pytest.raises(InputError, match="gt"):
        nocs_result([], "x", gt=[1, 2])


# -- mask PNG --------------------------------------------------------------------------


def test_mask_png_ids_and_overlap(tmp_path):
    a, b = make_object(), make_object(class_id=1, t=(0.03, 0.0, 0.6), seed=4)
    ids = instance_mask((H, W), [a, b])
    assert ids.dtype == np.uint8
    assert (ids[a.mask] == 1).all()  # the first object keeps the overlap
    assert set(np.unique(ids[b.mask & ~a.mask])) == {2}
    assert (ids[~(a.mask | b.mask)] == 0).all()
    path = write_mask_png(tmp_path / "m" / "mask.png", (H, W), [a, b])
    back = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert back.dtype == np.uint8 and back.shape == (H, W)
    np.testing.assert_array_equal(back, ids)


def test_mask_png_rejects_bad_arguments(tmp_path):
    with pytest.raises(InputError, match="png"):
        write_mask_png(tmp_path / "m.jpg", (H, W), [])
    with pytest.raises(InputError, match="mask"):
        write_mask_png(tmp_path / "m.png", (H + 1, W), [make_object()])
    with pytest.raises(InputError, match="255"):
        instance_mask((H, W), [make_object()] * 256)
